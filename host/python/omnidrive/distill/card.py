"""MODEL_CARD.md for a student produced by `omnidrive pipeline`: every number is read from
the JSON the commands wrote (the pipeline run, `omnidrive eval --robustness`, `omnidrive
demo --json`, the reproducibility check), none is typed in by hand."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional


def _fmt(c: dict) -> str:
    return f"{c['mean']:.1f} ± {c['std']:.1f}"


def _min(c: dict) -> float:
    r = c.get("rewards") or [c["mean"]]
    return min(r)


@dataclass
class CardExtras:
    """Optional inputs beyond the pipeline run folder."""

    robustness: Optional[Path] = None        # `omnidrive eval --robustness` of the bundled student
    discorl: Optional[Path] = None           # the same for the published DisCoRL student
    baseline: Optional[Path] = None          # the same for the previous bundled student
    baseline_label: str = "the previous bundled student"  # the heading's name for it
    demos: List[Path] = field(default_factory=list)  # `omnidrive demo --json` files
    reproducibility: Optional[Path] = None   # scripts/student-repro output
    test_seed_note: str = ""


def _load(p: Optional[Path]) -> Optional[dict]:
    return None if p is None else json.loads(Path(p).read_text())


def _student_row(matrix: dict, name: Optional[str] = None) -> dict:
    rows = [r for r in matrix["rows"] if not r.get("is_teacher")]
    if name is not None:
        rows = [r for r in rows if r["name"] == name] or rows
    return rows[-1]


def _teacher_row(matrix: dict) -> dict:
    return next(r for r in matrix["rows"] if r.get("is_teacher"))


def robustness_table(rb: dict, row: Optional[str] = None) -> List[str]:
    """condition × task: student mean ± std (min), oracle mean, %, and the target verdict."""
    tasks = rb["conditions"][0]["matrix"]["tasks"]
    head = "| condition |" + "".join(f" {t} student | {t} oracle | {t} % |" for t in tasks) + " target |"
    sep = "|---|" + "---:|---:|---:|" * len(tasks) + "---|"
    out = [head, sep]
    for c in rb["conditions"]:
        m = c["matrix"]
        s, te = _student_row(m, row), _teacher_row(m)
        cells, met = [], True
        target = c.get("target_fraction_of_teacher")
        for t in tasks:
            sc, tc = s["results"][t], te["results"][t]
            frac = sc.get("fraction_of_teacher")
            cells.append(f" {_fmt(sc)} (min {_min(sc):.0f}) | {tc['mean']:.1f} | "
                         f"{'–' if frac is None else f'{100 * frac:.1f} %'} |")
            if target is not None:
                met &= frac is not None and frac >= target
        verdict = "–" if target is None else f"≥ {100 * target:.0f} %: {'met' if met else '**missed**'}"
        out.append(f"| {c['label']} |" + "".join(cells) + f" {verdict} |")
    return out


def targets_met(rb: dict, row: Optional[str] = None) -> bool:
    ok = True
    for c in rb["conditions"]:
        target = c.get("target_fraction_of_teacher")
        if target is None:
            continue
        s = _student_row(c["matrix"], row)
        for t in c["matrix"]["tasks"]:
            f = s["results"][t].get("fraction_of_teacher")
            ok &= f is not None and f >= target
    return ok


def side_by_side(ours: dict, theirs: dict, ours_name: str, theirs_name: str) -> List[str]:
    """Two students' robustness tables on the same conditions: % of the oracle per task."""
    tasks = ours["conditions"][0]["matrix"]["tasks"]
    by_label = {c["label"]: c for c in theirs["conditions"]}
    head = "| condition |" + "".join(f" {t} {ours_name} | {t} {theirs_name} |" for t in tasks)
    out = [head, "|---|" + "---:|---:|" * len(tasks)]
    for c in ours["conditions"]:
        d = by_label.get(c["label"])
        if d is None:
            continue
        a, b = _student_row(c["matrix"]), _student_row(d["matrix"])
        cells = []
        for t in tasks:
            fa, fb = a["results"][t].get("fraction_of_teacher"), b["results"][t].get("fraction_of_teacher")
            cells.append(f" {_fmt(a['results'][t])} ({'–' if fa is None else f'{100 * fa:.0f} %'}) | "
                         f"{_fmt(b['results'][t])} ({'–' if fb is None else f'{100 * fb:.0f} %'}) |")
        out.append(f"| {c['label']} |" + "".join(cells))
    return out


