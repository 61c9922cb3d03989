"""Pluggable teachers: the ground-truth state, fitting an MLP teacher to an oracle dataset,
its ONNX export, and the exported file driving `omnidrive eval` / `omnidrive sim dataset`
through `--teacher onnx:PATH` (the Rust OnnxStateTeacher on omnidrive-onnx's interpreter).

The closed-loop tests need the `omnidrive` binary: $OMNIDRIVE_BIN (set by
scripts/test.d/55-teacher.sh), else $CARGO_TARGET_DIR (or target)/{release,debug}/omnidrive.

Measured on the dev machine (2 loaded cores, debug build): datasets TR on-policy 10 episodes
(seed 100) + grid walker 2 episodes (seed 200), 3012 states; fit 40 epochs in ~2 s, held-out
argmax agreement 0.978; onnxruntime vs PyTorch max |diff| 1.4e-6; `omnidrive eval --task TR
--episodes 10 --seed 7`: ONNX teacher 246.70 ± 3.47, oracle 246.70 ± 3.47 (100 %).
"""

from __future__ import annotations

import json
import os
import subprocess
import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from omnidrive.teacher import (STATE_FIELDS, STATE_LAYOUT, FitConfig, RelativeStateAdapter, TeacherDataError,
                               TeacherExportError, check_export, export_teacher, fit, load_states,
                               state_vectors)
from omnidrive.teacher.__main__ import main as teacher_main

ROOT = Path(__file__).resolve().parents[3]

# closed-loop acceptance: the fitted teacher keeps >= 90 % of the oracle's mean TR reward
EVAL_EPISODES = 10
EVAL_SEED = 7
MIN_FRACTION_OF_ORACLE = 0.90


def omnidrive_bin() -> Path:
    env = os.environ.get("OMNIDRIVE_BIN")
    if env:
        p = Path(env)
        assert p.is_file(), f"OMNIDRIVE_BIN={env} does not exist"
        return p
    for d in (Path(os.environ.get("CARGO_TARGET_DIR") or ROOT / "target"),):
        for prof in ("release", "debug"):
            p = d / prof / "omnidrive"
            if p.is_file():
                return p
    pytest.skip("no omnidrive binary: build it (cargo build -p omnidrive-host) or set OMNIDRIVE_BIN")


def run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, RUST_BACKTRACE="0")
    return subprocess.run([str(omnidrive_bin()), *args], capture_output=True, text=True, env=env, timeout=600)


def ok(*args: str) -> str:
    r = run(*args)
    assert r.returncode == 0, f"omnidrive {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"
    return r.stdout


# ---------------------------------------------------------------- state layout

def test_state_vector_layout_matches_the_rust_side():
    # the same numbers as ground_truth.rs `layout_is_robot_object_then_robot_minus_object`
    s = state_vectors(np.array([[0.5, -0.25]]), np.array([[-0.125, 0.75]]))
    assert s.dtype == np.float32 and s.shape == (1, 6)
    np.testing.assert_array_equal(s[0], [0.5, -0.25, -0.125, 0.75, 0.625, -1.0])
    assert STATE_FIELDS == ("robot_x", "robot_y", "object_x", "object_y", "rel_x", "rel_y")


def _gt_dataset(root: Path, task: str, with_objects: bool) -> Path:
    d = root / f"ds_{task}_{int(with_objects)}"
    d.mkdir()
    starts = np.array([1, 0, 0, 1, 0], bool)
    robot = np.arange(10, dtype=np.float64).reshape(5, 2) / 10
    proba = np.tile(np.array([0.7, 0.1, 0.1, 0.1], np.float32), (5, 1))
    np.savez(d / "preprocessed_data.npz", actions=np.zeros(5, np.int64), actions_proba=proba,
             rewards=np.zeros(5, np.int64), episode_starts=starts)
    gt = dict(target_positions=np.array([[0.1, 0.2], [-0.3, 0.4]]), ground_truth_states=robot,
              images_path=np.array([f"x/{i}" for i in range(5)]))
    if with_objects:
        gt["object_positions"] = np.full((5, 2), 0.5)
    np.savez(d / "ground_truth.npz", **gt)
    (d / "dataset_config.json").write_text(json.dumps({"task": task}))
    return d


