"""Robot against the Python fake firmware on python-can's virtual bus (the Rust
firmware needs SocketCAN, which this kernel lacks; tests/live/ runs the same
scenarios against the real firmware + simulator on vcan0)."""

from __future__ import annotations

import asyncio
import ctypes
import logging
import math
import struct
import threading
import time

import can
import can.interfaces.virtual
import pytest

from bridge_support import bare, commands, drain, f32, rig
from omnidrive.bridge import DbcError, FaultKind, FwState, Mode, Robot, RobotError, RobotTimeout
from omnidrive.bridge.robot import _bounded_duration
from omnidrive.bridge.fake import (ARM, CLEAR_FAULT, DISARM, ESTOP, SET_MODE, TELEOP_ACTION,
                                   TELEOP_STEP, TELEOP_VELOCITY, TIME_SYNC)


def test_arm_sequence_reaches_running_with_all_wheels_closed_loop():
    with rig() as (robot, fake):
        s = robot.arm(timeout=2.0)
        assert s.status.state == FwState.RUNNING
        assert robot.sent[0].arbitration_id == ARM and robot.sent[0].dlc == 0
        # The fake firmware's arming frames, per node: Clear_Errors, Set_Controller_Mode
        # (velocity, vel-ramp), Set_Axis_State(CLOSED_LOOP); all seen by the Robot.
        ids = [(m.arbitration_id, bytes(m.data)) for m in fake.sent if m.arbitration_id & 0x1F in (0x18, 0x0B, 0x07)]
        for node in range(3):
            mine = [x for x in ids if x[0] >> 5 == node][:3]
            assert mine == [((node << 5) | 0x18, b"\x00"),
                            ((node << 5) | 0x0B, struct.pack("<II", 2, 2)),
                            ((node << 5) | 0x07, struct.pack("<II", 8, 0))]
        s = robot.wait_for(lambda st: len(st.wheels) == 3 and all(w.closed_loop for w in st.wheels.values()),
                           1.0, "three closed-loop heartbeats")
        assert sorted(s.wheels) == [0, 1, 2]
        assert all(w.requested_state == 8 for w in s.wheels.values())


def test_every_frame_sent_is_standard_11_bit():
    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        robot.action(0)
        robot.step(0.05, -0.05)
        robot.velocity(0.1, 0.0, 0.0)
        robot.stop_motion()
        robot.estop()
        assert len(robot.sent) >= 10
        assert all(m.is_extended_id is False and m.arbitration_id <= 0x11F for m in robot.sent)
        with pytest.raises(ValueError, match="11-bit"):
            robot.send(can.Message(arbitration_id=0x102, data=b"", is_extended_id=True))


def test_teleop_frames_decode_to_the_commanded_values():
    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        robot.action(2)
        robot.step(0.05, -0.1)
        robot.velocity(0.25, -0.1, 0.5, keepalive=False)
        robot.stop_motion()
        time.sleep(0.1)
        assert commands(fake, SET_MODE) == [b"\x01"]
        assert commands(fake, TELEOP_ACTION)[:1] == [b"\x02"]
        (dx, dy), = [struct.unpack("<ff", d) for d in commands(fake, TELEOP_STEP)]
        assert (dx, dy) == (f32(0.05), f32(-0.1))
        vel = [struct.unpack("<hhh", d) for d in commands(fake, TELEOP_VELOCITY)]
        assert vel == [(250, -100, 500), (0, 0, 0)]  # mm/s, mm/s, mrad/s; then stop_motion's zero
        assert commands(fake, TELEOP_ACTION)[-1] == b"\x04"  # stop_motion's STOP


def test_bad_commands_are_refused_before_anything_is_sent():
    with rig() as (robot, fake):
        n = len(robot.sent)
        for bad in (lambda: robot.action(5), lambda: robot.action(-1), lambda: robot.step(math.nan, 0),
                    lambda: robot.step(0.2, 0), lambda: robot.velocity(math.inf, 0, 0),
                    lambda: robot.velocity(40.0, 0, 0), lambda: robot.set_mode("fast")):
            with pytest.raises(ValueError):
                bad()
        assert len(robot.sent) == n
        with pytest.raises(DbcError, match="no message 'Fw_Bogus'"):
            robot.on(lambda u: None, "Fw_Bogus")


def test_teleop_square_path_closes_within_5_cm():
    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        s0 = robot.wait_for(lambda s: s.odometry is not None, 1.0, "odometry")
        start = (s0.odometry.x, s0.odometry.y)
        corners = []
        for a in (0, 2, 1, 3):  # +x, +y, -x, -y
            s = robot.step_action(a, timeout=3.0)
            corners.append((s.odometry.x, s.odometry.y))
        want = [(0.1, 0.0), (0.1, 0.1), (0.0, 0.1), (0.0, 0.0)]
        for (x, y), (wx, wy) in zip(corners, want):
            assert math.hypot(x - start[0] - wx, y - start[1] - wy) < 0.005
        end = corners[-1]
        assert math.hypot(end[0] - start[0], end[1] - start[1]) < 0.05
        assert [int(d[0]) for d in commands(fake, TELEOP_ACTION)] == [0, 2, 1, 3]