def demo_table(demos: List[dict]) -> List[str]:
    tasks = ["TR", "TC", "TE"]
    out = ["| firmware | look | episodes × steps | seed |" + "".join(f" {t} |" for t in tasks),
           "|---|---|---|---:|" + "---:|" * len(tasks)]
    for d in demos:
        eps = {t: d["tasks"][t] for t in tasks if t in d["tasks"]}
        n = max((e["episodes"] for e in eps.values()), default=0)
        steps = d.get("steps_per_episode") or 251
        cells = "".join(
            f" {_fmt(eps[t])} (min {eps[t]['min']:.0f}) |" if t in eps else " – |" for t in tasks)
        out.append(f"| {d['firmware']} | {d['look'].split(' (')[0]} | {n} × {steps} | {d['seed']} |{cells}")
    return out


def changes_against(new: dict, old: dict, points: float = 3.0) -> List[str]:
    """The cells (condition × task) where `new`'s student is more than `points` percentage
    points of the oracle above or below `old`'s, on the same conditions and seeds."""
    def frac(rb):
        return {(c["label"], t): _student_row(c["matrix"])["results"][t]["fraction_of_teacher"]
                for c in rb["conditions"] for t in c["matrix"]["tasks"]}
    a, b = frac(new), frac(old)
    better, worse = [], []
    for k in a:
        if k in b and a[k] is not None and b[k] is not None:
            d = 100 * (a[k] - b[k])
            cell = f"{k[0]} {k[1]} {100 * b[k]:.1f} → {100 * a[k]:.1f} %"
            if d > points:
                better.append(cell)
            elif d < -points:
                worse.append(cell)
    out = [f"Against it (cells more than {points:.0f} points of the oracle apart; the rest agree within that):", ""]
    out.append("* better: " + ("; ".join(better) if better else "none"))
    out.append("* worse: " + ("; ".join(worse) if worse else "none"))
    return out


