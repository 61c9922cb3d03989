#!/usr/bin/env bash
# Pluggable teachers (docs/pipeline/teachers.md).
# 1. pytest: fits an MLP teacher on ground-truth state to a small TR oracle dataset (written
#    by `omnidrive sim dataset`), exports it to ONNX (onnx.checker, onnxruntime vs PyTorch),
#    runs it through `omnidrive eval --teacher onnx:...` and asserts its mean TR reward is
#    >= 90 % of the oracle's over 10 seeded episodes; error paths of the Rust loader.
# 2. `omnidrive pipeline --quick --teacher TR=onnx:...`: the fitted teacher records the TR
#    dataset and is the TR reference of the forgetting matrix (checked below).
# Uses the workspace's one debug build of the CLI (scripts/lib/artifact). ~1.5 min.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
export OMNIDRIVE_PYTHON="${OMNIDRIVE_PYTHON:-$root/.venv/bin/python}"
export OMNIDRIVE_TORCH_THREADS=1 RUST_BACKTRACE=0
py="$OMNIDRIVE_PYTHON"
OMNIDRIVE_BIN=$(scripts/lib/artifact bin:omnidrive)
export OMNIDRIVE_BIN
bin="$OMNIDRIVE_BIN"

echo "--- pytest: teacher"
set +e
(cd host/python && "$py" -m pytest -q -rs -p no:cacheprovider tests/test_teacher.py)
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "55-teacher: pytest collected no tests (exit 5): that is a failure" >&2
  exit 1
fi
[ "$rc" -eq 0 ] || exit "$rc"

echo "--- pipeline --quick with an ONNX TR teacher"
out=$(mktemp -d "${TMPDIR:-/tmp}/omnidrive-teacher.XXXXXX")
trap 'rm -rf "$out"' EXIT
"$bin" sim dataset --task TR --episodes 10 --size 16 --seed 100 --out "$out/tr" >/dev/null
"$bin" sim dataset --task TR --episodes 2 --size 16 --seed 200 --mode walker --out "$out/tr_walk" >/dev/null
"$py" -m omnidrive.teacher fit --data "$out/tr" "$out/tr_walk" --out "$out/tr_teacher.onnx" --no-progress 2>&1 \
  | grep -v torchvision
"$bin" pipeline --quick --teacher "TR=onnx:$out/tr_teacher.onnx" --out "$out/pipeline" > "$out/pipeline.log" 2>&1 \
  || { cat "$out/pipeline.log"; echo "pipeline --quick --teacher failed"; exit 1; }
"$py" - "$out" <<'PY'
import json, math, sys
from pathlib import Path
out = Path(sys.argv[1])
m = json.loads((out / "pipeline/forgetting.json").read_text())
assert m["meta"]["teachers"] == {"TR": f"onnx:{out}/tr_teacher.onnx", "TC": "oracle", "TE": "oracle"}, m["meta"]
t = [r for r in m["rows"] if r["is_teacher"]]
assert len(t) == 1 and t[0]["name"] == "teacher (TR onnx:tr_teacher.onnx, TC oracle, TE oracle)", t
tr = t[0]["results"]["TR"]
assert tr["episodes"] == 2 and tr["mean"] > 200, tr  # the fitted teacher reaches the target
for task, want in [("tr", "onnx:tr_teacher.onnx"), ("tc", "oracle-TC"), ("te", "oracle-TE")]:
    cfg = json.loads((out / f"pipeline/datasets/omnirobot_{task}/dataset_config.json").read_text())
    assert cfg["teacher"] == want, (task, cfg)
print(f"pipeline --quick --teacher: TR teacher {tr['mean']:.1f} (onnx), datasets record their teachers")
PY
