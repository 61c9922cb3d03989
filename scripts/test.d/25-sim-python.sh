#!/usr/bin/env bash
# The simulator from Python. The Rust test writes TR, TC (grid walker), TE (training
# randomisation) and merged datasets; pytest checks them against robotics-rl-srl's layout
# with numpy, replays TR and TE through the omnidrive_sim extension (rewards, states and
# frames must match), and runs the gymnasium envs (env checker, seeding, vector env).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# The test binary that suite 10-cargo built, run as cargo would: from its package folder.
dataset_test=$(scripts/lib/artifact test:omnidrive-sim/dataset)
(cd sim-harness && OMNIDRIVE_SIM_DATASET_OUT="$out" "$dataset_test" -q writes_robotics_rl_srl_layout)
set +e
OMNIDRIVE_SIM_DATASET="$out" "${OMNIDRIVE_PYTHON:-.venv/bin/python}" -m pytest -q -p no:cacheprovider \
  sim-harness/tests/python host/python/tests/test_sim.py
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: treating as failure" >&2
  exit 1
fi
exit "$rc"
