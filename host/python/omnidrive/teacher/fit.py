"""A small MLP teacher on ground-truth state, fitted to an oracle's ``actions_proba`` and
exported to ONNX: a stand-in for an RL-trained teacher with the same interface.

The loss is the cross-entropy of the MLP's softmax against the stored teacher
probabilities (= KL up to the targets' entropy), Adam, a held-out split, and the
best-validation weights kept, like the student's distillation. The export is checked with
``onnx.checker`` and onnxruntime against PyTorch on held-out states.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .state import STATE_FIELDS, STATE_LAYOUT, STATE_LEN, StateData

OPSET = 18
INPUT_NAME = "state"
OUTPUT_NAME = "logits"
ACTION_NAMES = ("+x", "-x", "+y", "-y")


class TeacherExportError(RuntimeError):
    """The export does not match PyTorch or does not pass onnx.checker."""


class TeacherMLP(nn.Module):
    """state (1, 6) -> logits (1, 4): Linear + ReLU layers (ops omnidrive's importer runs)."""

    def __init__(self, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        layers: List[nn.Module] = []
        width = STATE_LEN
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 4))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class RelativeStateAdapter(nn.Module):
    """Runs a policy trained on robotics-rl-srl's 2-float ground truth (robot - target,
    ``RELATIVE_POS = True``) on omnidrive's 6-float state: a fixed Linear picks rel_x, rel_y
    (indices 4, 5), so the graph stays in the importer's op set (no Slice/Gather)."""

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        self.select = nn.Linear(STATE_LEN, 2, bias=False)
        with torch.no_grad():
            self.select.weight.zero_()
            self.select.weight[0, 4] = 1.0
            self.select.weight[1, 5] = 1.0
        self.select.weight.requires_grad_(False)
        self.policy = policy

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.policy(self.select(x))


@dataclass
class FitConfig:
    hidden: Sequence[int] = (64, 64)
    epochs: int = 40
    batch_size: int = 64
    lr: float = 3e-3
    validation: float = 0.2
    seed: int = 0
    threads: int = 1
    progress: bool = True


@dataclass
class FitResult:
    model: TeacherMLP
    history: List[Dict[str, float]]
    best_epoch: int
    val_agreement: float   # argmax agreement with the teacher on held-out states
    val_states: np.ndarray
    seconds: float


def _soft_ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return -(target * F.log_softmax(logits, dim=1)).sum(1).mean()


def fit(data: StateData, cfg: FitConfig) -> FitResult:
    """Fits a TeacherMLP to ``data`` (tqdm progress over epochs)."""
    from tqdm import tqdm

    t0 = time.time()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(max(1, cfg.threads))
    rng = np.random.default_rng(cfg.seed)
    n = len(data)
    if n < 10:
        raise ValueError(f"{n} states are too few to fit a teacher (record more episodes)")
    idx = rng.permutation(n)
    n_val = max(1, int(round(n * cfg.validation)))
    val, tr = idx[:n_val], idx[n_val:]
    x = torch.from_numpy(data.states)
    p = torch.from_numpy(data.actions_proba / data.actions_proba.sum(1, keepdims=True))
    model = TeacherMLP(cfg.hidden)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    best, best_state, best_epoch = float("inf"), None, -1
    history = []
    bar = tqdm(range(cfg.epochs), desc="fit teacher", unit="epoch", disable=not cfg.progress)
    for epoch in bar:
        model.train()
        perm = torch.from_numpy(rng.permutation(tr))
        total = 0.0
        for i in range(0, len(perm), cfg.batch_size):
            b = perm[i:i + cfg.batch_size]
            loss = _soft_ce(model(x[b]), p[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(b)
        model.eval()
        with torch.no_grad():
            lv = model(x[val])
            vloss = float(_soft_ce(lv, p[val]))
            agree = float((lv.argmax(1) == p[val].argmax(1)).float().mean())
        history.append({"epoch": epoch, "train_loss": total / len(tr), "val_loss": vloss, "val_agreement": agree})
        if vloss < best:
            best, best_epoch = vloss, epoch
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        bar.set_postfix(val_loss=f"{vloss:.4f}", agree=f"{agree:.3f}")
    assert best_state is not None
    model.load_state_dict(best_state)
    model.eval()
    return FitResult(model, history, best_epoch, history[best_epoch]["val_agreement"],
                     data.states[val], time.time() - t0)


def teacher_metadata(output: str = "logits", extra: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """The metadata ``omnidrive --teacher onnx:PATH`` reads."""
    md = {
        "omnidrive.state_layout": STATE_LAYOUT,
        "omnidrive.state_fields": json.dumps(list(STATE_FIELDS)),
        "omnidrive.teacher_output": output,
        "omnidrive.action_names": json.dumps(list(ACTION_NAMES)),
    }
    md.update(extra or {})
    return md


def export_teacher(module: nn.Module, out: Path, *, output: str = "logits",
                   extra_metadata: Optional[Dict[str, str]] = None) -> "onnx.ModelProto":
    """Exports a policy on the 6-float state to a single-file ONNX (opset 18, batch 1)."""
    import onnx

    if output not in ("logits", "probabilities"):
        raise ValueError(f"output must be 'logits' or 'probabilities', not {output!r}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    module = module.eval()
    dummy = torch.zeros(1, STATE_LEN)
    with torch.no_grad():
        y = module(dummy)
    if tuple(y.shape) != (1, 4):
        raise TeacherExportError(f"the policy must map (1, {STATE_LEN}) to (1, 4), got {tuple(y.shape)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prog = torch.onnx.export(module, (dummy,), dynamo=True, external_data=False, optimize=True,
                                 input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], opset_version=OPSET,
                                 verbose=False)
        if prog is None:
            raise TeacherExportError("torch.onnx.export(dynamo=True) returned no program")
        prog.save(str(out), external_data=False)
    model = onnx.load(str(out))
    md = teacher_metadata(output, extra_metadata)
    md["omnidrive.exporter"] = f"torch {torch.__version__} (dynamo)"
    del model.metadata_props[:]
    for k, v in sorted(md.items()):
        e = model.metadata_props.add()
        e.key, e.value = k, v
    model.producer_name = "omnidrive.teacher"
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(out))
    return model


def check_export(module: nn.Module, path: Path, states: np.ndarray, atol: float = 1e-4) -> float:
    """Max |onnxruntime - PyTorch| over ``states`` (one at a time, batch 1); raises above atol."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    if list(inp.shape) != [1, STATE_LEN]:
        raise TeacherExportError(f"exported input shape {inp.shape}, expected [1, {STATE_LEN}]")
    worst = 0.0
    module = module.eval()
    with torch.no_grad():
        for s in np.asarray(states, np.float32):
            want = module(torch.from_numpy(s[None])).numpy()
            got = sess.run(None, {inp.name: s[None]})[0]
            worst = max(worst, float(np.abs(got - want).max()))
    if not worst <= atol:
        raise TeacherExportError(f"onnxruntime differs from PyTorch by {worst:.3g} (> {atol})")
    return worst


def fit_log(result: FitResult, cfg: FitConfig, data: StateData, parity: float) -> Dict:
    return {
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "state_layout": STATE_LAYOUT,
        "rows": len(data),
        "sources": data.sources,
        "best_epoch": result.best_epoch,
        "val_agreement": result.val_agreement,
        "onnxruntime_max_abs_diff": parity,
        "seconds": result.seconds,
        "history": result.history,
    }
