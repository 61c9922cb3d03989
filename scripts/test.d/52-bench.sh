#!/usr/bin/env bash
# The runtime against onnxruntime, one process, one thread each, the same input tensors,
# interleaved repeats (onnx/src/bin/bench.rs): fails if the runtime's median is more than
# 1.5x onnxruntime's on the bundled 64x64 student or the published DisCoRL 224x224 student.
# A ratio measured within one run, never an absolute time, so a slow or loaded machine
# slows both sides alike. The one release build of the test suites (the timing is the point).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
discorl="${OMNIDRIVE_DISCORL:-$root/../shared/discorl}"
if [ ! -f "$discorl/distillation_model.pkl" ]; then
  if [ "${CI:-}" = true ]; then
    echo "52-bench: FAIL: CI=true but $discorl/distillation_model.pkl is missing"; exit 1
  fi
  echo "52-bench: the DisCoRL student is NOT benchmarked: $discorl absent"
fi
cargo build --release --locked -p omnidrive-onnx --features bench --bin omnidrive-bench
bin="${CARGO_TARGET_DIR:-$root/target}/release/omnidrive-bench"
out="$root/out/bench"
mkdir -p "$out"
"$bin" --python "$root/.venv/bin/python" --repeats 5 --iters 20 --max-slowdown 1.5 \
  --json "$out/ci.json" --plot "$out/ci.png"
scripts/bench-table "$out/ci.json" -o "$out/ci.md" >/dev/null
python3 - "$out/ci.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
models = sorted({r["model"] for r in d["rows"]})
engines = {(r["model"], r["engine"]) for r in d["rows"]}
need = ["student"] + (["discorl_224"] if "discorl_224" in models else [])
for m in need:
    for e in ("omnidrive", "omnidrive+pre", "onnxruntime"):
        assert (m, e) in engines, f"{m}: no {e} row in {sys.argv[1]}"
for r in d["rows"]:
    assert len(r["repeat_medians_ms"]) == d["settings"]["repeats"], r
    assert 0 < r["min_ms"] <= r["median_ms"], r
assert not d["failures"], d["failures"]
print(f"52-bench: ok: {len(need)} models, ratios " + ", ".join(
    f"{r['model']} {r['onnxruntime_over_engine']:.2f}x" for r in d["rows"] if r["engine"] == "omnidrive"))
PY
