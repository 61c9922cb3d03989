"""Reading distillation datasets in the robotics-rl-srl layout.

A dataset folder holds ``record_%03d/frame%06d.jpg`` frames plus

* ``preprocessed_data.npz``: ``actions`` (N,), ``actions_proba`` (N, n_actions),
  ``rewards`` (N,), ``episode_starts`` (N,) bool;
* ``ground_truth.npz``: ``images_path`` (N,) str, ``target_positions``,
  ``ground_truth_states``;
* ``dataset_config.json``.

``images_path`` entries are what srl_zoo's data loader reads: paths relative to the
*data root* (robotics-rl-srl prefixes ``srl_zoo/data/``), so they normally start with the
dataset folder's own name (``omnirobot_tr/record_000/frame000000``), with or without the
``.jpg`` extension (the loader strips ``.jpg`` and appends it again). We resolve each entry
against the dataset folder's parent, then the folder itself, then as an absolute path, so
datasets written by robotics-rl-srl and by ``omnidrive sim dataset`` both load.

Frames are decoded as RGB (srl_zoo reads BGR with OpenCV and converts) and, when their size
differs from the student's input, resized with `area_resize`, the same fractional-weight
area average the runtime's preprocessing uses, so training and the robot see the same
pixels.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np


class DatasetError(Exception):
    """A dataset folder that is not in the robotics-rl-srl layout, with what is wrong."""


@dataclass
class DistillData:
    """Frames and teacher targets of one or more datasets, concatenated by episode."""

    frames: np.ndarray          # (N, H, W, 3) uint8 RGB at the student's input size
    actions_proba: np.ndarray   # (N, n_actions) float32 teacher probabilities
    actions: np.ndarray         # (N,) int64 actions the behaviour policy took
    episode_starts: np.ndarray  # (N,) bool
    sources: List[str] = field(default_factory=list)  # one dataset name per frame block
    source_index: Optional[np.ndarray] = None         # (N,) int: which source each frame is from

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.actions_proba.shape[1])

    @property
    def n_episodes(self) -> int:
        return int(self.episode_starts.sum())


def _weights(src: int, dst: int) -> np.ndarray:
    """(dst, src) matrix: row i averages src over [i*s, (i+1)*s) with fractional edges."""
    scale = src / dst
    w = np.zeros((dst, src), np.float64)
    for i in range(dst):
        lo, hi = i * scale, (i + 1) * scale
        j0, j1 = int(np.floor(lo)), min(int(np.ceil(hi)), src)
        for j in range(j0, j1):
            w[i, j] = min(hi, j + 1) - max(lo, j)
        w[i] /= w[i].sum()
    return w


def area_resize(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-average resize of an (H, W, C) uint8 image (OpenCV INTER_AREA when shrinking).

    Each output pixel is the mean of the input area it covers, partial pixels weighted by
    the covered fraction; rounded to the nearest uint8.
    """
    h, w = img.shape[:2]
    if (h, w) == (height, width):
        return img
    wy, wx = _weights(h, height), _weights(w, width)
    out = np.einsum("ih,hwc,jw->ijc", wy, img.astype(np.float64), wx)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _npz(path: Path) -> dict:
    if not path.exists():
        raise DatasetError(f"{path} is missing: a robotics-rl-srl dataset folder needs "
                           f"preprocessed_data.npz and ground_truth.npz (make one with "
                           f"`omnidrive sim dataset`)")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError:
        # robotics-rl-srl itself saves images_path as an object array on some versions.
        with np.load(path, allow_pickle=True) as z:
            return {k: z[k] for k in z.files}


