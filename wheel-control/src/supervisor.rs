//! The safety supervisor: a pure state machine between the control loop and the
//! motor controllers. Time is injected (`now`, µs, from any monotonic or virtual
//! clock), frames go in through [`Supervisor::on_frame`] and come out of
//! [`Supervisor::tick`] into a caller-owned [`FrameSink`]. No allocation, no I/O,
//! no clock reads, so lockstep HIL runs are bit-for-bit replayable.
//!
//! # States
//!
//! ```text
//!            arm()                 watchdogs set up, all heartbeats CLOSED_LOOP, no error
//! Disarmed ────────▶ Arming ───────────────────────────────────────────────▶ Running
//!    ▲                 │ timeout, ODrive setup failed                          │
//!    │ clear()         ▼                                                       │ heartbeat lost, axis error,
//!    └──────────── Fault (latched) ◀───────────────────────────────────────────┤ left closed loop, comms,
//!    └──────────── EStop (latched) ◀───────────────────────────────────────────┘ clock; host/bus e-stop
//! ```
//!
//! * **Disarmed**: nothing is sent (no setpoint is ever sent before `arm()`),
//!   except one stop burst right after a `disarm()`. Stop bursts (Estop, zero
//!   velocity, IDLE) after an e-stop or fault are the only frames that may go out
//!   without arming: an e-stop while disarmed still tells every node to stop.
//! * **Arming**, step 1 — the ODrive watchdog ([`watchdog_setup`]): per node
//!   `Get_Version`, then `RxSdo` writes of `watchdog_timeout` and `enable_watchdog`, then
//!   reads of both, compared with what was written. A node with an unknown firmware, a
//!   readback that differs, or no answer latches `Fault(OdriveSetup)` naming the node
//!   (skipped with `require_odrive_watchdog = false`). The watchdog is the backstop that
//!   needs no firmware: every `Set_Input_Vel` feeds it, so if this firmware stops
//!   sending (hung, stalled, crashed) each ODrive disarms on its own.
//! * **Arming**, step 2: one tick sends, to every node, `watchdog_feed` (when the
//!   node's table has it), `Clear_Errors`, `Set_Controller_Mode(VELOCITY, input_mode)`,
//!   `Set_Input_Vel(0, 0)` and `Set_Axis_State(CLOSED_LOOP_CONTROL)`; later ticks send
//!   `Set_Input_Vel(0, 0)`. It moves to Running once every node has sent a heartbeat
//!   *after* that sequence that reports CLOSED_LOOP_CONTROL with axis error 0. Heartbeat
//!   errors seen while arming are not latched (they may predate the Clear_Errors); if the
//!   nodes are not ready within `arming_timeout_us` of `arm()`, it latches
//!   `Fault(ArmingTimeout)`.
//! * **Running**: every tick sends one `Set_Input_Vel` per node: the caller's
//!   latest setpoint, or zero if it is older than `deadman_timeout_us` (deadman:
//!   zero velocity on the first tick after the timeout; the supervisor stays
//!   Running and resumes with the next fresh setpoint).
//! * **Fault** / **EStop** are latched: only [`Supervisor::clear`] (host
//!   `Fw_Clear_Fault`) leaves them, to Disarmed, and a new `arm()` is needed (whose
//!   `Clear_Errors` clears the ODrives' own error). On entry a *stop burst* goes out
//!   on the next tick: EStop sends `Estop` to every node, then both send
//!   `Set_Input_Vel(0, 0)` to every node, then `Set_Axis_State(IDLE)` to every node.
//!   A node that has not reported IDLE since gets the burst again, alone, after two
//!   heartbeat periods, then at doubling intervals up to `stop_retry_max_us`
//!   ([`stop_retry`]): only what is still needed, at a rate a node that is slow to
//!   change state can follow (requests it cannot keep up with would pile up and
//!   delay the next arming).
//!
//! # Timeouts and triggers (Running)
//!
//! | trigger | detected | result |
//! |---|---|---|
//! | no fresh setpoint for `deadman_timeout_us` | next tick | zero velocity |
//! | a node's heartbeat silent > 3 × `heartbeat_period_us` | next tick | Fault(HeartbeatLost), stop burst that tick |
//! | heartbeat with axis error ≠ 0 | on the frame | Fault(AxisError), stop burst next tick |
//! | heartbeat state ≠ CLOSED_LOOP | on the frame | Fault(LeftClosedLoop), stop burst next tick |
//! | axis error bit `ESTOP_REQUESTED` (0x02000000) | on the frame | EStop(Axis) |
//! | CANSimple `Estop` from any node 0..=7 (any state, any DLC, RTR too) | on the frame | EStop(Bus) |
//! | host `Fw_Estop` (any DLC, RTR too) / [`Supervisor::estop`] (any state) | immediately | EStop(Host) |
//! | write/read error, bus-off ([`Supervisor::on_bus_fault`], [`BusFaultKind`]) | immediately | Fault(Comms) |
//! | lockstep clock lost / jumped / stalled ([`Supervisor::on_clock_fault`]) | immediately | Fault(Clock) |
//!
//! Frames that fail to decode, or come from a node id 0..=7 that is not configured,
//! are ignored and counted by reason in [`RxCounters`]. Non-finite or
//! out-of-bound setpoints are rejected *and* drop the current setpoint, so the
//! next tick sends zero.

