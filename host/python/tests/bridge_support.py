"""Shared helpers for the bridge tests: a python-can `virtual` bus pair with the
Python fake firmware (omnidrive.bridge.fake) on one end and a Robot on the other."""

from __future__ import annotations

import contextlib
import struct
import uuid

import can

from omnidrive.bridge import Robot
from omnidrive.bridge.fake import FakeRobot


@contextlib.contextmanager
def rig(robot_kw=None, **fake_kw):
    ch = f"omnidrive-test-{uuid.uuid4().hex}"
    fake_bus = can.Bus(interface="virtual", channel=ch)
    robot_bus = can.Bus(interface="virtual", channel=ch)
    fake = FakeRobot(fake_bus, **fake_kw).start()
    robot = Robot(robot_bus, own_bus=True, **(robot_kw or {}))
    try:
        yield robot, fake
    finally:
        robot.close()
        fake.stop()
        fake_bus.shutdown()


def commands(fake, arb_id):
    """Payloads of the host commands with `arb_id` the fake accepted, in order."""
    return [d for i, d in fake.stats.commands if i == arb_id]


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]
