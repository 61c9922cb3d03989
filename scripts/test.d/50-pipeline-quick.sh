#!/usr/bin/env bash
# The DisCoRL pipeline end to end at CI size: datasets (sim) -> distillation (PyTorch) ->
# ONNX export -> compile (.odm) -> evaluation in the runtime inside the simulator ->
# forgetting matrix; `omnidrive pipeline --quick` asserts its outputs are there and sane.
# Release build: the runtime's kernels are far too slow unoptimised for 12 evaluations.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
export OMNIDRIVE_PYTHON="$root/.venv/bin/python"
"$OMNIDRIVE_PYTHON" -m pytest -q host/python/tests/test_distill.py
cargo build --release --locked -p omnidrive-host
bin="${CARGO_TARGET_DIR:-$root/target}/release/omnidrive"
out=$(mktemp -d "${TMPDIR:-/tmp}/omnidrive-pipeline.XXXXXX")
trap 'rm -rf "$out"' EXIT
start=$(date +%s)
"$bin" pipeline --quick --out "$out/pipeline" --walker-tasks TR --walker-episodes 1
"$bin" eval --model "$out/pipeline/stage3/student.odm" --task TE --episodes 2 --seed 1 --json "$out/te.json"
"$OMNIDRIVE_PYTHON" - "$out" <<'PY'
import json, math, sys
from pathlib import Path
out = Path(sys.argv[1])
m = json.loads((out / "pipeline/forgetting.json").read_text())
assert m["tasks"] == ["TR", "TC", "TE"], m["tasks"]
# the off-policy TR grid-walker set (one episode, 251 frames) went into every stage
w = out / "pipeline/datasets/omnirobot_tr_walker"
import numpy as np
n = len(np.load(w / "preprocessed_data.npz")["actions"])
assert n == 251, n
assert m["meta"]["walker_episodes"] == 1 and m["meta"]["walker_tasks"] == "TR", m["meta"]
assert len(m["rows"]) == 4 and m["rows"][-1]["is_teacher"], [r["name"] for r in m["rows"]]
for r in m["rows"]:
    for t in m["tasks"]:
        c = r["results"][t]
        assert c["episodes"] == 2 and len(c["rewards"]) == 2 and math.isfinite(c["mean"]), (r["name"], t, c)
e = json.loads((out / "te.json").read_text())
assert e["task"] == "TE" and e["episodes"] == 2 and math.isfinite(e["mean"]), e
print("pipeline quick: forgetting matrix and eval JSON are sane")
PY
echo "pipeline quick: $(( $(date +%s) - start )) s"
