# Bash helpers for tests that run in tests/vm/run-in-vm (source it: `. tests/vm/canwait.sh`).
#
# Why: the guest has one slow emulated CPU. Every fork+exec costs 0.1-0.5 s and a
# polling loop steals the time of the process it waits for, so these waits sleep with
# a bash builtin (read -t on a private FIFO) and count lines without spawning tools.
# candump has no "ready" signal and a frame sent before its socket is bound is never
# seen, so can_dump_start proves the dump is live with sync frames (id 0x7FF, data
# 53 59 = "SY"; outside the motor nodes 0x000-0x0FF and the firmware's 0x100-0x11F),
# which can_dump_frames / can_dump_count leave out.
#
#   can_dump_start dump.log [vcan0]   # candump -L in the background; returns once live
#   ...send frames...
#   can_wait_frames dump.log 3 [30]   # until 3 frames were logged (timeout s; 1 on timeout)
#   can_dump_stop
#   can_dump_frames dump.log          # the candump -L lines after the sync, sync frames dropped

CAN_SYNC_FRAME=7FF#5359
_canwait_dir=$(mktemp -d)
mkfifo "$_canwait_dir/nap"
exec {_canwait_napfd}<>"$_canwait_dir/nap"
rm -rf "$_canwait_dir"  # the open fd keeps the FIFO alive

# Sleep $1 seconds (fractions allowed) without forking.
can_nap() { read -r -t "$1" -u "$_canwait_napfd" _ || true; }

# Start `candump -L $2` (default vcan0) writing to $1; sets CAN_DUMP_PID. Returns 0 once
# the dump has logged a sync frame, 1 after ~30 s of trying.
can_dump_start() {
  local file=$1 iface=${2:-vcan0} i line
  candump -L "$iface" > "$file" &
  CAN_DUMP_PID=$!
  for i in $(seq 1 100); do
    cansend "$iface" "$CAN_SYNC_FRAME"
    can_nap 0.3
    while IFS= read -r line; do
      case "$line" in *" $iface $CAN_SYNC_FRAME") return 0 ;; esac
    done < "$file"
  done
  return 1
}

can_dump_stop() {
  [ -n "${CAN_DUMP_PID:-}" ] || return 0
  kill "$CAN_DUMP_PID" 2>/dev/null
  wait "$CAN_DUMP_PID" 2>/dev/null || true
  CAN_DUMP_PID=""
}

# Number of logged frames after the first sync frame, sync frames not counted.
can_dump_count() {
  local line seen=0 n=0
  while IFS= read -r line; do
    case "$line" in *" 7FF#5359") seen=1; continue ;; esac
    [ $seen = 1 ] && n=$((n + 1))
  done < "$1"
  echo "$n"
}

# The frames after the first sync frame, sync frames dropped (candump -L lines).
can_dump_frames() { awk '/ 7FF#5359$/ { s = 1; next } s' "$1"; }

# Wait until $1 holds at least $2 frames (see can_dump_count); $3 = timeout s (30).
can_wait_frames() {
  local file=$1 want=$2 steps=$(( ${3:-30} * 10 )) i
  for ((i = 0; i < steps; i++)); do
    [ "$(can_dump_count "$file")" -ge "$want" ] && return 0
    can_nap 0.1
  done
  return 1
}
