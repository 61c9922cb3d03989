"""The Python simulator (omnidrive_sim) replays the Rust datasets exactly.

Each episode of a dataset written by `dataset::writes_robotics_rl_srl_layout_and_merges`
(OMNIDRIVE_SIM_DATASET) is re-run through `omnidrive_sim.Env` from the dataset's own seed
with the recorded actions: rewards and ground-truth positions must match the dataset's
numbers, and every frame must match its JPEG (quality 95) up to JPEG's own error — so a
learner stepping the env from Python sees the trajectories, rewards and pixels that the
datasets record. TR is plain, TE carries the training randomisation.
"""
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import omnidrive_sim

ROOT = Path(os.environ.get("OMNIDRIVE_SIM_DATASET", ""))

#: Largest mean absolute difference (grey levels) allowed between a frame and its
#: quality-95 JPEG (measured: at most 1.74, on a noisy randomised episode).
JPEG_MAE = 2.5


def _need(name):
    if not (ROOT / name).is_dir():
        pytest.fail(f"OMNIDRIVE_SIM_DATASET={ROOT!s} has no {name}/: run scripts/test.d/25-sim-python.sh")


def _jpeg(name, rel):
    return np.asarray(Image.open(ROOT / (str(rel) + ".jpg")).convert("RGB"), dtype=np.int16)


@pytest.mark.parametrize("name", ["tr", "te_dr"])
def test_replays_the_datasets_rewards_states_and_frames(name):
    _need(name)
    cfg = json.loads((ROOT / name / "dataset_config.json").read_text())
    p = np.load(ROOT / name / "preprocessed_data.npz")
    g = np.load(ROOT / name / "ground_truth.npz")
    starts = np.flatnonzero(p["episode_starts"])
    ends = list(starts[1:]) + [len(p["actions"])]
    h, w, _ = cfg["img_shape"]
    env = omnidrive_sim.Env(task=cfg["task"], size=w, randomize=cfg["randomization"] is not None,
                            short_episodes=cfg["short_episodes"])
    worst, frames = 0.0, 0
    for ep, (a, b) in enumerate(zip(starts, ends)):
        obs, state = env.reset(cfg["seed"] + ep)
        for row in range(a, b):
            np.testing.assert_allclose(state[:2], g["ground_truth_states"][row], atol=1e-6)
            if row == a:
                np.testing.assert_allclose(state[2:4], g["target_positions"][ep], atol=1e-6)
                np.testing.assert_allclose(state[4:], state[:2] - state[2:4], atol=1e-6)
            mae = np.abs(obs.astype(np.int16) - _jpeg(name, g["images_path"][row])).mean()
            worst, frames = max(worst, mae), frames + 1
            obs, state, reward, terminated, truncated, _ = env.step(int(p["actions"][row]))
            assert reward == p["rewards"][row], (ep, row)
            assert (terminated or truncated) == (row == b - 1), (ep, row)
    assert frames == len(p["actions"]) and worst <= JPEG_MAE, f"worst frame MAE {worst:.2f}"
    # the check can fail: the next seed's first frame is far from the dataset's
    obs, _ = env.reset(cfg["seed"] + len(starts))
    assert np.abs(obs.astype(np.int16) - _jpeg(name, g["images_path"][0])).mean() > 2 * JPEG_MAE
