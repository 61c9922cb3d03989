"""MODEL_CARD.md for a student produced by `omnidrive pipeline` (numbers read from its output)."""

from __future__ import annotations

import json
from pathlib import Path


def _fmt(c: dict) -> str:
    return f"{c['mean']:.1f} ± {c['std']:.1f}"


def model_card(run: Path, command: str, stage: str = "stage3") -> str:
    """Markdown model card from a pipeline output folder `run` (forgetting.json + train logs)."""
    run = Path(run)
    m = json.loads((run / "forgetting.json").read_text())
    log = json.loads((run / stage / "train_log.json").read_text())
    meta = m.get("meta", {})
    tasks = m["tasks"]
    rows = m["rows"]
    teacher = next(r for r in rows if r.get("is_teacher"))
    final = [r for r in rows if not r.get("is_teacher")][-1]
    t = meta.get("timings", {})
    train_s = sum(v for k, v in t.items() if k.startswith("train_"))
    lines = [
        "# omnidrive bundled student: one CNN for TR + TC + TE (no task label)",
        "",
        "`student.onnx` (PyTorch export with omnidrive metadata) and `student.odm` (compiled for the",
        "omnidrive runtime) are the student after the third stage of DisCoRL's continual sequence",
        "TR → TC → TE, distilled from the simulator's oracle teachers. It sees only the camera frame.",
        "",
        "## Model",
        "",
        f"* srl_zoo CustomCNN (3× conv/BN/ReLU/max-pool, 64 channels) + Linear({64 if log['config']['size'] == 64 else 2304}, 4),"
        f" input {log['config']['size']}×{log['config']['size']} RGB, robotics-rl-srl layout (H/W transpose),"
        f" {log['config']['normalisation']} normalisation (recorded in the blob; the runtime applies it)",
        "* outputs logits for +x, −x, +y, −y (0.1 m steps); the action is the argmax",
        "",
        "## Data and training",
        "",
        f"* datasets: {', '.join(log['sources'])}: {meta.get('episodes_per_task')} episodes per task "
        f"({meta.get('sampling')} sampling with the oracle teacher), {log['n_frames']} frames in all, "
        f"{meta.get('look')} look",
        f"* distillation: loss `{log['config']['loss']}` (robotics-rl-srl's), T = {log['config']['temperature']}, Adam lr "
        f"{log['config']['lr']}, batch {log['config']['batch_size']}, {100 * log['config']['validation']:.0f} % held out "
        f"({log['n_val']} frames), {log['config']['epochs']} epochs (earlier stages {meta.get('early_epochs')}), "
        f"best epoch {log['best_epoch']} (val loss {log['best_val_loss']:.5f}), seed {log['config']['seed']}",
        f"* training time on this machine (2 shared cores, torch threads {log['config']['threads']}): final stage "
        f"{log['seconds']:.0f} s; all three stages incl. data loading and export {train_s:.0f} s; whole pipeline "
        f"{t.get('total_s', float('nan')):.0f} s",
        "",
        "| epoch | train loss | val loss | val argmax agreement |",
        "|---:|---:|---:|---:|",
    ]
    for h in log["history"]:
        lines.append(f"| {h['epoch']} | {h['train_loss']:.5f} | {h['val_loss']:.5f} | {100 * h['val_agreement']:.1f} % |")
    lines += [
        "",
        f"## Rewards (omnidrive runtime in the simulator, {meta.get('eval_episodes')} seeded episodes per task, seed {meta.get('seed')})",
        "",
        "| task | student | teacher (oracle) | student / teacher |",
        "|---|---:|---:|---:|",
    ]
    for task in tasks:
        s, te = final["results"][task], teacher["results"][task]
        frac = s.get("fraction_of_teacher")
        lines.append(f"| {task} | {_fmt(s)} | {_fmt(te)} | {'–' if frac is None else f'{100 * frac:.1f} %'} |")
    lines += [
        "",
        "Forgetting matrix (every stage's student on every task):",
        "",
        (run / "forgetting.md").read_text().strip(),
        "",
        "## Reproduce",
        "",
        "```sh",
        command,
        "```",
        "",
        "then copy `OUT/stage3/student.onnx` and `student.odm` here. The evaluation alone:",
        "`omnidrive eval --model models/student.odm --task TR --episodes 20 --seed 0`.",
        "",
    ]
    return "\n".join(lines)
