"""PyTorch student -> single-file ONNX with omnidrive metadata, checked against PyTorch.

The exported graph takes exactly the tensor `InputSpec.onnx_input_shape` describes (batch
fixed to 1). For robotics-rl-srl students (layout ``rlsrl``) that is an (N, H, W, C) frame
and the graph's first node is the Transpose(0, 3, 2, 1) robotics-rl-srl applies, so the
file is self-describing; `omnidrive compile` folds that Transpose into the input layout.
Normalisation is *not* in the graph: it is metadata, the firmware applies it while it
converts the camera frame.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import onnx
import torch
from torch import nn

from .preprocess import LAYOUTS, InputSpec

OPSET = 18
INPUT_NAME = "frame"
OUTPUT_NAME = "logits"


class ExportError(RuntimeError):
    """The module could not be exported, or the export does not match PyTorch."""


class _WithInputLayout(nn.Module):
    """Applies the layout permutation in front of the student, so it lands in the graph."""

    def __init__(self, student: nn.Module, perm: Optional[tuple]) -> None:
        super().__init__()
        self.student = student
        self.perm = perm

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.perm is not None:
            x = x.permute(*self.perm)
        return self.student(x)


def export(student: nn.Module, spec: InputSpec, out: Path, *, dynamo: bool = True,
           extra_metadata: Optional[Dict[str, str]] = None) -> onnx.ModelProto:
    """Exports `student` (in eval mode) to `out` and returns the checked ONNX model.

    ``dynamo=True`` uses torch.export + onnxscript (the supported exporter); ``False`` the
    TorchScript one. Either way: opset 18, batch 1, weights inside the file.
    """
    out = Path(out)
    student = student.eval()
    wrapped = _WithInputLayout(student, LAYOUTS[spec.layout]).eval()
    dummy = torch.zeros(spec.onnx_input_shape, dtype=torch.float32)
    with torch.no_grad():
        try:
            y = wrapped(dummy)
        except Exception as e:  # a wrong input size shows up here, with torch's message
            raise ExportError(f"the student does not accept input {spec.module_input_shape}: {e}") from e
    if y.ndim != 2 or y.shape[0] != 1:
        raise ExportError(f"the student must return (1, n_actions) logits, got {tuple(y.shape)}")
    if y.shape[1] != len(spec.action_names):
        raise ExportError(f"the student has {y.shape[1]} outputs but {len(spec.action_names)} "
                          f"action names were given")
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kwargs = dict(input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], opset_version=OPSET)
        if dynamo:
            prog = torch.onnx.export(wrapped, (dummy,), dynamo=True, external_data=False,
                                     optimize=False, **kwargs)
            if prog is None:
                raise ExportError("torch.onnx.export(dynamo=True) returned no program")
            _fold_constants(prog.model)
            prog.save(str(out), external_data=False)
        else:
            torch.onnx.export(wrapped, (dummy,), str(out), dynamo=False,
                              do_constant_folding=True, **kwargs)
    model = onnx.load(str(out))
    md = spec.to_metadata()
    md["omnidrive.exporter"] = f"torch {torch.__version__} ({'dynamo' if dynamo else 'torchscript'})"
    md.update(extra_metadata or {})
    del model.metadata_props[:]
    for k, v in sorted(md.items()):
        p = model.metadata_props.add()
        p.key, p.value = k, v
    model.producer_name = "omnidrive.export"
    strip_stack_traces(model)
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(out))
    return model


#: Per-node metadata key under which torch's exporter records the Python stack that made the
#: node: absolute source paths (the checkout, the venv's site-packages) and line numbers.
STACK_TRACE_KEY = "pkg.torch.onnx.stack_trace"


def strip_stack_traces(model: onnx.ModelProto) -> int:
    """Removes the exporter's per-node stack traces; returns how many were removed.

    They name the folder the package was imported from, so the same student exported from
    two checkouts (or two virtual environments) gave different bytes, and the pipeline's
    two-run reproducibility depended on where it ran. The other per-node keys (class
    hierarchy, name scopes, fx node) say which module made a node without naming a path,
    and stay.
    """
    removed = 0
    for body in [model.graph, *model.functions]:  # both hold nodes; our ops have no subgraphs
        for node in body.node:
            props = node.metadata_props
            for i in reversed(range(len(props))):
                if props[i].key == STACK_TRACE_KEY:
                    del props[i]
                    removed += 1
    return removed


def _fold_constants(model) -> None:
    """Constant folding and dead-node removal only.

    The exporter's full optimiser also fuses BatchNorm into Conv in float32; we keep the
    BatchNormalization nodes so that `omnidrive compile` folds them in float64 and the
    file still shows the student's real structure.
    """
    from onnx_ir.passes import PassManager
    from onnx_ir.passes import common as common_passes
    from onnxscript.optimizer import _constant_folding

    PassManager([
        _constant_folding.FoldConstantsPass(shape_inference=True, input_size_limit=1 << 20,
                                            output_size_limit=1 << 20),
        common_passes.RemoveUnusedNodesPass(),
        common_passes.RemoveUnusedFunctionsPass(),
        common_passes.RemoveUnusedOpsetsPass(),
    ], steps=2)(model)


def read_spec(path: Path) -> InputSpec:
    """The `InputSpec` stored in an exported file's metadata."""
    m = onnx.load(str(path), load_external_data=False)
    return InputSpec.from_metadata({p.key: p.value for p in m.metadata_props})


