#!/usr/bin/env bash
# The HIL suite on real SocketCAN vcan0 (inside the VM from tests/vm/run-in-vm, or on a
# host with vcan): the omnidrive-firmware binary and the HIL simulator (`omnidrive hil`)
# as separate processes on vcan0 in lockstep virtual time; faults injected with real
# tools (python-can foreign Estop, cansend error frame, cangen malformed + flood);
# every run's candump -L log decoded with cantools.
#   tests/hil/suite.sh OMNIDRIVE_BIN FIRMWARE_BIN
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
omni=${1:?usage: suite.sh OMNIDRIVE_BIN FIRMWARE_BIN}
fw=${2:?usage: suite.sh OMNIDRIVE_BIN FIRMWARE_BIN}
py=${OMNIDRIVE_PYTHON:-$root/.venv/bin/python}
out=$(mktemp -d /tmp/hil-suite.XXXXXX)
echo "hil-suite: kernel $(uname -r) $(uname -v)"
ip -details link show vcan0
candump -L vcan0 > "$out/bus.log" &
dump=$!
t0=${EPOCHREALTIME/./}
rc=0
"$omni" hil --can vcan0 --tools --firmware "$fw" --python "$py" --out "$out" \
  --episodes 1 --steps "${HIL_STEPS:-15}" --wait-ms 3000 || rc=$?
t1=${EPOCHREALTIME/./}
kill "$dump" 2>/dev/null || true
wait "$dump" 2>/dev/null || true
echo "hil-suite: omnidrive hil exit $rc after $(( (t1 - t0) / 1000 )) ms"
logs=("$out/bus.log")
for l in "$out"/*/can.log; do logs+=("$l"); done
drc=0
"$py" tests/hil/decode_logs.py wheel-control/omnidrive.dbc "${logs[@]}" || drc=$?
echo "hil-suite: decode_logs exit $drc"
[ "$rc" -eq 0 ] && [ "$drc" -eq 0 ] && echo "hil-suite: PASS" && exit 0
echo "hil-suite: FAIL"
exit 1
