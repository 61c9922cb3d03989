"""``Robot``: drive, watch and record the omnidrive robot over any python-can bus.

::

    import can
    from omnidrive.bridge import Robot

    with Robot(can.Bus(interface="socketcan", channel="vcan0")) as robot:
        robot.arm()                       # waits until the firmware reports Running
        robot.set_mode("teleop")
        robot.step_action(0)              # one 0.1 m step along +x, waits until done
        print(robot.state.odometry)
    # leaving the block: motion zeroed, robot disarmed (exit_policy="disarm")

Every frame is an 11-bit standard frame (``is_extended_id=False`` on every
``can.Message``; python-can's default is extended). Frames are encoded and decoded
with the project's DBC (:mod:`.dbc`). A :class:`can.Notifier` thread feeds received
frames to the state tracker, to callbacks (:meth:`Robot.on`), to recorders
(:meth:`Robot.record`) and to async iterators (:meth:`Robot.updates`).

Safety policy of the context manager (and of :meth:`Robot.close`):
  * always first: stop the keep-alive velocity task and send a zero velocity and the
    STOP action (4), so no motion is left commanded;
  * then ``exit_policy="disarm"`` (default) sends ``Fw_Disarm`` (axes to IDLE), or
    ``"estop"`` sends the latched e-stop (``Fw_Estop`` + CANSimple Estop to every node),
    or ``"none"`` leaves the robot armed (for handing over to another program);
  * if the block raised, the e-stop is sent whatever the policy (``estop_on_error``,
    default True): an exception in a script driving a robot is a reason to stop it hard.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from dataclasses import dataclass
from typing import AsyncIterator, Callable, Iterable, Optional

import can

from .dbc import Codec, Decoded
from .recording import PathLike, Recorder
from .state import (
    FwState,
    Mode,
    RobotState,
    StateTracker,
    check_names,
    enum_name,
    motor_message_name,
)

ACTION_STOP = 4
STEP_DISTANCE = 0.1  # m, robotics-rl-srl STEP_DISTANCE
VELOCITY_KEEPALIVE_S = 0.05  # 20 Hz, the control frequency; well inside the deadman


def milli(v: float) -> int:
    """Quantises to the wire's milli-units, rounding half away from zero as Rust's
    ``f64::round`` does (cantools' own scaling rounds half to even, which would make
    0.0005 m/s a different frame from the Rust side's)."""
    return int(math.copysign(math.floor(abs(v) * 1000.0 + 0.5), v))


class RobotError(Exception):
    """A command could not be carried out (message says what the robot reported)."""


class RobotTimeout(RobotError):
    """The robot did not reach the awaited state in time."""


@dataclass(frozen=True)
class Update:
    """What callbacks and async iterators receive: the decoded frame and the state
    right after it."""

    decoded: Decoded
    state: RobotState


Callback = Callable[[Update], None]


class Robot:
    """The robot behind a python-can bus.

    ``bus``: any python-can bus (socketcan, virtual, pcan, slcan, ...).
    ``nodes``: the motor controllers' CANSimple node ids (rl-srl preset: 0, 1, 2).
    ``own_bus``: shut the bus down in :meth:`close` (true when made by :meth:`open`).
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        codec: Optional[Codec] = None,
        nodes: Iterable[int] = (0, 1, 2),
        exit_policy: str = "disarm",
        estop_on_error: bool = True,
        own_bus: bool = False,
    ) -> None:
        if exit_policy not in ("disarm", "estop", "none"):
            raise ValueError(f"exit_policy {exit_policy!r}: use 'disarm', 'estop' or 'none'")
        self.bus = bus
        self.codec = codec if codec is not None else Codec()
        self.nodes = tuple(int(n) for n in nodes)
        check_names(self.codec, self.nodes)
        self.exit_policy = exit_policy
        self.estop_on_error = estop_on_error
        self._own_bus = own_bus
        self._tracker = StateTracker()
        self._cond = threading.Condition()
        self._callbacks: list[tuple[Optional[str], Callback]] = []
        self._recorders: list[Recorder] = []
        self._keepalive: Optional[can.broadcastmanager.CyclicSendTaskABC] = None
        self._send_lock = threading.Lock()
        self.sent: list[can.Message] = []  # every frame this Robot sent, in order
        self._closed = False
        self._notifier = can.Notifier(self.bus, [self._on_message], timeout=0.05)

    @classmethod
    def open(cls, interface: str = "socketcan", channel: str = "vcan0", **kwargs) -> "Robot":
        """Opens ``can.Bus(interface=..., channel=...)`` and owns it."""
        robot_kw = {k: kwargs.pop(k) for k in ("codec", "nodes", "exit_policy", "estop_on_error") if k in kwargs}
        try:
            bus = can.Bus(interface=interface, channel=channel, **kwargs)
        except Exception as e:
            raise RobotError(f"cannot open CAN interface {interface!r} channel {channel!r}: {e}") from e
        return cls(bus, own_bus=True, **robot_kw)

    # ---- receive side --------------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        for r in list(self._recorders):
            r.write(msg)
        d = self.codec.decode(msg)
        with self._cond:
            if d is None:
                self._tracker.count_undecoded()
                self._cond.notify_all()
                return
            state = self._tracker.update(d)
            self._cond.notify_all()
        up = Update(d, state)
        for name, cb in list(self._callbacks):
            if name is None or name == d.name:
                try:
                    cb(up)
                except Exception as e:  # a callback bug must not kill the receive thread
                    print(f"omnidrive.bridge: callback {cb!r} raised {e!r}; ignored")

    @property
    def state(self) -> RobotState:
        """The latest snapshot (immutable)."""
        with self._cond:
            return self._tracker.state

    def on(self, callback: Callback, message: Optional[str] = None) -> Callable[[], None]:
        """Calls ``callback(update)`` for every decoded frame (or only DBC message
        `message`, e.g. ``"Fw_Status"``), from the receive thread. Returns a function
        that unregisters it."""
        if message is not None:
            self.codec.message(message)  # raises for an unknown name
        entry = (message, callback)
        self._callbacks.append(entry)
        return lambda: self._callbacks.remove(entry) if entry in self._callbacks else None

    async def updates(self, message: Optional[str] = None) -> AsyncIterator[Update]:
        """Async iterator over decoded frames (optionally only DBC message `message`)::

            async for up in robot.updates("Fw_Odometry"):
                print(up.state.odometry)

        Frames reach the event loop through a :class:`can.AsyncBufferedReader` fed
        thread-safely from the notifier thread.
        """
        loop = asyncio.get_running_loop()
        reader = can.AsyncBufferedReader()

        def forward(msg: can.Message) -> None:
            loop.call_soon_threadsafe(reader.on_message_received, msg)

        self._notifier.add_listener(forward)
        try:
            async for msg in reader:
                d = self.codec.decode(msg)
                if d is not None and (message is None or d.name == message):
                    # The snapshot may already include frames received after `d`.
                    yield Update(d, self.state)
        finally:
            self._notifier.remove_listener(forward)
            reader.stop()

    def wait_for(self, predicate: Callable[[RobotState], bool], timeout: float, what: str = "condition") -> RobotState:
        """Blocks until ``predicate(state)`` holds; raises :class:`RobotTimeout`."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self._tracker.state):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RobotTimeout(f"timed out after {timeout:.2f} s waiting for {what}; "
                                       f"last status: {self._tracker.state.status}")
                self._cond.wait(left)
            return self._tracker.state

    def _fresh_status(self, pred: Callable[[RobotState], bool], since: float):
        def p(s: RobotState) -> bool:
            return s.status is not None and s.status.timestamp >= since and pred(s)
        return p

    # ---- send side -----------------------------------------------------------------
    def send(self, msg: can.Message) -> None:
        """Sends one frame (forced to an 11-bit id) and logs it to the recorders."""
        if msg.is_extended_id:
            raise ValueError(f"id {msg.arbitration_id:#x}: the project uses 11-bit ids only")
        if self._closed:
            raise RobotError("this Robot is closed")
        msg.timestamp = time.time()
        msg.is_rx = False
        with self._send_lock:
            try:
                self.bus.send(msg)
            except can.CanError as e:
                raise RobotError(f"CAN send of {msg.arbitration_id:#05x} failed: {e}") from e
            self.sent.append(msg)
        for r in list(self._recorders):
            r.write(msg)

    def _send_fw(self, name: str, **signals) -> can.Message:
        msg = self.codec.encode(name, signals)
        self.send(msg)
        return msg

    def _now(self) -> float:
        # The notifier stamps received frames with the interface clock (time.time()
        # for socketcan and virtual); compare statuses against the same clock.
        return time.time()

    # ---- commands ------------------------------------------------------------------
    def arm(self, wait: bool = True, timeout: float = 3.0) -> RobotState:
        """``Fw_Arm``; with `wait`, blocks until the status says Running (raises
        :class:`RobotError` at once if the robot latches Fault/EStop meanwhile, or if
        it is latched already: call :meth:`clear_fault` first)."""
        if wait and self.state.status is None:  # just connected: learn the state before acting
            self.wait_for(lambda s: s.status is not None, timeout, "the first Fw_Status")
        st = self.state.status
        if st is not None and st.state.latched:
            raise RobotError(f"robot is latched in {st.state.name} ({enum_name(st.fault_kind)} node {st.fault_node}); "
                             "call clear_fault() before arm()")
        t0 = self._now()
        self._send_fw("Fw_Arm")
        if not wait:
            return self.state
        s = self.wait_for(self._fresh_status(
            lambda s: s.status.state in (FwState.RUNNING, FwState.FAULT, FwState.ESTOP), t0),
            timeout, "state RUNNING after Fw_Arm")
        if s.status.state != FwState.RUNNING:
            raise RobotError(f"arming failed: robot latched {s.status.state.name}, fault "
                             f"{enum_name(s.status.fault_kind)} on node {s.status.fault_node}; "
                             "fix the cause, then clear_fault() and arm() again")
        return s

    def disarm(self, wait: bool = True, timeout: float = 2.0) -> RobotState:
        """Zero motion, then ``Fw_Disarm`` (axes IDLE)."""
        self.stop_motion()
        t0 = self._now()
        self._send_fw("Fw_Disarm")
        if not wait:
            return self.state
        return self.wait_for(self._fresh_status(
            lambda s: s.status.state in (FwState.DISARMED, FwState.FAULT, FwState.ESTOP), t0),
            timeout, "state DISARMED after Fw_Disarm")

    def estop(self, bus_wide: bool = True, wait: bool = False, timeout: float = 1.0) -> RobotState:
        """Latched e-stop: ``Fw_Estop``, and with `bus_wide` the CANSimple Estop to every
        motor node too, so the motors stop even if the firmware is not listening."""
        self._stop_keepalive()
        t0 = self._now()
        self._send_fw("Fw_Estop")
        if bus_wide:
            for n in self.nodes:
                self.send(self.codec.encode(motor_message_name(n, 0x02)))
        if not wait:
            return self.state
        return self.wait_for(self._fresh_status(lambda s: s.status.state == FwState.ESTOP, t0),
                             timeout, "state ESTOP after Fw_Estop")

    def clear_fault(self, wait: bool = True, timeout: float = 2.0) -> RobotState:
        """``Fw_Clear_Fault``: a latched Fault/EStop → Disarmed (re-arm needed)."""
        t0 = self._now()
        self._send_fw("Fw_Clear_Fault")
        if not wait:
            return self.state
        return self.wait_for(self._fresh_status(lambda s: s.status.state == FwState.DISARMED, t0),
                             timeout, "state DISARMED after Fw_Clear_Fault")

    def set_mode(self, mode: "Mode | str | int", wait: bool = True, timeout: float = 2.0) -> RobotState:
        """``Fw_Set_Mode``: ``"auto"`` (policy drives) or ``"teleop"``."""
        m = Mode.parse(mode)
        t0 = self._now()
        self._send_fw("Fw_Set_Mode", Mode=int(m))
        if not wait:
            return self.state
        return self.wait_for(self._fresh_status(lambda s: s.status.mode == m, t0), timeout,
                             f"mode {m.name}")

    def action(self, action: int) -> None:
        """``Fw_Teleop_Action``: 0 = +x, 1 = −x, 2 = +y, 3 = −y (0.1 m steps, ground
        frame), 4 = stop. Returns at once; see :meth:`step_action`."""
        a = int(action)
        if not 0 <= a <= 4:
            raise ValueError(f"action {action!r}: use 0 (+x), 1 (-x), 2 (+y), 3 (-y) or 4 (stop)")
        self._stop_keepalive()
        self._send_fw("Fw_Teleop_Action", Action=a)

    def step(self, dx: float, dy: float) -> None:
        """``Fw_Teleop_Step``: a continuous step (dx, dy) in metres, ground frame,
        each in [−0.1, 0.1] (robotics-rl-srl's continuous action)."""
        dx, dy = float(dx), float(dy)
        for n, v in (("dx", dx), ("dy", dy)):
            if not math.isfinite(v) or abs(v) > STEP_DISTANCE + 1e-9:
                raise ValueError(f"{n} = {v!r}: a step is finite and within ±{STEP_DISTANCE} m")
        self._stop_keepalive()
        self._send_fw("Fw_Teleop_Step", Dx=dx, Dy=dy)

    def velocity(self, vx: float, vy: float, omega: float = 0.0, keepalive: bool = True) -> None:
        """``Fw_Teleop_Velocity``: body velocity (m/s, m/s, rad/s), sent on the wire
        in mm/s and mrad/s. The firmware's deadman zeroes it unless refreshed, so with
        `keepalive` python-can's cyclic sender repeats it every 50 ms until the next
        motion command, :meth:`stop_motion` or close."""
        vals = (float(vx), float(vy), float(omega))
        for n, v in zip(("vx", "vy", "omega"), vals):
            if not math.isfinite(v) or abs(v) > 32.767:
                raise ValueError(f"{n} = {v!r}: must be finite and within ±32.767 (i16 milli-units)")
        msg = self.codec.encode("Fw_Teleop_Velocity", {k: milli(v) for k, v in zip(("Vx", "Vy", "Omega"), vals)},
                                raw=True)
        self._stop_keepalive()
        self.send(msg)
        if keepalive:
            self._keepalive = self.bus.send_periodic(msg, VELOCITY_KEEPALIVE_S)

    def stop_motion(self) -> None:
        """Stops the keep-alive, sends zero body velocity and the STOP action."""
        self._stop_keepalive()
        self.send(self.codec.encode("Fw_Teleop_Velocity", {"Vx": 0.0, "Vy": 0.0, "Omega": 0.0}))
        self._send_fw("Fw_Teleop_Action", Action=ACTION_STOP)

    def _stop_keepalive(self) -> None:
        if self._keepalive is not None:
            try:
                self._keepalive.stop()
            finally:
                self._keepalive = None

    # ---- steps ---------------------------------------------------------------------
    def wait_step_done(self, start: Optional[tuple[float, float]], distance: float, timeout: float = 3.0,
                       settle: int = 3, tolerance: float = 0.005, since: Optional[float] = None) -> RobotState:
        """Waits until a step that started at pose `start` is over, judged from the
        firmware's odometry (``Fw_Status`` carries no step-done bit): the pose moved by
        `distance` within `tolerance` and stayed put for `settle` odometry samples,
        or, for a refused step (a bump), did not move for ``2 * settle`` samples."""
        since = self._now() if since is None else since
        hist: list[tuple[float, float]] = []

        def done(s: RobotState) -> bool:
            o = s.odometry
            if o is None or o.timestamp < since:
                return False
            if not hist or hist[-1] != (o.x, o.y, o.seq):
                hist.append((o.x, o.y, o.seq))
            if start is None or len(hist) < settle + 1:
                return False
            last = hist[-(settle + 1):]
            still = all(math.hypot(p[0] - last[-1][0], p[1] - last[-1][1]) <= 0.001 for p in last)
            moved = math.hypot(o.x - start[0], o.y - start[1])
            if still and abs(moved - distance) <= tolerance:
                return True
            return still and moved <= tolerance and len(hist) >= 2 * settle + 1

        return self.wait_for(done, timeout, f"a {distance:.3f} m step to finish")

    def step_action(self, action: int, timeout: float = 3.0) -> RobotState:
        """Sends a discrete action and waits until the step is done (see
        :meth:`wait_step_done`). Needs Running + teleop."""
        s = self.state
        if s.status is None or s.status.state != FwState.RUNNING or s.status.mode != Mode.TELEOP:
            raise RobotError(f"step_action needs state RUNNING in TELEOP mode; status is {s.status}")
        o = s.odometry
        start = (o.x, o.y) if o is not None else None
        t0 = self._now()
        self.action(action)
        if start is None:
            start = (0.0, 0.0)
        return self.wait_step_done(start, 0.0 if action == ACTION_STOP else STEP_DISTANCE, timeout, since=t0)

    # ---- recording -----------------------------------------------------------------
    def record(self, path: PathLike, channel: Optional[str] = None) -> Recorder:
        """Starts logging every frame (received and sent) to `path` (candump -L for
        ``.log``; ``.asc``, ``.blf`` ... by suffix). Stop with ``recorder.stop()`` or
        :meth:`stop_recording`; :meth:`close` stops all.

        `channel`: the interface name every line gets (default: the bus's channel when
        it is a plain name such as ``vcan0``, else ``vcan0``)."""
        if channel is None:
            ch = getattr(self.bus, "channel", None)
            channel = ch if isinstance(ch, str) and ch.replace("_", "").isalnum() else "vcan0"
        rec = Recorder(path, channel=channel, force_channel=True)
        self._recorders.append(rec)
        return rec

    def stop_recording(self, rec: Recorder) -> None:
        if rec in self._recorders:
            self._recorders.remove(rec)
        rec.stop()

    # ---- lifecycle -----------------------------------------------------------------
    def close(self, error: bool = False) -> None:
        """Stops the robot per the exit policy, stops recorders and the notifier,
        shuts the bus down if owned. Safe to call twice."""
        if self._closed:
            return
        try:
            try:
                self.stop_motion()
            finally:
                if error and self.estop_on_error:
                    self.estop()
                elif self.exit_policy == "disarm":
                    self._send_fw("Fw_Disarm")
                elif self.exit_policy == "estop":
                    self.estop()
        finally:
            self._closed = True
            self._stop_keepalive()
            self._notifier.stop()
            for r in self._recorders:
                r.stop()
            self._recorders.clear()
            if self._own_bus:
                self.bus.shutdown()

    def __enter__(self) -> "Robot":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(error=exc_type is not None)
