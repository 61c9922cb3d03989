"""`python -m omnidrive.export`: export a student to ONNX and check it against PyTorch."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import List, Optional

import numpy as np


def _parse_size(s: str) -> tuple:
    try:
        h, w = s.lower().split("x")
        return int(h), int(w)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be HxW (e.g. 224x224), not {s!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m omnidrive.export", description=__doc__)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pickle", type=Path, help="robotics-rl-srl student pickle (distillation_model.pkl)")
    src.add_argument("--module", help="'package.module:factory' returning a torch.nn.Module")
    src.add_argument("--synth", help="generated student: 'custom_cnn:SIZE' or 'tiny'")
    p.add_argument("--state-dict", type=Path, help="weights for --module (torch.save'd state dict)")
    p.add_argument("-o", "--output", type=Path, required=True, help="ONNX file to write")
    p.add_argument("--input-norm", choices=["raw255", "imagenet", "unit", "perframe"], default="raw255",
                   help="how the student expects pixels: raw255 (robotics-rl-srl evaluation), "
                        "imagenet (its training), unit (x/255), perframe (each channel standardised over the frame)")
    p.add_argument("--layout", choices=["rlsrl", "nchw"], default=None,
                   help="rlsrl: (N,H,W,C) frames transposed to (N,C,W,H) [default for --pickle]; "
                        "nchw: plain PyTorch [default for --module]")
    p.add_argument("--input-size", type=_parse_size, default=None, help="HxW (default 224x224 for pickles)")
    p.add_argument("--actions", default="+x,-x,+y,-y", help="comma-separated action names")
    p.add_argument("--torchscript", action="store_true",
                   help="use the TorchScript exporter (dynamo=False) instead of torch.export")
    p.add_argument("--check-frames", type=Path, default=None,
                   help="npz with frames_hwc_rgb_u8 to check onnxruntime vs PyTorch on "
                        "(default: generated noise frames)")
    p.add_argument("--seed", type=int, default=0, help="seed for --synth weights")
    return p


def _load(args: argparse.Namespace):
    from .rlsrl import load_student
    from . import synth

    extra = {}
    if args.pickle is not None:
        model, info = load_student(args.pickle)
        extra = {"omnidrive.source": f"robotics-rl-srl pickle {args.pickle.name}",
                 "omnidrive.source_sha256": info.sha256}
        return model, "rlsrl", (224, 224), extra
    if args.synth is not None:
        if args.synth == "tiny":
            return synth.TinyCNN(seed=args.seed), "nchw", synth.TINY_INPUT, {"omnidrive.source": "synth tiny"}
        kind, _, size = args.synth.partition(":")
        if kind != "custom_cnn" or not size.isdigit():
            raise SystemExit(f"--synth must be 'tiny' or 'custom_cnn:SIZE', not {args.synth!r}")
        n = int(size)
        return (synth.custom_cnn(n, seed=args.seed), "rlsrl", (n, n),
                {"omnidrive.source": f"synth custom_cnn {n}x{n} seed {args.seed}"})
    mod_name, _, fn = args.module.partition(":")
    if not fn:
        raise SystemExit("--module must be 'package.module:factory'")
    model = getattr(importlib.import_module(mod_name), fn)()
    if args.state_dict is not None:
        import torch
        model.load_state_dict(torch.load(args.state_dict, map_location="cpu", weights_only=True))
    return model, "nchw", None, {"omnidrive.source": f"module {args.module}"}


def main(argv: Optional[List[str]] = None) -> int:
    from .onnx_export import check_export, export, sample_frames
    from .preprocess import InputSpec

    args = build_parser().parse_args(argv)
    model, layout, size, extra = _load(args)
    layout = args.layout or layout
    size = args.input_size or size
    if size is None:
        raise SystemExit("--input-size HxW is required with --module")
    spec = InputSpec.make(size[0], size[1], layout, args.input_norm,
                          action_names=[a.strip() for a in args.actions.split(",")])
    export(model, spec, args.output, dynamo=not args.torchscript, extra_metadata=extra)
    if args.check_frames is not None:
        frames = np.load(args.check_frames)["frames_hwc_rgb_u8"]
    else:
        frames = sample_frames(spec, n=4)
    agreement = check_export(args.output, model, spec, frames)
    print(f"wrote {args.output} ({args.output.stat().st_size} bytes); onnxruntime vs PyTorch on "
          f"{len(frames)} frames: {agreement}")
    print(json.dumps(spec.to_metadata(), indent=None))
    return 0 if agreement.within_tolerance and agreement.argmax_agreement == 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