pub mod config;
pub mod sink;
pub mod stop_retry;
pub mod watchdog_setup;

use core::fmt;

use embedded_can::Frame;

use crate::bus_fault::BusFaultKind;

pub use config::{ConfigError, HEARTBEAT_LOSS_PERIODS, SupervisorConfig};
pub use sink::{FrameBuf, FrameSink, SinkFull};
pub use watchdog_setup::{Awaiting, SetupDone, SetupProblem, WatchdogSetup};

use crate::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AxisState, ControlMode, Heartbeat, Message, NodeId,
    SdoOpcode, Version,
};
use crate::protocol::firmware::{self, FaultCode, FaultKind, FwMessage, FwState, TimeSync};
use crate::protocol::{self, BusMessage, Rejection};
use crate::time::Instant;
use stop_retry::StopRetry;
use watchdog_setup::SetupParams;

/// Number of wheels (and motor nodes) the supervisor drives.
pub const WHEELS: usize = 3;

/// Most frames one [`Supervisor::tick`] can emit (the closed-loop arming sequence: 5 per
/// node).
pub const MAX_FRAMES_PER_TICK: usize = 5 * WHEELS;

/// A frame buffer sized for one tick.
pub type TickBuf<F> = FrameBuf<F, MAX_FRAMES_PER_TICK>;

/// What went wrong with the lockstep clock (reported by the caller, which owns it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockFault {
    /// No `Fw_Time_Sync` for `silent_us` of wall-clock time: the simulator stopped, so
    /// nothing ticks the firmware any more.
    SyncLost {
        /// Wall-clock time since the last sync, µs.
        silent_us: u64,
    },
    /// A sync jumped further ahead than the configured bound.
    SyncJump {
        /// Last accepted virtual time, µs.
        from_us: u64,
        /// The time received, µs.
        to_us: u64,
    },
    /// Syncs kept repeating the same virtual time (time does not advance, so timeouts
    /// would never expire).
    SyncStalled {
        /// The repeated time, µs.
        at_us: u64,
        /// How many syncs carried it.
        repeats: u32,
    },
}

impl fmt::Display for ClockFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClockFault::SyncLost { silent_us } => write!(
                f,
                "no Fw_Time_Sync for {} ms of wall-clock time: the lockstep simulator stopped \
                 (lockstep belongs on a HIL bus; a robot runs clock.mode = \"monotonic\")",
                silent_us / 1000
            ),
            ClockFault::SyncJump { from_us, to_us } => write!(
                f,
                "Fw_Time_Sync jumped from {from_us} µs to {to_us} µs, more than \
                 clock.max_sync_step_ms ahead"
            ),
            ClockFault::SyncStalled { at_us, repeats } => write!(
                f,
                "{repeats} Fw_Time_Sync frames in a row carried the same time {at_us} µs: \
                 virtual time is not advancing"
            ),
        }
    }
}

/// Why the supervisor latched a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// A node's heartbeat was silent for `silent_us` > 3 heartbeat periods.
    HeartbeatLost {
        /// Node id.
        node: u8,
        /// How long it had been silent when detected, µs.
        silent_us: u64,
    },
    /// A node reported an axis error.
    AxisError {
        /// Node id.
        node: u8,
        /// The axis error bits.
        error: u32,
    },
    /// A node left closed-loop control while running.
    LeftClosedLoop {
        /// Node id.
        node: u8,
        /// The state it reported.
        state: u8,
    },
    /// Not every node reached closed loop in time; bit i set = wheel i not ready.
    ArmingTimeout {
        /// Bit mask of wheels that were not ready.
        not_ready: u8,
    },
    /// A node's watchdog could not be set up while arming.
    OdriveSetup {
        /// Node id.
        node: u8,
        /// What went wrong.
        problem: SetupProblem,
    },
    /// The caller reported a CAN failure (bus-off, write or read failed).
    Comms(BusFaultKind),
    /// The caller reported a lockstep clock problem.
    Clock(ClockFault),
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::HeartbeatLost { node, silent_us } => write!(
                f,
                "node {node}: no heartbeat for {} ms (> {HEARTBEAT_LOSS_PERIODS} periods); check \
                 its power, wiring and heartbeat_msg_rate_ms",
                silent_us / 1000
            ),
            Fault::AxisError { node, error } => {
                write!(f, "node {node}: axis error {error:#010x}")
            }
            Fault::LeftClosedLoop { node, state } => write!(
                f,
                "node {node}: left closed-loop control (axis state {state}) while running"
            ),
            Fault::ArmingTimeout { not_ready } => write!(
                f,
                "arming timed out; wheels not in closed loop (bit mask): {not_ready:#05b}"
            ),
            Fault::OdriveSetup { node, problem } => {
                write!(f, "node {node}: watchdog setup failed: {problem}")
            }
            Fault::Comms(e) => write!(f, "CAN comms fault: {e:?}"),
            Fault::Clock(c) => write!(f, "lockstep clock: {c}"),
        }
    }
}

/// What requested the e-stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EStopSource {
    /// The host (`Fw_Estop` frame or [`Supervisor::estop`]).
    Host,
    /// A CANSimple `Estop` frame for this node id was seen on the bus.
    Bus {
        /// Node id in the frame.
        node: u8,
    },
    /// A node reported the `ESTOP_REQUESTED` axis error.
    Axis {
        /// Node id.
        node: u8,
    },
}

