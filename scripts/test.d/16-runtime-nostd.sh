#!/usr/bin/env bash
# omnidrive-runtime must stay #![no_std] without alloc: build it without default features and
# check that no dependency (normal edges, the ones linked into the firmware) enables a
# `std`/`alloc` feature.
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-target}

grep -q '^#!\[no_std\]' runtime/src/lib.rs || { echo "runtime/src/lib.rs lost #![no_std]"; exit 1; }
if grep -rn 'extern crate alloc' runtime/src; then
  echo "omnidrive-runtime must not use the alloc crate"; exit 1
fi

cargo build -p omnidrive-runtime --no-default-features --lib --locked

tree=$(cargo tree -p omnidrive-runtime --no-default-features -e normal,features --prefix none --locked)
offenders=$(printf '%s\n' "$tree" | grep -E 'feature "(std|alloc|use-std)"' | sort -u || true)
if [ -n "$offenders" ]; then
  echo "dependencies of omnidrive-runtime (no default features) enable std/alloc:"
  printf '%s\n' "$offenders"
  printf '%s\n' "$tree" | grep -B3 -E 'feature "(std|alloc|use-std)"' | head -40
  exit 1
fi
echo "omnidrive-runtime: no_std, no alloc, $(printf '%s\n' "$tree" | grep -c ' v[0-9]') dependency nodes checked"

# The std feature (run-time CPU detection, writer, bench) builds too.
cargo build -p omnidrive-runtime --features std --lib --bins --locked
