#!/usr/bin/env bash
# Fuzz smoke run (bounded, ~45 s) of the model-blob loader: the libFuzzer target in
# runtime/fuzz feeds arbitrary bytes to Model::load (raw, and as a postcard header that it
# re-encodes with valid CRCs so validation and the kernels are reached) and runs whatever
# loads on every ISA; any panic fails the suite. Same stable-Rust approach as 30-fuzz.sh:
# libfuzzer-sys linked directly, coverage from stable -C flags, no cargo-fuzz or nightly.
#
#   FUZZ_SECONDS=300 scripts/test.d/35-runtime-fuzz.sh     # longer run
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root/runtime/fuzz"
secs=${FUZZ_SECONDS:-45}
export CARGO_TARGET_DIR="$root/runtime/fuzz/target"
. "$root/scripts/lib/fuzz-env.sh"
target=$FUZZ_TARGET
echo "35-runtime-fuzz: building the instrumented target"
cargo build -q --locked --release --target "$target" --bin load
bin="$CARGO_TARGET_DIR/$target/release/load"

corpus="$root/runtime/fuzz/corpus/load"
artifacts="$root/runtime/fuzz/artifacts"
mkdir -p "$corpus" "$artifacts"
# Seeds: valid blobs in both modes (regenerate with the fuzz_seeds example after a format change).
cp "$root"/runtime/fuzz/seeds/*.bin "$corpus/"

echo "35-runtime-fuzz: fuzzing for ${secs} s"
set +e
"$bin" -max_total_time="$secs" -max_len=4096 -print_final_stats=1 \
  -artifact_prefix="$artifacts/" "$corpus" > "$artifacts/last-run.log" 2>&1
rc=$?
set -e
tail -n 30 "$artifacts/last-run.log"
if [ "$rc" -ne 0 ]; then
  echo "35-runtime-fuzz: the fuzzer found a crash (exit $rc); reproduce with: $bin <artifact>"
  ls -l "$artifacts" || true
  exit "$rc"
fi
echo "35-runtime-fuzz: no crash in ${secs} s"
