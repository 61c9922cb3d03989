"""Small generated students for tests and benchmarks (no download, no training).

`custom_cnn(size)` is srl_zoo's CustomCNN layer stack for a ``size``x``size`` input (the
DisCoRL student at 224, seed 002's 64x64 students at 64) with seeded random weights and
non-trivial BatchNorm statistics, so BN folding is actually exercised.
"""

from __future__ import annotations

import torch
from torch import nn

from .rlsrl import CustomCNN


def _conv_out(n: int, k: int, s: int, p: int) -> int:
    return (n + 2 * p - k) // s + 1


def _randomise_bn(seq: nn.Sequential, gen: torch.Generator) -> None:
    for m in seq:
        if isinstance(m, nn.BatchNorm2d):
            c = m.num_features
            with torch.no_grad():
                m.weight.copy_(0.5 + torch.rand(c, generator=gen))
                m.bias.copy_(0.2 * torch.randn(c, generator=gen))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_var.copy_(0.5 + torch.rand(c, generator=gen))


def custom_cnn(size: int = 64, n_actions: int = 4, seed: int = 0) -> CustomCNN:
    """CustomCNN's layers for a size x size input, seeded random weights, eval mode."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    conv = nn.Sequential(
        nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False), nn.BatchNorm2d(64), nn.ReLU(),
        nn.MaxPool2d(3, stride=2, padding=1),
        nn.Conv2d(64, 64, 3, stride=1, padding=1, bias=False), nn.BatchNorm2d(64), nn.ReLU(),
        nn.MaxPool2d(3, stride=2),
        nn.Conv2d(64, 64, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(64), nn.ReLU(),
        nn.MaxPool2d(3, stride=2),
    )
    _randomise_bn(conv, gen)
    s = _conv_out(size, 7, 2, 3)
    s = _conv_out(s, 3, 2, 1)
    s = _conv_out(s, 3, 2, 0)
    s = _conv_out(_conv_out(s, 3, 2, 1), 3, 2, 0)
    if s < 1:
        raise ValueError(f"input {size}x{size} is too small for CustomCNN's layers")
    return CustomCNN(conv, nn.Linear(64 * s * s, n_actions)).eval()


class TinyCNN(nn.Module):
    """A few-thousand-parameter net touching every op the compiler supports on images:
    Conv (with and without bias), BatchNorm, ReLU, MaxPool, AveragePool, Tanh, Clip, Add,
    Flatten, Gemm. Rectangular input on purpose (catches H/W mix-ups)."""

    def __init__(self, n_actions: int = 4, seed: int = 0) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        self.c1 = nn.Conv2d(3, 8, 5, stride=2, padding=2, bias=False)
        self.bn1 = nn.BatchNorm2d(8)
        self.p1 = nn.MaxPool2d(3, stride=2, padding=1)
        self.c2 = nn.Conv2d(8, 8, 3, padding=1)
        self.c3 = nn.Conv2d(8, 8, (3, 1), padding=(1, 0))
        self.p2 = nn.AvgPool2d(2, stride=2)
        self.fc1 = nn.Linear(8 * 6 * 8, 16)
        self.fc2 = nn.Linear(16, n_actions)
        _randomise_bn(nn.Sequential(self.bn1), gen)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.p1(torch.relu(self.bn1(self.c1(x))))
        y = torch.tanh(self.c2(x))
        x = torch.clamp(self.c3(x), -1.0, 2.0) + y
        x = torch.flatten(self.p2(x), 1)
        return self.fc2(torch.relu(self.fc1(x)))


#: TinyCNN input (height, width): 48x64 -> conv 24x32 -> max pool 12x16 -> avg pool 6x8.
TINY_INPUT = (48, 64)