def model_card(run: Path, command: str, stage: str = "stage3",
               extras: Optional[CardExtras] = None) -> str:
    """Markdown model card from a pipeline output folder `run` (forgetting.json + train logs)
    and, in `extras`, the evaluations of the bundled blob on unseen seeds."""
    run = Path(run)
    extras = extras or CardExtras()
    m = json.loads((run / "forgetting.json").read_text())
    log = json.loads((run / stage / "train_log.json").read_text())
    meta = m.get("meta", {})
    dagger = meta.get("dagger")
    dlog = json.loads((run / "dagger" / "train_log.json").read_text()) if dagger else None
    tasks = m["tasks"]
    rows = m["rows"]
    teacher = next(r for r in rows if r.get("is_teacher"))
    final = [r for r in rows if not r.get("is_teacher")][-1]
    t = meta.get("timings", {})
    train_s = sum(v for k, v in t.items() if k.startswith("train_stage"))
    rb = _load(extras.robustness)
    lines = [
        "# omnidrive bundled student: one CNN for TR + TC + TE (no task label)",
        "",
        "`student.onnx` (PyTorch export with omnidrive metadata) and `student.odm` (compiled for the",
        "omnidrive runtime) are the student after the third stage of DisCoRL's continual sequence",
        "TR → TC → TE, distilled from the simulator's oracle teachers"
        + (f", then refined by one DAgger round on {dagger['tasks']} (the student drives, the oracle labels"
           " the states it reaches, the student is fine-tuned on everything)" if dagger else "")
        + ". It sees only the camera frame.",
        "",
    ]
    if rb is not None:
        rmeta = rb.get("meta", {})
        lines += [
            f"## Rewards on unseen seeds (omnidrive runtime in the simulator, {rmeta.get('episodes')} episodes per cell)",
            "",
            f"`omnidrive eval --model models/student.odm --assets ../shared/discorl --robustness DIR "
            f"--seed {rmeta.get('seed')} --episodes {rmeta.get('episodes')}` on {rmeta.get('machine', 'this machine')}. "
            f"{extras.test_seed_note}",
            "Every condition replays the same episodes (starts, scenes); only the pixels differ. The oracle",
            "acts on the ground truth, so its rewards do not change with the image. `original`: robotics-rl-srl's",
            "arena photo and markers; `procedural`: the built-in look; the perturbations are applied to the",
            "original look and lie outside every range the training randomisation samples (three levels each;",
            "the middle one has the 80 % target).",
            "",
            *robustness_table(rb),
            "",
            f"Targets (original ≥ 95 %, procedural ≥ 90 %, middle perturbation levels ≥ 80 % of the oracle): "
            f"**{'all met' if targets_met(rb) else 'not all met'}**. Reward against perturbation strength: "
            "`robustness_bundled/robustness.png` in docs/pipeline.",
            "",
        ]
    demos = [_load(p) for p in extras.demos]
    if demos:
        lines += [
            "## Through the firmware (`omnidrive demo`: HIL, physical drive, CAN, supervisor, 224×224 camera frames resized by the runtime)",
            "",
            *demo_table(demos),
            "",
            "In-process: the firmware's own Runner + ControlLoop on an in-process CAN bus; vcan0: the",
            "`omnidrive-firmware` binary as a child process on SocketCAN in the VM of the HIL suite",
            "(`HIL_ORIGINAL_TASKS=TR,TC,TE scripts/test.d/70-hil-vm.sh`, one full episode per task;",
            "CI runs the TE episode only).",
            "",
        ]
    dc = _load(extras.discorl)
    if rb is not None and dc is not None:
        lines += [
            "## The published DisCoRL student side by side",
            "",
            "`../shared/discorl/distillation_model.pkl` (224×224, ImageNet input) on the same conditions and",
            f"seeds ({dc.get('meta', {}).get('episodes')} episodes per cell; ours: "
            f"{rb.get('meta', {}).get('episodes')}). Mean ± std (% of the oracle):",
            "",
            *side_by_side(rb, dc, "ours", "DisCoRL"),
            "",
        ]
    base = _load(extras.baseline)
    if base is not None:
        lines += [
            f"## {extras.baseline_label[:1].upper()}{extras.baseline_label[1:]}, on the same conditions",
            "",
            *robustness_table(base),
            "",
        ]
        if rb is not None:
            lines += [*changes_against(rb, base), ""]
    lines += [
        "## Model",
        "",
        f"* srl_zoo CustomCNN (3× conv/BN/ReLU/max-pool, 64 channels) + Linear({64 if log['config']['size'] == 64 else 2304}, 4),"
        f" input {log['config']['size']}×{log['config']['size']} RGB, robotics-rl-srl layout (H/W transpose),"
        f" {log['config']['normalisation']} normalisation"
        + (" (each channel standardised over the frame, (u8 − μ)/(σ + 1): the camera's exposure, gain and"
           " white balance drop out)" if log['config']['normalisation'] == "perframe" else "")
        + " (recorded in the blob; the runtime applies it)",
        "* outputs logits for +x, −x, +y, −y (0.1 m steps); the action is the argmax",
        "",
        "## Data and training",
        "",
        f"* datasets: {', '.join(log['sources'])}: {meta.get('episodes_per_task')} episodes per task "
        f"({meta.get('sampling')} sampling with the oracle teacher)"
        + (f" + {meta.get('walker_episodes')} grid-walker episodes for {meta.get('walker_tasks')}"
           if meta.get("walker_episodes") else "")
        + f", {log['n_frames']} frames in all, {meta.get('look')} look",
        f"* distillation: loss `{log['config']['loss']}` (robotics-rl-srl's), T = {log['config']['temperature']}, Adam lr "
        f"{log['config']['lr']}, batch {log['config']['batch_size']}, {100 * log['config']['validation']:.0f} % held out "
        f"({log['n_val']} frames), {log['config']['epochs']} epochs (earlier stages {meta.get('early_epochs')}), "
        f"best epoch {log['best_epoch']} (val loss {log['best_val_loss']:.5f}), seed {log['config']['seed']}",
        *([f"* DAgger round (`--dagger-tasks {dagger['tasks']} --dagger-episodes {dagger['episodes']}`): the stage-3 "
           f"student's blob drives {dagger['episodes']} episodes per listed task in the simulator on the frames it would see "
           "(same look and randomisation as the datasets), the oracle labels every state; then the stage-3 weights are "
           f"fine-tuned {dlog['config']['epochs']} epoch(s) on all datasets plus these ({', '.join(dlog['sources'])}: "
           f"{dlog['n_frames']} frames), val loss {dlog['best_val_loss']:.5f} (a different split: the data changed), "
           f"{dlog['seconds']:.0f} s"] if dagger else []),
        f"* training time on {meta.get('machine', 'this machine')} (torch threads {log['config']['threads']}): final stage "
        f"{log['seconds']:.0f} s; all three stages incl. data loading and export {train_s:.0f} s; "
        + (f"DAgger round {t.get('dataset_dagger_s', 0) + t.get('train_dagger_s', 0):.0f} s; " if dagger else "")
        + "whole pipeline "
        f"{t.get('total_s', float('nan')):.0f} s"
        + (f" (of which the robustness evaluation {t['robustness_s']:.0f} s)" if "robustness_s" in t else ""),
    ]
    if meta.get("training_episode_seeds"):
        lines.append(
            f"* seeds: dataset episodes {', '.join(meta['training_episode_seeds'])} (one per episode); "
            f"validation split and shuffling seed {log['config']['seed']}; development evaluation (the recipe was "
            f"chosen on it) base seed {meta.get('eval_seed')}")
    lines += [
        "",
        "| epoch | train loss | val loss | val argmax agreement |",
        "|---:|---:|---:|---:|",
    ]
    for h in log["history"]:
        lines.append(f"| {h['epoch']} | {h['train_loss']:.5f} | {h['val_loss']:.5f} | {100 * h['val_agreement']:.1f} % |")
    for h in (dlog or {}).get("history", []):
        lines.append(f"| DAgger {h['epoch']} | {h['train_loss']:.5f} | {h['val_loss']:.5f} | {100 * h['val_agreement']:.1f} % |")
    rnd = run / "randomization.md"
    if rnd.exists():
        lines += [
            "",
            "### Domain randomisation (every dataset; seeded per episode, draws in each dataset's randomization.json)",
            "",
            rnd.read_text().strip(),
        ]
    lines += [
        "",
        f"## Development rewards (the pipeline's own evaluation, {meta.get('eval_episodes')} seeded episodes per task, "
        f"base seed {meta.get('eval_seed', meta.get('seed'))}, {meta.get('look')} look)",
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
    ]
    early, full = meta.get("early_epochs"), log["config"]["epochs"]
    if early is not None and early < full:
        lines += [
            f"Stages 1 and 2 train for {early} epoch(s) only (`--early-epochs`, to save time): their rows show",
            f"under-training, not forgetting. The {'stage-3 student that the DAgger round refines' if dagger else 'bundled stage-3 student'} trains {full} epochs on all three",
            "tasks' datasets.",
            "",
        ]
    lines += [
        "## Reproduce",
        "",
        "```sh",
        command,
        "```",
        "",
        f"then copy `OUT/{'dagger' if dagger else stage}/student.onnx` and `student.odm` here.",
    ]
    rep = _load(extras.reproducibility)
    if rep is not None:
        same = rep.get("identical")
        lines += [
            "",
            f"Two runs of this command ({rep.get('date')}, {rep.get('machine')}) gave "
            f"{'byte-identical' if same else 'DIFFERENT'} outputs: {rep.get('files')} files compared "
            f"(datasets, stage 1–3{' and DAgger' if dagger else ''} students and blobs); `student.odm` sha256 `{rep.get('student_odm_sha256', '')[:16]}…`, "
            f"`student.onnx` sha256 `{rep.get('student_onnx_sha256', '')[:16]}…`.",
        ]
    lines.append("")
    return "\n".join(lines)
