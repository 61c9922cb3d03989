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
cd "$root/wheel-control/fuzz"
secs=${FUZZ_SECONDS:-55}
export CARGO_TARGET_DIR="$root/wheel-control/fuzz/target"
. "$root/scripts/lib/fuzz-env.sh"
target=$FUZZ_TARGET
echo "30-fuzz: building the instrumented target"
cargo build -q --locked --release --target "$target" --bin decode
bin="$CARGO_TARGET_DIR/$target/release/decode"

corpus="$root/wheel-control/fuzz/corpus/decode"
mkdir -p "$corpus" "$root/wheel-control/fuzz/artifacts"
# Seeds: the DESIGN.md test vectors as text and as binary frames.
printf '02D#000020C00000803E' > "$corpus/seed-set-input-vel.txt"
printf '(1700000000.000000) vcan0 041#0000000008000000' > "$corpus/seed-heartbeat.txt"
printf '\x00\x2d\x00\x00\x00\x08\x00\x00\x20\xc0\x00\x00\x80\x3e' > "$corpus/seed-frame.bin"
printf '\x03\x00\x00\x41\x00\x00\x00\x08\x00\x00\x00\x00\x08\x00\x00\x00\x02\x0a' > "$corpus/seed-ops.bin"

echo "30-fuzz: fuzzing for ${secs} s"
set +e
"$bin" -max_total_time="$secs" -max_len=512 -print_final_stats=1 \
  -artifact_prefix="$root/wheel-control/fuzz/artifacts/" "$corpus" > "$root/wheel-control/fuzz/artifacts/last-run.log" 2>&1
rc=$?
set -e
tail -n 30 "$root/wheel-control/fuzz/artifacts/last-run.log"
if [ "$rc" -ne 0 ]; then
  echo "30-fuzz: the fuzzer found a crash (exit $rc); reproduce with: $bin <artifact>"
  ls -l "$root/wheel-control/fuzz/artifacts/" || true
  exit "$rc"
fi
echo "30-fuzz: no crash in ${secs} s"