def test_refused_step_at_the_arena_edge_reports_no_motion():
    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        fake.x = 0.8  # 0.8 + 0.1 leaves the ±0.85 m box: the firmware refuses the step
        robot.wait_for(lambda s: s.odometry is not None and abs(s.odometry.x - 0.8) < 1e-3, 1.0, "pose 0.8")
        s = robot.step_action(0, timeout=3.0)
        assert abs(s.odometry.x - 0.8) < 1e-3


def test_estop_latches_stops_all_wheels_and_needs_clear_and_rearm():
    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        robot.velocity(0.2, 0.0, 0.0)
        robot.wait_for(lambda s: all((w.setpoint_rev_s or 0) != 0 for w in s.wheels.values() if w.node != 1)
                       and len(s.wheels) == 3, 1.0, "wheels turning")
        t_estop = time.time()
        s = robot.estop(wait=True)
        assert s.status.state == FwState.ESTOP and s.status.fault_kind == FaultKind.ESTOP_HOST
        # Fw_Estop, then the CANSimple Estop to each node.
        assert [m.arbitration_id for m in robot.sent[-4:]] == [ESTOP, 0x002, 0x022, 0x042]
        s = robot.wait_for(lambda st: all(w.heartbeat_t and w.heartbeat_t > t_estop + 0.05
                                          for w in st.wheels.values()), 1.0, "fresh heartbeats")
        for w in s.wheels.values():
            assert w.axis_state == 1 and w.setpoint_rev_s == 0.0 and w.vel_rev_s == 0.0
        # Latched: arm is refused by the bridge, and a raw Fw_Arm does nothing.
        with pytest.raises(RobotError, match="clear_fault"):
            robot.arm()
        robot.send(robot.codec.encode("Fw_Arm"))
        time.sleep(0.15)
        assert robot.state.status.state == FwState.ESTOP
        # Teleop while latched moves nothing.
        x0 = fake.pose[0]
        robot.send(robot.codec.encode("Fw_Teleop_Action", {"Action": 0}))
        time.sleep(0.15)
        assert fake.pose[0] == x0
        assert robot.clear_fault().status.state == FwState.DISARMED
        assert robot.arm().status.state == FwState.RUNNING


def test_axis_error_latches_fault_naming_the_node():
    with rig() as (robot, fake):
        robot.arm()
        fake.inject_axis_error(1, 0x0100_0000)
        s = robot.wait_for(lambda st: st.status.state == FwState.FAULT, 1.0, "FAULT")
        assert (s.status.fault_kind, s.status.fault_node) == (FaultKind.AXIS_ERROR, 1)
        s = robot.wait_for(lambda st: st.wheels[1].axis_error, 1.0, "node 1 error in heartbeat")
        assert s.wheels[1].error_names == ["WATCHDOG_TIMER_EXPIRED"]
        with pytest.raises(RobotError, match="FAULT"):
            robot.arm()


def test_context_manager_estops_when_the_body_raises():
    with rig() as (robot, fake):
        with pytest.raises(RuntimeError, match="agent crashed"):
            with robot:
                robot.arm()
                robot.set_mode("teleop")
                robot.velocity(0.2, 0.1, 0.0)  # kept alive at 20 Hz
                time.sleep(0.2)
                raise RuntimeError("agent crashed")
        time.sleep(0.1)
        assert fake.state == 4 and fake.fault[0] == 6  # ESTOP, ESTOP_HOST
        assert all(n.setpoint == 0.0 and n.state == 1 for n in fake.nodes)
        # The keep-alive is gone: no velocity command arrives after close.
        n = len(commands(fake, TELEOP_VELOCITY))
        time.sleep(0.3)
        assert len(commands(fake, TELEOP_VELOCITY)) == n
        assert commands(fake, TELEOP_VELOCITY)[-1] == b"\x00" * 6


def test_context_manager_disarms_on_normal_exit():
    with rig() as (robot, fake):
        with robot:
            robot.arm()
            robot.set_mode("teleop")
            robot.velocity(0.1, 0.0, 0.0)
        time.sleep(0.1)
        assert fake.state == 0  # DISARMED
        assert commands(fake, DISARM) == [b""]
        assert all(n.setpoint == 0.0 and n.state == 1 for n in fake.nodes)
        with pytest.raises(RobotError, match="closed"):
            robot.arm()


def test_exit_policy_estop_latches_on_normal_exit():
    with rig(robot_kw={"exit_policy": "estop"}) as (robot, fake):
        with robot:
            robot.arm()
        time.sleep(0.1)
        assert fake.state == 4


