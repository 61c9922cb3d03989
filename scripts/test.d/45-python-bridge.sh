#!/usr/bin/env bash
# Suite: the Python bridge (omnidrive.bridge, host/python/tests/test_bridge*.py):
# Robot against the Python fake firmware on python-can's virtual bus, recording and
# log conversion (incl. can-utils log2asc/asc2log when installed), the gymnasium env,
# the CLI, and the round trips through candump -L logs with the Rust codec in both
# directions (the pytest runs `cargo test -p omnidrive-tests --test python_roundtrip`
# and the wheel-control dbc_vectors example). Live tests (host/python/tests/live/)
# are skipped with a printed reason unless a usable SocketCAN vcan0 and the firmware
# and simulator binaries are there; run them with
#   tests/vm/run-in-vm .venv/bin/python -m pytest -rs host/python/tests/live
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
py="$root/.venv/bin/python"
[ -x "$py" ] || { echo "45-python-bridge: $py missing; run scripts/setup-python"; exit 1; }
set +e
"$py" -m pytest -q -rs -p no:cacheprovider --rootdir "$root/host/python" \
  "$root"/host/python/tests/test_bridge*.py "$root/host/python/tests/live"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "45-python-bridge: pytest collected no tests (exit 5): that is a failure"
  exit 1
fi
exit "$rc"
