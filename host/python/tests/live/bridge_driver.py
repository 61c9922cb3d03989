"""A script that drives the robot and then hangs: the process the SIGSTOP test stops.

    python bridge_driver.py CHANNEL VX

Arms, switches to teleop, commands a body velocity with the bridge's keep-alive, prints
``DRIVING`` and then idles (its main thread stays alive, so only a stall of the whole
process -- SIGSTOP, a debugger -- stops the keep-alive).

Until the test writes ``hold`` to its stdin (answered ``HOLDING``), it drives the way a
user's script that wants to keep driving would: a keep-alive that the bridge ended because
the process was starved (a loaded emulated VM can miss the 150 ms bound; the bridge then
stops for good, as it must) is commanded again, with a ``RECOMMAND`` line. After ``hold``
it never commands again, so whatever moves the wheels after the test's SIGSTOP/SIGCONT is
the bridge's own doing. One thread reads stdin and commands: no race between the two.
"""

import select
import sys
import time

import can

from omnidrive.bridge import Robot

channel, vx = sys.argv[1], float(sys.argv[2])
robot = Robot(can.Bus(interface="socketcan", channel=channel), own_bus=True, clock="bus",
              exit_policy="none", stall_timeout=120.0)
robot.wait_for(lambda s: s.status is not None, 60.0, "the first Fw_Status")
if robot.state.status.state.latched:
    robot.clear_fault(timeout=5)
robot.arm(timeout=10)
robot.set_mode("teleop", timeout=5)
robot.velocity(vx, 0.0, 0.0)
print("DRIVING", flush=True)
# seen = 0, not the current count: a keep-alive starved before this line is re-commanded too
holding, seen = False, 0
while True:
    ready, _, _ = select.select([sys.stdin], [], [], 0.02)
    if ready:
        line = sys.stdin.readline()
        if line == "":  # the test closed our stdin: keep idling, never command again
            holding = True
        elif line.strip() == "hold":
            holding = True
            print("HOLDING", flush=True)
    n = robot.keepalive_interruptions
    if n != seen:
        seen = n
        if not holding:
            print(f"RECOMMAND: the keep-alive was interrupted ({n} so far): the process was starved", flush=True)
            robot.velocity(vx, 0.0, 0.0)
