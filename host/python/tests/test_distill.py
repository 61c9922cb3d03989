"""Distillation: robotics-rl-srl layout loading, the loss, the student, training, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from PIL import Image
from torch.nn import functional as F

from omnidrive.distill import (DatasetError, TrainConfig, area_resize, flatten_width, kd_loss,
                               load, load_one, make_student, model_input, resolve_image, train)
from omnidrive.distill.__main__ import main as cli_main
from omnidrive.export import InputSpec, read_spec


def synth_dataset(root: Path, name: str, n_episodes: int = 4, steps: int = 40, size: int = 64,
                  seed: int = 0, with_ext: bool = False) -> Path:
    """A dataset in the robotics-rl-srl layout whose teacher depends on the image.

    A bright square sits left or right; the teacher prefers action 0 when it is left and
    action 1 when it is right, with a soft distribution as the oracle teachers produce.
    """
    rng = np.random.default_rng(seed)
    folder = root / name
    paths, proba, actions, starts = [], [], [], []
    for ep in range(n_episodes):
        (folder / f"record_{ep:03d}").mkdir(parents=True, exist_ok=True)
        for t in range(steps):
            img = rng.integers(0, 60, size=(size, size, 3), dtype=np.uint8)
            left = bool(rng.integers(0, 2))
            y = int(rng.integers(4, size - 20))
            x = int(rng.integers(2, size // 2 - 18)) + (0 if left else size // 2)
            img[y:y + 16, x:x + 16] = (230, 40, 40)
            rel = f"{name}/record_{ep:03d}/frame{t:06d}"
            Image.fromarray(img).save(root / (rel + ".jpg"), quality=95)
            paths.append(rel + (".jpg" if with_ext else ""))
            p = np.full(4, 0.05, np.float32)
            p[0 if left else 1] = 0.85
            proba.append(p)
            actions.append(int(rng.choice(4, p=p / p.sum())))
            starts.append(t == 0)
    np.savez(folder / "preprocessed_data.npz", actions=np.array(actions), actions_proba=np.array(proba),
             rewards=np.zeros(len(paths)), episode_starts=np.array(starts))
    np.savez(folder / "ground_truth.npz", images_path=np.array(paths),
             target_positions=np.zeros((len(paths), 2)), ground_truth_states=np.zeros((len(paths), 2)))
    (folder / "dataset_config.json").write_text(json.dumps({"env": "OmnirobotEnv-v0"}))
    return folder


# ---------------------------------------------------------------- loss

def test_rlsrl_loss_is_robotics_rl_srl_formula_with_double_softmax():
    torch.manual_seed(0)
    logits = torch.randn(5, 4)
    teacher = torch.softmax(torch.randn(5, 4), 1)
    T = 0.1
    s = torch.softmax(torch.softmax(logits, 1) / T, 1)
    t = torch.softmax(teacher / T, 1)
    want = (t * torch.log(t / s)).mean()
    assert torch.allclose(kd_loss(logits, teacher, "rlsrl"), want, atol=1e-7)
    s_plain = torch.softmax(torch.softmax(logits, 1), 1)
    want_plain = (t * torch.log(t / s_plain)).mean()
    assert torch.allclose(kd_loss(logits, teacher, "rlsrl-plain"), want_plain, atol=1e-7)


def test_kl_loss_matches_torch_kl_div_and_is_zero_at_the_target():
    torch.manual_seed(1)
    logits = torch.randn(6, 4)
    teacher = torch.softmax(torch.randn(6, 4), 1)
    t = torch.softmax(teacher / 0.1, 1)
    want = F.kl_div(F.log_softmax(logits, 1), t, reduction="batchmean")
    assert torch.allclose(kd_loss(logits, teacher, "kl"), want, atol=1e-6)
    assert float(kd_loss(torch.log(t), teacher, "kl")) == pytest.approx(0.0, abs=1e-6)


def test_losses_decrease_when_the_student_agrees_more():
    teacher = torch.tensor([[0.85, 0.05, 0.05, 0.05]])
    for mode in ("rlsrl", "rlsrl-plain", "kl"):
        wrong = kd_loss(torch.tensor([[0.0, 3.0, 0.0, 0.0]]), teacher, mode)
        right = kd_loss(torch.tensor([[3.0, 0.0, 0.0, 0.0]]), teacher, mode)
        assert float(right) < float(wrong), mode


def test_unknown_loss_mode_is_rejected():
    with pytest.raises(ValueError, match="unknown loss mode"):
        kd_loss(torch.zeros(1, 4), torch.zeros(1, 4), "mse")


# ---------------------------------------------------------------- student

def test_custom_cnn_flatten_widths_and_published_shape():
    assert flatten_width(224) == 2304  # the published DisCoRL student's Linear(2304, 4)
    assert flatten_width(64) == 64
    m = make_student(224)
    assert m.fc.in_features == 2304 and m.fc.out_features == 4
    assert m(torch.zeros(2, 3, 224, 224)).shape == (2, 4)
    with pytest.raises(ValueError, match="too small"):
        make_student(16)


# ---------------------------------------------------------------- preprocessing

def test_area_resize_averages_exact_and_fractional_areas():
    img = np.arange(16, dtype=np.uint8).reshape(4, 4, 1) * 10
    out = area_resize(img, 2, 2)
    assert out[:, :, 0].tolist() == [[25, 45], [105, 125]]
    row = np.array([[[0], [90], [180]]], np.uint8)  # 1x3 -> 1x2: weights (1, .5) and (.5, 1)
    assert area_resize(row, 1, 2)[0, :, 0].tolist() == [30, 150]
    same = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    assert area_resize(same, 5, 7) is same


def test_model_input_equals_the_exported_specs_preprocessing():
    spec = InputSpec.make(8, 6, "rlsrl", "imagenet")
    frames = np.random.default_rng(2).integers(0, 256, (3, 8, 6, 3), dtype=np.uint8)
    want = torch.from_numpy(spec.prepare(frames)).permute(0, 3, 2, 1)  # the graph's Transpose
    got = model_input(torch.from_numpy(frames), spec)
    assert got.shape == (3, 3, 6, 8)
    assert torch.allclose(got, want, atol=1e-5)


def test_perframe_model_input_equals_prepare_and_ignores_exposure():
    spec = InputSpec.make(8, 6, "rlsrl", "perframe")
    frames = (np.random.default_rng(3).integers(0, 64, (2, 8, 6, 3)) * 4).astype(np.uint8)
    want = torch.from_numpy(spec.prepare(frames)).permute(0, 3, 2, 1)
    got = model_input(torch.from_numpy(frames), spec)
    assert torch.equal(got, want)  # same float32 arithmetic, bit for bit
    # each channel of each frame: mean 0, std sigma / (sigma + 1)
    x = got.double()
    assert x.mean(dim=(2, 3)).abs().max() < 1e-6
    sigma = torch.from_numpy(frames.astype(np.float64)).std(dim=(1, 2), unbiased=False)
    assert torch.allclose(x.std(dim=(2, 3), unbiased=False), sigma / (sigma + 1), atol=1e-5)
    # half the light and a black level of 10: nearly the same input (eps is 1 grey level)
    dim = (frames // 2 + 10).astype(np.uint8)
    assert (model_input(torch.from_numpy(dim), spec) - got).abs().max() < 0.05


# ---------------------------------------------------------------- dataset

def test_loads_the_layout_with_and_without_jpg_extension(tmp_path):
    a = synth_dataset(tmp_path, "ds_a", n_episodes=2, steps=5, with_ext=False)
    b = synth_dataset(tmp_path, "ds_b", n_episodes=3, steps=4, with_ext=True, seed=1)
    d = load([a, b], 32, 32, progress=False)
    assert len(d) == 10 + 12
    assert d.frames.shape == (22, 32, 32, 3) and d.frames.dtype == np.uint8
    assert d.n_episodes == 5
    assert d.sources == ["ds_a", "ds_b"]
    assert d.source_index.tolist() == [0] * 10 + [1] * 12
    assert np.allclose(d.actions_proba.sum(1), 1.0, atol=1e-5)
    assert resolve_image(a, "ds_a/record_001/frame000002") == a / "record_001" / "frame000002.jpg"
    assert resolve_image(a, "record_001/frame000002.jpg") == a / "record_001" / "frame000002.jpg"


def test_bad_datasets_give_clear_errors(tmp_path):
    with pytest.raises(DatasetError, match="not a folder"):
        load_one(tmp_path / "nope", 64, 64)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="preprocessed_data.npz is missing"):
        load_one(tmp_path / "empty", 64, 64)
    d = synth_dataset(tmp_path, "short", n_episodes=1, steps=3)
    np.savez(d / "preprocessed_data.npz", actions=np.zeros(3), actions_proba=np.full((2, 4), 0.25),
             rewards=np.zeros(3), episode_starts=np.zeros(3, bool))
    with pytest.raises(DatasetError, match="lengths disagree"):
        load_one(d, 64, 64, progress=False)
    d2 = synth_dataset(tmp_path, "noproba", n_episodes=1, steps=3)
    np.savez(d2 / "preprocessed_data.npz", actions=np.zeros(3), rewards=np.zeros(3),
             episode_starts=np.zeros(3, bool))
    with pytest.raises(DatasetError, match="actions_proba"):
        load_one(d2, 64, 64, progress=False)
    d3 = synth_dataset(tmp_path, "missingjpg", n_episodes=1, steps=3)
    (d3 / "record_000" / "frame000001.jpg").unlink()
    with pytest.raises(DatasetError, match="not found"):
        load_one(d3, 64, 64, progress=False)


# ---------------------------------------------------------------- training

def test_training_learns_an_image_dependent_teacher(tmp_path):
    d = load([synth_dataset(tmp_path, "lr", n_episodes=8, steps=40)], 64, 64, progress=False)
    cfg = TrainConfig(size=64, epochs=4, seed=0, progress=False)
    res = train(d, cfg)
    assert len(res.history) == 4
    assert res.n_train + res.n_val == len(d) and res.n_val == round(0.2 * len(d))
    assert all(np.isfinite([h.train_loss, h.val_loss]).all() for h in res.history)
    best = min(res.history, key=lambda h: h.val_loss)
    assert res.best_epoch == best.epoch and res.best_val_loss == pytest.approx(best.val_loss)
    assert res.history[-1].train_loss < res.history[0].train_loss
    assert best.val_agreement >= 0.9, [h.val_agreement for h in res.history]


def test_training_is_bit_identical_across_runs_with_one_thread(tmp_path):
    # The bundled student's promise: the same command gives the same bytes.
    d = load([synth_dataset(tmp_path, "det", n_episodes=3, steps=20)], 64, 64, progress=False)
    cfg = TrainConfig(size=64, epochs=2, seed=3, threads=1, progress=False)
    a, b = train(d, cfg), train(d, cfg)
    assert [h.val_loss for h in a.history] == [h.val_loss for h in b.history]
    for (ka, va), (kb, vb) in zip(a.model.state_dict().items(), b.model.state_dict().items()):
        assert ka == kb and torch.equal(va, vb), ka
    c = train(d, TrainConfig(size=64, epochs=2, seed=4, threads=1, progress=False))
    first = lambda r: next(iter(r.model.state_dict().values()))  # noqa: E731
    assert not torch.equal(first(a), first(c)), "another seed must give another student"


def test_training_refuses_wrong_sizes_and_tiny_data(tmp_path):
    from omnidrive.distill import TrainError

    d = load([synth_dataset(tmp_path, "t", n_episodes=1, steps=2)], 64, 64, progress=False)
    with pytest.raises(TrainError, match="student wants"):
        train(d, TrainConfig(size=32, epochs=1, progress=False))
    with pytest.raises(TrainError, match="cannot be split"):
        train(d, TrainConfig(size=64, epochs=1, validation=0.1, progress=False))


def test_cli_trains_exports_and_plots(tmp_path):
    ds = synth_dataset(tmp_path, "cli", n_episodes=2, steps=20)
    out = tmp_path / "run"
    rc = cli_main(["train", "--data", str(ds), "--out", str(out), "--epochs", "1", "--no-progress"])
    assert rc == 0
    for f in ("student.pt", "student.onnx", "loss_curve.png", "train_log.json"):
        assert (out / f).stat().st_size > 0, f
    log = json.loads((out / "train_log.json").read_text())
    assert log["n_frames"] == 40 and len(log["history"]) == 1
    assert np.isfinite(log["history"][0]["val_loss"])
    spec = read_spec(out / "student.onnx")
    assert (spec.height, spec.width, spec.layout, spec.normalisation) == (64, 64, "rlsrl", "imagenet")
    md = {p.key: p.value for p in onnx.load(str(out / "student.onnx")).metadata_props}
    assert md["omnidrive.train_loss"] == "rlsrl"
    assert Image.open(out / "loss_curve.png").size == (600, 400)


def test_cli_bars_draws_the_forgetting_matrix(tmp_path):
    m = {"tasks": ["TR", "TC", "TE"], "rows": [
        {"name": n, "results": {t: {"mean": float(i + j), "std": 1.0, "episodes": 3}
                                for j, t in enumerate(["TR", "TC", "TE"])}}
        for i, n in enumerate(["student 1", "student 2", "student 3", "teacher"])]}
    (tmp_path / "m.json").write_text(json.dumps(m))
    assert cli_main(["bars", str(tmp_path / "m.json"), "-o", str(tmp_path / "bars.png")]) == 0
    assert Image.open(tmp_path / "bars.png").size[0] == 1200


def test_cli_reports_dataset_errors_with_exit_code_2(tmp_path, capsys):
    assert cli_main(["train", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_model_card_reads_the_pipeline_outputs(tmp_path):
    from omnidrive.distill.card import model_card

    tasks = ["TR", "TC", "TE"]
    rows = [{"name": "student after stage 3 (TR+TC+TE)", "is_teacher": False,
             "results": {t: {"mean": 90.0, "std": 3.0, "episodes": 20, "fraction_of_teacher": 0.9}
                         for t in tasks}},
            {"name": "teacher (oracle)", "is_teacher": True,
             "results": {t: {"mean": 100.0, "std": 1.0, "episodes": 20, "fraction_of_teacher": 1.0}
                         for t in tasks}}]
    meta = {"episodes_per_task": 10, "sampling": "on-policy", "look": "procedural", "eval_episodes": 20,
            "seed": 0, "early_epochs": 1, "timings": {"train_stage3_s": 100.0, "total_s": 300.0}}
    (tmp_path / "forgetting.json").write_text(json.dumps({"tasks": tasks, "rows": rows, "meta": meta}))
    (tmp_path / "forgetting.md").write_text("| policy | TR |\n")
    (tmp_path / "stage3").mkdir()
    log = {"config": TrainConfig(epochs=2).__dict__, "sources": ["a", "b", "c"], "n_frames": 7530,
           "n_val": 1506, "best_epoch": 2, "best_val_loss": 0.01, "seconds": 90.0,
           "history": [{"epoch": 1, "train_loss": 0.1, "val_loss": 0.05, "val_agreement": 0.8},
                       {"epoch": 2, "train_loss": 0.05, "val_loss": 0.01, "val_agreement": 0.9}]}
    (tmp_path / "stage3" / "train_log.json").write_text(json.dumps(log))
    card = model_card(tmp_path, "omnidrive pipeline --seed 0")
    assert "| TR | 90.0 ± 3.0 | 100.0 ± 1.0 | 90.0 % |" in card
    assert "| 2 | 0.05000 | 0.01000 | 90.0 % |" in card
    assert "omnidrive pipeline --seed 0" in card and "7530 frames" in card
    assert "DAgger" not in card and "OUT/stage3/student.onnx" in card
    # with a DAgger round: its dataset, fine-tuning epochs and time, and OUT/dagger to copy
    meta["dagger"] = {"tasks": "TE", "episodes": 30, "epochs": 1}
    meta["timings"].update({"dataset_dagger_s": 16.0, "train_dagger_s": 240.0})
    (tmp_path / "forgetting.json").write_text(json.dumps({"tasks": tasks, "rows": rows, "meta": meta}))
    (tmp_path / "dagger").mkdir()
    dlog = dict(log, sources=["a", "b", "c", "omnirobot_te_dagger"], n_frames=15060, seconds=200.0,
                config=TrainConfig(epochs=1).__dict__, best_epoch=1, best_val_loss=0.02,
                history=[{"epoch": 1, "train_loss": 0.04, "val_loss": 0.02, "val_agreement": 0.85}])
    (tmp_path / "dagger" / "train_log.json").write_text(json.dumps(dlog))
    card = model_card(tmp_path, "omnidrive pipeline --dagger-episodes 30")
    assert "refined by one DAgger round on TE" in card
    assert "drives 30 episodes" in card and "15060 frames" in card and "DAgger round 256 s" in card
    assert "| DAgger 1 | 0.04000 | 0.02000 | 85.0 % |" in card and "OUT/dagger/student.onnx" in card


def _robustness(frac: float, name: str = "student") -> dict:
    def matrix(f):
        return {"tasks": ["TR", "TC", "TE"], "rows": [
            {"name": name, "is_teacher": False,
             "results": {t: {"mean": 100.0 * f, "std": 2.0, "episodes": 20, "rewards": [100.0 * f - 5, 100.0 * f + 5],
                             "fraction_of_teacher": f} for t in ("TR", "TC", "TE")}},
            {"name": "teacher (oracle)", "is_teacher": True,
             "results": {t: {"mean": 100.0, "std": 1.0, "episodes": 20, "rewards": [100.0],
                             "fraction_of_teacher": 1.0} for t in ("TR", "TC", "TE")}}]}
    conds = [{"label": "original", "look": "original", "perturbation": None, "target_fraction_of_teacher": 0.95,
              "matrix": matrix(frac)},
             {"label": "original + shift=24", "look": "original",
              "perturbation": {"kind": "shift", "level": 24, "unit": "camera px"},
              "target_fraction_of_teacher": 0.8, "matrix": matrix(frac - 0.1)}]
    return {"conditions": conds, "meta": {"seed": 2026, "episodes": 20, "machine": "test box"}}


def test_changes_against_lists_cells_beyond_the_threshold():
    from omnidrive.distill.card import changes_against

    new, old = _robustness(0.97), _robustness(0.90)
    out = changes_against(new, old)
    assert out[2].startswith("* better: original TR 90.0 → 97.0 %") and "original + shift=24 TE 80.0 → 87.0 %" in out[2], out
    assert out[3] == "* worse: none", out
    assert changes_against(old, old)[2] == "* better: none"


def test_model_card_tables_and_target_verdicts(tmp_path):
    from omnidrive.distill.card import demo_table, robustness_table, side_by_side, targets_met

    good, bad = _robustness(0.97), _robustness(0.85, "dc")
    t = robustness_table(good)
    assert t[2].startswith("| original | 97.0 ± 2.0 (min 92) | 100.0 | 97.0 % |"), t[2]
    assert t[2].endswith("≥ 95 %: met |") and t[3].endswith("≥ 80 %: met |")
    assert targets_met(good) and not targets_met(bad)
    assert "**missed**" in robustness_table(bad)[2]
    s = side_by_side(good, bad, "ours", "DisCoRL")
    assert s[2].startswith("| original | 97.0 ± 2.0 (97 %) | 85.0 ± 2.0 (85 %) |"), s[2]
    d = demo_table([{"firmware": "in-process", "look": "original (x)", "seed": 7, "steps_per_episode": None,
                     "tasks": {"TR": {"episodes": 3, "mean": 240.0, "std": 4.0, "min": 233.0}}}])
    assert d[2] == "| in-process | original | 3 × 251 | 7 | 240.0 ± 4.0 (min 233) | – | – |", d[2]


def test_training_can_continue_from_saved_weights(tmp_path):
    d = load([synth_dataset(tmp_path, "init", n_episodes=4, steps=30)], 64, 64, progress=False)
    cfg = TrainConfig(size=64, epochs=2, seed=0, progress=False)
    first = train(d, cfg)
    again = train(d, TrainConfig(size=64, epochs=1, seed=0, progress=False),
                  init_state=first.model.state_dict())
    fresh = train(d, TrainConfig(size=64, epochs=1, seed=0, progress=False))
    assert again.history[0].train_loss < fresh.history[0].train_loss
