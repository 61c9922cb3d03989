#!/usr/bin/env bash
# The HIL suite on real SocketCAN vcan0 (inside the VM from tests/vm/run-in-vm, or on a
# host with vcan): the omnidrive-firmware binary and the HIL simulator (`omnidrive hil`)
# as separate processes on vcan0 in lockstep virtual time; faults injected with real
# tools (python-can foreign Estop, cansend error frame, cangen malformed + flood);
# every run's candump -L log decoded with cantools.
#   tests/hil/suite.sh OMNIDRIVE_BIN FIRMWARE_BIN [RELEASE_OMNIDRIVE_BIN RELEASE_FIRMWARE_BIN]
# (the release pair runs the full-length original-look student episodes; default: the first pair)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
omni=${1:?usage: suite.sh OMNIDRIVE_BIN FIRMWARE_BIN}
fw=${2:?usage: suite.sh OMNIDRIVE_BIN FIRMWARE_BIN}
omni_rel=${3:-$omni}
fw_rel=${4:-$fw}
py=${OMNIDRIVE_PYTHON:-$root/.venv/bin/python}
out=$(mktemp -d /tmp/hil-suite.XXXXXX)
echo "hil-suite: kernel $(uname -r) $(uname -v)"
ip -details link show vcan0
# A 32 MiB receive buffer (SO_RCVBUFFORCE, root in the VM): under emulation candump is not
# always scheduled in time, and with the default ~200 KiB it dropped frames (12 082 of the
# flood scenario's 20 000 reached its log, and one frame of the demo that `omnidrive record`
# saw was missing, failing the cross-check below).
candump -r 33554432 -L vcan0 > "$out/bus.log" &
dump=$!
t0=${EPOCHREALTIME/./}
rc=0
fails=()  # what failed, repeated on the last line so a log tail shows it
"$omni" hil --can vcan0 --tools --firmware "$fw" --python "$py" --out "$out" \
  --episodes 1 --steps "${HIL_STEPS:-15}" --wait-ms 10000 --json "$root/out/safety/hil-vcan0.json" || { rc=$?; fails+=("omnidrive hil (fault scenarios) exit $rc"); }
t1=${EPOCHREALTIME/./}
echo "hil-suite: omnidrive hil exit $rc after $(( (t1 - t0) / 1000 )) ms"
# The README's main job on SocketCAN: the bundled student in the firmware binary, frames
# over the firmware's socket, two episodes (the second one catches a frame link that
# restarts its sequence numbers: the firmware would drop every frame and never decide).
# Meanwhile the operator tools on the live bus: `omnidrive record` (candump -L) and
# `omnidrive monitor` (DBC-decoded lines).
"$omni" record --can vcan0 -o "$out/record.log" --duration-s 600 > "$out/record.out" 2>&1 &
rec=$!
"$omni" monitor --can vcan0 --count 300 --duration-s 600 > "$out/monitor.txt" 2>&1 &
mon=$!
sleep 1
"$omni" demo --can vcan0 --firmware "$fw" --out "$out/demo" --tasks TR,TC --episodes 1 \
  --steps "${HIL_DEMO_STEPS:-8}" || { echo "hil-suite: demo --can vcan0 failed"; rc=1; fails+=("demo --can vcan0"); }
