#!/usr/bin/env bash
# omnidrive-sim datasets read back with numpy: the Rust test writes TR, TC (grid walker)
# and merged datasets, then pytest checks shapes and dtypes against robotics-rl-srl's.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
OMNIDRIVE_SIM_DATASET_OUT="$out" cargo test --locked -q -p omnidrive-sim --test dataset writes_robotics_rl_srl_layout
set +e
OMNIDRIVE_SIM_DATASET="$out" "${OMNIDRIVE_PYTHON:-.venv/bin/python}" -m pytest -q sim-harness/tests/python
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: treating as failure" >&2
  exit 1
fi
exit "$rc"
