#!/usr/bin/env bash
# Suite: the firmware on real SocketCAN vcan0 (in a QEMU VM where the host kernel has no
# CAN, via tests/vm/run-in-vm): the SocketCAN transport (frames both ways, kernel id
# filter, RTR, receive timeout) and the omnidrive-firmware binary on vcan0 (Fw_Status on
# the bus, SIGTERM -> zero setpoints + Set_Axis_State(IDLE) on the bus, exit 0).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
echo "65-firmware-vcan: the test binary (from the workspace's one debug build)"
exe=$(scripts/lib/artifact test:omnidrive-firmware/socketcan_vcan)
[ -x "$exe" ] || { echo "65-firmware-vcan: FAIL: test binary not built"; exit 1; }
out=$(mktemp)
trap 'rm -f "$out"' EXIT
tests/vm/run-in-vm "$exe" --ignored --nocapture --test-threads=1 2>&1 | tee "$out"
grep -q "vcan0 open: AF_CAN supported" "$out" || { echo "65-firmware-vcan: FAIL: the tests did not run on SocketCAN"; exit 1; }
grep -q "SIGTERM -> exit 0" "$out" || { echo "65-firmware-vcan: FAIL: binary SIGTERM check did not run"; exit 1; }
echo "65-firmware-vcan: ok"
