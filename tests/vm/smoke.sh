#!/usr/bin/env bash
# Smoke test of the SocketCAN environment, run where vcan0 exists (inside the VM from
# tests/vm/run-in-vm, or directly on a host with CAN):
#   tests/vm/run-in-vm tests/vm/smoke.sh [--exit N] [--probe PATH]
# (waits and candump synchronisation: tests/vm/canwait.sh)
# Checks: vcan0 is an up vcan link; candump -L receives, in order and byte for byte,
# what cansend (classic + FD) and cangen send; python-can on socketcan round-trips
# frames both ways with can-utils; the optional Rust probe (socketcan crate) does too.
# Prints timings (python start, round trips). On success exits with N (default 0), so
# the caller can check that a non-zero status crosses the VM boundary without a second
# boot; any failed check exits 1.
set -euo pipefail
want_exit=0
probe=""
while [ $# -gt 0 ]; do
  case "$1" in
    --exit) want_exit=$2; shift 2 ;;
    --probe) probe=$2; shift 2 ;;
    *) echo "smoke: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
py=${OMNIDRIVE_PYTHON:-$root/.venv/bin/python}
tmp=$(mktemp -d)
fails=0
ok() { echo "smoke: ok   $*"; }
bad() { echo "smoke: FAIL $*"; fails=$((fails + 1)); }
now() { echo "${EPOCHREALTIME/./}"; }  # microseconds, no fork of date
ms() { echo $(( ($2 - $1) / 1000 )); }

echo "smoke: kernel $(uname -r), $(nproc) cpu(s), $(awk '/MemTotal/ {print int($2/1024)}' /proc/meminfo) MiB"

# 1. vcan0 exists, is a vcan link, is up.
if ip -details link show vcan0 | grep -q 'vcan ' && ip link show vcan0 | grep -q '[<,]UP[,>]'; then
  ok "vcan0 is an up vcan link (mtu $(cat /sys/class/net/vcan0/mtu))"
else
  bad "vcan0 missing, not vcan, or down"; ip -details link show vcan0 || true
fi

. "$here/canwait.sh"
start_dump() { can_dump_start "$1"; }
stop_dump() { can_dump_stop; }
frames_after_sync() { can_dump_frames "$1"; }
wait_lines() { can_wait_frames "$1" "$2" 30; }

# 2. cansend -> candump -L, classic and FD frames, exact text.
if start_dump "$tmp/dump1"; then
  t0=$(now)
  cansend vcan0 123#DEADBEEF
  cansend vcan0 02D#000020C00000803E
  cansend vcan0 12345678#11
  cansend vcan0 '456##1112233445566778899AABBCCDDEEFF00'
  wait_lines "$tmp/dump1" 4 || true
  stop_dump
  # Newer kernels/can-utils also show CANFD_FDF (0x04) in the flags nibble: 1 -> 5.
  got=$(frames_after_sync "$tmp/dump1" | sed -e 's/^([0-9]*\.[0-9]\{6\}) //' -e 's/^\(vcan0 456##\)5/\11/')
  want=$'vcan0 123#DEADBEEF\nvcan0 02D#000020C00000803E\nvcan0 12345678#11\nvcan0 456##1112233445566778899AABBCCDDEEFF00'
  if [ "$got" = "$want" ]; then ok "candump -L got the 4 valid cansend frames (classic, extended, FD) exactly ($(ms "$t0" "$(now)") ms)"
  else bad "candump -L output differs"; echo "--- want"; echo "$want"; echo "--- got"; echo "$got"; fi
  if frames_after_sync "$tmp/dump1" | grep -Eqv '^\([0-9]+\.[0-9]{6}\) vcan0 [0-9A-F]{3,8}##?[0-9A-F]*$'; then
    bad "a candump line is not in -L format"; cat "$tmp/dump1"
  else ok "every candump line is '(sec.usec) vcan0 ID#DATA'"; fi
else
  bad "candump never saw the sync frame"; stop_dump
fi

# 3. cangen -> candump: count.
if start_dump "$tmp/dump2"; then
  cangen vcan0 -n 200 -g 1 -I 100 -L 8
  wait_lines "$tmp/dump2" 200 || true
  stop_dump
  n=$(frames_after_sync "$tmp/dump2" | grep -c ' vcan0 100#' || true)
  [ "$n" = 200 ] && ok "candump counted all 200 cangen frames" || bad "candump counted $n of 200 cangen frames"
else
  bad "candump never saw the sync frame"; stop_dump
fi

# 4. python-can on socketcan: start time, round trip to itself, both ways with can-utils.
if [ -x "$py" ]; then
  t0=$(now); "$py" -c pass; t1=$(now)
  # The Python side prints READY once its sockets are bound, so the shell's cansend
  # cannot race it; then it expects that frame and sends one candump must log.
  if start_dump "$tmp/dump3"; then
    t2=$(now)
    coproc PYCAN { "$py" "$here/pycan_roundtrip.py"; }
    read -r -t 120 line <&"${PYCAN[0]}" || line=""
    t3=$(now)
    echo "smoke: python start $(ms "$t0" "$t1") ms; to 'import can' + two buses bound $(ms "$t2" "$t3") ms"
    if [ "$line" = READY ]; then
      cansend vcan0 02D#000020C00000803E
      pyout=$(cat <&"${PYCAN[0]}")
      wait "$PYCAN_PID" && pyrc=0 || pyrc=$?
      echo "$pyout" | sed 's/^/smoke: python: /'
      [ $pyrc = 0 ] && ok "python-can round trip (python->python, cansend->python)" || bad "python-can round trip exited $pyrc"
      wait_lines "$tmp/dump3" 2 || true
      if frames_after_sync "$tmp/dump3" | grep -q ' vcan0 041#0000000008000000$'; then ok "candump saw the frame python-can sent"
      else bad "candump did not see python's 041#0000000008000000"; cat "$tmp/dump3"; fi
    else
      bad "python-can side never became ready (got '$line')"; kill "$PYCAN_PID" 2>/dev/null || true
    fi
    stop_dump
  else
    bad "candump never saw the sync frame"; stop_dump
  fi
else
  bad "no python at $py (run scripts/setup-python)"
fi

# 5. Rust socketcan crate (tests/vm/socketcan-probe), when built.
if [ -n "$probe" ]; then
  if [ -x "$probe" ] && out=$("$probe" vcan0 2>&1); then ok "socketcan crate: $out"
  else bad "socketcan probe failed: ${out:-$probe not executable}"; fi
fi

rm -rf "$tmp"
if [ "$fails" -gt 0 ]; then echo "smoke: $fails check(s) failed"; exit 1; fi
echo "smoke: all checks passed; exiting with $want_exit as asked"
exit "$want_exit"
