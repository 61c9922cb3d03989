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
. "$root/scripts/lib/fuzz-env.sh"
corpus="$root/runtime/fuzz/corpus/load"
mkdir -p "$corpus"
# Seeds: valid blobs in both modes (regenerate with the fuzz_seeds example after a format change).
cp "$root"/runtime/fuzz/seeds/*.bin "$corpus/"
fuzz_suite 35-runtime-fuzz "$root/runtime/fuzz" load "${FUZZ_SECONDS:-45}" 4096