def test_velocity_keepalive_feeds_the_deadman_and_its_absence_trips_it():
    with rig(deadman_s=0.15) as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        robot.velocity(0.2, 0.0, 0.0)
        time.sleep(0.6)
        assert fake.stats.deadman_trips == 0
        x_kept = fake.pose[0]
        assert x_kept > 0.06  # ≈ 0.2 m/s × 0.6 s, minus start-up latency
        robot.velocity(0.2, 0.0, 0.0, keepalive=False)
        time.sleep(0.5)
        assert fake.stats.deadman_trips == 1
        x1 = fake.pose[0]
        time.sleep(0.2)
        assert fake.pose[0] == x1  # stopped by the deadman
        assert x1 - x_kept < 0.2 * 0.3  # moved at most deadman + latency


def test_callbacks_see_only_their_message_and_can_unregister():
    with rig() as (robot, fake):
        got = []
        off = robot.on(lambda up: got.append(up), "Fw_Status")
        robot.arm()
        time.sleep(0.1)
        off()
        n = len(got)
        time.sleep(0.1)
        assert n >= 3 and len(got) == n
        assert {u.decoded.name for u in got} == {"Fw_Status"}
        assert got[-1].state.status.state == FwState.RUNNING
        assert got[-1].decoded.frame_id == 0x110 and got[-1].decoded.node is None


def test_async_iterator_yields_decoded_odometry():
    async def collect(robot, n):
        out = []
        async for up in robot.updates("Fw_Odometry"):
            out.append(up)
            if len(out) == n:
                break
        return out

    with rig() as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        robot.action(2)
        ups = asyncio.run(asyncio.wait_for(collect(robot, 8), 3.0))
        assert [u.decoded.name for u in ups] == ["Fw_Odometry"] * 8
        seqs = [u.decoded.signals["Seq"] for u in ups]
        assert seqs == sorted(seqs) and len(set(seqs)) == 8
        assert ups[-1].decoded.signals["Y"] > ups[0].decoded.signals["Y"]


def test_action_probabilities_and_last_action_in_auto_mode():
    with rig(auto_policy=lambda: [0.1, 0.2, 0.6, 0.1]) as (robot, fake):
        robot.arm()
        s = robot.wait_for(lambda st: st.action_probs is not None and st.status.last_action is not None,
                           2.0, "action probabilities")
        assert s.status.mode == Mode.AUTO
        for got, want in zip(s.action_probs.probs, (0.1, 0.2, 0.6, 0.1)):
            assert abs(got - want) <= 1 / 65535
        assert s.action_probs.argmax == 2 and s.status.last_action == 2
        assert s.status.frame_seq >= 1


def test_frames_outside_the_dbc_are_counted_not_decoded():
    with rig() as (robot, fake):
        before = robot.state
        for m in (can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False),
                  can.Message(arbitration_id=0x110, data=b"\x01", is_extended_id=False),  # short Fw_Status
                  can.Message(arbitration_id=0x12345, data=b"", is_extended_id=True)):
            fake.bus.send(m)
        s = robot.wait_for(lambda st: st.undecoded >= before.undecoded + 3, 1.0, "3 undecoded frames")
        assert s.undecoded == before.undecoded + 3


def test_counters_report_ignored_frames():
    with rig() as (robot, fake):
        robot.send(can.Message(arbitration_id=0x106, data=b"\x09", is_extended_id=False))  # action 9
        s = robot.wait_for(lambda st: st.counters is not None and st.counters.rx_ignored >= 1, 1.0, "counter")
        assert s.counters.rx_ignored == 1 and fake.stats.rx_ignored == 1


# ---- the bounded velocity keep-alive (a stalled script must not keep the robot driving) ----

P = 0.03  # keep-alive period in these tests: bound 3P = 90 ms


class StallClock:
    """The refresher's injected clock and sleep: `gate.clear()` stops the refresher at
    its next wake-up, as SIGSTOP would stop the process; `offset` moves its clock on, as
    the time the process was stopped; `gate.set()` is SIGCONT."""

    def __init__(self) -> None:
        self.offset = 0.0
        self.gate = threading.Event()
        self.gate.set()
        self.blocked = threading.Event()

    def now(self) -> float:
        return time.monotonic() + self.offset

    def sleep(self, s: float) -> None:
        time.sleep(s)
        if not self.gate.is_set():
            self.blocked.set()
            self.gate.wait()


def velocity_frames(listener):
    return [(t, d) for t, _, d in drain(listener, (TELEOP_VELOCITY,))]


def bridge_warnings(caplog):
    return [r for r in caplog.records if r.name == "omnidrive.bridge" and r.levelno == logging.WARNING]


