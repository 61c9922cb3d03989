//! Motion control: actions → limited body velocity → wheel setpoints, closed on odometry.
//!
//! [`MotionController`] is a pure state machine: each control tick the caller passes the tick
//! length `dt`, the odometry pose and (optionally) a new [`MotionCommand`], and gets back the
//! three motor setpoints to send. No clock, no I/O, no allocation.
//!
//! Per tick: desired ground velocity (step profile or velocity command) → body frame (rotate by
//! −yaw) → heading hold (ω) → speed clamp ([`clamp_body_speed`]) → slew limit → inverse
//! kinematics → per-wheel desaturation. The slew limiter remembers what was really sent
//! (after desaturation), so the acceleration bound holds on the wheels' actual command.
//!
//! **Step mode.** At the start of a step the target is fixed in the ground frame:
//! `base + displacement`, where `base` is the previous step's target if that step finished
//! (so 251 steps stay on robotics-rl-srl's 0.1 m grid instead of accumulating the tolerance),
//! and the current pose otherwise. Each tick the remaining error `e = target − position` is
//! driven toward zero along its own direction at speed `min(v_max, √(2·0.8·a·|e|), k·|e|)`:
//! the first term is the cruise speed, the second the braking curve of a trapezoid (with 20 %
//! margin so the slew-limited robot can follow it), the third a linear tail that lands without
//! chattering; ramp-up comes from the slew limit. Closing on the measured pose (not on time)
//! means wheel slip or lag lengthens the step instead of leaving it short.
//! The step reports [`MotionStatus::StepDone`] once `|e| ≤ position_tolerance_m`,
//! [`MotionStatus::StepTimedOut`] after `step_timeout_s`, and [`MotionStatus::StepStalled`]
//! when `|e|` has not shrunk by `stall_min_progress_m` within `stall_window_s`; in all three
//! cases the robot then ramps to zero and the status stays until the next command. A step whose
//! target lies outside [`MotionConfig::arena`] is refused up front ([`MotionStatus::StepBumped`],
//! the robot stays), as robotics-rl-srl does.
//!
//! **Velocity mode** holds a commanded velocity (ground or body frame) until replaced.
//!
//! **Bad input.** A non-finite pose or a bad `dt` means the loop cannot be closed: the output
//! is zero *immediately* (no ramp), the controller goes idle and [`MotionOutput::rejected`]
//! says why. An invalid command (non-finite, step out of range) is not executed: the
//! controller ramps to zero as for [`MotionCommand::Stop`] and flags it the same way.

mod action;
mod config;

use core::fmt;

pub use action::{
    DiscreteAction, MAX_CONTINUOUS_STEP, MotionCommand, N_DISCRETE_ACTIONS, RL_CONTROL_FREQ_HZ,
    STEP_DISTANCE, UnknownAction,
};
pub use config::{ArenaBounds, ConfigError, MotionConfig};

use crate::geometry::NUM_WHEELS;
use crate::kinematics::{BodyVelocity, GroundVelocity, Kinematics, MotorVelocities};
use crate::limits::{LimitError, SlewLimiter, clamp_body_speed, desaturate};
use crate::odometry::{Pose2, wrap_angle};

/// Fraction of the acceleration bound the braking curve plans with (the rest is margin for
/// the discrete-time slew limiter).
const BRAKING_FRACTION: f32 = 0.8;

/// One wheel's setpoint as it goes on the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelSetpoint {
    /// ODrive node id.
    pub node_id: u8,
    /// `Set_Input_Vel` velocity, motor rev/s.
    pub velocity_rev_s: f32,
}

/// What the controller is doing (persistent until the next command).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionStatus {
    /// Nothing commanded (start, after `Stop`, after a rejected input): ramping to / at zero.
    Idle,
    /// A step is under way.
    Stepping {
        /// Distance still to go, m.
        remaining_m: f32,
    },
    /// The last step reached its target.
    StepDone {
        /// Distance to the target when it was declared done, m.
        error_m: f32,
    },
    /// The last step did not finish within `step_timeout_s`.
    StepTimedOut {
        /// Distance still to go when it was abandoned, m.
        remaining_m: f32,
    },
    /// The last step made no progress for `stall_window_s` (blocked wheel, obstacle).
    StepStalled {
        /// Distance still to go when it was abandoned, m.
        remaining_m: f32,
    },
    /// The last step was refused because its target lies outside the arena
    /// ([`MotionConfig::arena`]); the robot stays, as robotics-rl-srl's "bump".
    StepBumped {
        /// The refused ground-frame target x, m.
        target_x: f32,
        /// The refused ground-frame target y, m.
        target_y: f32,
    },
    /// Holding a commanded velocity.
    Velocity,
}