def resolve_image(folder: Path, entry: str) -> Path:
    """The JPEG an ``images_path`` entry names (see the module doc for the search order)."""
    stem = str(entry)
    if stem.endswith(".jpg"):
        stem = stem[: -len(".jpg")]
    rel = Path(stem + ".jpg")
    for base in (folder.parent, folder):
        cand = base / rel
        if cand.exists():
            return cand
    # Entries relative to the folder but prefixed with a different data root name.
    parts = rel.parts
    for k in range(1, len(parts)):
        cand = folder / Path(*parts[k:])
        if cand.exists():
            return cand
    if rel.is_absolute() and rel.exists():
        return rel
    raise DatasetError(f"{folder}: image {entry!r} not found (looked in {folder.parent} and "
                       f"{folder}); images_path entries must be relative to the data root")


def _load_jpeg(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def load_one(folder: Path, height: int, width: int, limit: Optional[int] = None,
             progress: bool = True) -> DistillData:
    """One dataset folder -> `DistillData` with frames at (height, width)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder} is not a folder")
    pre = _npz(folder / "preprocessed_data.npz")
    gt = _npz(folder / "ground_truth.npz")
    for key in ("actions", "actions_proba", "episode_starts"):
        if key not in pre:
            raise DatasetError(f"{folder}/preprocessed_data.npz has no {key!r} (keys: "
                               f"{sorted(pre)}); the distillation needs the teacher's action "
                               f"probabilities")
    if "images_path" not in gt:
        raise DatasetError(f"{folder}/ground_truth.npz has no 'images_path' (keys: {sorted(gt)})")
    proba = np.asarray(pre["actions_proba"], np.float32)
    actions = np.asarray(pre["actions"]).astype(np.int64).reshape(-1)
    starts = np.asarray(pre["episode_starts"]).astype(bool).reshape(-1)
    paths = [str(p) for p in gt["images_path"]]
    n = len(paths)
    if proba.ndim != 2 or proba.shape[0] != n or actions.shape[0] != n or starts.shape[0] != n:
        raise DatasetError(f"{folder}: lengths disagree: images_path {n}, actions_proba "
                           f"{proba.shape}, actions {actions.shape}, episode_starts {starts.shape}")
    if n == 0:
        raise DatasetError(f"{folder}: the dataset is empty")
    if not np.all(np.isfinite(proba)) or np.any(proba < 0):
        raise DatasetError(f"{folder}: actions_proba has negative or non-finite values")
    if limit is not None and limit < n:
        n = limit
        proba, actions, starts, paths = proba[:n], actions[:n], starts[:n], paths[:n]
    frames = np.empty((n, height, width, 3), np.uint8)
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"load {folder.name}", unit="frame", leave=False)
    for i in it:
        img = _load_jpeg(resolve_image(folder, paths[i]))
        frames[i] = area_resize(img, height, width)
    starts = starts.copy()
    starts[0] = True
    return DistillData(frames=frames, actions_proba=proba, actions=actions, episode_starts=starts,
                       sources=[folder.name], source_index=np.zeros(n, np.int64))


def load(folders: Sequence[Path], height: int, width: int, limit: Optional[int] = None,
         progress: bool = True) -> DistillData:
    """Several dataset folders, concatenated by episode (the union D_1 ∪ … ∪ D_i)."""
    if not folders:
        raise DatasetError("no dataset folder given")
    parts = [load_one(Path(f), height, width, limit, progress) for f in folders]
    n_act = {p.n_actions for p in parts}
    if len(n_act) != 1:
        raise DatasetError(f"datasets disagree on the number of actions: {sorted(n_act)}")
    return DistillData(
        frames=np.concatenate([p.frames for p in parts]),
        actions_proba=np.concatenate([p.actions_proba for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        episode_starts=np.concatenate([p.episode_starts for p in parts]),
        sources=[p.sources[0] for p in parts],
        source_index=np.concatenate([np.full(len(p), i, np.int64) for i, p in enumerate(parts)]),
    )


def read_config(folder: Path) -> dict:
    """dataset_config.json of a dataset folder ({} when absent)."""
    p = Path(folder) / "dataset_config.json"
    if not p.exists():
        return {}
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{p}: not valid JSON ({e})") from None