/// Supervisor state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Nothing commanded.
    Disarmed,
    /// Arming sequence in progress.
    Arming,
    /// Setpoints sent every tick.
    Running,
    /// Latched fault.
    Fault(Fault),
    /// Latched e-stop.
    EStop(EStopSource),
}

impl State {
    /// True for Fault and EStop.
    pub fn is_latched(&self) -> bool {
        matches!(self, State::Fault(_) | State::EStop(_))
    }

    /// The state code sent in `Fw_Status`.
    pub fn wire_state(&self) -> FwState {
        match self {
            State::Disarmed => FwState::Disarmed,
            State::Arming => FwState::Arming,
            State::Running => FwState::Running,
            State::Fault(_) => FwState::Fault,
            State::EStop(_) => FwState::EStop,
        }
    }

    /// The fault code sent in `Fw_Status`.
    pub fn fault_code(&self) -> FaultCode {
        let (kind, node) = match *self {
            State::Disarmed | State::Arming | State::Running => return FaultCode::NONE,
            State::Fault(Fault::HeartbeatLost { node, .. }) => (FaultKind::HeartbeatLost, node),
            State::Fault(Fault::AxisError { node, .. }) => (FaultKind::AxisError, node),
            State::Fault(Fault::LeftClosedLoop { node, .. }) => (FaultKind::LeftClosedLoop, node),
            State::Fault(Fault::ArmingTimeout { .. }) => (FaultKind::ArmingTimeout, 0),
            State::Fault(Fault::OdriveSetup { node, problem }) => (
                match problem {
                    SetupProblem::NoAnswer(_) => FaultKind::OdriveNoAnswer,
                    SetupProblem::UnknownFirmware(_) => FaultKind::OdriveUnknownFirmware,
                    SetupProblem::Readback { .. } => FaultKind::WatchdogReadback,
                },
                node,
            ),
            State::Fault(Fault::Comms(_)) => (FaultKind::Comms, 0),
            State::Fault(Fault::Clock(c)) => (
                match c {
                    ClockFault::SyncLost { .. } => FaultKind::SyncLost,
                    ClockFault::SyncJump { .. } => FaultKind::SyncJump,
                    ClockFault::SyncStalled { .. } => FaultKind::SyncStalled,
                },
                0,
            ),
            State::EStop(EStopSource::Host) => (FaultKind::EstopHost, 0),
            State::EStop(EStopSource::Bus { node }) => (FaultKind::EstopBus, node),
            State::EStop(EStopSource::Axis { node }) => (FaultKind::EstopAxis, node),
        };
        FaultCode { kind, node }
    }
}

/// Ignored received frames, one counter per reason, plus transmit-side counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RxCounters {
    /// 29-bit ids.
    pub extended_id: u32,
    /// DLC did not match the message.
    pub wrong_dlc: u32,
    /// Node id not configured, or id outside the project's map.
    pub unknown_node: u32,
    /// Unknown CANSimple command or unassigned firmware id.
    pub unknown_command: u32,
    /// NaN/infinite float fields.
    pub non_finite: u32,
    /// RTR frames where none are allowed.
    pub unexpected_remote: u32,
    /// Enumerated fields with no meaning.
    pub bad_value: u32,
}

impl RxCounters {
    /// All ignored frames together.
    pub fn total(&self) -> u32 {
        self.extended_id
            .saturating_add(self.wrong_dlc)
            .saturating_add(self.unknown_node)
            .saturating_add(self.unknown_command)
            .saturating_add(self.non_finite)
            .saturating_add(self.unexpected_remote)
            .saturating_add(self.bad_value)
    }

    fn count(&mut self, r: Rejection) {
        let c = match r {
            Rejection::ExtendedId => &mut self.extended_id,
            Rejection::WrongDlc => &mut self.wrong_dlc,
            Rejection::UnknownNode => &mut self.unknown_node,
            Rejection::UnknownCommand => &mut self.unknown_command,
            Rejection::NonFinite => &mut self.non_finite,
            Rejection::UnexpectedRemote => &mut self.unexpected_remote,
            Rejection::BadValue => &mut self.bad_value,
        };
        *c = c.saturating_add(1);
    }
}

/// Supervisor-side event counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EventCounters {
    /// Times the supervisor's own setpoint deadman replaced a stale setpoint by zero
    /// (the backstop behind the control loop's decision deadman: it fires when the
    /// caller's setpoints stop or are rejected).
    pub setpoint_deadman_trips: u32,
    /// Setpoints rejected (non-finite or above `max_wheel_rev_s`).
    pub rejected_setpoints: u32,
    /// Frames emitted by `tick`.
    pub tx_frames: u32,
    /// Frames that did not fit the sink.
    pub tx_dropped: u32,
    /// CAN failures (write, read, bus-off) reported through `on_bus_fault`.
    pub tx_errors: u32,
    /// `now` values smaller than an earlier one (clamped).
    pub time_backwards: u32,
    /// Stop requests repeated to single nodes after the first burst.
    pub stop_repeats: u32,
}

