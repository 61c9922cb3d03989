//! The robot's control-loop core: one pure, allocation-free state machine that owns
//! the policy (model + arena), the safety supervisor, the motion controller and the
//! odometry, and turns "CAN frames received + maybe a new camera frame" into "CAN
//! frames to send" once per control tick. Time comes in as an [`Instant`] or a [`Clock`]
//! (monotonic, or lockstep virtual time frozen for the tick); I/O is the caller's (the Linux firmware, the simulator's
//! in-process HIL, tests), so the same code runs everywhere and lockstep runs are
//! repeatable bit for bit.
//!
//! # One tick ([`ControlLoop::tick`])
//!
//! 1. Every received frame goes to the [`Supervisor`] (heartbeats, e-stops, host
//!    arm/disarm/clear, counters of malformed frames). Encoder estimates are kept per
//!    wheel; host mode/teleop commands are taken here.
//! 2. When all three wheels reported a new encoder position, the odometry integrates
//!    them (exact arc).
//! 3. In auto mode and while Running, a new camera frame runs the [`Policy`]; its action
//!    becomes a motion command: in step mode one action = one 0.1 m ground-frame step
//!    closed on odometry (a decision that arrives while a step is under way waits for it
//!    to finish, as in training); in velocity mode it drives in the action's direction.
//! 4. **Decision deadman**: if no fresh decision (policy output in auto, a teleop command
//!    in teleop) arrived within `decision_timeout_us`, the wheels get zero *this tick*
//!    and the motion controller is reset; the supervisor's own setpoint deadman is the
//!    backstop should the caller stop ticking. A step under way counts as fresh (it is
//!    one decision, bounded by the step timeout); the deadman counts from its end.
//! 5. The motion controller's motor velocities go to the supervisor, which emits the
//!    `Set_Input_Vel` frames (or the arming sequence, or stop bursts) into the caller's
//!    fixed-capacity sink.
//! 6. Telemetry: `Fw_Action_Probs` after each decision, and every `status_period_us`
//!    `Fw_Status`, `Fw_Counters`, `Fw_Odometry` (+ `Fw_Model_Info` every tenth period);
//!    an extra `Fw_Status` goes out on the tick a step finishes.
//!
//! Between ticks, [`ControlLoop::on_camera`] takes a camera frame the moment it arrives
//! (the Linux firmware on its monotonic clock): step 3 and, when the decision starts a
//! motion, steps 4–5 run right then and the three `Set_Input_Vel` go out with the
//! decision's `Fw_Action_Probs`; supervision and periodic telemetry stay on the tick.
//!
//! [`ControlLoop::shutdown`] writes zero setpoints and `Set_Axis_State(IDLE)` for every
//! wheel (SIGTERM path).

mod policy;
#[cfg(test)]
mod tests;

use core::fmt;

pub use policy::{ArenaPolicy, CameraFrame, Decision, Policy, model_decision};

use omnidrive_wheel_control::cansimple::{self, AxisState, Message, NodeId};
use omnidrive_wheel_control::geometry::{GeometryError, NUM_WHEELS, RobotGeometry};
use omnidrive_wheel_control::kinematics::{BodyVelocity, Kinematics};
use omnidrive_wheel_control::motion::{
    DiscreteAction, MotionCommand, MotionConfig, MotionController, MotionError, MotionStatus,
};
use omnidrive_wheel_control::odometry::{Odometry, Pose2};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::time::{Clock, Duration, Instant};
use omnidrive_wheel_control::protocol::firmware::{
    self, ActionProbs, FwMessage, Mode, ModelInfo, Status, StatusFlags, TimeSync,
};
use omnidrive_wheel_control::bus_fault::BusFaultKind;
use omnidrive_wheel_control::supervisor::{
    self, FrameBuf, FrameSink, Inbound, MAX_FRAMES_PER_TICK, State, Supervisor, SupervisorConfig,
};

/// Telemetry frames one tick can add after the supervisor's frames (probs, status,
/// counters, odometry, model info, step-finished status).
pub const MAX_TELEMETRY_FRAMES_PER_TICK: usize = 6;
/// Capacity the output sink of [`ControlLoop::tick`] needs.
pub const MAX_OUT_FRAMES_PER_TICK: usize = MAX_FRAMES_PER_TICK + MAX_TELEMETRY_FRAMES_PER_TICK;
/// A sink sized for one tick.
pub type OutFrames = FrameBuf<CanFrame, MAX_OUT_FRAMES_PER_TICK>;
/// `Fw_Model_Info` goes out every this many status periods.
pub const MODEL_INFO_EVERY: u32 = 10;