def run_torch(student: nn.Module, spec: InputSpec, frames_hwc_u8: np.ndarray) -> np.ndarray:
    """Logits of the PyTorch module on RGB8 frames, preprocessed as `spec` says."""
    x = spec.prepare(frames_hwc_u8)
    perm = LAYOUTS[spec.layout]
    wrapped = _WithInputLayout(student.eval(), perm)
    with torch.no_grad():
        return np.concatenate([wrapped(torch.from_numpy(x[i:i + 1])).numpy()
                               for i in range(x.shape[0])])


def run_onnxruntime(path: Path, frames_hwc_u8: np.ndarray, spec: Optional[InputSpec] = None) -> np.ndarray:
    """Logits of the ONNX file under onnxruntime (one thread, CPU), frame by frame."""
    import onnxruntime as ort

    spec = spec or read_spec(path)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    x = spec.prepare(frames_hwc_u8)
    return np.concatenate([sess.run([OUTPUT_NAME], {INPUT_NAME: x[i:i + 1]})[0]
                           for i in range(x.shape[0])])


@dataclass
class Agreement:
    """How close two logit sets are (the project's parity criterion)."""

    max_abs: float
    max_rel: float
    argmax_agreement: float
    within_tolerance: bool

    def __str__(self) -> str:
        return (f"max abs {self.max_abs:.3g}, max rel {self.max_rel:.3g}, argmax agreement "
                f"{100 * self.argmax_agreement:.1f} %, {'ok' if self.within_tolerance else 'FAIL'}")


def compare(got: np.ndarray, want: np.ndarray, rel: float = 1e-4, abs_: float = 1e-3) -> Agreement:
    """Per element |got - want| <= max(abs_, rel * |want|), plus argmax agreement."""
    got = np.asarray(got, np.float64)
    want = np.asarray(want, np.float64)
    if got.shape != want.shape:
        raise ExportError(f"shape mismatch: {got.shape} vs {want.shape}")
    err = np.abs(got - want)
    ok = bool(np.all(err <= np.maximum(abs_, rel * np.abs(want))))
    return Agreement(max_abs=float(err.max()),
                     max_rel=float((err / np.maximum(np.abs(want), 1e-12)).max()),
                     argmax_agreement=float(np.mean(got.argmax(1) == want.argmax(1))),
                     within_tolerance=ok)


def check_export(path: Path, student: nn.Module, spec: InputSpec,
                 frames_hwc_u8: np.ndarray) -> Agreement:
    """onnxruntime on the exported file vs PyTorch on the same frames."""
    return compare(run_onnxruntime(path, frames_hwc_u8, spec),
                   run_torch(student, spec, frames_hwc_u8))


def sample_frames(spec: InputSpec, n: int = 4, seed: int = 0) -> np.ndarray:
    """Deterministic RGB8 test frames: uniform noise and 8x8-block noise, half each."""
    rng = np.random.default_rng(seed)
    out = rng.integers(0, 256, size=(n, spec.height, spec.width, 3), dtype=np.uint8)
    for i in range(n // 2, n):
        bh, bw = -(-spec.height // 8), -(-spec.width // 8)
        blocks = rng.integers(0, 256, size=(bh, bw, 3), dtype=np.uint8)
        out[i] = np.kron(blocks, np.ones((8, 8, 1), np.uint8))[:spec.height, :spec.width]
    return out
