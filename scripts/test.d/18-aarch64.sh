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

OMNIDRIVE_TEST_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
  cargo test --locked --target "$triple" -p omnidrive-wheel-control -p omnidrive-runtime -p omnidrive-firmware
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
scripts/arm-check "$out"
# Debug, so that the binaries share the dependencies the tests just built.
scripts/cross-build "$triple" --debug
