"""Checks with numpy that omnidrive-sim datasets load like robotics-rl-srl's.

The dataset folder comes from OMNIDRIVE_SIM_DATASET (written by the Rust test
`dataset::writes_robotics_rl_srl_layout_and_merges` with OMNIDRIVE_SIM_DATASET_OUT).
"""
import json
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(os.environ.get("OMNIDRIVE_SIM_DATASET", ""))


def _need():
    if not ROOT.is_dir():
        pytest.fail(f"OMNIDRIVE_SIM_DATASET={ROOT!s} is not a folder: run scripts/test.d/25-sim-python.sh")


@pytest.mark.parametrize("name,reward_dtype", [("tr", np.int64), ("tc", np.float64), ("merged", np.float64)])
def test_preprocessed_data(name, reward_dtype):
    _need()
    d = np.load(ROOT / name / "preprocessed_data.npz")
    assert set(d.files) == {"actions", "actions_proba", "rewards", "episode_starts"}
    n = d["actions"].shape[0]
    assert d["actions"].dtype == np.int64 and d["actions"].shape == (n,)
    assert d["actions_proba"].dtype == np.float32 and d["actions_proba"].shape == (n, 4)
    assert np.allclose(d["actions_proba"].sum(axis=1), 1.0, atol=1e-5)
    assert d["rewards"].dtype == reward_dtype and d["rewards"].shape == (n,)
    assert d["episode_starts"].dtype == np.bool_ and d["episode_starts"][0]
    assert set(np.unique(d["actions"])) <= {0, 1, 2, 3}
    assert n == 251 * int(d["episode_starts"].sum())


@pytest.mark.parametrize("name", ["tr", "tc", "merged"])
def test_ground_truth_and_frames(name):
    _need()
    g = np.load(ROOT / name / "ground_truth.npz")
    p = np.load(ROOT / name / "preprocessed_data.npz")
    n = p["actions"].shape[0]
    episodes = int(p["episode_starts"].sum())
    assert g["target_positions"].dtype == np.float64 and g["target_positions"].shape == (episodes, 2)
    assert g["ground_truth_states"].dtype == np.float64 and g["ground_truth_states"].shape == (n, 2)
    assert np.all(np.abs(g["ground_truth_states"]) < 0.9)
    paths = g["images_path"]
    assert paths.dtype.kind == "U" and paths.shape == (n,)
    assert paths[0] == f"{name}/record_000/frame000000"
    for rel in paths[:: max(1, n // 7)]:
        f = ROOT / (str(rel) + ".jpg")
        assert f.is_file(), f
        assert f.read_bytes()[:2] == b"\xff\xd8"  # JPEG
    cfg = json.loads((ROOT / name / "dataset_config.json").read_text())
    assert "relative_pos" in cfg
