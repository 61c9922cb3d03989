"""`python -m omnidrive.teacher`: fit an ONNX teacher on ground-truth state.

    # an oracle dataset (any sampling mode; walker covers the whole arena)
    omnidrive sim dataset --task TR --episodes 20 --size 16 --out data/tr
    # fit an MLP to the oracle's actions_proba, export + check teacher.onnx
    python -m omnidrive.teacher fit --data data/tr --out out/tr_teacher.onnx
    # use it wherever a teacher is taken
    omnidrive eval --teacher onnx:out/tr_teacher.onnx --task TR --episodes 20
    omnidrive pipeline --teacher TR=onnx:out/tr_teacher.onnx
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import List, Optional


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m omnidrive.teacher", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fit", help="fit an MLP on ground-truth states to a dataset's actions_proba; export ONNX")
    f.add_argument("--data", type=Path, nargs="+", required=True, help="dataset folders (robotics-rl-srl layout)")
    f.add_argument("--out", type=Path, required=True, help="the ONNX file to write (fit_log.json beside it)")
    f.add_argument("--hidden", type=int, nargs="+", default=[64, 64], help="hidden layer widths")
    f.add_argument("--epochs", type=int, default=40)
    f.add_argument("--batch-size", type=int, default=64)
    f.add_argument("--lr", type=float, default=3e-3)
    f.add_argument("--validation", type=float, default=0.2, help="held-out fraction")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--threads", type=int, default=int(os.environ.get("OMNIDRIVE_TORCH_THREADS", "1")),
                   help="torch CPU threads (default $OMNIDRIVE_TORCH_THREADS or 1)")
    f.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from .fit import FitConfig, check_export, export_teacher, fit, fit_log
    from .state import TeacherDataError, load_states

    try:
        data = load_states(args.data)
    except TeacherDataError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cfg = FitConfig(hidden=tuple(args.hidden), epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                    validation=args.validation, seed=args.seed, threads=args.threads,
                    progress=not args.no_progress)
    res = fit(data, cfg)
    export_teacher(res.model, args.out, extra_metadata={
        "omnidrive.teacher_sources": json.dumps(data.sources),
        "omnidrive.teacher_val_agreement": f"{res.val_agreement:.4f}",
    })
    parity = check_export(res.model, args.out, res.val_states[:200])
    log = fit_log(res, cfg, data, parity)
    log_path = args.out.with_name(args.out.stem + "_fit_log.json")
    log_path.write_text(json.dumps(log, indent=2))
    print(f"wrote {args.out}: {len(data)} states from {', '.join(data.sources)}, best epoch {res.best_epoch}, "
          f"held-out argmax agreement {res.val_agreement:.3f}, onnxruntime vs PyTorch {parity:.2e}, "
          f"{res.seconds:.0f} s; log {log_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
