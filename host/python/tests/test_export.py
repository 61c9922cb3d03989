"""Export parity: PyTorch -> ONNX (onnx.checker + onnxruntime) on generated and real students.

The DisCoRL tests read ../shared/discorl (never copied into the repo) and skip with the
reason printed when it is absent; the generated-model tests always run.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from omnidrive.export import (InputSpec, SpecError, StudentImportError, check_export, compare,
                              export, load_student, read_spec, run_onnxruntime, run_torch,
                              sample_frames)
from omnidrive.export.__main__ import main as cli_main
from omnidrive.export.synth import TINY_INPUT, TinyCNN, custom_cnn

ROOT = Path(__file__).resolve().parents[3]
DISCORL = Path(os.environ.get("OMNIDRIVE_DISCORL", ROOT.parent / "shared" / "discorl"))
PICKLE = DISCORL / "distillation_model.pkl"
REFERENCE = DISCORL / "reference_io.npz"
PICKLE_SHA256 = "1fb6abd72c38f7565a3727b48da93919cdfec76bcfc91866f7043d6a3e7ba73c"

ALLOWED_OPS = {"Conv", "BatchNormalization", "Relu", "MaxPool", "AveragePool", "GlobalAveragePool",
               "Gemm", "MatMul", "Add", "Flatten", "Reshape", "Softmax", "Tanh", "Clip", "Transpose"}


def _discorl_or_skip():
    if not PICKLE.exists() or not REFERENCE.exists():
        reason = f"DisCoRL reference artifacts not found at {DISCORL} (shared/discorl absent)"
        print(f"SKIP: {reason}")
        pytest.skip(reason)


def _ops(model: onnx.ModelProto):
    return [n.op_type for n in model.graph.node]


# ---------------------------------------------------------------- generated models (always run)

def test_tiny_cnn_export_matches_pytorch(tmp_path):
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="unit")
    model = TinyCNN(seed=3)
    onx = export(model, spec, tmp_path / "tiny.onnx")
    assert set(_ops(onx)) <= ALLOWED_OPS, _ops(onx)
    # BatchNorm stays in the graph: the compiler folds it in f64, not the exporter in f32.
    assert "BatchNormalization" in _ops(onx)
    assert [d.dim_value for d in onx.graph.input[0].type.tensor_type.shape.dim] == [1, 3, 48, 64]
    frames = sample_frames(spec, n=6, seed=1)
    a = check_export(tmp_path / "tiny.onnx", model, spec, frames)
    assert a.within_tolerance and a.argmax_agreement == 1.0, str(a)
    assert a.max_abs < 1e-4


def test_export_bytes_do_not_name_the_checkout_or_the_venv(tmp_path):
    """torch's exporter records each node's Python stack with absolute paths; kept, the same
    student exported from two checkouts gave different bytes (the pipeline's two-run
    reproducibility check found it: /work/wt12 vs /work/main)."""
    import omnidrive.export.onnx_export as onnx_export
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="unit")
    onx = export(TinyCNN(seed=3), spec, tmp_path / "tiny.onnx")
    raw = (tmp_path / "tiny.onnx").read_bytes()
    for folder in (Path(onnx_export.__file__).resolve().parents[2], Path(torch.__file__).resolve().parent):
        assert str(folder).encode() not in raw, f"{folder} is in the exported bytes"
    keys = [p.key for n in onx.graph.node for p in n.metadata_props]
    assert onnx_export.STACK_TRACE_KEY not in keys
    # what made each node, without paths, stays (dynamo exporter)
    assert "pkg.torch.onnx.name_scopes" in keys, sorted(set(keys))


def test_strip_stack_traces_counts_and_keeps_other_node_metadata():
    from omnidrive.export.onnx_export import STACK_TRACE_KEY, strip_stack_traces
    node = onnx.helper.make_node("Relu", ["x"], ["y"])
    for k, v in [("a", "1"), (STACK_TRACE_KEY, 'File "/x.py", line 3'), ("b", "2")]:
        p = node.metadata_props.add()
        p.key, p.value = k, v
    graph = onnx.helper.make_graph([node], "g", [onnx.helper.make_tensor_value_info("x", 1, [1])],
                                   [onnx.helper.make_tensor_value_info("y", 1, [1])])
    model = onnx.helper.make_model(graph)
    assert strip_stack_traces(model) == 1
    assert [(p.key, p.value) for p in model.graph.node[0].metadata_props] == [("a", "1"), ("b", "2")]
    assert strip_stack_traces(model) == 0


def test_rlsrl_layout_puts_the_transpose_first(tmp_path):
    spec = InputSpec.make(64, 64, layout="rlsrl", normalisation="imagenet")
    model = custom_cnn(64, seed=5)
    onx = export(model, spec, tmp_path / "s64.onnx")
    assert _ops(onx)[0] == "Transpose"
    perm = [a for a in onx.graph.node[0].attribute if a.name == "perm"][0].ints
    assert list(perm) == [0, 3, 2, 1]
    assert [d.dim_value for d in onx.graph.input[0].type.tensor_type.shape.dim] == [1, 64, 64, 3]
    frames = sample_frames(spec, n=4, seed=2)
    a = check_export(tmp_path / "s64.onnx", model, spec, frames)
    assert a.within_tolerance and a.argmax_agreement == 1.0, str(a)


def test_transpose_is_height_width_swap_not_identity(tmp_path):
    """A non-square input catches a layout that silently reads H for W."""
    spec = InputSpec.make(48, 64, layout="rlsrl", normalisation="raw255")

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.c = torch.nn.Conv2d(3, 2, 3, stride=2)
            self.fc = torch.nn.Linear(2 * 31 * 23, 4)

        def forward(self, x):
            assert x.shape[2:] == (64, 48)  # (N, C, W, H)
            return self.fc(torch.flatten(self.c(x), 1))

    net = Net().eval()
    export(net, spec, tmp_path / "t.onnx")
    frames = sample_frames(spec, n=2)
    a = compare(run_onnxruntime(tmp_path / "t.onnx", frames), run_torch(net, spec, frames))
    assert a.within_tolerance


def test_metadata_round_trip(tmp_path):
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="imagenet",
                          action_names=["a", "b", "c", "d"])
    export(TinyCNN(), spec, tmp_path / "m.onnx")
    back = read_spec(tmp_path / "m.onnx")
    assert back.height == 48 and back.width == 64 and back.layout == "nchw"
    assert back.normalisation == "imagenet" and list(back.action_names) == ["a", "b", "c", "d"]
    np.testing.assert_allclose(back.mean_u8, [123.675, 116.28, 103.53], rtol=1e-6)
    np.testing.assert_allclose(back.std_u8, [58.395, 57.12, 57.375], rtol=1e-6)
    m = onnx.load(str(tmp_path / "m.onnx"))
    md = {p.key: p.value for p in m.metadata_props}
    assert md["omnidrive.model_layout"] == "NCHW" and md["omnidrive.channel_order"] == "RGB"
    assert m.opset_import[0].version == 18
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in m.graph.initializer)


def test_perframe_metadata_round_trip(tmp_path):
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="perframe")
    export(TinyCNN(), spec, tmp_path / "m.onnx")
    assert read_spec(tmp_path / "m.onnx").normalisation == "perframe"
    md = {p.key: p.value for p in onnx.load(str(tmp_path / "m.onnx")).metadata_props}
    assert md["omnidrive.perframe_eps_u8"] == "1.0"


def test_prepare_normalises_in_u8_units():
    spec = InputSpec.make(2, 2, layout="nchw", normalisation="imagenet")
    f = np.full((1, 2, 2, 3), 255, np.uint8)
    x = spec.prepare(f)
    assert x.shape == (1, 3, 2, 2)
    np.testing.assert_allclose(x[0, :, 0, 0], (1 - np.array([0.485, 0.456, 0.406])) /
                               np.array([0.229, 0.224, 0.225]), rtol=1e-5)
    with pytest.raises(SpecError):
        spec.prepare(np.zeros((1, 3, 2, 3), np.uint8))
    with pytest.raises(SpecError):
        InputSpec.make(2, 2, layout="nhwc", normalisation="raw255")


def test_wrong_action_count_is_refused(tmp_path):
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="raw255", action_names=["x"])
    with pytest.raises(Exception, match="4 outputs but 1 action names"):
        export(TinyCNN(), spec, tmp_path / "x.onnx")


def test_torchscript_exporter_also_matches(tmp_path):
    spec = InputSpec.make(*TINY_INPUT, layout="nchw", normalisation="raw255")
    model = TinyCNN(seed=1)
    export(model, spec, tmp_path / "ts.onnx", dynamo=False)
    a = check_export(tmp_path / "ts.onnx", model, spec, sample_frames(spec, 2))
    assert a.within_tolerance and a.argmax_agreement == 1.0, str(a)


def test_importer_refuses_foreign_classes(tmp_path):
    import pickle

    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps({"model": os.getcwd}))  # os.getcwd: not a student
    with pytest.raises(StudentImportError, match="posix.getcwd|os.getcwd"):
        load_student(p)


def test_cli_synth(tmp_path, capsys):
    rc = cli_main(["--synth", "tiny", "-o", str(tmp_path / "c.onnx"), "--input-norm", "unit"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "argmax agreement 100.0 %" in out
    assert read_spec(tmp_path / "c.onnx").normalisation == "unit"


# ------------------------------------------------------------- the published DisCoRL student

@pytest.fixture(scope="module")
def student():
    _discorl_or_skip()
    return load_student(PICKLE)


def test_pickle_import_rebuilds_custom_cnn(student):
    model, info = student
    assert info.sha256 == PICKLE_SHA256
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride, c.padding) for c in convs] == [
        (3, 64, (7, 7), (2, 2), (3, 3)), (64, 64, (3, 3), (1, 1), (1, 1)),
        (64, 64, (3, 3), (2, 2), (1, 1))]
    assert all(c.bias is None for c in convs)
    assert model.fc.in_features == 2304 and model.fc.out_features == 4
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules()) == 3


@pytest.mark.parametrize("norm,key", [("raw255", "logits_raw255_transposed"),
                                      ("imagenet", "logits_imagenet_transposed")])
def test_discorl_student_parity(student, tmp_path, norm, key):
    model, _ = student
    ref = np.load(REFERENCE)
    frames, want = ref["frames_hwc_rgb_u8"], ref[key]
    spec = InputSpec.make(224, 224, layout="rlsrl", normalisation=norm)
    onx = export(model, spec, tmp_path / f"student_{norm}.onnx")
    assert _ops(onx)[0] == "Transpose" and set(_ops(onx)) <= ALLOWED_OPS
    pt = run_torch(model, spec, frames)
    ort_ = run_onnxruntime(tmp_path / f"student_{norm}.onnx", frames)
    for name, got in (("pytorch", pt), ("onnxruntime", ort_)):
        a = compare(got, want)
        print(f"{norm} {name} vs reference: {a}")
        assert a.within_tolerance, f"{name}: {a}"
        assert a.argmax_agreement == 1.0, f"{name}: {a}"
