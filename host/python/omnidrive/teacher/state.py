"""The ground-truth state a pluggable task teacher sees, read from datasets.

Layout ``omnidrive-state-v1``: one float32 vector of 6 per step, the same as the Rust side
(``sim-harness/src/ground_truth.rs``; documented in ``docs/pipeline/teachers.md``)::

    0 robot_x   1 robot_y     reported robot position (m), = ground_truth_states
    2 object_x  3 object_y    task object: TR target, TC centre (0, 0), TE chaser
    4 rel_x     5 rel_y       robot - object (robotics-rl-srl's RELATIVE_POS state)

Datasets written by ``omnidrive sim dataset`` store the per-step object as
``object_positions`` in ``ground_truth.npz``. Datasets made by robotics-rl-srl itself only
have ``target_positions`` (one row per episode, at reset): we repeat it over the episode,
which is exact for TR and TC and stale for TE's moving chaser (a warning says so).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import List, Sequence

import numpy as np

STATE_LAYOUT = "omnidrive-state-v1"
STATE_FIELDS = ("robot_x", "robot_y", "object_x", "object_y", "rel_x", "rel_y")
STATE_LEN = len(STATE_FIELDS)


class TeacherDataError(Exception):
    """A dataset that cannot give (state, teacher probabilities) pairs, with what is wrong."""


def state_vectors(robot: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """(N, 6) float32 states from (N, 2) robot and (N, 2) object positions."""
    robot = np.asarray(robot, np.float64).reshape(-1, 2)
    obj = np.asarray(obj, np.float64).reshape(-1, 2)
    if robot.shape != obj.shape:
        raise TeacherDataError(f"robot positions {robot.shape} and object positions {obj.shape} differ")
    return np.concatenate([robot, obj, robot - obj], axis=1).astype(np.float32)


@dataclass
class StateData:
    """Ground-truth states and the teacher's probabilities at them."""

    states: np.ndarray         # (N, 6) float32, layout STATE_LAYOUT
    actions_proba: np.ndarray  # (N, 4) float32
    episode_starts: np.ndarray  # (N,) bool
    sources: List[str]

    def __len__(self) -> int:
        return int(self.states.shape[0])


def _objects_per_step(gt, starts: np.ndarray, folder: Path) -> np.ndarray:
    if "object_positions" in gt.files:
        return np.asarray(gt["object_positions"], np.float64)
    targets = np.asarray(gt["target_positions"], np.float64).reshape(-1, 2)
    n_ep = int(starts.sum())
    if targets.shape[0] != n_ep:
        raise TeacherDataError(f"{folder}: {targets.shape[0]} target_positions for {n_ep} episodes "
                               "and no object_positions column")
    cfg = folder / "dataset_config.json"
    task = json.loads(cfg.read_text()).get("task") if cfg.exists() else None
    if task is None or str(task).upper().startswith("TE"):
        warnings.warn(f"{folder}: no per-step object_positions; using the episode's start "
                      "target_positions, which is stale for a moving object (TE's chaser)")
    episode = np.cumsum(starts) - 1
    return targets[episode]


def load_states(folders: Sequence[Path]) -> StateData:
    """States (layout ``omnidrive-state-v1``) and ``actions_proba`` of datasets, concatenated."""
    states, proba, starts_all, sources = [], [], [], []
    for folder in map(Path, folders):
        try:
            pre = np.load(folder / "preprocessed_data.npz")
            gt = np.load(folder / "ground_truth.npz")
        except FileNotFoundError as e:
            raise TeacherDataError(f"{folder} is not a dataset in the robotics-rl-srl layout: {e}") from e
        p = np.asarray(pre["actions_proba"], np.float32)
        starts = np.asarray(pre["episode_starts"], bool)
        robot = np.asarray(gt["ground_truth_states"], np.float64)
        if robot.ndim != 2 or robot.shape[1] < 2:
            raise TeacherDataError(f"{folder}: ground_truth_states has shape {robot.shape}, expected (N, 2)")
        robot = robot[:, :2]
        if not (len(p) == len(starts) == len(robot)):
            raise TeacherDataError(f"{folder}: {len(p)} actions_proba, {len(starts)} episode_starts, "
                                   f"{len(robot)} ground_truth_states: the columns must have one row per step")
        if p.ndim != 2 or p.shape[1] != 4:
            raise TeacherDataError(f"{folder}: actions_proba has shape {p.shape}, expected (N, 4)")
        obj = _objects_per_step(gt, starts, folder)
        if obj.shape != robot.shape:
            raise TeacherDataError(f"{folder}: object_positions {obj.shape} vs ground_truth_states {robot.shape}")
        states.append(state_vectors(robot, obj))
        proba.append(p)
        starts_all.append(starts)
        sources.append(folder.name)
    if not states:
        raise TeacherDataError("no dataset given")
    return StateData(np.concatenate(states), np.concatenate(proba), np.concatenate(starts_all), sources)
