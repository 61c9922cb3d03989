# Sourced by the fuzz suites (scripts/test.d/30-fuzz.sh, 35-runtime-fuzz.sh): the one place
# that says how a libFuzzer target is built on stable Rust — libfuzzer-sys linked directly,
# coverage instrumentation from stable -C flags (no cargo-fuzz, no nightly sanitizers).
# Sets FUZZ_TARGET and RUSTFLAGS; makes sure a C++ compiler exists (libFuzzer is C++).
FUZZ_TARGET=x86_64-unknown-linux-gnu
# Used with `cargo build --target "$FUZZ_TARGET"`, which keeps these flags off build
# scripts and proc macros.
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
if ! command -v c++ >/dev/null 2>&1; then
  echo "fuzz: installing g++ (libfuzzer-sys compiles libFuzzer, which is C++)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends g++
fi
