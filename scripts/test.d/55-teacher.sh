#!/usr/bin/env bash
# Pluggable teachers (docs/pipeline/teachers.md): pytest fits an MLP teacher on ground-truth
# state to a small TR oracle dataset (written by `omnidrive sim dataset`), exports it to ONNX
# (onnx.checker, onnxruntime vs PyTorch), then runs it through `omnidrive eval --teacher
# onnx:...` and asserts its mean TR reward is >= 90 % of the oracle's over 10 seeded episodes.
# Uses the release binary 50-pipeline-quick.sh builds (a no-op rebuild after it). ~30 s.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
py="${OMNIDRIVE_PYTHON:-$root/.venv/bin/python}"
cargo build --release --locked -q -p omnidrive-host
export OMNIDRIVE_BIN="${CARGO_TARGET_DIR:-$root/target}/release/omnidrive"
set +e
(cd host/python && OMNIDRIVE_TORCH_THREADS=1 "$py" -m pytest -q -rs -p no:cacheprovider tests/test_teacher.py)
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "55-teacher: pytest collected no tests (exit 5): that is a failure" >&2
  exit 1
fi
exit "$rc"