impl MotionStatus {
    /// A step has ended (done, bumped, timed out or stalled): time for the next action.
    pub fn step_finished(&self) -> bool {
        matches!(
            self,
            Self::StepDone { .. }
                | Self::StepBumped { .. }
                | Self::StepTimedOut { .. }
                | Self::StepStalled { .. }
        )
    }
}

/// Why an input was not used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionError {
    /// The odometry pose is NaN/infinite.
    NonFinitePose,
    /// `dt` is NaN, infinite or negative.
    BadDt(f32),
    /// A command contains NaN/infinite values.
    NonFiniteCommand,
    /// A continuous step with |dx| or |dy| above [`MAX_CONTINUOUS_STEP`].
    StepOutOfRange {
        /// Requested x displacement, m.
        dx: f32,
        /// Requested y displacement, m.
        dy: f32,
    },
    /// A limit stage refused its input (cannot happen with validated config and finite input;
    /// kept so that no path needs a panic).
    Limit(LimitError),
    /// The configuration is invalid.
    Config(ConfigError),
}

impl fmt::Display for MotionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinitePose => {
                f.write_str("odometry pose is NaN or infinite; wheels stopped, reset odometry")
            }
            Self::BadDt(dt) => write!(
                f,
                "control tick dt = {dt} s must be finite and >= 0; wheels stopped"
            ),
            Self::NonFiniteCommand => {
                f.write_str("motion command contains NaN or infinity; ignored, stopping")
            }
            Self::StepOutOfRange { dx, dy } => write!(
                f,
                "continuous step ({dx}, {dy}) m is outside [-{MAX_CONTINUOUS_STEP}, {MAX_CONTINUOUS_STEP}] per axis; ignored, stopping"
            ),
            Self::Limit(e) => write!(f, "limit stage: {e}"),
            Self::Config(e) => write!(f, "{e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MotionError {}

/// One tick's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionOutput {
    /// The body velocity the setpoints realise (after every limit), m/s, rad/s.
    pub body: BodyVelocity,
    /// Motor velocities in wheel order, rev/s.
    pub motor: MotorVelocities,
    /// The same with node ids: send one `Set_Input_Vel` per entry.
    pub setpoints: [WheelSetpoint; NUM_WHEELS],
    /// Mode / step progress.
    pub status: MotionStatus,
    /// Desaturation factor applied this tick, (0, 1].
    pub desaturation_scale: f32,
    /// Set when this tick's pose, dt or command was refused.
    pub rejected: Option<MotionError>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    /// Ramp to zero; `status` says why.
    Halt,
    Step(StepState),
    VelocityGround(GroundVelocity),
    VelocityBody(BodyVelocity),
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct StepState {
    target_x: f32,
    target_y: f32,
    elapsed_s: f32,
    best_remaining_m: f32,
    since_progress_s: f32,
}

/// The motion state machine (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionController {
    kin: Kinematics,
    config: MotionConfig,
    slew: SlewLimiter,
    mode: Mode,
    status: MotionStatus,
    /// Target of the last step that finished with `StepDone`, the base of the next step.
    last_done_target: Option<(f32, f32)>,
}