/// What a policy action means for the wheels in auto mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyMotion {
    /// One action = one 0.1 m ground-frame step, closed on odometry (as in training).
    Step,
    /// One action = drive in its ground direction at this speed (m/s) until the next.
    Velocity {
        /// Speed, m/s.
        speed_mps: f32,
    },
}

/// Everything the loop is built from (validated by [`ControlLoop::new`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlConfig {
    /// Wheel geometry; its node ids are also the supervisor's.
    pub geometry: RobotGeometry,
    /// Speeds, accelerations, step mode.
    pub motion: MotionConfig,
    /// Supervisor timeouts (`nodes` is overwritten with the geometry's node ids).
    pub supervisor: SupervisorConfig,
    /// Step or velocity mode for policy actions.
    pub policy_motion: PolicyMotion,
    /// Mode at start-up.
    pub start_mode: Mode,
    /// Decision deadman: a decision older than this stops the wheels, µs.
    pub decision_timeout_us: u64,
    /// Status telemetry period, µs.
    pub status_period_us: u64,
    /// Reported in `Fw_Model_Info` (none = not sent).
    pub model_info: Option<ModelInfo>,
    /// The loop is clocked by lockstep `Fw_Time_Sync` frames (reported in `Fw_Status`).
    pub lockstep: bool,
}

/// Why a [`ControlConfig`] was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlError {
    /// Bad geometry.
    Geometry(GeometryError),
    /// Bad motion settings.
    Motion(MotionError),
    /// Bad supervisor settings.
    Supervisor(supervisor::ConfigError),
    /// `decision_timeout_us` or `status_period_us` is 0, or the velocity-mode speed is
    /// not a positive finite number.
    BadTiming(&'static str),
}

impl fmt::Display for ControlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControlError::Geometry(e) => write!(f, "robot geometry: {e}"),
            ControlError::Motion(e) => write!(f, "motion: {e}"),
            ControlError::Supervisor(e) => write!(f, "supervisor: {e}"),
            ControlError::BadTiming(what) => write!(f, "{what} must be a positive, finite value"),
        }
    }
}

impl core::error::Error for ControlError {}

/// Loop-level counters (the supervisor keeps its own for frames and setpoints).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopCounters {
    /// Policy decisions taken.
    pub decisions: u32,
    /// Frames the policy refused (does not fit the model, ...).
    pub policy_errors: u32,
    /// Camera frames whose byte count does not match their size.
    pub bad_frames: u32,
    /// Camera frames not run because the loop was not Running in auto mode.
    pub frames_skipped: u32,
    /// Teleop commands received in auto mode (ignored).
    pub teleop_ignored: u32,
    /// Actions out of range (ignored).
    pub bad_actions: u32,
    /// Motion inputs refused by the motion controller.
    pub motion_rejected: u32,
    /// Odometry updates refused (non-finite encoder data).
    pub odometry_errors: u32,
    /// Times the decision deadman stopped the wheels.
    pub decision_deadman_trips: u32,
    /// Telemetry frames that could not be encoded or did not fit the sink.
    pub telemetry_dropped: u32,
    /// Ticks the caller reported as late ([`ControlLoop::note_overrun`]).
    pub overruns: u32,
}

/// The camera part of a tick's input.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickInput<'a> {
    /// Frames received since the last tick, oldest first (may be empty when the caller
    /// feeds them through [`ControlLoop::on_frame`] as they arrive).
    pub frames: &'a [CanFrame],
    /// A new camera frame, if one arrived.
    pub camera: Option<CameraFrame<'a>>,
}

