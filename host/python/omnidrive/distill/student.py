"""The student: srl_zoo's CustomCNN (the DisCoRL student's layers) at any square input size.

The layer stack is the one read from the published DisCoRL pickle (see
``shared/discorl/README.md``); only the flatten width depends on the input size: 2304 at
224x224 (the published student), 64 at 64x64. We build it as
`omnidrive.export.rlsrl.CustomCNN` (``conv_layers`` + ``fc``) so that a trained student has
the same module names as an imported robotics-rl-srl one and exports the same way.

Default input 64x64: DisCoRL's seed-002 students used it, it costs about 1/12 of the
multiply-adds of 224x224 (20 M vs 241 M per frame), so training and inference on two
shared CPU cores take minutes instead of hours, and the three task markers (red target,
blue circle centre, yellow chaser) stay several pixels wide at the camera's scale.
"""

from __future__ import annotations

import torch
from torch import nn

from ..export.rlsrl import CustomCNN

#: Input sizes the student is documented and tested for.
DEFAULT_SIZE = 64
PUBLISHED_SIZE = 224


def conv_layers() -> nn.Sequential:
    """CustomCNN's conv_layers (three conv/BN/ReLU/max-pool blocks, 64 channels)."""
    return nn.Sequential(
        nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False), nn.BatchNorm2d(64),
        nn.ReLU(inplace=True), nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
        nn.Conv2d(64, 64, kernel_size=3, stride=1, padding=1, bias=False), nn.BatchNorm2d(64),
        nn.ReLU(inplace=True), nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 64, kernel_size=3, stride=2, padding=1, bias=False), nn.BatchNorm2d(64),
        nn.ReLU(inplace=True), nn.MaxPool2d(kernel_size=3, stride=2),
    )


def flatten_width(size: int) -> int:
    """Width of the flattened conv output for a size x size input (2304 at 224, 64 at 64)."""
    with torch.no_grad():
        return int(conv_layers().eval()(torch.zeros(1, 3, size, size)).numel())


def make_student(size: int = DEFAULT_SIZE, n_actions: int = 4, seed: int = 0) -> CustomCNN:
    """A freshly initialised CustomCNN for a size x size RGB input returning logits."""
    if size < 32:
        raise ValueError(f"input size {size} is too small for CustomCNN (three stride-2 convs "
                         f"and three max pools need at least 32x32)")
    torch.manual_seed(seed)
    conv = conv_layers()
    fc = nn.Linear(flatten_width(size), n_actions)
    return CustomCNN(conv, fc)
