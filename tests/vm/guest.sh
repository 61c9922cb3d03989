#!/bin/sh
# Runs inside the VM, chrooted into the host root (read-only 9p) with the work tree
# mounted read-write at its own path. Creates vcan0, prints the kernel version and the
# vcan0 details (CI logs must show them), runs the command tests/vm/run-in-vm wrote to
# $run/cmd.sh, and writes its exit status to $run/rc (QEMU's own exit code says nothing
# about the guest). stdout/stderr go to the two virtio serial ports run-in-vm connected
# to its own stdout/stderr (fallback: files $run/stdout, $run/stderr).
run=$1
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

port() {  # $1 = port name given by run-in-vm -> /dev/vportNpM
  for p in /sys/class/virtio-ports/*; do
    [ "$(cat "$p/name" 2>/dev/null)" = "$1" ] && { echo "/dev/${p##*/}"; return 0; }
  done
  return 1
}
out=$(port omnidrive.stdout) || out="$run/stdout"
err=$(port omnidrive.stderr) || err="$run/stderr"

status() {  # $1 = exit status (run-in-vm reads it after QEMU is gone; init syncs)
  echo "$1" > "$run/rc"
}

# Few processes: each exec of a host binary over 9p costs ~0.1-0.5 s of emulated CPU.
printf 'link add dev vcan0 type vcan\nlink set up vcan0\nlink set up lo\n' | ip -batch - >>"$err" 2>&1 \
  || { echo "omnidrive-vm: creating vcan0 failed (ip -batch above)" >>"$err"; status 125; exit 0; }

read -r release < /proc/sys/kernel/osrelease
read -r kversion < /proc/sys/kernel/version
read -r up _ < /proc/uptime
{
  echo "omnidrive-vm: guest kernel $release $kversion; userspace after $up s"
  ip -details link show vcan0
} >>"$out" 2>>"$err"

/bin/bash "$run/cmd.sh" </dev/null >>"$out" 2>>"$err"
status $?
