"""Live tests of the bridge on a real SocketCAN ``vcan0``.

Run where vcan0 exists (this project's build host has no CAN; use the VM)::

    tests/vm/run-in-vm .venv/bin/python -m pytest -rs host/python/tests/live

What drives the bus is picked by ``OMNIDRIVE_LIVE_TARGET``:

* ``hil`` (default): the real firmware binary against the simulator's virtual ODrive
  nodes. ``OMNIDRIVE_LIVE_FIRMWARE`` (default ``target/debug/omnidrive-firmware``) is
  started with ``--config $OMNIDRIVE_LIVE_CONFIG`` (default
  ``config/firmware.example.toml``) ``--can vcan0 --clock monotonic``, and
  ``OMNIDRIVE_LIVE_SIM_CMD`` (a shell command that runs the simulator's motor nodes
  on vcan0) beside it. Skipped, with the reason printed, while either is missing.
* ``fake``: the Python fake firmware (omnidrive.bridge.fake) on its own SocketCAN
  socket: checks the bridge over the kernel's CAN stack until the firmware and the
  simulator are ready.

Every test is skipped (reason printed with ``-rs``) when no usable vcan0 is there.
"""

from __future__ import annotations

import math
import os
import shlex
import signal
import subprocess
import time
from pathlib import Path

import can
import pytest

from omnidrive.bridge import FwState, Robot, RobotError

ROOT = Path(__file__).resolve().parents[4]
CHANNEL = os.environ.get("OMNIDRIVE_LIVE_CHANNEL", "vcan0")
TARGET = os.environ.get("OMNIDRIVE_LIVE_TARGET", "hil")

pytestmark = pytest.mark.live


def _socketcan_reason() -> str | None:
    try:
        bus = can.Bus(interface="socketcan", channel=CHANNEL)
    except Exception as e:  # OSError (no AF_CAN / no such device), CanError
        return (f"no usable SocketCAN {CHANNEL} ({type(e).__name__}: {e}); "
                "run inside tests/vm/run-in-vm")
    bus.shutdown()
    return None


def _stop(proc: subprocess.Popen) -> int | None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return proc.wait(timeout=5)
    return proc.returncode


@pytest.fixture
def live(tmp_path):
    """Yields (robot, stop_target) with something answering on the bus."""
    reason = _socketcan_reason()
    if reason:
        pytest.skip(reason)
    procs: list[subprocess.Popen] = []
    fake = None
    if TARGET == "fake":
        from omnidrive.bridge.fake import FakeRobot

        fake_bus = can.Bus(interface="socketcan", channel=CHANNEL)
        fake = FakeRobot(fake_bus).start()
    elif TARGET == "hil":
        fw = Path(os.environ.get("OMNIDRIVE_LIVE_FIRMWARE", ROOT / "target" / "debug" / "omnidrive-firmware"))
        cfg = Path(os.environ.get("OMNIDRIVE_LIVE_CONFIG", ROOT / "config" / "firmware.example.toml"))
        sim = os.environ.get("OMNIDRIVE_LIVE_SIM_CMD")
        if not fw.is_file():
            pytest.skip(f"firmware binary {fw} not built (cargo build -p omnidrive-firmware) "
                        "or set OMNIDRIVE_LIVE_FIRMWARE; OMNIDRIVE_LIVE_TARGET=fake runs the Python fake")
        if not sim:
            pytest.skip("OMNIDRIVE_LIVE_SIM_CMD is not set: no simulator motor nodes to drive "
                        "(the firmware cannot arm without them); OMNIDRIVE_LIVE_TARGET=fake runs the Python fake")
        log = open(tmp_path / "hil.out", "w")
        procs.append(subprocess.Popen(shlex.split(sim), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True))
        procs.append(subprocess.Popen([str(fw), "--config", str(cfg), "--can", CHANNEL, "--clock", "monotonic",
                                       "--can-log", str(tmp_path / "firmware.log")], cwd=ROOT, stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True))
    else:
        pytest.fail(f"OMNIDRIVE_LIVE_TARGET={TARGET!r}: use 'hil' or 'fake'")
    robot = Robot(can.Bus(interface="socketcan", channel=CHANNEL), own_bus=True)
    try:
        robot.wait_for(lambda s: s.status is not None, 20.0, "the first Fw_Status on the bus")
        yield robot
    finally:
        robot.close()
        codes = [_stop(p) for p in reversed(procs)]
        if fake is not None:
            alive = fake._thread.is_alive()
            fake.stop()
            fake.bus.shutdown()
            print(f"fake firmware: alive={alive}, {fake.stats.tx_errors} tx errors, "
                  f"{fake.stats.rx_ignored} rx ignored, {len(fake.stats.commands)} commands")
            assert alive, "the fake firmware's thread died (see the traceback above)"
        if procs:
            # SIGTERM must stop the firmware cleanly (zero velocity, axes IDLE, exit 0).
            assert codes[0] == 0, f"firmware exited {codes[0]} on SIGTERM; see {tmp_path / 'hil.out'}"


def test_live_arm_teleop_square_closes_within_5_cm(live):
    robot = live
    if robot.state.status.state.latched:
        robot.clear_fault(timeout=5)
    robot.arm(timeout=10)
    robot.set_mode("teleop", timeout=5)
    s0 = robot.wait_for(lambda s: s.odometry is not None, 5, "odometry")
    x0, y0 = s0.odometry.x, s0.odometry.y
    for a in (0, 2, 1, 3):
        robot.step_action(a, timeout=10)
    o = robot.state.odometry
    err = math.hypot(o.x - x0, o.y - y0)
    print(f"square path closed with {err * 1000:.1f} mm odometry error")
    assert err < 0.05


def test_live_estop_latches_and_stops_all_wheels(live):
    robot = live
    if robot.state.status.state.latched:
        robot.clear_fault(timeout=5)
    robot.arm(timeout=10)
    robot.set_mode("teleop", timeout=5)
    robot.velocity(0.1, 0.0, 0.0)
    time.sleep(0.5)
    t = time.time()
    s = robot.estop(wait=True, timeout=5)
    assert s.status.state == FwState.ESTOP
    s = robot.wait_for(lambda st: len(st.wheels) >= 3 and all(
        w.heartbeat_t and w.heartbeat_t > t + 0.2 and w.axis_state != 8 for w in st.wheels.values()),
        5, "every axis out of closed loop after the e-stop")
    for w in s.wheels.values():
        assert w.setpoint_t is None or w.setpoint_t < t + 0.2 or w.setpoint_rev_s == 0.0
    with pytest.raises(RobotError, match="clear_fault"):
        robot.arm()
    time.sleep(0.5)
    assert robot.state.status.state == FwState.ESTOP  # still latched
    assert robot.clear_fault(timeout=5).status.state == FwState.DISARMED
    assert robot.arm(timeout=10).status.state == FwState.RUNNING


def test_live_context_manager_stops_the_robot_when_the_script_raises(live):
    robot = live
    if robot.state.status.state.latched:
        robot.clear_fault(timeout=5)
    with pytest.raises(KeyError):
        with robot:
            robot.arm(timeout=10)
            robot.set_mode("teleop", timeout=5)
            robot.velocity(0.1, 0.0, 0.0)
            time.sleep(0.3)
            raise KeyError("script bug")
    # The robot object is closed; watch the bus with a fresh one.
    with Robot(can.Bus(interface="socketcan", channel=CHANNEL), own_bus=True, exit_policy="none") as watch:
        s = watch.wait_for(lambda st: st.status is not None, 5, "status")
        assert s.status.state == FwState.ESTOP
