#!/usr/bin/env bash
# DBC cross-check: frames produced by the Rust codecs (candump -L, from the
# dbc_vectors example) decoded by cantools with wheel-control/omnidrive.dbc, and the
# project's CANSimple messages compared with the official ODrive DBC (PyPI odrive-can).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
py="$root/.venv/bin/python"
[ -x "$py" ] || { echo "20-python-dbc: $py missing; run scripts/setup-python"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$(scripts/lib/artifact example:omnidrive-wheel-control/dbc_vectors)" > "$tmp/vectors.log"
echo "20-python-dbc: $(wc -l < "$tmp/vectors.log") frames from the Rust codec"
set +e
OMNIDRIVE_CAN_VECTORS="$tmp/vectors.log" "$py" -m pytest -q -p no:cacheprovider \
  --rootdir "$root/tests/python" "$root/tests/python/test_dbc.py"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "20-python-dbc: pytest collected no tests (exit 5): that is a failure"
  exit 1
fi
exit "$rc"
