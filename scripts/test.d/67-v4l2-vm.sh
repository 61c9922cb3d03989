#!/usr/bin/env bash
# Suite: the firmware's V4L2 camera frame source against the kernel's vivid virtual
# camera (in the QEMU VM of tests/vm/run-in-vm with OMNIDRIVE_VM_MODULES=vivid): formats
# negotiated, 20 frames per format with increasing sequences, colour bars where vivid
# draws them, unplug -> errors, `omnidrive-firmware --check` with a v4l2 config. Also
# runs the firmware's unit tests with the `v4l2` feature (the default build lacks it:
# the v4l crate needs libclang to build, installed by scripts/setup).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
echo "67-v4l2-vm: unit tests with --features v4l2"
cargo test --locked -q -p omnidrive-firmware --features v4l2 --lib -- frame_source config
# the V4L2 build carries the marker `omnidrive flash` reads (Features::of_binary)
cargo test --locked -q -p omnidrive-firmware --features v4l2 --test features
echo "67-v4l2-vm: building the capture test and the firmware with --features v4l2"
# One `cargo test` invocation for the test and the binary it drives (a `cargo build` would
# resolve features without the dev-dependencies and rebuild what they share).
built=$(cargo test --locked -p omnidrive-firmware --features v4l2 --test v4l2_vivid --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") != "compiler-artifact" or not m.get("executable"):
        continue
    kind, name, test = m["target"]["kind"][0], m["target"]["name"], m["profile"]["test"]
    if (kind, name, test) in (("test", "v4l2_vivid", True), ("bin", "omnidrive-firmware", False)):
        print(name, m["executable"])')
exe=$(printf '%s\n' "$built" | sed -n 's/^v4l2_vivid //p')
fw=$(printf '%s\n' "$built" | sed -n 's/^omnidrive-firmware //p')
[ -x "$exe" ] || { echo "67-v4l2-vm: FAIL: test binary not built"; exit 1; }
[ -x "$fw" ] || { echo "67-v4l2-vm: FAIL: firmware not built"; exit 1; }
# Keep this build's binaries (a later suite's default build replaces target/debug's), in
# the work tree: the VM sees the host's /tmp hidden under its own tmpfs.
mkdir -p "$root/.cache"
bin=$(mktemp -d "$root/.cache/v4l2.XXXXXX")
trap 'rm -rf "$bin"' EXIT
cp "$exe" "$bin/v4l2_vivid"
cp "$fw" "$bin/omnidrive-firmware-v4l2"
out="$bin/log"
OMNIDRIVE_VM_MODULES=vivid tests/vm/run-in-vm tests/v4l2/vivid.sh "$bin/v4l2_vivid" "$bin/omnidrive-firmware-v4l2" 2>&1 | tee "$out"
grep -q "v4l2-vivid: PASS" "$out" || { echo "67-v4l2-vm: FAIL"; exit 1; }
grep -q "vivid: YUYV and RGB24 captured 20 frames each" "$out" || { echo "67-v4l2-vm: FAIL: the capture test did not run on vivid"; exit 1; }
echo "67-v4l2-vm: ok"
