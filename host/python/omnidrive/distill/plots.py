"""PNG plots of the pipeline: loss curves and the per-task reward bars (DisCoRL Fig. 4)."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def loss_curve(history: Sequence[dict], out: Path, title: str = "distillation loss") -> Path:
    """Train and validation loss per epoch (log scale) plus validation argmax agreement."""
    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.plot(epochs, [h["train_loss"] for h in history], "o-", label="train")
    ax.plot(epochs, [h["val_loss"] for h in history], "s-", label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("KD loss")
    if all(h["train_loss"] > 0 and h["val_loss"] > 0 for h in history):
        ax.set_yscale("log")
    ax2 = ax.twinx()
    ax2.plot(epochs, [100 * h["val_agreement"] for h in history], "g^--", alpha=0.6,
             label="val. argmax agreement")
    ax2.set_ylabel("agreement with teacher (%)")
    ax2.set_ylim(0, 100)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="center right")
    ax.set_title(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def reward_bars(rows: List[str], tasks: List[str], mean: Dict[str, Dict[str, float]],
                std: Dict[str, Dict[str, float]], out: Path,
                title: str = "mean episode reward per task") -> Path:
    """One panel per task, one bar per policy (teacher, student after each stage).

    Rewards of different tasks live on different scales (TC is ~10x TR), so each task gets
    its own panel and y axis, like DisCoRL's Figure 4 normalises per task.
    """
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 4), dpi=100, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, task in zip(axes[0], tasks):
        xs = range(len(rows))
        ms = [mean[r].get(task, float("nan")) for r in rows]
        ss = [std[r].get(task, 0.0) for r in rows]
        ax.bar(xs, ms, yerr=ss, capsize=4, color=[colours[i % len(colours)] for i in xs])
        ax.set_xticks(list(xs))
        ax.set_xticklabels(rows, rotation=30, ha="right", fontsize=8)
        ax.set_title(task)
        ax.axhline(0, color="black", linewidth=0.5)
    axes[0][0].set_ylabel("episode reward (mean ± std)")
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
