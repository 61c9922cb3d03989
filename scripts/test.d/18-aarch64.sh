#!/usr/bin/env bash
# The robot's Linux boards are aarch64 (Raspberry Pi 4/5, Jetson): the unit and property
# tests of omnidrive-wheel-control and omnidrive-runtime and the firmware's tests (lockstep
# HIL, allocation counts, model slots, SIGTERM handling of the binary) built for
# aarch64-unknown-linux-gnu and run under qemu-aarch64 (.cargo/config.toml's runner; the
# firmware binary the tests start goes through the same emulator, OMNIDRIVE_TEST_RUNNER);
# the NEON and portable kernels on the published DisCoRL student against reference_io.npz
# and on the bundled student against the x86 kernels (scripts/arm-check, parity only; the
# committed docs/arm/ adds the instruction counts); then the firmware binary and the
# omnidrive CLI cross-build (scripts/cross-build).
# The vcan0 tests stay #[ignore]d here as on x86: they run in the VM suites.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}
triple=aarch64-unknown-linux-gnu

OMNIDRIVE_TEST_RUNNER=qemu-aarch64 timeout 1800 \
  cargo test --locked --target "$triple" -p omnidrive-wheel-control -p omnidrive-runtime -p omnidrive-firmware
echo "18-aarch64: unit and firmware tests under qemu-aarch64 done (${SECONDS} s)"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
scripts/arm-check "$out"
echo "18-aarch64: arm-check done (${SECONDS} s)"
# Debug, so that the binaries share the dependencies the tests just built.
scripts/cross-build "$triple" --debug
echo "18-aarch64: cross-build done (${SECONDS} s)"

# The aarch64 CLI under qemu-aarch64 runs the in-process HIL (the firmware's Runner and
# control loop on the in-process CAN bus, lockstep virtual time): two fault scenarios and
# one short demo episode of the bundled student, results equal to the x86 CLI's. (The
# aarch64 firmware on vcan0 cannot run under qemu-user: docs/arm/README.md says why.)
arm=(qemu-aarch64 "$CARGO_TARGET_DIR/$triple/debug/omnidrive")
x86=("$(scripts/lib/artifact bin:omnidrive)")
for who in arm x86; do
  declare -n cli=$who
  "${cli[@]}" hil --scenarios host-estop,heartbeat-loss --episodes 0 --out "$out/hil-$who" --json "$out/hil-$who.json" > "$out/hil-$who.log" 2>&1 \
    || { cat "$out/hil-$who.log"; echo "18-aarch64: the $who CLI's HIL scenarios failed"; exit 1; }
  "${cli[@]}" demo --episodes 1 --tasks TE --steps 60 --out "$out/demo-$who" --json "$out/demo-$who.json" > "$out/demo-$who.log" 2>&1 \
    || { cat "$out/demo-$who.log"; echo "18-aarch64: the $who CLI's demo failed"; exit 1; }
done
python3 scripts/lib/compare_hil.py "$out/hil-arm.json" "$out/hil-x86.json" "$out/demo-arm.json" "$out/demo-x86.json"
