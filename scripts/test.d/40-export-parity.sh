#!/usr/bin/env bash
# Export parity: PyTorch -> ONNX (pytest: onnx.checker, onnxruntime vs PyTorch vs the
# DisCoRL reference logits), then ONNX -> blob -> runtime, the f64 interpreter and tract vs
# the same references (cargo test of omnidrive-onnx; OMNIDRIVE_TRACT=0 leaves tract out). DisCoRL cases skip, with the reason printed,
# only when ../shared/discorl is absent; the generated models always run.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
py="$root/.venv/bin/python"
discorl="${OMNIDRIVE_DISCORL:-$root/../shared/discorl}"
out=$(mktemp -d "${TMPDIR:-/tmp}/omnidrive-parity.XXXXXX")
trap 'rm -rf "$out"' EXIT

echo "--- pytest: export"
(cd host/python && "$py" -m pytest -q -p no:cacheprovider tests/test_export.py)

echo "--- export the ONNX files the Rust parity tests read"
if [ -f "$discorl/distillation_model.pkl" ] && [ -f "$discorl/reference_io.npz" ]; then
  for norm in raw255 imagenet; do
    if ! (cd host/python && "$py" -m omnidrive.export --pickle "$discorl/distillation_model.pkl" \
        -o "$out/discorl_$norm.onnx" --input-norm "$norm" --check-frames "$discorl/reference_io.npz") \
        > "$out/export_$norm.log" 2>&1; then
      cat "$out/export_$norm.log"; echo "export of discorl_$norm.onnx failed"; exit 1
    fi
    grep -E "^wrote" "$out/export_$norm.log"
  done
else
  echo "SKIP: DisCoRL reference artifacts not found at $discorl (shared/discorl absent); generated models only"
fi

echo "--- cargo test: compile + runtime parity (DisCoRL + generated student)"
# tract parity (default on): `--features tract` in the test profile, reusing what suite 10
# built (crates whose features tract changes are rebuilt); tract's own crates build at
# opt-level 1 without debug info (Cargo.toml), since only their answers are compared, not
# their speed (a release build of tract alone is a 7-17 min cold build on two cores).
# OMNIDRIVE_TRACT=0 skips it.
if [ "${OMNIDRIVE_TRACT:-1}" = 1 ]; then
  extra=(--features tract)
else
  extra=()
fi
OMNIDRIVE_PARITY_DIR="$out" OMNIDRIVE_DISCORL="$discorl" \
  cargo test --locked -p omnidrive-onnx "${extra[@]}" --test parity --test compile -- --nocapture