t2=${EPOCHREALTIME/./}
echo "hil-suite: demo --can vcan0 done after $(( (t2 - t1) / 1000 )) ms"
# The bus tools stop here: the long original-look run below is the firmware's own CAN log
# (decoded with the others). Every extra reader of vcan0 costs each frame a copy and a
# wake-up in the emulated kernel: with candump and record still reading, its ticks ran at
# ~60 % of the rate without them.
kill -INT "$rec" 2>/dev/null || true
wait "$rec" || { echo "hil-suite: omnidrive record failed: $(tail -3 "$out/record.out")"; rc=1; fails+=("omnidrive record"); }
wait "$mon" || { echo "hil-suite: omnidrive monitor failed: $(tail -3 "$out/monitor.txt")"; rc=1; fails+=("omnidrive monitor"); }
kill "$dump" 2>/dev/null || true
wait "$dump" 2>/dev/null || true
# The bundled student on the original look (the arena photo of ../shared/discorl) through
# the firmware binary on vcan0: one full episode per task of $HIL_ORIGINAL_TASKS (default all
# three), rewards into out/pipeline/ for the model card. Required under CI=true; elsewhere
# said and skipped when absent.
discorl="${OMNIDRIVE_DISCORL:-$root/../shared/discorl}"
if [ -f "$discorl/back_ground.jpg" ]; then
  mkdir -p "$root/out/pipeline"
  "$omni_rel" demo --can vcan0 --firmware "$fw_rel" --out "$out/demo-original" --tasks "${HIL_ORIGINAL_TASKS:-TR,TC,TE}" --episodes 1 \
    --steps "${HIL_ORIGINAL_STEPS:-251}" --seed "${HIL_ORIGINAL_SEED:-2026}" --assets "$discorl" \
    --json "$root/out/pipeline/demo-vcan0-original.json" || { echo "hil-suite: demo --can vcan0 --assets failed"; rc=1; fails+=("demo --can vcan0 --assets (original look)"); }
  t2b=${EPOCHREALTIME/./}
  echo "hil-suite: demo --can vcan0 --assets (original look) done after $(( (t2b - t2) / 1000 )) ms"
elif [ "${CI:-}" = true ]; then
  echo "hil-suite: FAIL: CI=true but $discorl is missing (the original-look demo needs it)"; rc=1; fails+=("original-look assets missing")
else
  echo "hil-suite: NOT RUN: original-look demo ($discorl absent)"
fi
logs=("$out/bus.log")
for l in "$out"/*/can.log "$out"/demo/firmware/can.log "$out"/demo-original/firmware/can.log; do [ -f "$l" ] && logs+=("$l"); done
[ -f "$out/record.log" ] && logs+=("$out/record.log")
drc=0
"$py" tests/hil/decode_logs.py wheel-control/omnidrive.dbc "${logs[@]}" || { drc=$?; fails+=("decode_logs exit $drc"); }
echo "hil-suite: decode_logs exit $drc"
# record captured the same frames as candump: per CAN id (one sender each) a contiguous run
# of candump's frames of that id, in order, none missing or extra. Not one contiguous run of
# the whole bus: with two guest CPUs, frames that two senders put on vcan0 at the same time
# are delivered by two CPUs' softirqs and two readers can see them interleaved differently
# (a real multi-core robot computer behaves the same). Monitor printed 300 decoded frames.
"$py" - "$out/bus.log" "$out/record.log" "$out/monitor.txt" <<'PY' || { drc=1; fails+=("record/monitor cross-check"); }
import sys
from collections import defaultdict
def frames(p):
    return [l.split()[2] for l in open(p) if l.startswith("(")]
def by_id(fs):
    d = defaultdict(list)
    for f in fs:
        can_id, _, data = f.partition("#")
        d[can_id].append(data)
    return d
def contiguous_at(seq, run):
    """Where run occurs in seq as one contiguous run, or None."""
    i = -1
    while True:
        try:
            i = seq.index(run[0], i + 1)
        except ValueError:
            return None
        if seq[i:i + len(run)] == run:
            return i
bus, rec = frames(sys.argv[1]), frames(sys.argv[2])
assert len(rec) > 1000, f"record.log has only {len(rec)} frames"
bus_ids = by_id(bus)
bad = [(cid, len(run)) for cid, run in sorted(by_id(rec).items()) if contiguous_at(bus_ids.get(cid, []), run) is None]
if bad:
    sys.exit(f"record.log vs candump's bus.log: for {len(bad)} CAN id(s) record's frames are not a contiguous "
             f"run of candump's frames of that id (id, frames in record.log: {bad[:5]}): a tool dropped, "
             "duplicated or reordered frames")
mon = [l for l in open(sys.argv[3]) if l.startswith("(")]
named = [l for l in mon if "Axis" in l or "Fw_" in l]
assert len(mon) == 300 and len(named) >= 290, (len(mon), len(named))
print(f"hil-suite: record.log = candump's frames, per CAN id one contiguous run in order ({len(rec)} of "
      f"{len(bus)} frames, {len(by_id(rec))} ids); monitor decoded {len(named)}/{len(mon)} frames by DBC name")
PY
[ "$rc" -eq 0 ] && [ "$drc" -eq 0 ] && echo "hil-suite: PASS" && exit 0
echo "hil-suite: FAIL: ${fails[*]:-unknown}"
exit 1
