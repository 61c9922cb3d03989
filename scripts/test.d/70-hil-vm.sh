#!/usr/bin/env bash
# Suite: HIL on real SocketCAN vcan0 — the omnidrive-firmware binary against the HIL
# simulator as separate processes, lockstep virtual time, fault scenarios with stop
# latencies, SIGTERM, candump logs decoded with cantools. One VM boot for the whole
# suite (tests/vm/run-in-vm; no VM where the host kernel has vcan).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
# The workspace's one debug build (scripts/lib/artifact; its dependencies, simulator and
# kernels optimised), also for the full-length original-look episodes: their time goes to
# the emulated kernel's CAN path (~9 frames per 10 ms tick), not to our code, and a release
# build for them cost more CI time than it saved. Two guest CPUs (MTTCG on the host's two
# cores): the firmware and the simulator tick in parallel, ~1.3x the tick rate of one.
# The full-length original-look episode is one task's here (TE; any one shows the firmware
# binary serving the student on vcan0): 251 steps, ~18 000 ticks, 2 min in a quiet run on
# this machine (150 ticks/s), 3-4 min at the 70-95 ticks/s of slower runs. The model
# card's figure has all three (HIL_ORIGINAL_TASKS=TR,TC,TE, see docs/pipeline/README.md).
echo "70-hil-vm: omnidrive + omnidrive-firmware (host side, before the VM boots)"
bins=$(scripts/lib/artifact bin:omnidrive bin:omnidrive-firmware)
omni=${bins%%$'\n'*} fw=${bins##*$'\n'}
out=$(mktemp)
trap 'rm -f "$out"' EXIT
HIL_ORIGINAL_TASKS=${HIL_ORIGINAL_TASKS:-TE} OMNIDRIVE_VM_SMP=${OMNIDRIVE_VM_SMP:-2} tests/vm/run-in-vm tests/hil/suite.sh "$omni" "$fw" 2>&1 | tee "$out"
grep -q "hil-suite: PASS" "$out" || { echo "70-hil-vm: FAIL"; exit 1; }
grep -q "vcan0" "$out" || { echo "70-hil-vm: FAIL: no vcan0 details in the log"; exit 1; }
echo "70-hil-vm: ok"
