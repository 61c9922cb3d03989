#!/usr/bin/env bash
# The V4L2 camera frame source against the kernel's vivid virtual camera. Runs inside
#   OMNIDRIVE_VM_MODULES=vivid tests/vm/run-in-vm tests/v4l2/vivid.sh <v4l2_vivid test exe> <omnidrive-firmware>
# (scripts/test.d/67-v4l2-vm.sh builds both with --features v4l2 on the host first).
# Checks `omnidrive-firmware --check` reports the negotiated camera format (YUYV and
# forced RGB24 at 640x480) and refuses a size vivid's webcam input does not offer, then
# runs the firmware on the camera until it logs 10 frames (frames counted, SIGTERM -> exit 0) and the
# capture test (20 frames per format, sequences, colour bars, unplug).
set -euo pipefail
test_exe=$1
fw=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
echo "v4l2-vivid: kernel $(uname -r)"
for n in /sys/class/video4linux/*; do
  [ -e "$n/name" ] && echo "v4l2-vivid: /dev/$(basename "$n"): $(cat "$n/name")"
done
[ -c /dev/video0 ] || { echo "v4l2-vivid: FAIL: no /dev/video0 (vivid not loaded?)"; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# A config for the vivid camera: the example with source = "v4l2" at 640x480 and the
# bundled student (its preprocessing resizes 640x480 frames to the model's input).
config() {  # <file> <width> <height> <pixel_format>
  sed -e 's/^source = "socket"/source = "v4l2"/' \
      -e "s/^width = 224/width = $2/" -e "s/^height = 224/height = $3/" \
      -e "s|^# device = \"/dev/video0\"|device = \"/dev/video0\"|" \
      -e "s/^# pixel_format = \"auto\"/pixel_format = \"$4\"/" \
      -e "s|^model = \"model.odm\"|model = \"$root/models/student.odm\"|" \
      "$root/config/firmware.hil.toml" > "$1"
  grep -q '^source = "v4l2"' "$1" && grep -q "^pixel_format = \"$4\"" "$1" \
    || { echo "v4l2-vivid: FAIL: could not derive a v4l2 config from config/firmware.hil.toml"; exit 1; }
}

config "$tmp/auto.toml" 640 480 auto
out=$("$fw" --config "$tmp/auto.toml" --check)
echo "$out"
echo "$out" | grep -q '^camera ok; /dev/video0 (vivid, .*): YUYV 640x480' \
  || { echo "v4l2-vivid: FAIL: --check did not report YUYV 640x480"; exit 1; }

config "$tmp/rgb.toml" 640 480 rgb24
out=$("$fw" --config "$tmp/rgb.toml" --check)
echo "$out"
echo "$out" | grep -q '^camera ok; /dev/video0 (vivid, .*): RGB24 640x480' \
  || { echo "v4l2-vivid: FAIL: --check did not report RGB24 640x480"; exit 1; }

config "$tmp/small.toml" 224 224 auto
set +e
err=$("$fw" --config "$tmp/small.toml" --check 2>&1 >/dev/null)
rc=$?
set -e
echo "$err"
[ "$rc" = 2 ] && echo "$err" | grep -q 'delivers YUYV at .*not the configured 224x224' \
  || { echo "v4l2-vivid: FAIL: 224x224 should be refused with the size vivid offers (rc $rc)"; exit 1; }
echo "v4l2-vivid: --check ok (YUYV, RGB24 negotiated; 224x224 refused)"

# The firmware itself on the camera: monotonic clock, in-process bus, until it has logged
# 10 camera frames (progress, not wall time: under emulation on a loaded host the start
# alone can take seconds), then SIGTERM.
"$fw" --config "$tmp/auto.toml" --can fake --clock monotonic > "$tmp/fw.log" 2>&1 &
pid=$!
for _ in $(seq 1 600); do
  grep -q 'camera frames received frames=10' "$tmp/fw.log" 2>/dev/null && break
  kill -0 "$pid" 2>/dev/null || break
  sleep 0.5
done
kill -TERM "$pid"
set +e
wait "$pid"
rc=$?
set -e
grep -E "camera streaming|firmware stopped" "$tmp/fw.log" | sed 's/\x1b\[[0-9;]*m//g'
frames=$(sed 's/\x1b\[[0-9;]*m//g' "$tmp/fw.log" | grep -o 'camera_frames: [0-9]*' | tail -1 | grep -o '[0-9]*$' || true)
[ "$rc" = 0 ] && [ "${frames:-0}" -ge 10 ] \
  || { echo "v4l2-vivid: FAIL: firmware on the camera: exit $rc, ${frames:-no} camera frames"; cat "$tmp/fw.log"; exit 1; }
echo "v4l2-vivid: firmware on the camera: $frames camera frames, SIGTERM -> exit 0"

"$test_exe" --ignored --nocapture --test-threads=1
echo "v4l2-vivid: PASS"
