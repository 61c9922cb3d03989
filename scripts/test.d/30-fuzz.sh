#!/usr/bin/env bash
# Fuzz smoke run (bounded, ~60 s): the libFuzzer target in wheel-control/fuzz feeds
# arbitrary bytes to the CANSimple/firmware/bus/candump decoders and drives the
# supervisor with them; any panic or broken safety invariant fails the suite.
# Stable Rust only: libfuzzer-sys is linked directly and coverage instrumentation
# comes from stable -C flags (no cargo-fuzz, no nightly sanitizers).
#
#   FUZZ_SECONDS=300 scripts/test.d/30-fuzz.sh     # longer run
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
. "$root/scripts/lib/fuzz-env.sh"
corpus="$root/wheel-control/fuzz/corpus/decode"
mkdir -p "$corpus"
# Seeds: the DESIGN.md test vectors as text and as binary frames.
printf '02D#000020C00000803E' > "$corpus/seed-set-input-vel.txt"
printf '(1700000000.000000) vcan0 041#0000000008000000' > "$corpus/seed-heartbeat.txt"
printf '\x00\x2d\x00\x00\x00\x08\x00\x00\x20\xc0\x00\x00\x80\x3e' > "$corpus/seed-frame.bin"
printf '\x03\x00\x00\x41\x00\x00\x00\x08\x00\x00\x00\x00\x08\x00\x00\x00\x02\x0a' > "$corpus/seed-ops.bin"
fuzz_suite 30-fuzz "$root/wheel-control/fuzz" decode "${FUZZ_SECONDS:-55}" 512
