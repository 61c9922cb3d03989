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
[ "$rc" -eq 0 ] || exit "$rc"

# The live tests over a real SocketCAN vcan0 (a VM here) against the real firmware binary
# (`--clock lockstep`) and the simulated robot's ODrive nodes in paced lockstep
# (`omnidrive sim robot --can vcan0 --lockstep`: each tick waits for the firmware's
# Fw_Tick, never faster than real time), both started by the test fixture
# (host/python/tests/live/test_live_bridge.py); the tests' timeouts are simulated time
# (Robot(clock="bus")), so they do not depend on how fast the emulated VM runs. Two guest
# CPUs and --speed 0.5 (half the bus rate) so the Python processes see every frame: on one
# emulated CPU of a slow two-core host the Robot fell behind the bus and its socket dropped
# Fw_Time_Sync frames (194 in one run). OMNIDRIVE_BRIDGE_LIVE=0 skips this part;
# OMNIDRIVE_LIVE_TARGET=fake runs them against the Python fake firmware instead.
if [ "${OMNIDRIVE_BRIDGE_LIVE:-1}" = 1 ]; then
  echo "45-python-bridge: omnidrive + omnidrive-firmware for the live tests (the workspace's one debug build)"
  bins=$(scripts/lib/artifact bin:omnidrive bin:omnidrive-firmware)
  omni=${bins%%$'\n'*} fw=${bins##*$'\n'}
  log=$(mktemp)
  trap 'rm -f "$log"' EXIT
  set +e
  OMNIDRIVE_SAFETY_JSON_DIR="$root/out/safety" \
  OMNIDRIVE_LIVE_TARGET="${OMNIDRIVE_LIVE_TARGET:-hil}" \
  OMNIDRIVE_LIVE_FIRMWARE="$fw" \
  OMNIDRIVE_LIVE_SIM_CMD="$omni sim robot --can vcan0 --lockstep --speed 0.5 --wait-ms 10000 --report-every 5" \
    OMNIDRIVE_VM_SMP="${OMNIDRIVE_VM_SMP:-2}" tests/vm/run-in-vm "$py" -m pytest -q -rs -s -p no:cacheprovider \
    --rootdir "$root/host/python" "$root/host/python/tests/live" 2>&1 | tee "$log"
  rc=${PIPESTATUS[0]}
  set -e
  if [ "$rc" -ne 0 ]; then
    # Repeat pytest's verdict lines last, so the tail of a CI log says which test failed.
    grep -E "^(FAILED|ERROR) |^E  |timed out|[0-9]+ (passed|failed)" "$log" | tail -n 20 | sed 's/^/45-python-bridge: /'
    echo "45-python-bridge: live tests on vcan0 failed (exit $rc)"; exit 1
  fi
  want=5; [ "${OMNIDRIVE_LIVE_TARGET:-hil}" = fake ] && want=3   # the camera env and SIGSTOP tests need the simulator
  grep -Eq "^$want passed" "$log" || { echo "45-python-bridge: live tests did not all run (want $want passed; see the skip reasons above)"; exit 1; }
  echo "45-python-bridge: live tests passed on SocketCAN vcan0 (target ${OMNIDRIVE_LIVE_TARGET:-hil})"
fi
