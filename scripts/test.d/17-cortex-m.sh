#!/usr/bin/env bash
# The no_std proof on a target that has no std at all: omnidrive-wheel-control,
# omnidrive-runtime and omnidrive-virtual-odrive (no default features) build for
# thumbv7em-none-eabihf (Cortex-M4F/M7), and mcu/'s programs run on an emulated Cortex-M7
# (QEMU mps2-an500): the bundled student's logits equal the host's within 1e-4 relative,
# the supervisor's arm -> Running -> e-stop transcript equals the host's byte for byte, and
# both programs fit an STM32H743 (scripts/mcu-check; the committed tables are docs/mcu/).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}

cargo build -q --locked --target thumbv7em-none-eabihf --no-default-features --lib \
  -p omnidrive-wheel-control -p omnidrive-runtime -p omnidrive-virtual-odrive
echo "17-cortex-m: wheel-control, runtime, virtual-odrive build for thumbv7em-none-eabihf"

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
scripts/mcu-check "$out"