/// What the supervisor knows about one node.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeHealth {
    /// When the last heartbeat arrived.
    pub last_heartbeat_at: Option<Instant>,
    /// The last heartbeat.
    pub last_heartbeat: Option<Heartbeat>,
    /// The last encoder estimate (pos rev, vel rev/s) and its time.
    pub last_encoder: Option<(f32, f32, Instant)>,
    /// The firmware/hardware version it reported last.
    pub version: Option<Version>,
}

impl NodeHealth {
    fn last_idle_heartbeat_at(&self) -> Option<Instant> {
        match (self.last_heartbeat_at, self.last_heartbeat) {
            (Some(t), Some(hb)) if hb.state() == AxisState::IDLE => Some(t),
            _ => None,
        }
    }
}

/// What [`Supervisor::on_frame`] found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    /// A heartbeat from a configured node (health updated, faults checked).
    Heartbeat {
        /// Wheel index.
        wheel: usize,
    },
    /// An encoder estimate from a configured node, for odometry.
    Encoder {
        /// Wheel index.
        wheel: usize,
        /// Position, rev.
        pos_rev: f32,
        /// Velocity, rev/s.
        vel_rev_s: f32,
    },
    /// A configured node answered `Get_Version`.
    Version {
        /// Wheel index.
        wheel: usize,
        /// What it runs.
        version: Version,
    },
    /// A host command the supervisor acted on itself (arm, disarm, clear, e-stop),
    /// with the outcome.
    Handled {
        /// The command.
        cmd: FwMessage,
        /// Whether it was accepted.
        result: Result<(), CommandError>,
    },
    /// A host command for the caller (mode, teleop).
    HostCommand(FwMessage),
    /// A lockstep time/sync frame.
    Sync(TimeSync),
    /// A CANSimple e-stop seen on the bus (the supervisor latched EStop).
    BusEstop {
        /// Node id in the frame.
        node: u8,
    },
    /// A valid frame the supervisor has no use for (e.g. another master's
    /// commands, firmware reports).
    Other(BusMessage),
    /// The frame was ignored and counted.
    Ignored(Rejection),
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandError {
    /// `arm` while a fault or e-stop is latched.
    Latched(State),
    /// `clear` with nothing latched.
    NothingToClear(State),
}

impl fmt::Display for CommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CommandError::Latched(s) => write!(
                f,
                "cannot arm while {s:?} is latched; send Clear_Fault (0x104) first, then Arm"
            ),
            CommandError::NothingToClear(s) => {
                write!(
                    f,
                    "nothing to clear: state is {s:?}, no fault or e-stop is latched"
                )
            }
        }
    }
}

impl core::error::Error for CommandError {}

/// Why a setpoint was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetpointError {
    /// Not Running: setpoints are only taken while Running (never sent otherwise).
    NotRunning(State),
    /// A value is NaN or infinite.
    NonFinite {
        /// Wheel index.
        wheel: usize,
    },
    /// |value| exceeds `max_wheel_rev_s`.
    TooFast {
        /// Wheel index.
        wheel: usize,
        /// The value, rev/s.
        rev_s: f32,
    },
}

impl fmt::Display for SetpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SetpointError::NotRunning(s) => {
                write!(
                    f,
                    "setpoint ignored: supervisor is {s:?}, not Running; arm first"
                )
            }
            SetpointError::NonFinite { wheel } => write!(
                f,
                "wheel {wheel}: setpoint is NaN or infinite; rejected, wheels get zero this tick"
            ),
            SetpointError::TooFast { wheel, rev_s } => write!(
                f,
                "wheel {wheel}: setpoint {rev_s} rev/s exceeds max_wheel_rev_s; rejected, wheels \
                 get zero this tick (clamp in the motion layer)"
            ),
        }
    }
}

impl core::error::Error for SetpointError {}

/// Why [`Supervisor::tick`] could not emit everything.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickError {
    /// The sink filled up; `dropped` frames were lost (a pending stop burst is
    /// retried next tick).
    SinkFull {
        /// Frames not emitted.
        dropped: usize,
    },
}

impl fmt::Display for TickError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TickError::SinkFull { dropped } => write!(
                f,
                "{dropped} frame(s) did not fit the sink; give tick() room for \
                 MAX_FRAMES_PER_TICK ({MAX_FRAMES_PER_TICK}) frames"
            ),
        }
    }
}

impl core::error::Error for TickError {}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pending {
    None,
    Stop,
}

/// The arming sequence in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Arming {
    /// `arm()` time; the arming timeout counts from here.
    started_at: Option<Instant>,
    /// Step 1, per wheel.
    setup: [WatchdogSetup; WHEELS],
    /// Step 2: when the closed-loop sequence went out.
    enable_sent_at: Option<Instant>,
}

/// The supervisor. Build with [`Supervisor::new`]; see the module docs.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    nodes: [NodeId; WHEELS],
    state: State,
    now: Instant,
    arming: Arming,
    pending: Pending,
    stop: [StopRetry; WHEELS],
    health: [NodeHealth; WHEELS],
    setpoint: [f32; WHEELS],
    setpoint_at: Option<Instant>,
    deadman_active: bool,
    watchdog_verified: bool,
    rx: RxCounters,
    ev: EventCounters,
}

struct Emitter<'a, F, S: FrameSink<F>> {
    sink: &'a mut S,
    sent: u32,
    dropped: usize,
    _f: core::marker::PhantomData<F>,
}

