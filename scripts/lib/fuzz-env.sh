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

# fuzz_suite NAME CRATE_DIR BIN SECONDS MAX_LEN: builds BIN of the fuzz crate in CRATE_DIR
# (its own target dir: the instrumented build must not mix with the workspace's), fuzzes
# CRATE_DIR/corpus/BIN (the caller has put its seeds there) for SECONDS, and exits non-zero
# with the reproduce command when libFuzzer found a crash. The log stays in
# CRATE_DIR/artifacts/last-run.log.
fuzz_suite() {
  local name=$1 dir=$2 bin_name=$3 secs=$4 max_len=$5
  export CARGO_TARGET_DIR="$dir/target"
  echo "$name: building the instrumented target"
  (cd "$dir" && cargo build -q --locked --release --target "$FUZZ_TARGET" --bin "$bin_name")
  local bin="$CARGO_TARGET_DIR/$FUZZ_TARGET/release/$bin_name"
  local corpus="$dir/corpus/$bin_name" artifacts="$dir/artifacts"
  mkdir -p "$corpus" "$artifacts"
  echo "$name: fuzzing for ${secs} s"
  local rc=0
  "$bin" -max_total_time="$secs" -max_len="$max_len" -print_final_stats=1 \
    -artifact_prefix="$artifacts/" "$corpus" > "$artifacts/last-run.log" 2>&1 || rc=$?
  tail -n 30 "$artifacts/last-run.log"
  if [ "$rc" -ne 0 ]; then
    echo "$name: the fuzzer found a crash (exit $rc); reproduce with: $bin <artifact>"
    ls -l "$artifacts" || true
    exit "$rc"
  fi
  echo "$name: no crash in ${secs} s"
}
