"""`python -m omnidrive.distill`: distil robotics-rl-srl datasets into one student.

    # after task i: distil D_1 ∪ … ∪ D_i (no task label anywhere)
    python -m omnidrive.distill train --data out/ds/tr out/ds/tc --out out/stage2 \
        --size 64 --epochs 10 --seed 0
    # -> out/stage2/{student.pt, student.onnx, loss_curve.png, train_log.json}
    omnidrive compile out/stage2/student.onnx -o out/stage2/student.odm

    # bar chart of a forgetting matrix written by `omnidrive pipeline`
    python -m omnidrive.distill bars out/pipeline/forgetting.json -o forgetting.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import List, Optional


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m omnidrive.distill", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="distil datasets into a student and export it to ONNX")
    t.add_argument("--data", type=Path, nargs="+", required=True,
                   help="dataset folders in the robotics-rl-srl layout (their union is distilled)")
    t.add_argument("--out", type=Path, required=True, help="output folder")
    t.add_argument("--size", type=int, default=64, help="student input size (square; 64 default, 224 = published)")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--validation", type=float, default=0.2, help="held-out fraction")
    t.add_argument("--loss", choices=["rlsrl", "rlsrl-plain", "kl"], default="rlsrl",
                   help="rlsrl: robotics-rl-srl's loss as its train() runs it (softmax applied "
                        "again to the student's probabilities, T=0.1 on both); rlsrl-plain: its "
                        "other branch (no T on the student); kl: KL on the student's logits")
    t.add_argument("--norm", choices=["imagenet", "raw255", "unit", "perframe"], default="imagenet",
                   help="input normalisation (recorded in the ONNX metadata; the runtime applies it)")
    t.add_argument("--limit", type=int, default=None, help="use at most this many frames per dataset")
    t.add_argument("--threads", type=int, default=int(os.environ.get("OMNIDRIVE_TORCH_THREADS", "2")),
                   help="torch CPU threads (default $OMNIDRIVE_TORCH_THREADS or 2; use 1 on a "
                        "loaded machine, where 2 threads oversubscribe and run 5x slower)")
    t.add_argument("--no-progress", action="store_true", help="no progress bars")
    t.add_argument("--no-export", action="store_true", help="skip the ONNX export")
    t.add_argument("--init", type=Path, default=None,
                   help="start from these weights (a student.pt) instead of a fresh student")
    c = sub.add_parser("card", help="MODEL_CARD.md from an `omnidrive pipeline` output folder")
    c.add_argument("run", type=Path)
    c.add_argument("-o", "--output", type=Path, required=True)
    c.add_argument("--command", required=True, help="the command that produced the run")
    c.add_argument("--robustness", type=Path, help="robustness.json of the bundled blob on unseen seeds "
                   "(omnidrive eval --robustness)")
    c.add_argument("--discorl", type=Path, help="robustness.json of the published DisCoRL student")
    c.add_argument("--baseline", type=Path, help="robustness.json of the previous bundled student")
    c.add_argument("--baseline-label", default="the previous bundled student",
                   help="what the --baseline student is, for its section's heading")
    c.add_argument("--demo", type=Path, action="append", default=[], help="omnidrive demo --json output (repeat)")
    c.add_argument("--reproducibility", type=Path, help="JSON of scripts/student-repro (two runs compared)")
    c.add_argument("--test-seed-note", default="", help="one sentence on the evaluation seeds")
    b = sub.add_parser("bars", help="bar chart PNG of a forgetting-matrix JSON")
    b.add_argument("matrix", type=Path)
    b.add_argument("-o", "--output", type=Path, required=True)
    b.add_argument("--title", default="mean episode reward per task (runtime in the simulator)")
    return p


def cmd_train(args: argparse.Namespace) -> int:
    import torch

    from ..export import check_export, export, sample_frames
    from . import dataset, plots
    from .train import TrainConfig, train

    cfg = TrainConfig(size=args.size, epochs=args.epochs, seed=args.seed, batch_size=args.batch_size,
                      lr=args.lr, validation=args.validation, loss=args.loss,
                      normalisation=args.norm, threads=args.threads,
                      progress=not args.no_progress)
    t0 = time.monotonic()
    data = dataset.load(args.data, cfg.size, cfg.size, limit=args.limit, progress=cfg.progress)
    t_load = time.monotonic() - t0
    print(f"distill: {len(data)} frames, {data.n_episodes} episodes from "
          f"{', '.join(data.sources)} (loaded in {t_load:.1f} s)", flush=True)

    def on_epoch(s):
        print(f"distill: epoch {s.epoch:3}/{cfg.epochs} train_loss {s.train_loss:.6f} "
              f"val_loss {s.val_loss:.6f} val_agreement {100 * s.val_agreement:.1f} % "
              f"({s.seconds:.1f} s)", flush=True)

    init = torch.load(args.init, map_location="cpu", weights_only=True) if args.init else None
    result = train(data, cfg, on_epoch, init_state=init)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    torch.save(result.model.state_dict(), out / "student.pt")
    log = {"config": cfg.__dict__, "datasets": [str(d) for d in args.data],
           "init": str(args.init) if args.init else None,
           "sources": data.sources, "n_frames": len(data), "n_episodes": data.n_episodes,
           "load_seconds": t_load, **result.to_json()}
    plots.loss_curve(log["history"], out / "loss_curve.png",
                     title=f"distillation of {'+'.join(data.sources)} ({cfg.loss} loss)")
    if not args.no_export:
        onnx_path = out / "student.onnx"
        export(result.model, result.spec, onnx_path, extra_metadata={
            "omnidrive.source": f"omnidrive.distill {'+'.join(data.sources)}",
            "omnidrive.train_seed": str(cfg.seed), "omnidrive.train_epochs": str(cfg.epochs),
            "omnidrive.train_loss": cfg.loss})
        agreement = check_export(onnx_path, result.model, result.spec,
                                 sample_frames(result.spec, n=4) if len(data) < 4 else data.frames[:4])
        log["onnx"] = str(onnx_path)
        log["export_check"] = str(agreement)
        print(f"distill: wrote {onnx_path}; onnxruntime vs PyTorch: {agreement}", flush=True)
        if not agreement.within_tolerance:
            print("distill: the ONNX export does not match PyTorch", file=sys.stderr)
            return 1
    (out / "train_log.json").write_text(json.dumps(log, indent=2))
    print(f"distill: best epoch {result.best_epoch} val_loss {result.best_val_loss:.6f}; "
          f"training {result.seconds:.1f} s; wrote {out}", flush=True)
    return 0


def cmd_bars(args: argparse.Namespace) -> int:
    from . import plots

    m = json.loads(args.matrix.read_text())
    rows = [r["name"] for r in m["rows"]]
    mean = {r["name"]: {t: c["mean"] for t, c in r["results"].items()} for r in m["rows"]}
    std = {r["name"]: {t: c["std"] for t, c in r["results"].items()} for r in m["rows"]}
    plots.reward_bars(rows, m["tasks"], mean, std, args.output, title=args.title)
    print(f"wrote {args.output}")
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    from .dataset import DatasetError
    from .train import TrainError

    args = build_parser().parse_args(argv)
    try:
        if args.cmd == "card":
            from .card import CardExtras, model_card

            extras = CardExtras(robustness=args.robustness, discorl=args.discorl, baseline=args.baseline,
                                baseline_label=args.baseline_label, demos=args.demo, reproducibility=args.reproducibility,
                                test_seed_note=args.test_seed_note)
            args.output.write_text(model_card(args.run, args.command, extras=extras))
            print(f"wrote {args.output}")
            return 0
        return cmd_train(args) if args.cmd == "train" else cmd_bars(args)
    except (DatasetError, TrainError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