impl<F: Frame, S: FrameSink<F>> Emitter<'_, F, S> {
    fn send(&mut self, node: NodeId, msg: &Message) {
        // Only constant or validated finite values reach here, so encoding cannot
        // fail for a conforming frame type; a refusing frame type counts as dropped.
        match cansimple::encode::<F>(node, msg) {
            Ok(f) => match self.sink.push(f) {
                Ok(()) => self.sent += 1,
                Err(SinkFull) => self.dropped += 1,
            },
            Err(_) => self.dropped += 1,
        }
    }
}

const ZERO_VEL: Message = Message::SetInputVel {
    vel: 0.0,
    torque_ff: 0.0,
};

impl Supervisor {
    /// A Disarmed supervisor, or why the config is unusable.
    pub fn new(cfg: SupervisorConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let mut nodes =
            [NodeId::new(0).ok_or(ConfigError::NodeOutOfRange { wheel: 0, node: 0 })?; WHEELS];
        for (i, n) in cfg.nodes.iter().enumerate() {
            nodes[i] = NodeId::new(*n).ok_or(ConfigError::NodeOutOfRange { wheel: i, node: *n })?;
        }
        Ok(Self {
            cfg,
            nodes,
            state: State::Disarmed,
            now: Instant::ZERO,
            arming: Arming {
                started_at: None,
                setup: [WatchdogSetup::skipped(); WHEELS],
                enable_sent_at: None,
            },
            pending: Pending::None,
            stop: [StopRetry::default(); WHEELS],
            health: [NodeHealth::default(); WHEELS],
            setpoint: [0.0; WHEELS],
            setpoint_at: None,
            deadman_active: false,
            watchdog_verified: false,
            rx: RxCounters::default(),
            ev: EventCounters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }
    /// Current state.
    pub fn state(&self) -> State {
        self.state
    }
    /// Ignored-frame counters.
    pub fn rx_counters(&self) -> &RxCounters {
        &self.rx
    }
    /// Event counters.
    pub fn event_counters(&self) -> &EventCounters {
        &self.ev
    }
    /// Health of wheel `i` (0..3), `None` if out of range.
    pub fn node_health(&self, wheel: usize) -> Option<&NodeHealth> {
        self.health.get(wheel)
    }
    /// True while Running and the deadman is holding the wheels at zero.
    pub fn deadman_active(&self) -> bool {
        self.deadman_active
    }
    /// Whether the last arming configured and read back every node's ODrive watchdog
    /// (false before the first arming and with `require_odrive_watchdog = false`).
    pub fn watchdog_verified(&self) -> bool {
        self.watchdog_verified
    }
    /// How the watchdog setup of wheel `i` stands in the current (or last) arming.
    pub fn watchdog_setup(&self, wheel: usize) -> Option<&WatchdogSetup> {
        self.arming.setup.get(wheel)
    }

    /// The firmware counters message: `decision_deadman_trips` are the control loop's
    /// (no fresh decision → zero), the deadman an operator cares about.
    pub fn counters_message(&self, overruns: u16, decision_deadman_trips: u32) -> firmware::Counters {
        let sat = |v: u32| v.min(u16::MAX as u32) as u16;
        firmware::Counters {
            rx_ignored: sat(self.rx.total()),
            tx_errors: sat(self.ev.tx_errors.saturating_add(self.ev.tx_dropped)),
            deadman_trips: sat(decision_deadman_trips),
            overruns,
        }
    }

    fn clock(&mut self, now: Instant) -> Instant {
        if now < self.now {
            self.ev.time_backwards = self.ev.time_backwards.saturating_add(1);
        } else {
            self.now = now;
        }
        self.now
    }

    fn wheel_of(&self, node: NodeId) -> Option<usize> {
        self.nodes.iter().position(|n| *n == node)
    }

    fn setup_params(&self) -> SetupParams {
        SetupParams {
            watchdog_us: self.cfg.odrive_watchdog_us,
            tables: self.cfg.odrive_endpoints,
        }
    }

    fn latch(&mut self, s: State) {
        let take = match (self.state, s) {
            // The first latched cause is kept...
            (State::Fault(_), State::Fault(_)) | (State::EStop(_), _) => false,
            // ...except that an e-stop outranks a fault (it also sends Estop).
            _ => true,
        };
        if take {
            self.state = s;
            self.pending = Pending::Stop;
            self.setpoint_at = None;
            self.deadman_active = false;
        }
    }

    /// Requests arming: Disarmed → Arming (the sequence goes out from the next tick).
    /// A no-op in Arming/Running; refused while latched.
    pub fn arm(&mut self, now: Instant) -> Result<(), CommandError> {
        let now = self.clock(now);
        match self.state {
            State::Disarmed => {
                self.state = State::Arming;
                let setup = if self.cfg.require_odrive_watchdog {
                    WatchdogSetup::start()
                } else {
                    WatchdogSetup::skipped()
                };
                self.arming = Arming {
                    started_at: Some(now),
                    setup: [setup; WHEELS],
                    enable_sent_at: None,
                };
                self.watchdog_verified = false;
                self.pending = Pending::None;
                self.setpoint_at = None;
                Ok(())
            }
            State::Arming | State::Running => Ok(()),
            s => Err(CommandError::Latched(s)),
        }
    }

    /// Arming/Running → Disarmed with a stop burst on the next tick. A no-op when
    /// Disarmed; a latched state stays latched (use `clear`).
    pub fn disarm(&mut self, now: Instant) {
        self.clock(now);
        if matches!(self.state, State::Arming | State::Running) {
            self.state = State::Disarmed;
            self.pending = Pending::Stop;
            self.setpoint_at = None;
            self.deadman_active = false;
        }
    }

    /// Latches EStop (from any state).
    pub fn estop(&mut self, now: Instant, source: EStopSource) {
        self.clock(now);
        self.latch(State::EStop(source));
    }

    /// Leaves a latched Fault/EStop for Disarmed; `arm` is needed to drive again.
    pub fn clear(&mut self, now: Instant) -> Result<(), CommandError> {
        self.clock(now);
        if self.state.is_latched() {
            self.state = State::Disarmed;
            self.pending = Pending::None;
            self.stop = [StopRetry::default(); WHEELS];
            Ok(())
        } else {
            Err(CommandError::NothingToClear(self.state))
        }
    }

    /// Reports a CAN failure from the driver (bus-off, a failed write or read; the
    /// driver's error maps to a [`BusFaultKind`] with its `kind()`): latches
    /// Fault(Comms) (an e-stop stays an e-stop) and retries the stop burst.
    pub fn on_bus_fault(&mut self, now: Instant, kind: BusFaultKind) {
        self.clock(now);
        self.ev.tx_errors = self.ev.tx_errors.saturating_add(1);
        self.latch(State::Fault(Fault::Comms(kind)));
    }

    /// Reports a lockstep clock problem (the caller owns the clock): latches
    /// Fault(Clock) and sends the stop burst on the next tick.
    pub fn on_clock_fault(&mut self, now: Instant, fault: ClockFault) {
        self.clock(now);
        self.latch(State::Fault(Fault::Clock(fault)));
    }

    /// Gives the wheel setpoints (rev/s, index = wheel) for the next ticks. Only
    /// taken while Running; non-finite or too-fast values are rejected and drop
    /// the current setpoint (zero goes out on the next tick).
    pub fn set_wheel_setpoints(
        &mut self,
        now: Instant,
        rev_s: [f32; WHEELS],
    ) -> Result<(), SetpointError> {
        let now = self.clock(now);
        if self.state != State::Running {
            return Err(SetpointError::NotRunning(self.state));
        }
        for (wheel, &v) in rev_s.iter().enumerate() {
            let err = if !v.is_finite() {
                Some(SetpointError::NonFinite { wheel })
            } else if v.abs() > self.cfg.max_wheel_rev_s {
                Some(SetpointError::TooFast { wheel, rev_s: v })
            } else {
                None
            };
            if let Some(e) = err {
                self.ev.rejected_setpoints = self.ev.rejected_setpoints.saturating_add(1);
                self.setpoint_at = None;
                return Err(e);
            }
        }
        self.setpoint = rev_s;
        self.setpoint_at = Some(now);
        self.deadman_active = false;
        Ok(())
    }

    /// Feeds one received frame (any frame on the bus).
    pub fn on_frame<F: Frame>(&mut self, now: Instant, frame: &F) -> Inbound {
        let now = self.clock(now);
        let msg = match protocol::decode_bus(frame) {
            Ok(m) => m,
            Err(e) => {
                let r = e.rejection();
                self.rx.count(r);
                return Inbound::Ignored(r);
            }
        };
        match msg {
            BusMessage::Motor {
                node,
                msg: Message::Estop,
            } => {
                self.latch(State::EStop(EStopSource::Bus { node: node.get() }));
                Inbound::BusEstop { node: node.get() }
            }
            BusMessage::Motor { node, msg } => {
                let Some(wheel) = self.wheel_of(node) else {
                    self.rx.count(Rejection::UnknownNode);
                    return Inbound::Ignored(Rejection::UnknownNode);
                };
                match msg {
                    Message::Heartbeat(hb) => {
                        self.on_heartbeat(now, wheel, hb);
                        Inbound::Heartbeat { wheel }
                    }
                    Message::EncoderEstimates { pos, vel } => {
                        self.health[wheel].last_encoder = Some((pos, vel, now));
                        Inbound::Encoder {
                            wheel,
                            pos_rev: pos,
                            vel_rev_s: vel,
                        }
                    }
                    Message::Version(version) => {
                        self.health[wheel].version = Some(version);
                        if self.state == State::Arming {
                            let p = self.setup_params();
                            self.arming.setup[wheel].on_version(version, &p);
                            self.check_setup();
                        }
                        Inbound::Version { wheel, version }
                    }
                    Message::TxSdo { endpoint, value } => {
                        if self.state == State::Arming {
                            let p = self.setup_params();
                            self.arming.setup[wheel].on_tx_sdo(endpoint, value, &p);
                            self.check_setup();
                        }
                        Inbound::Other(BusMessage::Motor { node, msg })
                    }
                    other => Inbound::Other(BusMessage::Motor { node, msg: other }),
                }
            }
            BusMessage::Firmware(cmd) => match cmd {
                FwMessage::Estop => {
                    self.latch(State::EStop(EStopSource::Host));
                    Inbound::Handled {
                        cmd,
                        result: Ok(()),
                    }
                }
                FwMessage::Arm => Inbound::Handled {
                    cmd,
                    result: self.arm(now),
                },
                FwMessage::Disarm => {
                    self.disarm(now);
                    Inbound::Handled {
                        cmd,
                        result: Ok(()),
                    }
                }
                FwMessage::ClearFault => Inbound::Handled {
                    cmd,
                    result: self.clear(now),
                },
                FwMessage::TimeSync(t) => Inbound::Sync(t),
                FwMessage::SetMode(_)
                | FwMessage::TeleopAction(_)
                | FwMessage::TeleopStep { .. }
                | FwMessage::TeleopVelocity(_) => Inbound::HostCommand(cmd),
                other => Inbound::Other(BusMessage::Firmware(other)),
            },
        }
    }

    /// Latches the first failed node setup.
    fn check_setup(&mut self) {
        let failed = self
            .arming
            .setup
            .iter()
            .enumerate()
            .find_map(|(i, s)| s.failed().map(|p| (i, p)));
        if let Some((wheel, problem)) = failed {
            self.latch(State::Fault(Fault::OdriveSetup {
                node: self.nodes[wheel].get(),
                problem,
            }));
        }
    }

    fn on_heartbeat(&mut self, now: Instant, wheel: usize, hb: Heartbeat) {
        self.health[wheel].last_heartbeat_at = Some(now);
        self.health[wheel].last_heartbeat = Some(hb);
        let node = self.nodes[wheel].get();
        match self.state {
            State::Running => {
                if hb.axis_error & AXIS_ERROR_ESTOP_REQUESTED != 0 {
                    self.latch(State::EStop(EStopSource::Axis { node }));
                } else if hb.axis_error != 0 {
                    self.latch(State::Fault(Fault::AxisError {
                        node,
                        error: hb.axis_error,
                    }));
                } else if hb.state() != AxisState::CLOSED_LOOP_CONTROL {
                    self.latch(State::Fault(Fault::LeftClosedLoop {
                        node,
                        state: hb.axis_state,
                    }));
                }
            }
            State::Arming if self.ready_mask() == 0 => {
                self.state = State::Running;
                self.watchdog_verified = self
                    .arming
                    .setup
                    .iter()
                    .all(|s| matches!(s.done(), Some(SetupDone::Verified(_))));
                self.setpoint_at = None;
                self.deadman_active = true;
            }
            _ => {}
        }
    }

    /// Bit i set = wheel i has not yet sent a closed-loop, error-free heartbeat
    /// since the closed-loop sequence went out.
    fn ready_mask(&self) -> u8 {
        let Some(sent) = self.arming.enable_sent_at else {
            return (1 << WHEELS) - 1;
        };
        let mut mask = 0u8;
        for (i, h) in self.health.iter().enumerate() {
            let ok = matches!((h.last_heartbeat_at, h.last_heartbeat),
                (Some(t), Some(hb)) if t > sent && hb.is_closed_loop_ok());
            if !ok {
                mask |= 1 << i;
            }
        }
        mask
    }

    fn stop_frames<F: Frame, S: FrameSink<F>>(&self, node: NodeId, out: &mut Emitter<'_, F, S>) {
        if matches!(self.state, State::EStop(_)) {
            out.send(node, &Message::Estop);
        }
        out.send(node, &ZERO_VEL);
        out.send(node, &Message::SetAxisState(AxisState::IDLE));
    }

    fn stop_burst<F: Frame, S: FrameSink<F>>(&mut self, now: Instant, out: &mut Emitter<'_, F, S>) {
        let before = out.dropped;
        if matches!(self.state, State::EStop(_)) {
            for n in self.nodes {
                out.send(n, &Message::Estop);
            }
        }
        for n in self.nodes {
            out.send(n, &ZERO_VEL);
        }
        for n in self.nodes {
            out.send(n, &Message::SetAxisState(AxisState::IDLE));
        }
        let first = self.cfg.stop_retry_first();
        for r in self.stop.iter_mut() {
            r.requested(now, first);
        }
        self.pending = if out.dropped > before {
            Pending::Stop
        } else {
            Pending::None
        };
    }

    /// Repeats the stop to each node that has not reported IDLE since (see [`stop_retry`]).
    fn stop_repeats<F: Frame, S: FrameSink<F>>(&mut self, now: Instant, out: &mut Emitter<'_, F, S>) {
        for wheel in 0..WHEELS {
            if self.stop[wheel].due(now, self.health[wheel].last_idle_heartbeat_at()) {
                self.stop_frames(self.nodes[wheel], out);
                self.stop[wheel].repeated(now, self.cfg.stop_retry_max());
                self.ev.stop_repeats = self.ev.stop_repeats.saturating_add(1);
            }
        }
    }

    fn arming_tick<F: Frame, S: FrameSink<F>>(&mut self, now: Instant, em: &mut Emitter<'_, F, S>) {
        let started = *self.arming.started_at.get_or_insert(now);
        if now - started > self.cfg.arming_timeout() {
            let waiting = self
                .arming
                .setup
                .iter()
                .enumerate()
                .find_map(|(i, s)| s.awaiting().map(|a| (i, a)));
            let fault = match waiting {
                Some((wheel, a)) => Fault::OdriveSetup {
                    node: self.nodes[wheel].get(),
                    problem: SetupProblem::NoAnswer(a),
                },
                None => Fault::ArmingTimeout {
                    not_ready: self.ready_mask(),
                },
            };
            self.latch(State::Fault(fault));
            self.stop_burst(now, em);
            return;
        }
        if self.arming.setup.iter().any(|s| s.done().is_none()) {
            // Step 1: watchdog setup (nothing else goes out: the axes are still idle).
            let p = self.setup_params();
            for wheel in 0..WHEELS {
                let node = self.nodes[wheel];
                self.arming.setup[wheel].poll(now, &p, |m| em.send(node, &m));
            }
            return;
        }
        match self.arming.enable_sent_at {
            None => {
                for wheel in 0..WHEELS {
                    let n = self.nodes[wheel];
                    // Feed first: an expiry latched while idle would come straight back
                    // after Clear_Errors and make the node refuse closed loop.
                    if let Some(SetupDone::Verified(t)) = self.arming.setup[wheel].done() {
                        em.send(
                            n,
                            &Message::RxSdo {
                                opcode: SdoOpcode::Write,
                                endpoint: t.ids.watchdog_feed,
                                value: 0,
                            },
                        );
                    }
                    em.send(n, &Message::ClearErrors { identify: false });
                    em.send(
                        n,
                        &Message::SetControllerMode {
                            control_mode: ControlMode::VELOCITY,
                            input_mode: self.cfg.input_mode,
                        },
                    );
                    em.send(n, &ZERO_VEL);
                    em.send(n, &Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL));
                }
                self.arming.enable_sent_at = Some(now);
            }
            Some(_) => {
                for n in self.nodes {
                    em.send(n, &ZERO_VEL);
                }
            }
        }
    }

    /// One control tick at `now`: checks timeouts and writes this tick's frames
    /// into `out` (at most [`MAX_FRAMES_PER_TICK`]). Returns the number emitted.
    pub fn tick<F: Frame, S: FrameSink<F>>(
        &mut self,
        now: Instant,
        out: &mut S,
    ) -> Result<usize, TickError> {
        let now = self.clock(now);
        let mut em = Emitter {
            sink: out,
            sent: 0,
            dropped: 0,
            _f: core::marker::PhantomData,
        };
        match self.state {
            State::Disarmed => {
                if self.pending == Pending::Stop {
                    self.stop_burst(now, &mut em);
                }
            }
            State::Arming => self.arming_tick(now, &mut em),
            State::Running => self.running_tick(now, &mut em),
            State::Fault(_) | State::EStop(_) => {
                if self.pending == Pending::Stop {
                    self.stop_burst(now, &mut em);
                } else {
                    self.stop_repeats(now, &mut em);
                }
            }
        }
        self.count_emitted(&em)
    }

    /// Running: latches Fault(HeartbeatLost) and starts the stop burst if a node went
    /// silent, else writes every wheel's `Set_Input_Vel` (zero once the setpoint
    /// deadman expired).
    fn running_tick<F: Frame, S: FrameSink<F>>(&mut self, now: Instant, em: &mut Emitter<'_, F, S>) {
        let loss = self.cfg.heartbeat_loss();
        let mut lost = None;
        for (i, h) in self.health.iter().enumerate() {
            let silent = now - h.last_heartbeat_at.unwrap_or(Instant::ZERO);
            if silent > loss {
                lost = Some((self.nodes[i].get(), silent.total_micros()));
                break;
            }
        }
        if let Some((node, silent_us)) = lost {
            self.latch(State::Fault(Fault::HeartbeatLost { node, silent_us }));
            self.stop_burst(now, em);
        } else {
            let fresh = self
                .setpoint_at
                .is_some_and(|t| now - t <= self.cfg.deadman_timeout());
            if !fresh && !self.deadman_active {
                self.deadman_active = true;
                self.ev.setpoint_deadman_trips =
                    self.ev.setpoint_deadman_trips.saturating_add(1);
            }
            for (i, n) in self.nodes.into_iter().enumerate() {
                let vel = if fresh { self.setpoint[i] } else { 0.0 };
                em.send(
                    n,
                    &Message::SetInputVel {
                        vel,
                        torque_ff: 0.0,
                    },
                );
            }
        }
    }

    /// Writes the wheels' `Set_Input_Vel` now, between ticks, when a decision changed
    /// them (event-driven decisions: the setpoints go out in the wake-up the camera
    /// frame arrived in, not on the next tick). The same checks as a tick's Running
    /// branch run first (a silent node latches its fault and the stop burst goes out
    /// instead); in any other state nothing is written. Returns the frames written.
    pub fn setpoints_now<F: Frame, S: FrameSink<F>>(
        &mut self,
        now: Instant,
        out: &mut S,
    ) -> Result<usize, TickError> {
        let now = self.clock(now);
        if self.state != State::Running {
            return Ok(0);
        }
        let mut em = Emitter {
            sink: out,
            sent: 0,
            dropped: 0,
            _f: core::marker::PhantomData,
        };
        self.running_tick(now, &mut em);
        self.count_emitted(&em)
    }

    fn count_emitted<F, S: FrameSink<F>>(&mut self, em: &Emitter<'_, F, S>) -> Result<usize, TickError> {
        self.ev.tx_frames = self.ev.tx_frames.saturating_add(em.sent);
        self.ev.tx_dropped = self.ev.tx_dropped.saturating_add(em.dropped as u32);
        if em.dropped > 0 {
            Err(TickError::SinkFull {
                dropped: em.dropped,
            })
        } else {
            Ok(em.sent as usize)
        }
    }
}
