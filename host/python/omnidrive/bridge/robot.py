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

A stalled script never keeps the robot driving (:meth:`Robot.velocity`): the velocity
keep-alive is a *bounded* cyclic send (``duration = 3 × period``) that a refresher
thread re-arms every period; it ends on its own within three periods when the process
is stopped (SIGSTOP, a debugger) or starved, and is never resumed afterwards. ``hold``
bounds a hung-but-running script. With ``clock="bus"`` every timeout is measured in
the lockstep simulator's virtual time (``Fw_Time_Sync``).
"""

from __future__ import annotations

import asyncio
import ctypes
import logging
import math
import socket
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

try:  # the SocketCAN broadcast manager's task (Linux only)
    from can.interfaces.socketcan import constants as _bcm
    from can.interfaces.socketcan import socketcan as _socketcan
except Exception:  # pragma: no cover - platforms without the socketcan module
    _bcm = _socketcan = None  # type: ignore[assignment]

log = logging.getLogger("omnidrive.bridge")

ACTION_STOP = 4
STEP_DISTANCE = 0.1  # m, robotics-rl-srl STEP_DISTANCE
VELOCITY_KEEPALIVE_S = 0.05  # 20 Hz, the control frequency; well inside the deadman
KEEPALIVE_PERIODS = 3  # the keep-alive's bounded duration, in periods
BCM_TX_EXPIRED = 9  # linux/can/bcm.h: a tx op's count ran out (sent with TX_COUNTEVT)
STALL_TIMEOUT_S = 120.0  # clock="bus": no Fw_Time_Sync for this long (wall) = simulator stopped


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


def _bounded_duration(period: float) -> float:
    """``KEEPALIVE_PERIODS × period``, nudged up so that python-can's SocketCAN task,
    which sends ``int(duration / period)`` frames, sends exactly that many: (3 × 0.05)
    / 0.05 happens to be 3.0000000000000004, but (3 × 0.175) / 0.175 is
    2.9999999999999996, which would give 2 frames."""
    d = KEEPALIVE_PERIODS * period
    while int(d / period) < KEEPALIVE_PERIODS:
        d = math.nextafter(d, math.inf)
    return d


def _bcm_expired(task) -> bool:
    """Reads the BCM socket's pending notifications (python-can never reads them) and
    says whether one is TX_EXPIRED for `task`: its count ran out, the op has stopped."""
    n = ctypes.sizeof(_socketcan.BcmMsgHead)
    expired = False
    for _ in range(1024):
        try:
            data = task.bcm_socket.recv(4096, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            break
        except OSError as e:
            log.debug("reading the BCM socket failed: %r", e)
            break
        if not data:
            break
        if len(data) >= n:
            head = _socketcan.BcmMsgHead.from_buffer_copy(data[:n])
            expired |= head.opcode == BCM_TX_EXPIRED and head.can_id == task.task_id
    return expired


class _KeepAlive:
    """One velocity command kept alive: the bounded cyclic task and its refresh state.
    ``last_refresh``/``next_due`` are on the wall clock; ``hold_end`` on the Robot's
    clock (``hold_end_wall`` the same instant on the wall clock, with clock="wall")."""

    def __init__(self, msg: can.Message, task: can.broadcastmanager.CyclicSendTaskABC, owner: threading.Thread,
                 period: float, now: float, hold_end: Optional[float], hold_end_wall: Optional[float]) -> None:
        self.msg = msg
        self.task = task
        self.owner = owner
        self.period = period
        self.last_refresh = now
        self.next_due = now + period
        self.hold_end = hold_end
        self.hold_end_wall = hold_end_wall


# A SocketCAN socket's default receive buffer (rmem_default, ~200 KiB) holds a few hundred
# frames (each costs a full skb): a Python process paused by its GC or the scheduler for a
# fraction of a second on a busy 1 Mbit/s bus loses frames. `Robot(receive_buffer_bytes=…)`
# asks for more. Not the default: a process that cannot keep up at all then runs ever
# further behind the bus instead of skipping frames (measured in the emulated VM of the
# live tests: 3× slower, never failing).
_SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def _enlarge_receive_buffer(bus: can.BusABC, size: Optional[int]) -> Optional[int]:
    """Asks for `size` bytes on a SocketCAN bus's socket (SO_RCVBUFFORCE with
    CAP_NET_ADMIN, else SO_RCVBUF, which the kernel caps at net.core.rmem_max); returns
    the size the kernel grants, or None for buses without a socket (virtual, …)."""
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return None
    if size is not None:
        for opt in (_SO_RCVBUFFORCE, socket.SO_RCVBUF):
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, int(size))
                break
            except OSError:
                continue
    granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if size is not None and granted < size:
        log.info("CAN receive buffer %d bytes (asked for %d; raise net.core.rmem_max to get more)", granted, size)
    return granted


class Robot:
    """The robot behind a python-can bus.

    ``bus``: any python-can bus (socketcan, virtual, pcan, slcan, ...).
    ``nodes``: the motor controllers' CANSimple node ids (rl-srl preset: 0, 1, 2).
    ``own_bus``: shut the bus down in :meth:`close` (true when made by :meth:`open`).
    ``keepalive_period``: the velocity keep-alive's period, s (its bounded duration is
    three periods; see :meth:`velocity`).
    ``clock``: ``"wall"`` (default) or ``"bus"``: every timeout (:meth:`wait_for` and the
    commands that wait), :meth:`now`, :meth:`sleep` and ``hold`` in the virtual time of the
    ``Fw_Time_Sync`` frames on the bus (lockstep HIL); ``stall_timeout`` wall seconds
    without one raise :class:`RobotTimeout` (the simulator stopped).
    ``wall_clock`` / ``wall_sleep``: the monotonic clock and the sleep the keep-alive
    refresher (and the wall clock's timeouts) use; tests inject them to simulate a
    stopped process.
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
        keepalive_period: float = VELOCITY_KEEPALIVE_S,
        clock: str = "wall",
        stall_timeout: float = STALL_TIMEOUT_S,
        wall_clock: Callable[[], float] = time.monotonic,
        wall_sleep: Callable[[float], None] = time.sleep,
        receive_buffer_bytes: Optional[int] = None,
    ) -> None:
        if exit_policy not in ("disarm", "estop", "none"):
            raise ValueError(f"exit_policy {exit_policy!r}: use 'disarm', 'estop' or 'none'")
        if clock not in ("wall", "bus"):
            raise ValueError(f"clock {clock!r}: use 'wall' or 'bus'")
        kp = float(keepalive_period)
        if not (math.isfinite(kp) and 0.001 <= kp <= 10.0):
            raise ValueError(f"keepalive_period {keepalive_period!r}: a period in seconds, 0.001 .. 10")
        st = float(stall_timeout)
        if not (math.isfinite(st) and st > 0):
            raise ValueError(f"stall_timeout {stall_timeout!r}: a positive number of seconds")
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
        self.clock = clock
        self.stall_timeout = st
        self.keepalive_period = kp
        self._keepalive_duration = _bounded_duration(kp)
        self._wall = wall_clock
        self._wall_sleep = wall_sleep
        self._last_sync_wall: Optional[float] = None  # wall_clock() when the last Fw_Time_Sync came
        # The velocity keep-alive: the current one, guarded by _ka_lock (every motion
        # command takes it, so a refresh never interleaves with a new command).
        self._ka_lock = threading.RLock()
        self._ka_cond = threading.Condition(self._ka_lock)
        self._ka: Optional[_KeepAlive] = None
        self._ka_interruptions = 0
        self._refresher: Optional[threading.Thread] = None
        self._refresher_quit = False
        self._send_lock = threading.Lock()
        self.sent: list[can.Message] = []  # every frame this Robot sent, in order
        self._closed = False
        self.receive_buffer_bytes = _enlarge_receive_buffer(self.bus, receive_buffer_bytes)
        self._notifier = can.Notifier(self.bus, [self._on_message], timeout=0.05)

    @classmethod
    def open(cls, interface: str = "socketcan", channel: str = "vcan0", **kwargs) -> "Robot":
        """Opens ``can.Bus(interface=..., channel=...)`` and owns it."""
        robot_kw = {k: kwargs.pop(k) for k in ("codec", "nodes", "exit_policy", "estop_on_error", "keepalive_period",
                                               "clock", "stall_timeout", "wall_clock", "wall_sleep", "receive_buffer_bytes")
                    if k in kwargs}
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
            if d.name == "Fw_Time_Sync":
                self._last_sync_wall = self._wall()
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
        """Blocks until ``predicate(state)`` holds; raises :class:`RobotTimeout`.
        `timeout` is in the Robot's clock: wall seconds, or with ``clock="bus"``
        simulated seconds (``Fw_Time_Sync``), with the stall guard."""
        s = self._wait(predicate, timeout, what)
        if s is None:
            unit = " simulated" if self.clock == "bus" else ""
            st = self._tracker.state
            lost = (f"; this Robot missed {st.syncs_missed} Fw_Time_Sync frames so far (its socket dropped "
                    f"frames: the process does not keep up with the bus)" if st.syncs_missed else "")
            raise RobotTimeout(f"timed out after {timeout:.2f}{unit} s waiting for {what}; "
                               f"last status: {st.status}{lost}")
        return s

    def _wait(self, predicate: Callable[[RobotState], bool], timeout: float, what: str,
              count_blind: bool = False) -> Optional[RobotState]:
        """The state once ``predicate`` holds, ``None`` once `timeout` has passed in the
        Robot's clock; with the bus clock raises :class:`RobotTimeout` when the simulator
        stalls.

        With the bus clock a timeout counts only the simulated time this Robot saw: ticks
        whose Fw_Time_Sync its socket dropped (a gap in their tick counter: the process did
        not keep up, e.g. a loaded emulated VM) are time in which it could not have seen an
        answer, and the first frames after such a gap are a sync and then the answer, so
        counting the gap would time out one frame before the answer. `count_blind` counts
        them too (a sleep is about the robot's time, not what was seen)."""
        if self.clock == "wall":
            deadline = self._wall() + timeout
            with self._cond:
                while not predicate(self._tracker.state):
                    left = deadline - self._wall()
                    if left <= 0:
                        return None
                    self._cond.wait(left)
                return self._tracker.state
        # Bus clock: the virtual time that passed is summed over the Fw_Time_Sync frames
        # seen while waiting (a time going backwards, a simulator restart, adds nothing).
        # Only syncs that reached the socket after the wait began count: a Robot whose
        # receive thread runs behind the bus (a slow or emulated machine) still has older
        # frames to work through, and their time passed before, not during, the wait.
        start = self._wall()
        began = time.time()  # the clock of received frames' timestamps
        with self._cond:
            prev, prev_missed = None, 0
            elapsed = 0.0
            while True:
                st = self._tracker.state
                if predicate(st):
                    return st
                sync = st.time_sync
                if sync is not None and sync.timestamp >= began and sync is not prev:
                    if prev is not None and sync.time_us > prev.time_us:
                        dt = (sync.time_us - prev.time_us) * 1e-6
                        ticks = (sync.tick - prev.tick) % 65536
                        blind = st.syncs_missed - prev_missed
                        if not count_blind and blind > 0 and 0 < ticks < 32768:
                            dt *= max(0, ticks - blind) / ticks
                        elapsed += dt
                    prev, prev_missed = sync, st.syncs_missed
                if elapsed >= timeout:
                    return None
                ref = self._last_sync_wall if self._last_sync_wall is not None else start
                quiet = self._wall() - ref
                if quiet >= self.stall_timeout:
                    raise RobotTimeout(
                        f"no Fw_Time_Sync for {quiet:.1f} s (wall) while waiting for {what}: the simulator "
                        f"stopped (clock='bus', stall_timeout={self.stall_timeout:g} s); "
                        f"{elapsed:.3f} of {timeout:.3f} simulated s had passed")
                # Frames wake us; the slice bounds how late the stall guard may notice.
                self._cond.wait(min(0.05, self.stall_timeout - quiet))

    def now(self) -> float:
        """The Robot's clock, s: the wall clock (monotonic), or with ``clock="bus"`` the
        virtual time of the latest ``Fw_Time_Sync`` (:class:`RobotError` if none yet)."""
        if self.clock == "wall":
            return self._wall()
        t = self._bus_time()
        if t is None:
            raise RobotError("clock='bus': no Fw_Time_Sync seen yet; is the lockstep simulator running?")
        return t

    def sleep(self, seconds: float) -> None:
        """Sleeps `seconds` in the Robot's clock (simulated seconds with ``clock="bus"``,
        raising :class:`RobotTimeout` when the simulator stalls)."""
        if seconds <= 0:
            return
        if self.clock == "wall":
            self._wall_sleep(seconds)
        else:
            self._wait(lambda s: False, seconds, f"{seconds:g} simulated s to pass", count_blind=True)

    def _bus_time(self) -> Optional[float]:
        sync = self._tracker.state.time_sync  # an immutable snapshot: read without the lock
        return None if sync is None else sync.seconds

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
        t0 = self._now()
        try:
            self._send_fw("Fw_Estop")  # first: nothing waits in front of the e-stop
            if bus_wide:
                for n in self.nodes:
                    self.send(self.codec.encode(motor_message_name(n, 0x02)))
        finally:
            self._stop_keepalive()  # a trailing velocity frame meets a latched firmware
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
        with self._ka_lock:
            self._stop_keepalive(join=True)  # a velocity frame after the action would cancel it
            self._send_fw("Fw_Teleop_Action", Action=a)

    def step(self, dx: float, dy: float) -> None:
        """``Fw_Teleop_Step``: a continuous step (dx, dy) in metres, ground frame,
        each in [−0.1, 0.1] (robotics-rl-srl's continuous action)."""
        dx, dy = float(dx), float(dy)
        for n, v in (("dx", dx), ("dy", dy)):
            if not math.isfinite(v) or abs(v) > STEP_DISTANCE + 1e-9:
                raise ValueError(f"{n} = {v!r}: a step is finite and within ±{STEP_DISTANCE} m")
        with self._ka_lock:
            self._stop_keepalive(join=True)  # a velocity frame after the step would cancel it
            self._send_fw("Fw_Teleop_Step", Dx=dx, Dy=dy)

    def velocity(self, vx: float, vy: float, omega: float = 0.0, keepalive: bool = True, *,
                 hold: Optional[float] = None) -> None:
        """``Fw_Teleop_Velocity``: body velocity (m/s, m/s, rad/s), sent on the wire
        in mm/s and mrad/s. The firmware's deadman zeroes it unless refreshed.

        With `keepalive` the frame is repeated every ``keepalive_period`` (50 ms) by
        python-can's cyclic sender, **bounded**: ``send_periodic(msg, period,
        duration=3*period)``, re-armed every period by the Robot's refresher thread, so
        whatever stops the refresher stops the frames within three periods, the SocketCAN
        kernel sender included. The keep-alive ends, and is never restarted on its own:

        * at the next motion command, :meth:`stop_motion`, :meth:`estop`, :meth:`close`;
        * when the thread that called ``velocity()`` has exited;
        * when a refresh comes later than the bounded duration (the process was stopped,
          e.g. SIGSTOP or a debugger, or starved): the frames have already stopped and
          the firmware's deadman has zeroed the wheels; the bridge sends nothing more for
          this command (nothing resumes after SIGCONT), logs one warning and counts it in
          :attr:`keepalive_interruptions`: command again to drive;
        * after `hold` seconds (Robot clock), if given: then zero velocity and STOP are
          sent, as by :meth:`stop_motion`. This bounds a script that hangs while its
          process still runs; its control loop refreshes the command by calling
          ``velocity()`` again within `hold`.

        Calling ``velocity()`` again with the values already kept alive re-arms the
        running keep-alive (no extra frame); new values go out at once.
        """
        vals = (float(vx), float(vy), float(omega))
        for n, v in zip(("vx", "vy", "omega"), vals):
            if not math.isfinite(v) or abs(v) > 32.767:
                raise ValueError(f"{n} = {v!r}: must be finite and within ±32.767 (i16 milli-units)")
        if hold is not None:
            hold = float(hold)
            if not (math.isfinite(hold) and hold > 0):
                raise ValueError(f"hold = {hold!r}: a positive number of seconds")
            if not keepalive:
                raise ValueError("hold needs keepalive=True (without the keep-alive the firmware's deadman "
                                 "stops the robot anyway)")
        msg = self.codec.encode("Fw_Teleop_Velocity", {k: milli(v) for k, v in zip(("Vx", "Vy", "Omega"), vals)},
                                raw=True)
        if not keepalive:
            with self._ka_lock:
                self._stop_keepalive(replacement=msg)
                self.send(msg)
            return
        hold_end = self.now() + hold if hold is not None else None
        hold_end_wall = hold_end if self.clock == "wall" else None
        owner = threading.current_thread()
        with self._ka_lock:
            if self._closed:
                raise RobotError("this Robot is closed")
            now = self._wall()
            ka = self._ka
            # The same command again: re-arm the running task in place (no extra frame),
            # while it surely still sends (less than 2 periods since its last re-arm).
            if (ka is not None and bytes(ka.msg.data) == bytes(msg.data)
                    and now - ka.last_refresh < 2 * ka.period and self._try_rearm(ka)):
                ka.last_refresh = now
                ka.owner, ka.hold_end, ka.hold_end_wall = owner, hold_end, hold_end_wall
                self._ka_cond.notify_all()
                return
            self._stop_keepalive(replacement=msg)
            msg.timestamp = time.time()
            msg.is_rx = False
            with self._send_lock:
                try:
                    # The first frame goes out now (SocketCAN: TX_SETUP with STARTTIMER
                    # announces it; the thread-based task sends before its first sleep).
                    task = self.bus.send_periodic(msg, self.keepalive_period, duration=self._keepalive_duration)
                except (can.CanError, OSError, NotImplementedError) as e:
                    raise RobotError(f"CAN cyclic send of {msg.arbitration_id:#05x} failed: {e}") from e
                self.sent.append(msg)
            for r in list(self._recorders):
                r.write(msg)
            self._ka = _KeepAlive(msg, task, owner, self.keepalive_period, self._wall(), hold_end, hold_end_wall)
            self._start_refresher()
            self._ka_cond.notify_all()

    @property
    def keepalive_active(self) -> bool:
        """True while a velocity keep-alive is running."""
        with self._ka_lock:
            return self._ka is not None

    @property
    def keepalive_interruptions(self) -> int:
        """Keep-alives that ended without being told to: a refresh came too late (the
        process was stopped or starved) or the cyclic task ended by itself."""
        return self._ka_interruptions

    def stop_motion(self) -> None:
        """Stops the keep-alive, sends zero body velocity and the STOP action."""
        with self._ka_lock:
            self._stop_keepalive(replacement=self._zero_velocity())
            self._send_zero_motion()

    def _zero_velocity(self) -> can.Message:
        return self.codec.encode("Fw_Teleop_Velocity", {"Vx": 0.0, "Vy": 0.0, "Omega": 0.0})

    def _send_zero_motion(self) -> None:
        self.send(self._zero_velocity())
        self._send_fw("Fw_Teleop_Action", Action=ACTION_STOP)

    # ---- the velocity keep-alive -----------------------------------------------------
    #
    # Re-arming. The bounded task must be extended every period without a burst (an
    # extra frame) or a gap, and must never be restarted once it has run out. What
    # python-can 4.6.1 offers, and what it does:
    #
    # * SocketCAN ``CyclicSendTask``: ``_tx_setup`` (also behind ``start()``) sends a BCM
    #   TX_SETUP with SETTIMER | STARTTIMER | TX_COUNTEVT, count = int(duration /
    #   period), ival1 = period, ival2 = 0. In the kernel (net/can/bcm.c, bcm_tx_setup)
    #   STARTTIMER cancels the timer, *sends a frame at once* (it implies TX_ANNOUNCE)
    #   and restarts the timer from now. Re-arming with ``start()`` therefore adds a frame
    #   next to the timer's whenever the re-arm lands just after one (a burst), moves
    #   the phase to the refresher's jitter, and restarts a task that had run out: the
    #   one thing a stalled host must not get. ``modify_data()`` is TX_SETUP without
    #   SETTIMER: new data, count untouched, so the task still stops after 3 frames (a
    #   gap). ``stop()`` is TX_DELETE; stop + a new ``send_periodic`` announces a frame
    #   just as ``start()`` does.
    # * ``ThreadBasedCyclicSendTask`` (virtual, and every interface without a native
    #   task): ``start()`` does nothing while the thread runs (``end_time`` is set only
    #   when a thread is made), so the task stops after ``duration`` (a gap); once the
    #   thread has ended, ``start()`` makes a new one that sends at once (a restart).
    #   ``modify_data()`` only swaps the messages.
    #
    # Chosen: re-arm *in place*, leaving the phase alone. SocketCAN: our own TX_SETUP
    # with SETTIMER and without STARTTIMER (count = 3 again, same ival1, same frame):
    # the kernel leaves the running hrtimer as it is, so the cadence stays the kernel's,
    # with no extra frame and no gap; an op whose count has run out has no timer left,
    # and without STARTTIMER nothing restarts it. Thread-based: ``end_time =
    # perf_counter() + duration``, which the send loop checks before every frame: same
    # cadence, and a thread that has ended stays ended (reported: ``stopped``). Any
    # other task type (interfaces with their own hardware cyclic send) is replaced by a
    # new bounded ``send_periodic``, which may put one extra frame next to the old
    # task's. Either way the last frame goes out less than 3 periods after the last
    # re-arm; a refresh later than that is a stall (see _service_keepalive). The
    # kernel's third frame after a re-arm can come up to one period before the 3-period
    # bound (its phase is the kernel's, not ours), so a SocketCAN re-arm also reads the
    # op's TX_EXPIRED notification (TX_COUNTEVT): a re-arm that came after the count ran
    # out is an interruption too, never a silently dead keep-alive.

    def _rearm(self, ka: _KeepAlive) -> Optional[str]:
        """Extends `ka`'s bounded task by a full duration from now; ``None`` when done,
        else why the task had already ended on its own (it is never restarted)."""
        task = ka.task
        if _socketcan is not None and isinstance(task, _socketcan.CyclicSendTask):
            sec = int(ka.period)
            usec = int(round((ka.period - sec) * 1e6))
            header = _socketcan.build_bcm_header(
                opcode=_bcm.CAN_BCM_TX_SETUP, flags=task.flags | _bcm.SETTIMER | _bcm.TX_COUNTEVT,
                count=int(self._keepalive_duration / ka.period), ival1_seconds=sec, ival1_usec=usec,
                ival2_seconds=0, ival2_usec=0, can_id=task.task_id, nframes=1)
            _socketcan.send_bcm(task.bcm_socket, header + _socketcan.build_can_frame(ka.msg))
            if _bcm_expired(task):
                return "the kernel's cyclic task had run out before this re-arm (BCM TX_EXPIRED)"
            return None
        if isinstance(task, can.broadcastmanager.ThreadBasedCyclicSendTask):
            if task.stopped or task.thread is None or not task.thread.is_alive():
                return "the cyclic send task had ended by itself (run out, or a send error)"
            task.end_time = time.perf_counter() + self._keepalive_duration
            return None
        new = self.bus.send_periodic(ka.msg, ka.period, duration=self._keepalive_duration)
        self._end_task(task)
        ka.task = new
        return None

    def _try_rearm(self, ka: _KeepAlive) -> bool:
        try:
            return self._rearm(ka) is None
        except (can.CanError, OSError) as e:
            log.debug("re-arming the velocity keep-alive failed: %r", e)
            return False

    def _end_task(self, task: can.broadcastmanager.CyclicSendTaskABC, join: bool = False,
                  replacement: Optional[can.Message] = None) -> None:
        """Stops `task`. SocketCAN's TX_DELETE is synchronous; a thread-based task may be
        past its stop check, about to send one more frame: with `replacement` (the frame
        the caller sends next) that frame is the replacement (it reads its message under
        the send lock, after ``modify_data``), and with `join` we wait (at most a period)
        until the thread has ended."""
        if replacement is not None and isinstance(task, can.broadcastmanager.ThreadBasedCyclicSendTask):
            try:
                task.modify_data(replacement)
            except ValueError:  # another id: cannot stand in
                pass
        try:
            task.stop()
        except Exception as e:  # e.g. the interface went down: the task is gone anyway
            log.warning("stopping the velocity keep-alive task raised %r", e)
        t = getattr(task, "thread", None)
        if join and isinstance(t, threading.Thread) and t is not threading.current_thread():
            t.join(timeout=2 * self.keepalive_period + 0.1)

    def _stop_keepalive(self, join: bool = False, replacement: Optional[can.Message] = None) -> None:
        with self._ka_lock:
            ka = self._ka
            if ka is None:
                return
            self._ka = None
            self._ka_cond.notify_all()
            gap = self._wall() - ka.last_refresh
            if gap > self._keepalive_duration:  # stalled, and the refresher has not noticed yet
                self._interrupted(gap)
            self._end_task(ka.task, join=join, replacement=replacement)

    def _interrupted(self, gap: Optional[float], why: str = "") -> None:
        self._ka_interruptions += 1
        cause = why or (f"no refresh for {gap:.3f} s, longer than the keep-alive's bounded "
                        f"{self._keepalive_duration:.3f} s: the process was stopped or starved")
        log.warning("velocity keep-alive interrupted (%s). Its frames had stopped and the firmware's deadman "
                    "has stopped the wheels; the bridge does not resume this command: call velocity() again "
                    "to drive.", cause)

    def _start_refresher(self) -> None:
        if self._refresher is None or not self._refresher.is_alive():
            self._refresher_quit = False
            self._refresher = threading.Thread(target=self._refresher_main, name="omnidrive-keepalive",
                                               daemon=True)
            self._refresher.start()

    def _refresher_main(self) -> None:
        while True:
            with self._ka_cond:
                while self._ka is None and not self._refresher_quit:
                    self._ka_cond.wait()
                if self._refresher_quit:
                    return
                ka = self._ka
                wake = ka.next_due if ka.hold_end_wall is None else min(ka.next_due, ka.hold_end_wall)
            delay = wake - self._wall()
            if delay > 0:
                self._wall_sleep(delay)
            with self._ka_cond:
                if self._ka is not ka:
                    continue
                try:
                    self._service_keepalive(ka)
                except Exception as e:  # never leave a keep-alive running on a refresher bug
                    log.exception("velocity keep-alive refresher failed (%r); keep-alive stopped", e)
                    if self._ka is ka:
                        self._ka = None
                        self._end_task(ka.task)

    def _service_keepalive(self, ka: _KeepAlive) -> None:
        """One refresher wake-up for `ka` (under _ka_lock): end it, or re-arm it if due."""
        now = self._wall()
        if not ka.owner.is_alive():
            self._ka = None
            self._end_task(ka.task)
            log.warning("velocity keep-alive stopped: thread %r, which commanded it, has exited", ka.owner.name)
            return
        gap = now - ka.last_refresh
        if gap > self._keepalive_duration:
            # The bounded task has run out already: the process was stopped (SIGSTOP, a
            # debugger) or starved for longer than its duration. Resuming now would
            # restart the wheels out of the blue; stop for good instead.
            self._ka = None
            self._end_task(ka.task)
            self._interrupted(gap)
            return
        if ka.hold_end is not None:
            t = now if self.clock == "wall" else self._bus_time()
            if t is not None and t >= ka.hold_end:
                self._ka = None
                self._end_task(ka.task, replacement=self._zero_velocity())
                try:
                    self._send_zero_motion()
                except RobotError as e:
                    log.warning("velocity hold expired; sending the zero velocity failed: %s", e)
                return
        if now < ka.next_due:  # woken for the hold, not due yet
            return
        try:
            why = self._rearm(ka)
        except (can.CanError, OSError) as e:
            why = f"re-arming the cyclic send task failed: {e}"
        if why is not None:
            self._ka = None
            self._end_task(ka.task)
            self._interrupted(None, why)
            return
        ka.last_refresh = now
        ka.next_due += ka.period
        if ka.next_due <= now:  # late but within the bound: keep the period from now on
            ka.next_due = now + ka.period

    # ---- steps ---------------------------------------------------------------------
    def wait_step_done(self, start: Optional[tuple[float, float]], distance: float, timeout: float = 3.0,
                       settle: int = 3, tolerance: float = 0.005, since: Optional[float] = None) -> RobotState:
        """Waits until a step that started at pose `start` is over, judged from the
        firmware's odometry (``Fw_Status`` carries no step-done bit): two consecutive
        odometry samples at `distance` from `start` (within `tolerance`) and within 1 mm
        of each other, or, for a refused step (a bump), no motion over ``2 * settle + 1``
        samples. Two samples, not more: a process that cannot keep up with the bus (a
        loaded emulated VM) loses most frames and may see only a few of the 10 Hz
        odometry samples (measured: 2 in 12 s, with 849 syncs lost)."""
        since = self._now() if since is None else since
        hist: list[tuple[float, float]] = []

        def done(s: RobotState) -> bool:
            o = s.odometry
            if o is None or o.timestamp < since:
                return False
            if not hist or hist[-1] != (o.x, o.y, o.seq):
                hist.append((o.x, o.y, o.seq))
            if start is None or len(hist) < 2:
                return False
            moved = math.hypot(o.x - start[0], o.y - start[1])
            a, b = hist[-2], hist[-1]
            if abs(moved - distance) <= tolerance and math.hypot(a[0] - b[0], a[1] - b[1]) <= 0.001:
                return True
            if len(hist) < 2 * settle + 1:
                return False
            last = hist[-(2 * settle + 1):]
            still = all(math.hypot(p[0] - last[-1][0], p[1] - last[-1][1]) <= 0.001 for p in last)
            return still and moved <= tolerance

        try:
            return self.wait_for(done, timeout, f"a {distance:.3f} m step to finish")
        except RobotTimeout as e:
            # Say what the odometry showed, so a step that ended short, one that never
            # started and odometry that never arrived can be told apart.
            o = self.state.odometry
            seen = (f"{len(hist)} odometry samples since the command, first {hist[0][:2]}, last {hist[-1][:2]}"
                    if hist else "no odometry sample since the command")
            latest = "none" if o is None else f"({o.x:.4f}, {o.y:.4f}) seq {o.seq}, {o.timestamp - since:+.3f} s after it"
            raise RobotTimeout(f"{e}; step from {start}, {seen}; latest odometry {latest}") from None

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
            with self._ka_cond:
                self._refresher_quit = True
                self._ka_cond.notify_all()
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
