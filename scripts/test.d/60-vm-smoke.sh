#!/usr/bin/env bash
# Suite: SocketCAN through tests/vm/run-in-vm (a QEMU VM here, where the host kernel
# has no CAN; directly on hosts that have vcan). One boot runs tests/vm/smoke.sh:
# vcan0 up, cansend/cangen -> candump -L, python-can round trips, the socketcan-crate
# probe; the smoke script exits 7 on success so the suite also sees that a non-zero
# status crosses the VM boundary. The runner's own error paths are checked without a
# full boot (bad usage -> 125, timeout -> 124).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
# The probe is its own workspace: give it its own target dir (no lock contention with
# the workspace build that shares CARGO_TARGET_DIR).
probe_target=${CARGO_TARGET_DIR:-$root/target}/vm-probe
log=$(mktemp)
rcfile=$(mktemp)
trap 'rm -f "$log" "$rcfile"' EXIT
fail() { echo "60-vm-smoke: FAIL: $*"; exit 1; }

expect_rc() {  # $1 = wanted status, $2 = what, rest = command
  local want=$1 what=$2 rc=0
  shift 2
  "$@" >"$log" 2>&1 || rc=$?
  [ "$rc" = "$want" ] || { cat "$log"; fail "$what: exit $rc, expected $want"; }
  echo "60-vm-smoke: ok   $what (exit $rc)"
}
expect_rc 125 "run-in-vm without a command is a usage error" tests/vm/run-in-vm
expect_rc 125 "run-in-vm rejects OMNIDRIVE_VM=sometimes" env OMNIDRIVE_VM=sometimes tests/vm/run-in-vm true

echo "60-vm-smoke: building the socketcan probe (tests/vm/socketcan-probe)"
CARGO_TARGET_DIR=$probe_target cargo build --locked --quiet --manifest-path tests/vm/socketcan-probe/Cargo.toml
probe=$probe_target/debug/omnidrive-socketcan-probe

if ! tests/vm/host-vcan 2>/dev/null; then
  # Builds/caches the image too, so the timing below is the boot, not the download.
  expect_rc 125 "OMNIDRIVE_VM=never fails on a host without vcan" env OMNIDRIVE_VM=never tests/vm/run-in-vm true
  expect_rc 124 "a VM that outlives OMNIDRIVE_VM_TIMEOUT=1 is killed" env OMNIDRIVE_VM_TIMEOUT=1 tests/vm/run-in-vm true
fi

start=$(date +%s)
{ rc=0; tests/vm/run-in-vm tests/vm/smoke.sh --exit 7 --probe "$probe" || rc=$?; echo "$rc" > "$rcfile"; } 2>&1 | tee "$log"
rc=$(cat "$rcfile")
echo "60-vm-smoke: run-in-vm took $(( $(date +%s) - start )) s"
[ "$rc" = 7 ] || fail "smoke run exited $rc, expected 7 (smoke.sh's success status)"
grep -Eq '^omnidrive-vm: (guest kernel|no VM \(host has vcan0\): kernel) [0-9]' "$log" || fail "no kernel version line in the log"
grep -Eq '^[0-9]+: vcan0: <[A-Z_,]*UP[A-Z_,]*>' "$log" || fail "no 'ip -details link show vcan0' output in the log"
grep -Eq '^ +vcan ' "$log" || fail "ip -details did not show a vcan link"
grep -q '^smoke: all checks passed' "$log" || fail "smoke.sh did not report success"
echo "60-vm-smoke: ok   smoke checks passed in the guest and its exit status 7 came back"
