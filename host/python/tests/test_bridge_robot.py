"""Robot against the Python fake firmware on python-can's virtual bus (the Rust
firmware needs SocketCAN, which this kernel lacks; tests/live/ runs the same
scenarios against the real firmware + simulator on vcan0)."""

from __future__ import annotations

import asyncio
import math
import struct
import time

import can
import pytest

from bridge_support import commands, f32, rig
from omnidrive.bridge import DbcError, FaultKind, FwState, Mode, RobotError
from omnidrive.bridge.fake import (ARM, CLEAR_FAULT, DISARM, ESTOP, SET_MODE, TELEOP_ACTION,
                                   TELEOP_STEP, TELEOP_VELOCITY)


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
