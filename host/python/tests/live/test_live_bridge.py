"""Live tests of the bridge on a real SocketCAN ``vcan0``.

Run where vcan0 exists (this project's build host has no CAN; use the VM)::

    tests/vm/run-in-vm .venv/bin/python -m pytest -rs host/python/tests/live

What drives the bus is picked by ``OMNIDRIVE_LIVE_TARGET``:

* ``hil`` (default): the real firmware binary against the simulator's virtual ODrive
  nodes, in **paced lockstep**: ``OMNIDRIVE_LIVE_SIM_CMD`` (a shell command that runs
  the simulated robot on vcan0, e.g. ``target/debug/omnidrive sim robot --can vcan0
  --lockstep``) sends ``Fw_Time_Sync`` every tick and waits for the firmware before the
  next one, never faster than real time; ``OMNIDRIVE_LIVE_FIRMWARE`` (default
  ``target/debug/omnidrive-firmware``) runs ``--config $OMNIDRIVE_LIVE_CONFIG`` (default
  ``config/firmware.hil.toml``, the simulator reads the same file) ``--model
  $OMNIDRIVE_LIVE_MODEL`` (default the bundled ``models/student.odm``) ``--can vcan0
  --clock lockstep``. Heartbeats, deadman and watchdogs then run in virtual time, and
  the tests' Robot uses ``clock="bus"``: every timeout below is simulated seconds, so the
  tests pass however slowly an emulated VM on a loaded host runs. Skipped, with the
  reason printed, while either is missing. scripts/test.d/45-python-bridge.sh sets both
  and runs this target in the VM.
* ``fake``: the Python fake firmware (omnidrive.bridge.fake) on its own SocketCAN
  socket: the bridge over the kernel's CAN stack without any Rust binary.

Every test is skipped (reason printed with ``-rs``) when no usable vcan0 is there.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import sys
import signal
import struct
import subprocess
import time
from pathlib import Path

import can
import pytest

import numpy as np

from omnidrive.bridge import FwState, Robot, RobotError
from omnidrive.bridge.env import OmniRobotCanEnv, target_reaching_reward
from omnidrive.bridge.frames import UnixFrameSocket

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


# Only the slow start-up of debug binaries in the emulated VM is waited for in wall
# time; everything after it in simulated time (the Robot's bus clock).
STARTUP_WALL_S = 120.0


@pytest.fixture
def live(tmp_path):
    """Yields a Robot with something answering on the bus."""
    yield from _live(tmp_path, [])


def _live(tmp_path, sim_extra: list[str]):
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
        cfg = Path(os.environ.get("OMNIDRIVE_LIVE_CONFIG", ROOT / "config" / "firmware.hil.toml"))
        sim = os.environ.get("OMNIDRIVE_LIVE_SIM_CMD")
        if not fw.is_file():
            pytest.skip(f"firmware binary {fw} not built (cargo build -p omnidrive-firmware) "
                        "or set OMNIDRIVE_LIVE_FIRMWARE; OMNIDRIVE_LIVE_TARGET=fake runs the Python fake")
        if not sim:
            pytest.skip("OMNIDRIVE_LIVE_SIM_CMD is not set: no simulator motor nodes to drive "
                        "(the firmware cannot arm without them); OMNIDRIVE_LIVE_TARGET=fake runs the Python fake")
        log = open(tmp_path / "hil.out", "w")
        procs.append(subprocess.Popen(shlex.split(sim) + ["--config", str(cfg)] + sim_extra, cwd=ROOT, stdout=log,
                                      stderr=subprocess.STDOUT,
                                      start_new_session=True))
        model = Path(os.environ.get("OMNIDRIVE_LIVE_MODEL", ROOT / "models" / "student.odm"))
        procs.append(subprocess.Popen([str(fw), "--config", str(cfg), "--model", str(model), "--can", CHANNEL,
                                       "--clock", "lockstep", "--can-log", str(tmp_path / "firmware.log")],
                                      cwd=ROOT, stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True))
    else:
        pytest.fail(f"OMNIDRIVE_LIVE_TARGET={TARGET!r}: use 'hil' or 'fake'")
    robot = Robot(can.Bus(interface="socketcan", channel=CHANNEL), own_bus=True,
                  clock="bus" if TARGET == "hil" else "wall", stall_timeout=STARTUP_WALL_S)
    try:
        if TARGET == "hil":
            # Both processes up: the firmware's status and heartbeats from all three axes (a
            # debug build takes seconds to start in the emulated VM: the stall guard waits in
            # wall time for the simulator's first syncs).
            robot.wait_for(lambda s: s.status is not None and sum(1 for w in s.wheels.values() if w.heartbeat_t) >= 3,
                           60.0, "the firmware's Fw_Status and heartbeats from the three simulated axes")
        else:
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
            log.close()
            out = (tmp_path / "hil.out").read_text(errors="replace")
            print(f"--- firmware + simulator output (exit codes {codes}):\n{out[-6000:]}")
            # SIGTERM must stop the firmware cleanly (zero velocity, axes IDLE, exit 0).
            assert codes[0] == 0, f"firmware exited {codes[0]} on SIGTERM; its output is printed above"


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
    robot.sleep(0.5)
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
    robot.sleep(0.5)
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
            robot.sleep(0.3)
            raise KeyError("script bug")
    # The robot object is closed; watch the bus with a fresh one.
    with Robot(can.Bus(interface="socketcan", channel=CHANNEL), own_bus=True, exit_policy="none",
               clock="bus" if TARGET == "hil" else "wall") as watch:
        s = watch.wait_for(lambda st: st.status is not None, 5, "status")
        assert s.status.state == FwState.ESTOP


@pytest.fixture
def live_camera(tmp_path):
    """A live robot whose simulator also renders the TR camera view at the robot's true
    pose into a Unix socket the test listens on (``omnidrive sim robot --frames-socket``)."""
    if TARGET != "hil":
        pytest.skip("camera frames come from the simulator: OMNIDRIVE_LIVE_TARGET=hil only")
    sock = tmp_path / "camera.sock"
    with UnixFrameSocket(sock, timeout=10.0) as frames:
        for robot in _live(tmp_path, ["--frames-socket", str(sock), "--task", "TR", "--fps", "5", "--size", "64"]):
            yield robot, frames


def test_live_gym_env_steps_the_simulated_robot_and_sees_it_move(live_camera):
    robot, frames = live_camera
    if robot.state.status.state.latched:
        robot.clear_fault(timeout=5)
    env = OmniRobotCanEnv(robot, frames, target_reaching_reward((0.0, 0.0)), obs_shape=(64, 64, 3),
                          step_timeout=10.0, arm_timeout=10.0)
    obs0, info0 = env.reset()
    assert obs0.shape == (64, 64, 3) and obs0.dtype == np.uint8  # the simulator's --size
    obs, infos = obs0, [info0]
    for a in (0, 2, 1, 3):
        obs_next, reward, terminated, truncated, info = env.step(a)
        assert not terminated and not truncated
        assert info["moved"] and not info["bumped"]
        # The camera sees the robot's new pose: the rendered frame changed.
        assert np.abs(obs_next.astype(int) - obs.astype(int)).mean() > 0.1
        obs = obs_next
        infos.append(info)
    steps = [math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(infos, infos[1:])]
    print("env step lengths (m):", [round(d, 4) for d in steps])
    assert all(abs(d - 0.1) < 0.01 for d in steps), steps
    assert math.hypot(infos[-1]["x"] - info0["x"], infos[-1]["y"] - info0["y"]) < 0.05


class _Candump:
    """`candump -L` on the bus into a file (C keeps up where a Python listener in the
    emulated VM loses frames): every frame with its kernel receive time, which compares
    with time.time()."""

    def __init__(self, path: Path):
        self.path = path
        self.out = open(path, "w")
        self.proc = subprocess.Popen(["candump", "-L", CHANNEL], stdout=self.out, stderr=subprocess.STDOUT)
        # Parsed so far: the log is read incrementally (re-reading the whole file at
        # every poll is quadratic, and in a loaded emulated VM took minutes per wait).
        self._pos, self._sync, self._frames, self._tail = 0, 0, [], b""

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)
        self.out.close()

    def frames(self):
        """[(kernel time s, last Fw_Time_Sync µs, id, data)] so far."""
        self.out.flush()
        with open(self.path, "rb") as f:
            f.seek(self._pos)
            chunk = f.read()
        self._pos += len(chunk)
        lines = (self._tail + chunk).split(b"\n")
        self._tail = lines.pop()  # an incomplete last line waits for the next read
        for raw in lines:
            parts = raw.decode(errors="replace").split()
            if len(parts) < 3 or not parts[0].startswith("(") or "#" not in parts[2]:
                continue
            ident, data = parts[2].split("#", 1)
            b = b"" if data.startswith("R") else bytes.fromhex(data)
            fid = int(ident, 16)
            if fid == 0x101 and len(b) == 8:
                self._sync = int.from_bytes(b[:6], "little")
            self._frames.append((float(parts[0].strip("()")), self._sync, fid, b))
        return self._frames

    def teleop_velocity(self, after: float = 0.0):
        """Kernel times of the Fw_Teleop_Velocity frames at or after `after` (time.time())."""
        return [t for t, _, fid, _ in self.frames() if fid == 0x108 and t >= after]

    def wait(self, pred, timeout_s: float, what: str, stall_s: float = 120.0):
        """Polls the log until `pred(frames)` holds; `timeout_s` in simulated time (the
        Fw_Time_Sync frames logged after the call), `stall_s` of wall time without a sync."""
        begin, start_us, last_sync_wall, last_us = time.time(), None, time.monotonic(), None
        while True:
            fr = self.frames()
            if pred(fr):
                return fr
            now_us = next((u for t, u, fid, _ in reversed(fr) if fid == 0x101 and t >= begin), None)
            if now_us is not None:
                start_us = now_us if start_us is None else start_us
                if now_us != last_us:
                    last_us, last_sync_wall = now_us, time.monotonic()
                if now_us - start_us >= timeout_s * 1e6:
                    raise AssertionError(f"timed out after {timeout_s} simulated s waiting for {what}")
            if time.monotonic() - last_sync_wall > stall_s:
                raise AssertionError(f"no Fw_Time_Sync for {stall_s} s while waiting for {what}")
            time.sleep(0.05)

    def sleep(self, seconds: float) -> None:
        """Waits `seconds` of simulated time."""
        try:
            self.wait(lambda fr: False, seconds, f"{seconds} simulated s")
        except AssertionError as e:
            if "timed out" not in str(e):
                raise


def _process_stopped(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat.rsplit(") ", 1)[1].startswith("T")


def _firmware_log(path: Path):
    """The firmware's own CAN log (candump -L, every frame it received or sent, in its
    order): [(last Fw_Time_Sync µs, id, data)]. Complete however slow this process is."""
    out, sync = [], 0
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) < 3 or "#" not in parts[2]:
            continue
        ident, data = parts[2].split("#", 1)
        if data.startswith("R"):
            data = ""
        b = bytes.fromhex(data)
        fid = int(ident, 16)
        if fid == 0x101 and len(b) == 8:
            sync = int.from_bytes(b[:6], "little")
        out.append((sync, fid, b))
    return out


def test_live_sigstopped_bridge_stops_within_the_deadman_and_does_not_resume(live, tmp_path):
    """A Python script driving with velocity() is SIGSTOPped: its bounded keep-alive runs
    out (<= 3 frames), the firmware's decision deadman zeroes the wheels within deadman +
    one tick of the last keep-alive (simulated time, from the firmware's own CAN log), and
    after SIGCONT the script does not drive again on its own."""
    if TARGET != "hil":
        pytest.skip("needs the firmware binary and the simulated robot (OMNIDRIVE_LIVE_TARGET=hil)")
    # Only the driving script's Robot reads the bus in Python (each Python reader costs
    # the one emulated CPU a lot): the test watches through candump and the firmware's log.
    live.exit_policy = "none"
    live.close()
    deadman_ms, period_ms = 150, 10  # config/firmware.hil.toml [supervisor] deadman_ms, [clock]
    log = _Candump(tmp_path / "candump.log")
    driver = subprocess.Popen([sys.executable, str(Path(__file__).with_name("bridge_driver.py")), CHANNEL, "0.1"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              start_new_session=True)
    said: list[str] = []

    def driver_output() -> str:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        rest, _ = driver.communicate(timeout=60)
        return "".join(said) + (rest or "")

    try:
        # The bridge may log (a starved keep-alive: the script re-commands it) before DRIVING.
        while said[-1:] != ["DRIVING\n"]:
            said.append(driver.stdout.readline())
            if said[-1] == "":
                pytest.fail(f"the driving script did not start driving: {driver_output()}")

        def driving(fr):
            return any(fid < 0x100 and fid & 0x1F == 0x0D and len(b) == 8 and abs(struct.unpack("<f", b[:4])[0]) > 0.05
                       for _, _, fid, b in fr[-200:])
        try:
            log.wait(driving, 5, "non-zero setpoints from the driving script")
        except AssertionError as e:
            pytest.fail(f"{e}; the driving script said: {driver_output()}")
        # From here on the script never commands again (a starved keep-alive it would have
        # re-commanded until now stays ended): what follows is the bridge's own behaviour.
        driver.stdin.write("hold\n")
        driver.stdin.flush()
        while said[-1].strip() != "HOLDING":
            said.append(driver.stdout.readline())
            if said[-1] == "":
                pytest.fail(f"the driving script ended before it held: {driver_output()}")
        recommands = sum(s.startswith("RECOMMAND") for s in said)
        print(f"driving script: keep-alive re-commanded {recommands} times after starvation before the hold")
        os.kill(driver.pid, signal.SIGSTOP)
        t0 = time.time()
        while not _process_stopped(driver.pid):
            time.sleep(0.001)
        stopped = time.time()
        log.sleep(1.0)  # simulated
        # Kernel timestamps: what reached the bus after the process stopped (the kernel's
        # broadcast manager sends on its own).
        after = log.teleop_velocity(after=stopped)
        print(f"keep-alive frames after SIGSTOP: {len(after)} (stop took {1e3 * (stopped - t0):.1f} ms wall)")
        assert len(after) <= 3, f"{len(after)} keep-alive frames after the process stopped"
        # SIGCONT: the keep-alive noticed the stall and stays stopped; the wheels stay at zero.
        resumed = time.time()
        os.kill(driver.pid, signal.SIGCONT)
        log.sleep(1.0)
        assert log.teleop_velocity(after=resumed) == [], "the script drove again after SIGCONT"
        # The latency, from what the firmware itself received and sent.
        fw = _firmware_log(tmp_path / "firmware.log")
        last_keepalive = max(i for i, (_, fid, _) in enumerate(fw) if fid == 0x108)
        decided_us = next(t for t, fid, _ in fw[last_keepalive:] if fid == 0x101)  # the tick that took it
        sp = [(t, fid >> 5, struct.unpack("<f", b[:4])[0]) for t, fid, b in fw[last_keepalive:]
              if fid < 0x100 and fid & 0x1F == 0x0D and len(b) == 8]
        zero_from = min(t for t, _, _ in sp if all(v == 0.0 for t2, _, v in sp if t2 >= t))
        latency_ms = (zero_from - decided_us) / 1000
        print(f"bridge SIGSTOP: wheels zeroed {latency_ms:.0f} ms (simulated, firmware log) after the tick that took "
              f"the last keep-alive (deadman {deadman_ms} ms + 1 tick); {len(after)} keep-alive frames after the stop")
        assert 0 < latency_ms <= deadman_ms + period_ms, latency_ms
        assert all(v == 0.0 for t, _, v in sp if t >= zero_from), "non-zero setpoint after the deadman"
        out = os.environ.get("OMNIDRIVE_SAFETY_JSON_DIR")
        if out:  # docs/safety.md's table (scripts/safety-table)
            Path(out).mkdir(parents=True, exist_ok=True)
            (Path(out) / "bridge-sigstop.json").write_text(json.dumps({
                "scenario": "bridge-sigstop", "where": f"Python bridge + firmware binary on SocketCAN {CHANNEL}",
                "hazard": "the Python script driving the robot is SIGSTOPped (hung, debugger)",
                "keepalive_frames_after_stop": len(after), "keepalive_bound": 3,
                "stop_ms": latency_ms, "bound_ms": deadman_ms + period_ms,
                "resumed_after_sigcont": False, "verdict": "PASS"}, indent=2) + "\n")
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait(timeout=10)
        log.stop()