impl MotionController {
    /// A controller at rest.
    pub fn new(kin: Kinematics, config: MotionConfig) -> Result<Self, MotionError> {
        config.validate().map_err(MotionError::Config)?;
        let slew = SlewLimiter::new(config.slew_limits()).map_err(MotionError::Limit)?;
        Ok(Self {
            kin,
            config,
            slew,
            mode: Mode::Halt,
            status: MotionStatus::Idle,
            last_done_target: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MotionConfig {
        &self.config
    }
    /// The kinematics.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }
    /// The current status (as in the last output).
    pub fn status(&self) -> MotionStatus {
        self.status
    }
    /// The ground-frame target of the step under way, if any.
    pub fn step_target(&self) -> Option<(f32, f32)> {
        match self.mode {
            Mode::Step(s) => Some((s.target_x, s.target_y)),
            _ => None,
        }
    }

    /// Forget everything and stand still *now* (the wheels were stopped by someone else, e.g.
    /// the supervisor disarmed or the odometry was reset). The next command starts from rest.
    pub fn reset(&mut self) {
        self.slew.set_last(BodyVelocity::ZERO);
        self.mode = Mode::Halt;
        self.status = MotionStatus::Idle;
        self.last_done_target = None;
    }

    /// One control tick.
    pub fn update(&mut self, dt: f32, pose: Pose2, command: Option<MotionCommand>) -> MotionOutput {
        if !(dt.is_finite() && dt >= 0.0) {
            return self.emergency_zero(MotionError::BadDt(dt));
        }
        if !pose.is_finite() {
            return self.emergency_zero(MotionError::NonFinitePose);
        }
        let mut rejected = None;
        if let Some(cmd) = command
            && let Err(e) = self.start(cmd, pose)
        {
            rejected = Some(e);
            self.mode = Mode::Halt;
            self.status = MotionStatus::Idle;
            self.last_done_target = None;
        }
        let desired = self.desired_body_velocity(dt, pose);
        let mut out = match self.limit_and_map(desired, dt) {
            Ok(out) => out,
            Err(e) => return self.emergency_zero(e),
        };
        out.rejected = rejected;
        out
    }

    fn start(&mut self, cmd: MotionCommand, pose: Pose2) -> Result<(), MotionError> {
        let (dx, dy) = match cmd {
            MotionCommand::Step(a) => a.ground_displacement(),
            MotionCommand::StepBy { dx, dy } => {
                if !dx.is_finite() || !dy.is_finite() {
                    return Err(MotionError::NonFiniteCommand);
                }
                let lim = MAX_CONTINUOUS_STEP * (1.0 + 1e-6);
                if libm::fabsf(dx) > lim || libm::fabsf(dy) > lim {
                    return Err(MotionError::StepOutOfRange { dx, dy });
                }
                (dx, dy)
            }
            MotionCommand::VelocityGround(v) => {
                if !v.is_finite() {
                    return Err(MotionError::NonFiniteCommand);
                }
                self.mode = Mode::VelocityGround(v);
                self.status = MotionStatus::Velocity;
                self.last_done_target = None;
                return Ok(());
            }
            MotionCommand::VelocityBody(v) => {
                if !v.is_finite() {
                    return Err(MotionError::NonFiniteCommand);
                }
                self.mode = Mode::VelocityBody(v);
                self.status = MotionStatus::Velocity;
                self.last_done_target = None;
                return Ok(());
            }
            MotionCommand::Stop => {
                self.mode = Mode::Halt;
                self.status = MotionStatus::Idle;
                self.last_done_target = None;
                return Ok(());
            }
        };
        // Set only by StepDone, kept by StepBumped, cleared by everything else.
        let (bx, by) = self.last_done_target.unwrap_or((pose.x, pose.y));
        let (tx, ty) = (bx + dx, by + dy);
        let moves = dx != 0.0 || dy != 0.0;
        if moves && self.config.enforce_arena && !self.config.arena.contains(tx, ty) {
            // robotics-rl-srl refuses a move that would leave the box: the robot stays and the
            // step counts as a bump. The grid base is unchanged (the robot did not move).
            self.mode = Mode::Halt;
            self.status = MotionStatus::StepBumped {
                target_x: tx,
                target_y: ty,
            };
            return Ok(());
        }
        self.last_done_target = None;
        let remaining = libm::hypotf(tx - pose.x, ty - pose.y);
        self.mode = Mode::Step(StepState {
            target_x: tx,
            target_y: ty,
            elapsed_s: 0.0,
            best_remaining_m: remaining,
            since_progress_s: 0.0,
        });
        self.status = MotionStatus::Stepping {
            remaining_m: remaining,
        };
        Ok(())
    }

    fn heading_rate(&self, pose: Pose2) -> f32 {
        if !self.config.hold_heading {
            return 0.0;
        }
        let err = wrap_angle(self.config.heading_rad - pose.yaw);
        (self.config.heading_gain * err)
            .clamp(-self.config.max_omega_radps, self.config.max_omega_radps)
    }

    /// The unlimited body velocity the current mode wants this tick (advances step state).
    fn desired_body_velocity(&mut self, dt: f32, pose: Pose2) -> BodyVelocity {
        match self.mode {
            Mode::Halt => BodyVelocity::ZERO,
            Mode::VelocityBody(v) => v,
            Mode::VelocityGround(v) => {
                let mut b = v.to_body(pose.yaw);
                if v.omega == 0.0 {
                    b.omega = self.heading_rate(pose);
                }
                b
            }
            Mode::Step(mut s) => {
                let (ex, ey) = (s.target_x - pose.x, s.target_y - pose.y);
                let d = libm::hypotf(ex, ey);
                s.elapsed_s += dt;
                if d < s.best_remaining_m - self.config.stall_min_progress_m {
                    s.best_remaining_m = d;
                    s.since_progress_s = 0.0;
                } else {
                    s.since_progress_s += dt;
                }
                if d <= self.config.position_tolerance_m {
                    self.finish(
                        MotionStatus::StepDone { error_m: d },
                        Some((s.target_x, s.target_y)),
                    );
                    return BodyVelocity::ZERO;
                }
                if s.elapsed_s > self.config.step_timeout_s {
                    self.finish(MotionStatus::StepTimedOut { remaining_m: d }, None);
                    return BodyVelocity::ZERO;
                }
                if s.since_progress_s > self.config.stall_window_s {
                    self.finish(MotionStatus::StepStalled { remaining_m: d }, None);
                    return BodyVelocity::ZERO;
                }
                self.mode = Mode::Step(s);
                self.status = MotionStatus::Stepping { remaining_m: d };
                let c = &self.config;
                let braking = libm::sqrtf(2.0 * BRAKING_FRACTION * c.max_linear_accel_mps2 * d);
                let speed = c.max_speed_mps.min(braking).min(c.position_gain * d);
                let k = speed / d; // d > tolerance > 0
                let g = GroundVelocity::new(ex * k, ey * k, 0.0);
                let mut b = g.to_body(pose.yaw);
                b.omega = self.heading_rate(pose);
                b
            }
        }
    }

    fn finish(&mut self, status: MotionStatus, done_target: Option<(f32, f32)>) {
        self.mode = Mode::Halt;
        self.status = status;
        self.last_done_target = done_target;
    }

    fn limit_and_map(
        &mut self,
        desired: BodyVelocity,
        dt: f32,
    ) -> Result<MotionOutput, MotionError> {
        let c = &self.config;
        let clamped = clamp_body_speed(desired, c.max_speed_mps, c.max_omega_radps)
            .map_err(|_| MotionError::NonFiniteCommand)?;
        let slewed = self.slew.step(clamped, dt).map_err(MotionError::Limit)?;
        let motor = self.kin.motor_velocities(slewed);
        let d = desaturate(motor, c.max_motor_rev_s).map_err(MotionError::Limit)?;
        let body = BodyVelocity::new(
            slewed.vx * d.scale,
            slewed.vy * d.scale,
            slewed.omega * d.scale,
        );
        self.slew.set_last(body);
        Ok(self.output(body, d.motor, d.scale, None))
    }

    fn emergency_zero(&mut self, why: MotionError) -> MotionOutput {
        self.reset();
        self.output(BodyVelocity::ZERO, MotorVelocities::ZERO, 1.0, Some(why))
    }

    fn output(
        &self,
        body: BodyVelocity,
        motor: MotorVelocities,
        scale: f32,
        rejected: Option<MotionError>,
    ) -> MotionOutput {
        let ids = self.kin.node_ids();
        MotionOutput {
            body,
            motor,
            setpoints: core::array::from_fn(|i| WheelSetpoint {
                node_id: ids[i],
                velocity_rev_s: motor.0[i],
            }),
            status: self.status,
            desaturation_scale: scale,
            rejected,
        }
    }
}

#[cfg(test)]
mod tests;