/// What happened in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickReport {
    /// Supervisor state after the tick.
    pub state: State,
    /// Auto or teleop.
    pub mode: Mode,
    /// The decision taken this tick, if a frame was run.
    pub decision: Option<Decision>,
    /// Motion status after the tick.
    pub motion: MotionStatus,
    /// Body velocity commanded this tick (zero when not driving).
    pub body: BodyVelocity,
    /// Motor setpoints handed to the supervisor (rev/s, wheel order).
    pub setpoints: [f32; NUM_WHEELS],
    /// Frames written to the sink.
    pub frames_out: usize,
    /// Frames that did not fit the sink.
    pub frames_dropped: usize,
    /// The last `Fw_Time_Sync` among this tick's input frames.
    pub sync: Option<TimeSync>,
    /// Odometry pose after the tick.
    pub pose: Pose2,
}

/// What [`ControlLoop::on_camera`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraReport {
    /// The decision taken on the frame (`None`: skipped, refused or not Running in auto).
    pub decision: Option<Decision>,
    /// Frames written to the sink (`Set_Input_Vel` ×3 when a motion started, probs).
    pub frames_out: usize,
    /// Frames that did not fit the sink.
    pub frames_dropped: usize,
}

/// The control loop (see the module docs).
#[derive(Debug)]
pub struct ControlLoop<P: Policy> {
    policy: P,
    cfg: ControlConfig,
    kin: Kinematics,
    sup: Supervisor,
    motion: MotionController,
    odom: Odometry,
    mode: Mode,
    /// A command to start on the next tick (teleop, mode change).
    command: Option<MotionCommand>,
    /// A policy command waiting for the current step to finish.
    pending: Option<MotionCommand>,
    decision_at: Option<Instant>,
    deadman_tripped: bool,
    was_running: bool,
    last_tick_at: Option<Instant>,
    next_status_at: Instant,
    status_periods: u32,
    encoder_pos: [f32; NUM_WHEELS],
    encoder_fresh: u8,
    last_odom_at: Option<Instant>,
    odom_seq: u16,
    last_action: Option<u8>,
    last_frame_seq: u64,
    last_inference_us: u32,
    probs_due: Option<[f32; 4]>,
    counters: LoopCounters,
    last_sync: Option<TimeSync>,
}

/// Counts what goes into the caller's sink.
struct Counted<'a, S> {
    sink: &'a mut S,
    sent: usize,
    dropped: usize,
}

impl<S: FrameSink<CanFrame>> FrameSink<CanFrame> for Counted<'_, S> {
    fn push(&mut self, frame: CanFrame) -> Result<(), supervisor::SinkFull> {
        let r = self.sink.push(frame);
        match r {
            Ok(()) => self.sent += 1,
            Err(_) => self.dropped += 1,
        }
        r
    }
}

impl<S: FrameSink<CanFrame>> Counted<'_, S> {
    fn push_fw(&mut self, msg: &FwMessage, counters: &mut LoopCounters) {
        match firmware::encode::<CanFrame>(msg) {
            Ok(f) => {
                if self.push(f).is_err() {
                    counters.telemetry_dropped = counters.telemetry_dropped.saturating_add(1);
                }
            }
            Err(_) => counters.telemetry_dropped = counters.telemetry_dropped.saturating_add(1),
        }
    }
}

fn sat_i16(v: f32) -> i16 {
    if !v.is_finite() {
        return 0;
    }
    libm::roundf(v).clamp(i16::MIN as f32, i16::MAX as f32) as i16
}

