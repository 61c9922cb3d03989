"""Distilling teacher action distributions into one student, robotics-rl-srl style.

Adam (lr 1e-3), minibatches of 32, 20 % of the frames held out for validation, the
student with the best validation loss kept (robotics-rl-srl saves a checkpoint whenever
the validation loss improves). Frames are preprocessed exactly as the exported model's
metadata says (`InputSpec`: normalisation, then the robotics-rl-srl (N,H,W,C)->(N,C,W,H)
transpose), so the runtime on the robot computes the same input tensor.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, List, Optional

import numpy as np
import torch

from ..export.preprocess import LAYOUTS, PERFRAME_EPS_U8, InputSpec
from .dataset import DistillData
from .loss import MODES, TEMPERATURE, kd_loss
from .student import make_student

BATCH_SIZE = 32
VALIDATION_SIZE = 0.2
LEARNING_RATE = 1e-3


class TrainError(Exception):
    """Training cannot start or went wrong (too little data, non-finite loss)."""


@dataclass
class TrainConfig:
    """Everything that decides a training run (stored in the run's log)."""

    size: int = 64
    epochs: int = 10
    seed: int = 0
    batch_size: int = BATCH_SIZE
    lr: float = LEARNING_RATE
    validation: float = VALIDATION_SIZE
    loss: str = "rlsrl"
    temperature: float = TEMPERATURE
    normalisation: str = "imagenet"
    layout: str = "rlsrl"
    threads: int = 2
    progress: bool = True

    def spec(self, n_actions: int = 4) -> InputSpec:
        from ..export.preprocess import OMNIROBOT_ACTIONS

        names = OMNIROBOT_ACTIONS if n_actions == 4 else tuple(f"a{i}" for i in range(n_actions))
        return InputSpec.make(self.size, self.size, self.layout, self.normalisation, names)


@dataclass
class EpochStats:
    epoch: int
    train_loss: float
    val_loss: float
    val_agreement: float  # student argmax == teacher argmax on held-out frames
    seconds: float


@dataclass
class TrainResult:
    model: torch.nn.Module
    spec: InputSpec
    history: List[EpochStats] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = math.inf
    n_train: int = 0
    n_val: int = 0
    seconds: float = 0.0

    def to_json(self) -> dict:
        return {"history": [asdict(h) for h in self.history], "best_epoch": self.best_epoch,
                "best_val_loss": self.best_val_loss, "n_train": self.n_train,
                "n_val": self.n_val, "seconds": self.seconds}


def model_input(frames_u8: torch.Tensor, spec: InputSpec) -> torch.Tensor:
    """(N,H,W,3) uint8 frames -> the tensor the PyTorch student is called with.

    Same arithmetic as `InputSpec.prepare` followed by the layout permutation the exported
    graph applies: ``(u8 - mean_u8) / std_u8`` per channel, then (N,C,W,H) for ``rlsrl``.
    """
    x = frames_u8.float()
    if spec.channel_order == "BGR":
        x = x.flip(-1)
    if spec.normalisation == "perframe":
        # per frame and channel, as `InputSpec.prepare` and the runtime compute it
        x64 = x.double()
        m = x64.mean(dim=(1, 2), keepdim=True)
        sd = ((x64 - m) ** 2).mean(dim=(1, 2), keepdim=True).sqrt()
        x = (x - m.float()) / (sd.float() + PERFRAME_EPS_U8)
    else:
        mean = torch.tensor(spec.mean_u8, dtype=torch.float32)
        std = torch.tensor(spec.std_u8, dtype=torch.float32)
        x = (x - mean) / std
    perm = LAYOUTS[spec.layout]
    return x.permute(*perm).contiguous() if perm else x.permute(0, 3, 1, 2).contiguous()


def split(n: int, validation: float, seed: int) -> tuple:
    """Random (train, validation) index split; at least one frame on each side."""
    rng = np.random.default_rng(seed)
    idx = rng.permutation(n)
    n_val = int(round(validation * n))
    if n_val < 1 or n - n_val < 1:
        raise TrainError(f"{n} frames cannot be split {100 * (1 - validation):.0f}/"
                         f"{100 * validation:.0f} into training and validation; generate more data")
    return np.sort(idx[n_val:]), np.sort(idx[:n_val])


def _batches(idx: np.ndarray, batch: int, rng: Optional[np.random.Generator]) -> List[np.ndarray]:
    if rng is not None:
        idx = rng.permutation(idx)
    return [idx[i:i + batch] for i in range(0, len(idx), batch)]


def evaluate(model: torch.nn.Module, data: DistillData, idx: np.ndarray, cfg: TrainConfig,
             spec: InputSpec) -> tuple:
    """(mean loss, teacher-argmax agreement) of `model` in eval mode on frames `idx`."""
    model.eval()
    frames = torch.from_numpy(data.frames)
    proba = torch.from_numpy(data.actions_proba)
    total, n, agree = 0.0, 0, 0
    with torch.no_grad():
        for b in _batches(idx, 256, None):
            logits = model(model_input(frames[b], spec))
            loss = kd_loss(logits, proba[b], cfg.loss, cfg.temperature)
            total += float(loss) * len(b)
            n += len(b)
            agree += int((logits.argmax(1) == proba[b].argmax(1)).sum())
    return total / max(n, 1), agree / max(n, 1)


def train(data: DistillData, cfg: TrainConfig,
          on_epoch: Optional[Callable[[EpochStats], None]] = None,
          init_state: Optional[dict] = None) -> TrainResult:
    """Trains a student on `data` (fresh, or from `init_state` to continue a run); returns
    the best-validation student (eval mode)."""
    if cfg.loss not in MODES:
        raise TrainError(f"unknown loss {cfg.loss!r}; use one of {MODES}")
    if data.frames.shape[1:3] != (cfg.size, cfg.size):
        raise TrainError(f"frames are {data.frames.shape[1:3]}, the student wants "
                         f"{cfg.size}x{cfg.size}; load the data with that size")
    if cfg.epochs < 1:
        raise TrainError("epochs must be >= 1")
    torch.set_num_threads(max(1, cfg.threads))
    spec = cfg.spec(data.n_actions)
    model = make_student(cfg.size, data.n_actions, cfg.seed)
    if init_state is not None:
        model.load_state_dict(init_state)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    tr_idx, va_idx = split(len(data), cfg.validation, cfg.seed)
    frames = torch.from_numpy(data.frames)
    proba = torch.from_numpy(data.actions_proba)
    rng = np.random.default_rng(cfg.seed + 1)
    result = TrainResult(model=model, spec=spec, n_train=len(tr_idx), n_val=len(va_idx))
    best_state = copy.deepcopy(model.state_dict())
    t_start = time.monotonic()
    for epoch in range(1, cfg.epochs + 1):
        t0 = time.monotonic()
        model.train()
        batches = _batches(tr_idx, cfg.batch_size, rng)
        bar = None
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(batches), desc=f"epoch {epoch}/{cfg.epochs}", unit="batch",
                       leave=False)
        total, n = 0.0, 0
        for b in batches:
            if len(b) < 2:  # BatchNorm needs two samples in training mode
                continue
            logits = model(model_input(frames[b], spec))
            loss = kd_loss(logits, proba[b], cfg.loss, cfg.temperature)
            if not torch.isfinite(loss):
                raise TrainError(f"non-finite loss at epoch {epoch}; lower the learning rate")
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
            n += len(b)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{total / n:.5f}")
        if bar is not None:
            bar.close()
        val_loss, agreement = evaluate(model, data, va_idx, cfg, spec)
        stats = EpochStats(epoch, total / max(n, 1), val_loss, agreement, time.monotonic() - t0)
        result.history.append(stats)
        if val_loss < result.best_val_loss:
            result.best_val_loss, result.best_epoch = val_loss, epoch
            best_state = copy.deepcopy(model.state_dict())
        if on_epoch is not None:
            on_epoch(stats)
    model.load_state_dict(best_state)
    model.eval()
    result.seconds = time.monotonic() - t_start
    return result