def test_keepalive_is_a_bounded_cyclic_send_rearmed_without_burst_or_gap():
    with bare(keepalive_period=P) as (robot, listener):
        calls = []
        real = robot.bus.send_periodic

        def spy(msg, period, duration=None, **kw):
            calls.append((period, duration))
            return real(msg, period, duration=duration, **kw)

        robot.bus.send_periodic = spy
        robot.velocity(0.1, -0.2, 0.3)
        time.sleep(12 * P)  # 4 bounded durations: kept going by re-arming alone
        assert robot.keepalive_active
        robot.stop_motion()
        got = velocity_frames(listener)
    assert calls == [(P, pytest.approx(3 * P))] and int(calls[0][1] / P) == 3  # never without a duration
    kept = [t for t, d in got if d == struct.pack("<hhh", 100, -200, 300)]
    assert got[-1][1] == b"\x00" * 6 and len(kept) == len(got) - 1
    gaps = sorted(b - a for a, b in zip(kept, kept[1:]))
    # One frame per period (re-arming adds none: a burst per re-arm would double the
    # count) and never a stop (a failed re-arm ends the frames after 3 periods). The
    # bounds leave room for the OS scheduling python-can's send thread late on a
    # loaded machine; the SocketCAN test below checks the cadence exactly.
    assert 10 <= len(kept) <= 14, gaps
    assert 0.8 * P < gaps[len(gaps) // 2] < 1.2 * P, gaps
    assert gaps[-1] < 2.5 * P, gaps
    with bare() as (robot, listener):  # the default: 50 ms, bounded to 150 ms
        assert robot.keepalive_period == 0.05 and robot._keepalive_duration == pytest.approx(0.15)
    for period in (0.05, 0.175, 0.03, 1.0):  # python-can's SocketCAN task sends int(duration / period)
        assert int(_bounded_duration(period) / period) == 3
    unused = can.Bus(interface="virtual", channel="unused")
    for bad in ({"clock": "sim"}, {"keepalive_period": 0}, {"stall_timeout": -1}):
        with pytest.raises(ValueError):
            Robot(unused, **bad)
    unused.shutdown()


def test_keepalive_stops_within_3_periods_of_a_stall_and_is_not_resumed(caplog):
    caplog.set_level(logging.WARNING, logger="omnidrive.bridge")
    clk = StallClock()
    with bare(keepalive_period=P, wall_clock=clk.now, wall_sleep=clk.sleep) as (robot, listener):
        robot.velocity(0.2, 0.0, 0.0)
        time.sleep(5 * P)
        assert len(velocity_frames(listener)) >= 4
        t_stop = time.time()
        clk.gate.clear()  # the process is stopped: the refresher no longer runs
        assert clk.blocked.wait(1.0)
        time.sleep(6 * P)  # meanwhile the bounded sender runs out by itself
        during = [t for t, _ in velocity_frames(listener)]
        assert len(during) <= 4  # the frames of at most one re-arm (3), +1 in flight
        assert all(t < t_stop + 4 * P for t in during), (t_stop, during)
        assert robot.keepalive_active  # the bridge has not seen the stall yet
        clk.offset += 0.5  # it was stopped for 0.5 s
        clk.gate.set()  # SIGCONT
        time.sleep(4 * P)
        assert velocity_frames(listener) == []  # nothing resumes
        assert not robot.keepalive_active and robot.keepalive_interruptions == 1
        (w,) = bridge_warnings(caplog)
        assert "interrupted" in w.getMessage() and "velocity() again" in w.getMessage()
        # Commanding again is what drives again.
        robot.velocity(0.2, 0.0, 0.0)
        time.sleep(2 * P)
        assert len(velocity_frames(listener)) >= 2 and robot.keepalive_active
        robot.stop_motion()
    assert robot.keepalive_interruptions == 1 and len(bridge_warnings(caplog)) == 1


def test_keepalive_ends_when_the_commanding_thread_exits(caplog):
    caplog.set_level(logging.WARNING, logger="omnidrive.bridge")
    with bare(keepalive_period=P) as (robot, listener):
        agent = threading.Thread(target=robot.velocity, args=(0.1, 0.0, 0.0), name="agent-thread")
        agent.start()
        agent.join()
        t_end = time.time()
        deadline = time.monotonic() + 1.0
        while robot.keepalive_active and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not robot.keepalive_active
        time.sleep(3 * P)
        got = [t for t, _ in velocity_frames(listener)]
        assert 1 <= len(got) <= 3 and all(t < t_end + 3 * P for t in got)
        assert robot.keepalive_interruptions == 0
        (w,) = bridge_warnings(caplog)
        assert "agent-thread" in w.getMessage() and "exited" in w.getMessage()


def test_hold_sends_zero_velocity_after_hold_seconds_unless_commanded_again():
    with bare(keepalive_period=P) as (robot, listener):
        t0 = time.time()
        robot.velocity(0.1, 0.0, 0.0, hold=0.2)
        time.sleep(0.2 + 3 * P)
        got = drain(listener, (TELEOP_VELOCITY, TELEOP_ACTION))
        assert not robot.keepalive_active
        moving = [t for t, i, d in got if i == TELEOP_VELOCITY and d == struct.pack("<hhh", 100, 0, 0)]
        assert [(i, d) for _, i, d in got[len(moving):]] == [(TELEOP_VELOCITY, b"\x00" * 6), (TELEOP_ACTION, b"\x04")]
        t_zero = got[len(moving)][0]
        assert 0.2 <= t_zero - t0 < 0.2 + 2 * P
        assert 6 <= len(moving) <= 8  # one per period until the hold ran out
        # A loop that keeps commanding within `hold` keeps driving, and re-commanding the
        # same values re-arms the running keep-alive: no extra frames.
        t0 = time.time()
        while time.time() - t0 < 0.2:
            robot.velocity(0.1, 0.0, 0.0, hold=2 * P)
            t_last = time.time()
            time.sleep(P / 3)
        assert robot.keepalive_active
        time.sleep(2 * P + 0.03)
        assert not robot.keepalive_active
        got = drain(listener, (TELEOP_VELOCITY, TELEOP_ACTION))
        assert [(i, d) for _, i, d in got[-2:]] == [(TELEOP_VELOCITY, b"\x00" * 6), (TELEOP_ACTION, b"\x04")]
        assert all(d == struct.pack("<hhh", 100, 0, 0) for _, _, d in got[:-2])
        assert 8 <= len(got) - 2 <= 11  # 0.2 s + the last hold, one frame per period
        assert t_last + 2 * P - 0.002 <= got[-2][0] < t_last + 3 * P
    with bare() as (robot, listener):
        for bad in (0, -1, math.nan):
            with pytest.raises(ValueError, match="hold"):
                robot.velocity(0.1, 0, 0, hold=bad)
        with pytest.raises(ValueError, match="keepalive"):
            robot.velocity(0.1, 0, 0, keepalive=False, hold=1.0)


# python-can's SocketCAN task, run against a recording stand-in for the BCM socket, and a
# model of the kernel side (net/can/bcm.c: bcm_tx_setup, bcm_tx_timeout_handler).
try:
    from can.interfaces.socketcan import constants as bcm
    from can.interfaces.socketcan import socketcan
except Exception:  # pragma: no cover
    bcm = socketcan = None
TX_ANNOUNCE = 0x0008


class RecordingBcmSocket:
    """Records what is sent to the BCM; `notify` queues a message from the kernel."""

    def __init__(self) -> None:
        self.log: list[tuple[float, bytes]] = []
        self.inbox: list[bytes] = []

    def send(self, data: bytes) -> int:
        self.log.append((time.monotonic(), bytes(data)))
        return len(data)

    def recv(self, size: int, flags: int = 0) -> bytes:
        if not self.inbox:
            raise BlockingIOError
        return self.inbox.pop(0)

    def notify(self, opcode: int, can_id: int) -> None:
        self.inbox.append(bytes(socketcan.BcmMsgHead(opcode=opcode, can_id=can_id)))


class BcmVirtualBus(can.interfaces.virtual.VirtualBus):
    """A virtual bus whose cyclic tasks are python-can's SocketCAN BCM tasks."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self.bcm = RecordingBcmSocket()
        self.task_ids = 0

    def _send_periodic_internal(self, msgs, period, duration=None, autostart=True, modifier_callback=None):
        self.task_ids += 1
        task = socketcan.CyclicSendTask(self.bcm, self.task_ids, msgs, period, duration, autostart=False)
        task.start()  # what autostart does, without the TX_READ probe a real socket answers
        return task


def heads(log):
    n = ctypes.sizeof(socketcan.BcmMsgHead)
    return [(t, socketcan.BcmMsgHead.from_buffer_copy(d[:n])) for t, d in log]


def kernel_frames(log, until):
    """When the kernel's tx op sends, given the BCM commands in `log`."""
    sent, count, ival1, due = [], 0, 0.0, None

    def run(t):
        nonlocal count, due
        while due is not None and due <= t:
            now = due
            if ival1 and count > 0:
                sent.append(now)
                count -= 1
            due = now + ival1 if ival1 and count else None

    for t, h in heads(log):
        run(t)
        if h.opcode == bcm.CAN_BCM_TX_DELETE:
            due = None
            continue
        if h.flags & bcm.SETTIMER:
            count, ival1 = h.count, h.ival1_tv_sec + h.ival1_tv_usec * 1e-6
        announce = bool(h.flags & TX_ANNOUNCE)
        if h.flags & bcm.STARTTIMER:  # cancels the timer and implies TX_ANNOUNCE
            due, announce = None, True
        if announce:
            sent.append(t)
            count = max(0, count - 1)
        if h.flags & bcm.STARTTIMER:
            due = t + ival1 if ival1 and count else None
    run(until)
    return sent


@pytest.mark.skipif(socketcan is None, reason="python-can's socketcan module is not importable here")
def test_socketcan_keepalive_is_rearmed_in_place_and_never_restarted():
    clk = StallClock()
    ch = f"bcm-{time.monotonic_ns()}"
    bus = BcmVirtualBus(ch)
    robot = Robot(bus, own_bus=True, keepalive_period=P, wall_clock=clk.now, wall_sleep=clk.sleep)
    try:
        robot.velocity(0.2, 0.0, 0.0)
        time.sleep(6 * P)
        clk.gate.clear()  # SIGSTOP
        assert clk.blocked.wait(1.0)
        t_stop = time.monotonic()
        time.sleep(4 * P)
        clk.offset += 0.5
        clk.gate.set()  # SIGCONT
        time.sleep(3 * P)
        assert not robot.keepalive_active and robot.keepalive_interruptions == 1
        end = time.monotonic()
    finally:
        robot.close()
    h = heads(bus.bcm.log)
    first, rearms, last = h[0][1], [x for x in h[1:-1]], h[-1][1]
    # python-can's own TX_SETUP: STARTTIMER (announces the first frame), 3 frames, 30 ms.
    assert first.opcode == bcm.CAN_BCM_TX_SETUP and first.flags & bcm.STARTTIMER and first.count == 3
    assert (first.ival1_tv_sec, first.ival1_tv_usec, first.ival2_tv_sec, first.ival2_tv_usec) == (0, 30000, 0, 0)
    # The re-arms: SETTIMER only, count 3 again, same interval, never STARTTIMER/ANNOUNCE.
    assert len(rearms) >= 4
    for _, r in rearms:
        assert (r.opcode, r.flags, r.count, r.ival1_tv_usec, r.ival2_tv_usec, r.can_id) == (
            bcm.CAN_BCM_TX_SETUP, bcm.SETTIMER | bcm.TX_COUNTEVT, 3, 30000, 0, first.can_id)
    assert last.opcode == bcm.CAN_BCM_TX_DELETE and last.can_id == first.can_id
    assert all(t < t_stop for t, _ in rearms)  # nothing re-armed after the stall
    frames_at = kernel_frames(bus.bcm.log, end)
    gaps = [b - a for a, b in zip(frames_at, frames_at[1:])]
    assert gaps and all(g == pytest.approx(P) for g in gaps)  # the kernel's cadence: no burst, no gap
    assert frames_at[-1] < rearms[-1][0] + 3 * P  # ran out within 3 periods of the last re-arm
    assert frames_at[-1] < t_stop + 3 * P


# ---- the bus clock (lockstep HIL) --------------------------------------------------------


class SyncFeeder:
    """Sends Fw_Time_Sync on `channel`: `us` of virtual time every `wall` seconds."""

    def __init__(self, channel: str, us: int, wall: float, frames: int = 10**9, start_us: int = 1_000_000) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.us, self.wall, self.frames, self.t = us, wall, frames, start_us
        self.stop_ev = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def send(self, t_us: int, tick: int = 0) -> None:
        self.bus.send(can.Message(arbitration_id=TIME_SYNC, is_extended_id=False,
                                  data=struct.pack("<Q", t_us)[:6] + struct.pack("<H", tick)))

    def _run(self) -> None:
        for tick in range(self.frames):
            if self.stop_ev.is_set():
                return
            self.send(self.t, tick & 0xFFFF)
            self.t += self.us
            self.stop_ev.wait(self.wall)

    def __enter__(self) -> "SyncFeeder":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop_ev.set()
        self.thread.join()
        self.bus.shutdown()


@pytest.mark.parametrize("us_per_10ms, timeout, wall_min, wall_max", [
    (1_000, 0.02, 0.15, 1.0),  # the simulator at 1/10 real time: 0.02 s simulated ≈ 0.2 s wall
    (100_000, 1.0, 0.0, 0.5),  # at 10× real time: 1 s simulated ≈ 0.1 s wall
])
def test_bus_clock_timeouts_follow_the_simulated_time(us_per_10ms, timeout, wall_min, wall_max):
    with bare(clock="bus") as (robot, listener):
        with pytest.raises(RobotError, match="no Fw_Time_Sync seen yet"):
            robot.now()
        with SyncFeeder(robot.bus.channel_id, us_per_10ms, 0.01):
            robot.wait_for(lambda s: s.time_sync is not None, 1.0, "a sync")
            t0 = time.monotonic()
            with pytest.raises(RobotTimeout, match=r"timed out after .* simulated s waiting for nothing"):
                robot.wait_for(lambda s: False, timeout, "nothing")
            wall = time.monotonic() - t0
            assert wall_min <= wall <= wall_max
            v0 = robot.now()
            robot.sleep(timeout)
            assert robot.now() - v0 >= timeout - 1e-9
        s = robot.state.time_sync
        assert s.time_us >= 1_000_000 and s.seconds == pytest.approx(s.time_us * 1e-6)


def test_bus_clock_stall_guard_says_the_simulator_stopped():
    clk = StallClock()
    with bare(clock="bus", wall_clock=clk.now) as (robot, listener):  # stall_timeout: 120 s (wall)
        with SyncFeeder(robot.bus.channel_id, 10_000, 0.005, frames=5) as feed:
            robot.wait_for(lambda s: s.time_sync is not None and s.time_sync.tick == 4, 1.0, "5 syncs")
            assert robot.now() == pytest.approx((feed.t - feed.us) * 1e-6)
            errors = []

            def wait():
                try:
                    robot.wait_for(lambda s: False, 10.0, "Godot")
                except RobotTimeout as e:
                    errors.append(e)

            waiter = threading.Thread(target=wait)
            waiter.start()
            time.sleep(0.05)
            assert waiter.is_alive()  # no sync, but only 0.05 s of quiet
            clk.offset += 121  # two minutes without one
            waiter.join(1.0)
            assert not waiter.is_alive()
        (e,) = errors
        assert "no Fw_Time_Sync for 121" in str(e) and "simulator stopped" in str(e) and "Godot" in str(e)


def test_bus_clock_arm_waits_in_simulated_time():
    with rig(robot_kw={"clock": "bus"}) as (robot, fake):
        with SyncFeeder(robot.bus.channel_id, 1_000, 0.02):  # 1/20 real time
            t0 = time.monotonic()
            s = robot.arm(timeout=0.02)  # 20 ms simulated ≈ 0.4 s wall; arming takes ≥ 3 ticks (30 ms)
            assert s.status.state == FwState.RUNNING
            assert time.monotonic() - t0 > 0.02


# ---- the fake firmware -------------------------------------------------------------------


def test_fake_counts_deadman_trips_once_per_stale_decision():
    with rig(deadman_s=0.05) as (robot, fake):
        robot.arm()
        robot.set_mode("teleop")
        for _ in range(2):  # two bursts of velocity commands, each followed by a gap
            for _ in range(4):
                robot.velocity(0.1, 0.0, 0.0, keepalive=False)
                time.sleep(0.02)
            time.sleep(0.15)  # many ticks past the deadman: one trip, not one per tick
        assert fake.stats.deadman_trips == 2
        robot.wait_for(lambda st: st.counters is not None and st.counters.deadman_trips == 2, 1.0, "2 trips")
        # Refused or ignored commands are no decision: action 9, a velocity in auto mode.
        robot.send(can.Message(arbitration_id=TELEOP_ACTION, data=b"\x09", is_extended_id=False))
        robot.set_mode("auto")
        robot.velocity(0.1, 0.0, 0.0, keepalive=False)
        time.sleep(0.15)
        assert fake.stats.deadman_trips == 2


@pytest.mark.parametrize("frame", [
    can.Message(arbitration_id=ESTOP, data=b"\x00", is_extended_id=False),  # cansend can0 100#00
    can.Message(arbitration_id=ESTOP, data=b"\x00" * 8, is_extended_id=False),  # 100#0000000000000000
    can.Message(arbitration_id=ESTOP, is_remote_frame=True, dlc=0, is_extended_id=False),  # 100#R
], ids=["dlc1", "dlc8", "rtr"])
def test_padded_and_remote_estops_latch_the_fake(frame):
    with rig() as (robot, fake):
        robot.arm()
        robot.send(frame)
        s = robot.wait_for(lambda st: st.status.state == FwState.ESTOP, 1.0, "ESTOP")
        assert s.status.fault_kind == FaultKind.ESTOP_HOST and fake.fault == (6, 0)
        assert fake.stats.rx_ignored == 0


def test_status_flags_are_decoded():
    with rig() as (robot, fake):
        s = robot.wait_for(lambda st: st.status is not None, 1.0, "status")
        assert (s.status.watchdog_unchecked, s.status.lockstep) == (False, False)
    with bare() as (robot, listener):
        # Mode TELEOP in bits 8..11, Watchdog_Unchecked bit 12, Lockstep bit 13, fault SYNC_STALLED.
        listener.send(can.Message(arbitration_id=0x110, data=bytes([2, 0x31, 0xFF, 14, 0, 0, 0, 0]),
                                  is_extended_id=False))
        s = robot.wait_for(lambda st: st.status is not None, 1.0, "status")
        assert (s.status.mode, s.status.watchdog_unchecked, s.status.lockstep) == (Mode.TELEOP, True, True)
        assert s.status.fault_kind == FaultKind.SYNC_STALLED


@pytest.mark.skipif(socketcan is None, reason="python-can's socketcan module is not importable here")
def test_socketcan_keepalive_that_ran_out_before_its_rearm_is_an_interruption(caplog):
    # The kernel's third frame can precede the 3-period bound (its phase is its own): a
    # re-arm that finds the op's TX_EXPIRED notification must not leave a dead keep-alive
    # that claims to be active.
    caplog.set_level(logging.WARNING, logger="omnidrive.bridge")
    bus = BcmVirtualBus(f"bcm-{time.monotonic_ns()}")
    robot = Robot(bus, own_bus=True, keepalive_period=P)
    try:
        robot.velocity(0.2, 0.0, 0.0)
        time.sleep(2.5 * P)
        bus.bcm.notify(8, 99)  # another op's TX_STATUS / TX_EXPIRED: not ours, ignored
        bus.bcm.notify(9, 99)
        time.sleep(1.5 * P)
        assert robot.keepalive_active
        bus.bcm.notify(9, bus.task_ids)  # TX_EXPIRED for our op
        time.sleep(1.5 * P)
        assert not robot.keepalive_active and robot.keepalive_interruptions == 1
        (w,) = bridge_warnings(caplog)
        assert "TX_EXPIRED" in w.getMessage() and "velocity() again" in w.getMessage()
        assert heads(bus.bcm.log)[-1][1].opcode == bcm.CAN_BCM_TX_DELETE
    finally:
        robot.close()


def test_missed_syncs_are_counted_and_named_in_a_timeout():
    """Gaps in Fw_Time_Sync's 16-bit tick counter are frames this reader's socket dropped;
    a timeout says so (the process is not keeping up with the bus)."""
    with bare(clock="bus") as (robot, listener):
        feeder = SyncFeeder(robot.bus.channel_id, 10_000, 0.0)
        try:
            # 65533, 65534, (65535, 0 lost) 1 across the wrap; a restart (time back) counts
            # nothing; 7, 8, (9 lost) 10
            for t, tick in ((10_000, 65_533), (20_000, 65_534), (50_000, 1), (5_000, 7), (15_000, 8), (35_000, 10)):
                feeder.send(t, tick)
            robot.wait_for(lambda s: s.time_sync is not None and s.time_sync.tick == 10, 1.0, "the syncs")
            assert robot.state.syncs_missed == 3
            feeder.send(45_000, 11)
            with pytest.raises(RobotTimeout, match=r"missed 3 Fw_Time_Sync frames"):
                robot.wait_for(lambda s: False, 0.0, "nothing")
        finally:
            feeder.bus.shutdown()


def test_bus_clock_timeouts_do_not_count_ticks_whose_syncs_were_lost():
    """A reader that lost frames (a gap in the sync ticks) could not have seen an answer in
    that time: a 50 ms timeout survives a 180 ms gap of lost syncs, and the status that
    follows the gap ends the wait; the same time seen frame by frame times out. A sleep
    counts the robot's time, seen or not."""
    teleop = can.Message(arbitration_id=0x110, data=bytes([2, 0x01, 0xFF, 0, 0, 0, 0, 0]), is_extended_id=False)

    def wait_with(frames):
        with bare(clock="bus") as (robot, listener):
            feeder = SyncFeeder(robot.bus.channel_id, 10_000, 0.0)
            try:
                feeder.send(1_000_000, 1)
                robot.wait_for(lambda s: s.time_sync is not None, 1.0, "a sync")

                def later():
                    time.sleep(0.1)  # the wait has begun
                    for t, tick in frames:
                        feeder.send(t, tick)
                        time.sleep(0.002)
                    listener.send(teleop)
                sender = threading.Thread(target=later, daemon=True)
                sender.start()
                try:
                    return robot.wait_for(lambda s: s.status is not None and s.status.mode == Mode.TELEOP, 0.05,
                                          "mode TELEOP")
                finally:
                    sender.join(2.0)
            finally:
                feeder.bus.shutdown()

    # ticks 2, 3, then 4..21 lost (18 ticks, 180 ms) and 22: 30 ms seen
    s = wait_with([(1_010_000, 2), (1_020_000, 3), (1_210_000, 22)])
    assert s.status.mode == Mode.TELEOP and s.syncs_missed == 18
    with pytest.raises(RobotTimeout, match="waiting for mode TELEOP"):
        wait_with([(1_000_000 + 10_000 * k, 1 + k) for k in range(1, 22)])  # 210 ms, all seen
    with bare(clock="bus") as (robot, listener):
        feeder = SyncFeeder(robot.bus.channel_id, 10_000, 0.0)
        try:
            feeder.send(1_000_000, 1)
            robot.wait_for(lambda s: s.time_sync is not None, 1.0, "a sync")
            done = threading.Event()
            threading.Thread(target=lambda: (robot.sleep(0.1), done.set()), daemon=True).start()
            time.sleep(0.1)
            feeder.send(1_010_000, 2)
            time.sleep(0.01)
            feeder.send(1_150_000, 16)  # 13 lost, but 140 ms of the robot's time passed
            assert done.wait(1.0)
        finally:
            feeder.bus.shutdown()


def test_receive_buffer_is_asked_for_only_when_given():
    """The socket option path on any socket (AF_CAN is not available outside the VM)."""
    import socket as pysocket
    from omnidrive.bridge.robot import _enlarge_receive_buffer

    class _WithSocket:
        def __init__(self):
            self.socket = pysocket.socket(pysocket.AF_INET, pysocket.SOCK_DGRAM)

    b = _WithSocket()
    try:
        default = _enlarge_receive_buffer(b, None)
        asked = _enlarge_receive_buffer(b, 4 << 20)
        assert default > 0 and asked >= default  # the kernel reports twice the request, capped by rmem_max
    finally:
        b.socket.close()
    assert _enlarge_receive_buffer(object(), 4 << 20) is None  # virtual buses have no socket