impl<P: Policy> ControlLoop<P> {
    /// Builds the loop; every part validates its settings.
    pub fn new(policy: P, mut cfg: ControlConfig) -> Result<Self, ControlError> {
        cfg.geometry.validate().map_err(ControlError::Geometry)?;
        let kin = Kinematics::new(&cfg.geometry).map_err(ControlError::Geometry)?;
        cfg.supervisor.nodes = cfg.geometry.node_ids();
        let sup = Supervisor::new(cfg.supervisor).map_err(ControlError::Supervisor)?;
        let motion = MotionController::new(kin, cfg.motion).map_err(ControlError::Motion)?;
        if cfg.decision_timeout_us == 0 {
            return Err(ControlError::BadTiming("decision_timeout_us"));
        }
        if cfg.status_period_us == 0 {
            return Err(ControlError::BadTiming("status_period_us"));
        }
        if let PolicyMotion::Velocity { speed_mps } = cfg.policy_motion
            && !(speed_mps.is_finite() && speed_mps > 0.0)
        {
            return Err(ControlError::BadTiming("policy velocity speed_mps"));
        }
        Ok(Self {
            policy,
            cfg,
            kin,
            sup,
            motion,
            odom: Odometry::new(Pose2::new(0.0, 0.0, 0.0)),
            mode: cfg.start_mode,
            command: None,
            pending: None,
            decision_at: None,
            deadman_tripped: false,
            was_running: false,
            last_tick_at: None,
            next_status_at: Instant::ZERO,
            status_periods: 0,
            encoder_pos: [0.0; NUM_WHEELS],
            encoder_fresh: 0,
            last_odom_at: None,
            odom_seq: 0,
            last_action: None,
            last_frame_seq: 0,
            last_inference_us: 0,
            probs_due: None,
            counters: LoopCounters::default(),
            last_sync: None,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }
    /// The supervisor (state, counters, node health).
    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }
    /// The motion controller.
    pub fn motion(&self) -> &MotionController {
        &self.motion
    }
    /// The kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }
    /// The odometry pose.
    pub fn pose(&self) -> Pose2 {
        self.odom.pose()
    }
    /// Auto or teleop.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// Loop counters.
    pub fn counters(&self) -> &LoopCounters {
        &self.counters
    }
    /// The policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }
    /// The policy, mutably (e.g. to swap a reloaded model in between ticks).
    pub fn policy_mut(&mut self) -> &mut P {
        &mut self.policy
    }
    /// Sets the `Fw_Model_Info` contents (after a model reload).
    pub fn set_model_info(&mut self, info: Option<ModelInfo>) {
        self.cfg.model_info = info;
    }

    /// Jumps the odometry to `pose` (episode reset in HIL); non-finite poses are refused.
    pub fn reset_odometry(&mut self, pose: Pose2) -> bool {
        let ok = self.odom.reset(pose).is_ok();
        if ok {
            self.encoder_fresh = 0;
            self.last_odom_at = None;
        }
        ok
    }

    /// The caller's tick ran late (counted, reported in `Fw_Counters`).
    pub fn note_overrun(&mut self) {
        self.counters.overruns = self.counters.overruns.saturating_add(1);
    }

    /// Reports a CAN failure (bus-off, a failed write or read): the supervisor latches a
    /// comms fault.
    pub fn on_bus_fault(&mut self, now: Instant, kind: BusFaultKind) {
        self.sup.on_bus_fault(now, kind);
    }

    /// Reports a lockstep clock problem: the supervisor latches Fault(Clock) and the
    /// stop burst goes out on the next tick.
    pub fn on_clock_fault(&mut self, now: Instant, fault: supervisor::ClockFault) {
        self.sup.on_clock_fault(now, fault);
    }

    /// Host e-stop through the API (same as a `Fw_Estop` frame).
    pub fn estop(&mut self, now: Instant) {
        self.sup.estop(now, supervisor::EStopSource::Host);
    }

    /// Feeds one received frame now (instead of, or in addition to, `TickInput::frames`).
    pub fn on_frame(&mut self, now: Instant, frame: &CanFrame) -> Inbound {
        let inbound = self.sup.on_frame(now, frame);
        match inbound {
            Inbound::Encoder { wheel, pos_rev, .. } if wheel < NUM_WHEELS => {
                self.encoder_pos[wheel] = pos_rev;
                self.encoder_fresh |= 1 << wheel;
            }
            Inbound::HostCommand(cmd) => self.host_command(now, cmd),
            Inbound::Sync(t) => self.last_sync = Some(t),
            _ => {}
        }
        inbound
    }

    fn host_command(&mut self, now: Instant, cmd: FwMessage) {
        let teleop = self.mode == Mode::Teleop;
        let command = match cmd {
            FwMessage::SetMode(m) => {
                if m != self.mode {
                    self.mode = m;
                    self.pending = None;
                    self.decision_at = None;
                    self.command = Some(MotionCommand::Stop);
                }
                return;
            }
            FwMessage::TeleopAction(a) if teleop => match DiscreteAction::from_index(a) {
                Ok(DiscreteAction::Stop) => MotionCommand::Stop,
                Ok(act) => MotionCommand::Step(act),
                Err(_) => {
                    self.counters.bad_actions = self.counters.bad_actions.saturating_add(1);
                    return;
                }
            },
            FwMessage::TeleopStep { dx, dy } if teleop => MotionCommand::StepBy { dx, dy },
            FwMessage::TeleopVelocity(v) if teleop => {
                MotionCommand::VelocityBody(BodyVelocity::new(
                    v.vx_mm_s as f32 * 1e-3,
                    v.vy_mm_s as f32 * 1e-3,
                    v.omega_mrad_s as f32 * 1e-3,
                ))
            }
            FwMessage::TeleopAction(_)
            | FwMessage::TeleopStep { .. }
            | FwMessage::TeleopVelocity(_) => {
                self.counters.teleop_ignored = self.counters.teleop_ignored.saturating_add(1);
                return;
            }
            _ => return,
        };
        if self.sup.state() == State::Running {
            self.command = Some(command);
            self.decision_at = Some(now);
        }
    }

    fn run_policy(
        &mut self,
        now: Instant,
        clock: &dyn Clock,
        frame: &CameraFrame<'_>,
    ) -> Option<Decision> {
        if !frame.is_consistent() {
            self.counters.bad_frames = self.counters.bad_frames.saturating_add(1);
            return None;
        }
        if self.mode != Mode::Auto || self.sup.state() != State::Running {
            self.counters.frames_skipped = self.counters.frames_skipped.saturating_add(1);
            return None;
        }
        let d = match self.policy.decide(clock, frame) {
            Ok(d) => d,
            Err(_) => {
                self.counters.policy_errors = self.counters.policy_errors.saturating_add(1);
                return None;
            }
        };
        self.counters.decisions = self.counters.decisions.saturating_add(1);
        self.last_frame_seq = frame.sequence;
        self.last_inference_us = d.inference_us;
        self.probs_due = Some(d.probs);
        let act = match DiscreteAction::from_index(d.action) {
            Ok(a) => a,
            Err(_) => {
                self.counters.bad_actions = self.counters.bad_actions.saturating_add(1);
                return Some(d);
            }
        };
        self.last_action = Some(act.index());
        self.decision_at = Some(now);
        let cmd = match (act, self.cfg.policy_motion) {
            (DiscreteAction::Stop, _) => MotionCommand::Stop,
            (a, PolicyMotion::Step) => MotionCommand::Step(a),
            (a, PolicyMotion::Velocity { speed_mps }) => {
                MotionCommand::VelocityGround(a.ground_velocity(speed_mps))
            }
        };
        match self.cfg.policy_motion {
            PolicyMotion::Step => self.pending = Some(cmd),
            PolicyMotion::Velocity { .. } => self.command = Some(cmd),
        }
        Some(d)
    }

    fn update_odometry(&mut self, now: Instant) {
        if self.encoder_fresh != (1 << NUM_WHEELS) - 1 {
            return;
        }
        self.encoder_fresh = 0;
        let dt = self
            .last_odom_at
            .map_or(0.0, |t| (now - t).as_secs_f32());
        self.last_odom_at = Some(now);
        if self
            .odom
            .update_from_positions(&self.kin, self.encoder_pos, dt)
            .is_err()
        {
            self.counters.odometry_errors = self.counters.odometry_errors.saturating_add(1);
        }
    }

    /// One control tick (see the module docs) at `clock.now()`, read once; the policy
    /// times its decision on the same clock (lockstep passes its virtual time, an
    /// [`Instant`]: a stopped clock, so the decision takes 0 µs and runs repeat bit for
    /// bit). `out` needs room for [`MAX_OUT_FRAMES_PER_TICK`] frames; frames that do not
    /// fit are counted in the report (a pending stop burst is retried by the supervisor).
    pub fn tick<S: FrameSink<CanFrame>>(
        &mut self,
        clock: &dyn Clock,
        input: TickInput<'_>,
        out: &mut S,
    ) -> TickReport {
        let now = clock.now();
        self.last_sync = None;
        for f in input.frames {
            self.on_frame(now, f);
        }
        let dt = self
            .last_tick_at
            .map_or(0.0, |t| (now - t).as_secs_f32());
        self.last_tick_at = Some(now);
        self.update_odometry(now);

        let running = self.note_running();

        let decision = input.camera.and_then(|c| self.run_policy(now, clock, &c));

        let before = self.motion.status();
        let (body, setpoints) = self.drive(now, dt, running);
        let step_finished_now = !before.step_finished() && self.motion.status().step_finished();

        let mut em = Counted {
            sink: out,
            sent: 0,
            dropped: 0,
        };
        // Sent/dropped are counted by `em`; a SinkFull result is already in `dropped`.
        let _ = self.sup.tick(now, &mut em);
        self.telemetry(now, step_finished_now, &mut em);

        TickReport {
            state: self.sup.state(),
            mode: self.mode,
            decision,
            motion: self.motion.status(),
            body,
            setpoints,
            frames_out: em.sent,
            frames_dropped: em.dropped,
            sync: self.last_sync,
            pose: self.odom.pose(),
        }
    }

    /// Whether the supervisor is Running; on the first call that finds it Running after
    /// it was not (a fresh start after arming) drops any stale command: a new decision
    /// is needed.
    fn note_running(&mut self) -> bool {
        let running = self.sup.state() == State::Running;
        if running && !self.was_running {
            self.motion.reset();
            self.pending = None;
            self.command = None;
            self.decision_at = None;
            self.deadman_tripped = false;
        }
        self.was_running = running;
        running
    }

    /// Steps the motion controller by `dt` seconds at `now` and hands its motor
    /// velocities to the supervisor, with the decision deadman in between (module docs,
    /// steps 4 and 5). Returns the body velocity and setpoints commanded.
    fn drive(&mut self, now: Instant, dt: f32, running: bool) -> (BodyVelocity, [f32; NUM_WHEELS]) {
        let mut body = BodyVelocity::ZERO;
        let mut setpoints = [0.0f32; NUM_WHEELS];
        if running {
            let fresh = self
                .decision_at
                .is_some_and(|t| now - t <= Duration::from_micros(self.cfg.decision_timeout_us));
            if fresh {
                self.deadman_tripped = false;
                let mut command = self.command.take();
                if command.is_none()
                    && !matches!(self.motion.status(), MotionStatus::Stepping { .. })
                {
                    command = self.pending.take();
                }
                let m = self.motion.update(dt, self.odom.pose(), command);
                if m.rejected.is_some() {
                    self.counters.motion_rejected = self.counters.motion_rejected.saturating_add(1);
                }
                body = m.body;
                setpoints = m.motor.0;
                if matches!(m.status, MotionStatus::Stepping { .. }) {
                    // A step is one decision: it stays fresh until the step ends (bounded
                    // by the motion controller's step timeout); the deadman counts from there.
                    self.decision_at = Some(now);
                }
            } else {
                if !self.deadman_tripped && self.decision_at.is_some() {
                    self.counters.decision_deadman_trips =
                        self.counters.decision_deadman_trips.saturating_add(1);
                }
                self.deadman_tripped = self.decision_at.is_some();
                self.motion.reset();
                self.pending = None;
                self.command = None;
            }
            // A refusal (non-finite, too fast) makes the supervisor send zero this tick.
            let _ = self.sup.set_wheel_setpoints(now, setpoints);
        } else {
            self.motion.reset();
            self.pending = None;
            self.command = None;
        }
        (body, setpoints)
    }

    /// Event-driven decision: runs the policy on `camera` the moment it arrives,
    /// between ticks, and when the decision starts a motion now (velocity mode; step
    /// mode with no step under way) steps the motion controller and writes the three
    /// `Set_Input_Vel` and the decision's `Fw_Action_Probs` into `out`, so the wheels
    /// get it in the same wake-up instead of on the next tick. Supervision, heartbeats
    /// and telemetry stay on [`ControlLoop::tick`]; a decision that has to wait (a step
    /// under way) is taken by the tick that finds the step finished, as in
    /// [`ControlLoop::tick`]. Outside Running in auto mode the frame is counted as
    /// skipped, as a tick would. `out` needs room for [`MAX_OUT_FRAMES_PER_TICK`]. Time
    /// as in [`ControlLoop::tick`]: `clock.now()` read once, the policy timed on `clock`.
    pub fn on_camera<S: FrameSink<CanFrame>>(
        &mut self,
        clock: &dyn Clock,
        camera: CameraFrame<'_>,
        out: &mut S,
    ) -> CameraReport {
        let now = clock.now();
        let mut em = Counted {
            sink: out,
            sent: 0,
            dropped: 0,
        };
        let running = self.note_running();
        let decision = self.run_policy(now, clock, &camera);
        let starts_now = decision.is_some()
            && (self.command.is_some()
                || (self.pending.is_some()
                    && !matches!(self.motion.status(), MotionStatus::Stepping { .. })));
        if starts_now && running {
            let dt = self
                .last_tick_at
                .map_or(0.0, |t| (now - t).as_secs_f32());
            self.last_tick_at = Some(now);
            self.drive(now, dt, true);
            let _ = self.sup.setpoints_now(now, &mut em);
        }
        if decision.is_some() {
            let mut c = self.counters;
            if let Some(p) = self.probs_due.take() {
                match ActionProbs::from_probs(p) {
                    Ok(q) => em.push_fw(&FwMessage::ActionProbs(q), &mut c),
                    Err(_) => c.telemetry_dropped = c.telemetry_dropped.saturating_add(1),
                }
            }
            self.counters = c;
        }
        CameraReport {
            decision,
            frames_out: em.sent,
            frames_dropped: em.dropped,
        }
    }

    fn status_message(&self) -> FwMessage {
        let state = self.sup.state();
        FwMessage::Status(Status {
            state: state.wire_state(),
            mode: self.mode,
            flags: StatusFlags {
                watchdog_unchecked: !self.cfg.supervisor.require_odrive_watchdog,
                lockstep: self.cfg.lockstep,
            },
            last_action: self.last_action,
            fault: state.fault_code(),
            frame_seq: self.last_frame_seq as u16,
            inference_us: self.last_inference_us.min(u16::MAX as u32) as u16,
        })
    }

    fn telemetry<S: FrameSink<CanFrame>>(
        &mut self,
        now: Instant,
        step_finished: bool,
        em: &mut Counted<'_, S>,
    ) {
        let mut c = self.counters;
        if let Some(p) = self.probs_due.take() {
            match ActionProbs::from_probs(p) {
                Ok(q) => em.push_fw(&FwMessage::ActionProbs(q), &mut c),
                Err(_) => c.telemetry_dropped = c.telemetry_dropped.saturating_add(1),
            }
        }
        if now >= self.next_status_at {
            self.next_status_at = now + Duration::from_micros(self.cfg.status_period_us);
            em.push_fw(&self.status_message(), &mut c);
            let overruns = c.overruns.min(u16::MAX as u32) as u16;
            em.push_fw(
                &FwMessage::Counters(
                    self.sup
                        .counters_message(overruns, c.decision_deadman_trips),
                ),
                &mut c,
            );
            let pose = self.odom.pose();
            self.odom_seq = self.odom_seq.wrapping_add(1);
            em.push_fw(
                &FwMessage::Odometry(firmware::Odometry {
                    x_mm: sat_i16(pose.x * 1e3),
                    y_mm: sat_i16(pose.y * 1e3),
                    yaw_e4: sat_i16(pose.yaw * 1e4),
                    seq: self.odom_seq,
                }),
                &mut c,
            );
            if self.status_periods.is_multiple_of(MODEL_INFO_EVERY)
                && let Some(info) = self.cfg.model_info
            {
                em.push_fw(&FwMessage::ModelInfo(info), &mut c);
            }
            self.status_periods = self.status_periods.wrapping_add(1);
        } else if step_finished {
            em.push_fw(&self.status_message(), &mut c);
        }
        self.counters = c;
    }

    /// The SIGTERM path: disarms and writes `Set_Input_Vel(0, 0)` then
    /// `Set_Axis_State(IDLE)` for every wheel into `out` (6 frames). Returns the number
    /// written.
    pub fn shutdown<S: FrameSink<CanFrame>>(&mut self, now: Instant, out: &mut S) -> usize {
        self.sup.disarm(now);
        self.motion.reset();
        self.pending = None;
        self.command = None;
        let nodes = self.cfg.geometry.node_ids();
        let mut n = 0;
        for msg in [
            Message::SetInputVel {
                vel: 0.0,
                torque_ff: 0.0,
            },
            Message::SetAxisState(AxisState::IDLE),
        ] {
            for id in nodes {
                let Some(node) = NodeId::new(id) else {
                    continue;
                };
                if let Ok(f) = cansimple::encode::<CanFrame>(node, &msg)
                    && out.push(f).is_ok()
                {
                    n += 1;
                }
            }
        }
        n
    }
}
