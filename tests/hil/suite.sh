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
echo "hil-suite: omnidrive hil exit $rc after $(( (t1 - t0) / 1000 )) ms"
# The README's main job on SocketCAN: the bundled student in the firmware binary, frames
# over the firmware's socket, two episodes (the second one catches a frame link that
# restarts its sequence numbers: the firmware would drop every frame and never decide).
"$omni" demo --can vcan0 --firmware "$fw" --out "$out/demo" --tasks TR,TC --episodes 1 \
  --steps "${HIL_DEMO_STEPS:-8}" || { echo "hil-suite: demo --can vcan0 failed"; rc=1; }
t2=${EPOCHREALTIME/./}
echo "hil-suite: demo --can vcan0 done after $(( (t2 - t1) / 1000 )) ms"
kill "$dump" 2>/dev/null || true
wait "$dump" 2>/dev/null || true
logs=("$out/bus.log")
for l in "$out"/*/can.log "$out"/demo/firmware/can.log; do [ -f "$l" ] && logs+=("$l"); done
drc=0
"$py" tests/hil/decode_logs.py wheel-control/omnidrive.dbc "${logs[@]}" || drc=$?
echo "hil-suite: decode_logs exit $drc"
[ "$rc" -eq 0 ] && [ "$drc" -eq 0 ] && echo "hil-suite: PASS" && exit 0
echo "hil-suite: FAIL"
exit 1