def test_load_states_uses_per_step_objects_or_the_episode_target(tmp_path):
    d = load_states([_gt_dataset(tmp_path, "TE", with_objects=True)])
    np.testing.assert_allclose(d.states[:, 2:4], 0.5)
    np.testing.assert_allclose(d.states[:, 4:6], d.states[:, 0:2] - 0.5, atol=1e-7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # TR: the start target is exact, no warning
        d = load_states([_gt_dataset(tmp_path, "TR", with_objects=False)])
    np.testing.assert_allclose(d.states[:3, 2:4], [[0.1, 0.2]] * 3, atol=1e-7)
    np.testing.assert_allclose(d.states[3:, 2:4], [[-0.3, 0.4]] * 2, atol=1e-7)
    with pytest.warns(UserWarning, match="stale for a moving object"):
        load_states([_gt_dataset(tmp_path, "TE", with_objects=False)])


def test_load_states_errors_say_what_is_wrong(tmp_path):
    with pytest.raises(TeacherDataError, match="not a dataset"):
        load_states([tmp_path / "nothing"])
    d = _gt_dataset(tmp_path, "TR", with_objects=True)
    g = dict(np.load(d / "ground_truth.npz"))
    g["ground_truth_states"] = g["ground_truth_states"][:4]
    np.savez(d / "ground_truth.npz", **g)
    with pytest.raises(TeacherDataError, match="one row per step"):
        load_states([d])


def test_relative_adapter_feeds_robot_minus_object_only():
    torch.manual_seed(0)
    inner = torch.nn.Linear(2, 4)
    a = RelativeStateAdapter(inner)
    x = torch.randn(3, 6)
    torch.testing.assert_close(a(x), inner(x[:, 4:6]))
    assert not any(p.requires_grad for p in a.select.parameters())


def test_export_refuses_a_policy_without_four_outputs(tmp_path):
    with pytest.raises(TeacherExportError, match=r"\(1, 4\)"):
        export_teacher(torch.nn.Linear(6, 3), tmp_path / "bad.onnx")


# ---------------------------------------------------------------- closed loop

@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("teacher_ds")
    ok("sim", "dataset", "--task", "TR", "--episodes", "10", "--size", "16", "--seed", "100",
       "--out", str(root / "tr"))
    ok("sim", "dataset", "--task", "TR", "--episodes", "2", "--size", "16", "--seed", "200",
       "--mode", "walker", "--out", str(root / "tr_walk"))
    return [root / "tr", root / "tr_walk"]


@pytest.fixture(scope="module")
def fitted(datasets, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "tr_teacher.onnx"
    data = load_states(datasets)
    assert len(data) == 10 * 251 + 2 * 251
    g = np.load(datasets[0] / "ground_truth.npz")
    assert g["object_positions"].shape == g["ground_truth_states"].shape  # the writer's per-step object
    res = fit(data, FitConfig(epochs=40, seed=0, threads=1))
    export_teacher(res.model, out)
    return res, out


def test_fit_learns_the_oracle_and_export_matches_pytorch(fitted):
    res, out = fitted
    assert res.val_agreement >= 0.95, f"held-out argmax agreement {res.val_agreement:.3f}"
    hist = [h["val_loss"] for h in res.history]
    assert hist[res.best_epoch] == min(hist) and hist[res.best_epoch] < hist[0]
    m = onnx.load(str(out))
    onnx.checker.check_model(m, full_check=True)
    md = {p.key: p.value for p in m.metadata_props}
    assert md["omnidrive.state_layout"] == STATE_LAYOUT and md["omnidrive.teacher_output"] == "logits"
    assert m.opset_import[0].version == 18
    dims = [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == [1, 6]
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in m.graph.initializer)
    assert check_export(res.model, out, res.val_states[:100]) < 1e-4


def _eval(teacher: str, tmp: Path, name: str) -> dict:
    j = tmp / f"{name}.json"
    ok("eval", "--teacher", teacher, "--task", "TR", "--episodes", str(EVAL_EPISODES), "--seed", str(EVAL_SEED),
       "--json", str(j))
    return json.loads(j.read_text())


def test_onnx_teacher_in_omnidrive_eval_keeps_the_oracles_reward(fitted, tmp_path):
    _, out = fitted
    onnx_r = _eval(f"onnx:{out}", tmp_path, "onnx")
    oracle_r = _eval("oracle", tmp_path, "oracle")
    assert onnx_r["policy"] == "teacher (onnx:tr_teacher.onnx)" and onnx_r["episodes"] == EVAL_EPISODES
    assert oracle_r["mean"] > 200, oracle_r  # the oracle reaches TR's target in every episode
    frac = onnx_r["mean"] / oracle_r["mean"]
    print(f"TR over {EVAL_EPISODES} episodes, seed {EVAL_SEED}: ONNX teacher {onnx_r['mean']:.2f} ± "
          f"{onnx_r['std']:.2f}, oracle {oracle_r['mean']:.2f} ± {oracle_r['std']:.2f} ({100 * frac:.1f} %)")
    assert frac >= MIN_FRACTION_OF_ORACLE, (onnx_r, oracle_r)


def test_onnx_teacher_records_a_dataset_under_its_name(fitted, tmp_path):
    _, out = fitted
    ds = tmp_path / "tr_onnx"
    stdout = ok("sim", "dataset", "--task", "TR", "--episodes", "2", "--size", "16", "--seed", "300",
                "--teacher", f"onnx:{out}", "--out", str(ds))
    cfg = json.loads((ds / "dataset_config.json").read_text())
    assert cfg["teacher"] == "onnx:tr_teacher.onnx" and cfg["task"] == "TR"
    p = np.load(ds / "preprocessed_data.npz")["actions_proba"]
    assert p.shape == (502, 4) and np.allclose(p.sum(1), 1, atol=1e-5)
    mean = float(stdout.strip().rsplit(" ", 1)[-1])
    assert mean > 200, stdout


def test_rust_side_refuses_a_wrongly_declared_output(fitted, tmp_path):
    _, out = fitted
    m = onnx.load(str(out))
    for p in m.metadata_props:
        if p.key == "omnidrive.teacher_output":
            p.value = "probabilities"  # it outputs logits: not a distribution
    bad = tmp_path / "declared_probs.onnx"
    onnx.save(m, str(bad))
    r = run("eval", "--teacher", f"onnx:{bad}", "--task", "TR", "--episodes", "1")
    assert r.returncode != 0 and "is not a probability distribution" in r.stderr, r.stderr
    # the spec overrides the metadata
    r = run("eval", "--teacher", f"onnx-logits:{bad}", "--task", "TR", "--episodes", "1")
    assert r.returncode == 0, r.stderr


def test_cli_fit_writes_the_onnx_and_its_log(datasets, tmp_path):
    out = tmp_path / "cli_teacher.onnx"
    assert teacher_main(["fit", "--data", str(datasets[1]), "--out", str(out), "--epochs", "3",
                         "--no-progress", "--hidden", "16"]) == 0
    log = json.loads((tmp_path / "cli_teacher_fit_log.json").read_text())
    assert log["rows"] == 502 and len(log["history"]) == 3 and log["state_layout"] == STATE_LAYOUT
    assert log["onnxruntime_max_abs_diff"] < 1e-4
    ok("eval", "--teacher", f"onnx:{out}", "--task", "TR", "--episodes", "1")
    assert teacher_main(["fit", "--data", str(tmp_path / "missing"), "--out", str(out)]) == 2


def test_a_relative_state_policy_runs_through_the_adapter(tmp_path):
    # robotics-rl-srl's ground-truth agents see robot - target only: move against it
    torch.manual_seed(0)
    inner = torch.nn.Linear(2, 4)
    with torch.no_grad():
        inner.weight.copy_(torch.tensor([[-10.0, 0.0], [10.0, 0.0], [0.0, -10.0], [0.0, 10.0]]))
        inner.bias.zero_()
    out = tmp_path / "rel_teacher.onnx"
    adapter = RelativeStateAdapter(inner)
    export_teacher(adapter, out)
    assert check_export(adapter, out, np.random.default_rng(0).uniform(-0.8, 0.8, (20, 6))) < 1e-5
    j = tmp_path / "rel.json"
    ok("eval", "--teacher", f"onnx:{out}", "--task", "TR", "--episodes", "3", "--seed", str(EVAL_SEED),
       "--json", str(j))
    oracle = _eval("oracle", tmp_path, "oracle_rel")
    # greedy descent on robot - target is the TR oracle's choice away from the walls
    assert json.loads(j.read_text())["mean"] >= MIN_FRACTION_OF_ORACLE * np.mean(oracle["rewards"][:3])
