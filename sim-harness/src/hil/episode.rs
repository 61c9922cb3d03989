//! One task episode through the firmware, in agent steps as in training.
//!
//! An episode starts with a **reset drive**: the firmware's odometry starts where the
//! robot was switched on, and no CAN message moves it, so — as on the real robot — the
//! robot *drives* (teleop velocity, closed on the simulator's ground truth) to the
//! episode's start pose. Then each agent step:
//!
//! 1. the policy decides: [`Driver::Oracle`] asks the task's oracle teacher and sends the
//!    action as `Fw_Teleop_Action` (firmware in teleop mode: the same step motion,
//!    supervisor and frames as a model decision); [`Driver::Camera`] renders the camera
//!    frame and hands it to the firmware, whose model decides (auto mode);
//! 2. the firmware executes the 0.1 m step over several control ticks;
//! 3. the step ends when the firmware's setpoints went to zero after moving (or it never
//!    moved within 6 ticks of its decision: a refused move = a bump, no move at all = an
//!    idle step), and the task's reward is computed at the robot's true pose with the
//!    simulator's own [`Env`].
//!
//! Every tick also checks the firmware's output: three `Set_Input_Vel`, whose forward
//! kinematics equal the commanded body velocity (in-process, against the tick report)
//! and point along the step's ground direction (any firmware).

use omnidrive_firmware::transport::Transport;
use omnidrive_wheel_control::geometry::NUM_WHEELS;
use omnidrive_wheel_control::kinematics::{BodyVelocity, MotorVelocities};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, FwState, Mode, TeleopVelocity};
use omnidrive_wheel_control::protocol::ids;
use omnidrive_wheel_control::supervisor::State;

use super::camera_link::CameraLink;
use super::failure::{HilError, HilResult};
use super::sim::{FirmwareSide, HilSim, TickSeen};
use crate::arena::{self, Action, Point2};
use crate::env::Env;
use crate::env_scene::scene_of;
use crate::render::{Image, Renderer};
use crate::rng::SimRng;
use crate::teacher::{Oracle, Selection, Teacher, select};
use crate::world::Pose;

/// Who chooses the actions.
pub enum Driver<'a> {
    /// The task's oracle teacher, through the firmware's teleop path.
    Oracle {
        /// Greedy or sampled.
        selection: Selection,
    },
    /// The firmware's own model on rendered camera frames.
    Camera {
        /// Where frames go.
        link: &'a mut dyn CameraLink,
        /// The camera renderer.
        renderer: &'a mut Renderer,
        /// Image buffer the renderer draws into.
        frame: &'a mut Image,
    },
}

/// Limits of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeOptions {
    /// Agent steps (None = the task's episode length, 251).
    pub max_steps: Option<u32>,
    /// Ticks one agent step may take before it counts as timed out.
    pub step_timeout_ticks: u32,
    /// Ticks the reset drive may take.
    pub reset_timeout_ticks: u32,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self { max_steps: None, step_timeout_ticks: 400, reset_timeout_ticks: 3000 }
    }
}

/// Per-tick checks of the firmware's output, accumulated over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TickChecks {
    /// Ticks checked while Running.
    pub running_ticks: u64,
    /// Running ticks that carried exactly one `Set_Input_Vel` per wheel.
    pub three_setpoint_ticks: u64,
    /// Largest |FK(setpoints) − commanded body velocity| (m/s or rad/s), in-process only.
    pub max_fk_error: f32,
    /// Ticks compared against a tick report.
    pub fk_compared: u64,
    /// Largest lateral/forward ratio of the FK ground velocity while stepping.
    pub max_direction_error: f32,
    /// Largest real time of one tick (sim + firmware), µs.
    pub max_tick_wall_us: u64,
    /// Sum of tick real time, µs.
    pub total_tick_wall_us: u64,
    /// Ticks.
    pub ticks: u64,
}

impl TickChecks {
    /// Folds one tick in; `step_dir` is the ground direction of the step under way.
    pub fn observe<T: Transport>(&mut self, sim: &HilSim<T>, seen: &TickSeen, running: bool, step_dir: Option<Point2>) {
        self.ticks += 1;
        self.max_tick_wall_us = self.max_tick_wall_us.max(seen.wall_us);
        self.total_tick_wall_us += seen.wall_us;
        if !running {
            return;
        }
        self.running_ticks += 1;
        let Some(sp) = all_setpoints(seen) else { return };
        if seen.vel_frames == NUM_WHEELS as u32 {
            self.three_setpoint_ticks += 1;
        }
        let body = sim.plant.kinematics().body_from_motor(MotorVelocities(sp));
        if let Some(r) = seen.report {
            let e = (body.vx - r.body.vx).abs().max((body.vy - r.body.vy).abs()).max((body.omega - r.body.omega).abs());
            self.max_fk_error = self.max_fk_error.max(e);
            self.fk_compared += 1;
        }
        if let Some(d) = step_dir {
            let yaw = sim.plant.pose().yaw;
            let g = body_to_ground(body, yaw);
            let speed = g.0.hypot(g.1);
            if speed > 0.02 {
                let along = g.0 * d.x as f32 + g.1 * d.y as f32;
                let lateral = (g.0 * d.y as f32 - g.1 * d.x as f32).abs();
                let err = if along > 0.0 { lateral / along } else { f32::INFINITY };
                self.max_direction_error = self.max_direction_error.max(err);
            }
        }
    }

    /// Mean real time per tick, µs.
    pub fn mean_tick_wall_us(&self) -> f64 {
        if self.ticks == 0 { 0.0 } else { self.total_tick_wall_us as f64 / self.ticks as f64 }
    }
}

fn body_to_ground(b: BodyVelocity, yaw: f32) -> (f32, f32) {
    let (s, c) = yaw.sin_cos();
    (c * b.vx - s * b.vy, s * b.vx + c * b.vy)
}

/// The tick's three setpoints, if all arrived.
pub fn all_setpoints(seen: &TickSeen) -> Option<[f32; NUM_WHEELS]> {
    let s = seen.setpoints;
    Some([s[0]?, s[1]?, s[2]?])
}

/// Whether the firmware is Running after `seen` (tick report in-process, else the last
/// `Fw_Status` on the bus).
pub fn is_running<T>(sim: &HilSim<T>, seen: &TickSeen) -> bool {
    match seen.report {
        Some(r) => r.state == State::Running,
        None => sim.last_status.is_some_and(|s| s.state == FwState::Running),
    }
}

/// Ticks (short waits) until the firmware answers with its first `Fw_Status`: an
/// external firmware may still be verifying its model, and a command sent before it
/// listens is lost (its arming timeout would then run out on queued syncs).
pub fn wait_for_firmware<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, max_ticks: u32) -> HilResult<()> {
    for _ in 0..max_ticks {
        let seen = sim.tick(fw)?;
        if seen.report.is_some() || sim.last_status.is_some() {
            return Ok(());
        }
    }
    Err(HilError::ArmFailed { ticks: max_ticks, state: "no Fw_Status from the firmware".into() })
}

/// Arms the firmware (`Fw_Arm`) and ticks until it runs.
pub fn arm<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, max_ticks: u32) -> HilResult<u32> {
    wait_for_firmware(sim, fw, max_ticks * 10)?;
    sim.send_fw(&FwMessage::Arm)?;
    let mut last = String::from("unknown");
    for k in 1..=max_ticks {
        if k % 25 == 0 {
            // The first Fw_Arm may have gone out before an external firmware was listening.
            sim.send_fw(&FwMessage::Arm)?;
        }
        let seen = sim.tick(fw)?;
        if is_running(sim, &seen) && sim.nodes.all_closed_loop() {
            return Ok(k);
        }
        last = match seen.report {
            Some(r) => format!("{:?}", r.state),
            None => format!("{:?}", sim.last_status.map(|s| s.state)),
        };
    }
    Err(HilError::ArmFailed { ticks: max_ticks, state: last })
}

/// One tick of teleop velocity toward `target` (ground frame, P-control, ≤ 0.2 m/s, heading
/// hold); returns the distance left.
fn reset_command<T: Transport>(sim: &mut HilSim<T>, target: Point2) -> HilResult<f64> {
    let p = sim.plant.pose();
    let (ex, ey) = (target.x - f64::from(p.x), target.y - f64::from(p.y));
    let dist = ex.hypot(ey);
    let speed = (4.0 * dist).min(0.2);
    let (gx, gy) = if dist > 1e-9 { (ex / dist * speed, ey / dist * speed) } else { (0.0, 0.0) };
    let (s, c) = (f64::from(p.yaw)).sin_cos();
    let (bx, by) = (c * gx + s * gy, -s * gx + c * gy);
    let mm = |v: f64| (v * 1e3).round().clamp(-32_000.0, 32_000.0) as i16;
    sim.send_fw(&FwMessage::TeleopVelocity(TeleopVelocity {
        vx_mm_s: mm(bx),
        vy_mm_s: mm(by),
        omega_mrad_s: mm(-2.0 * f64::from(p.yaw)),
    }))?;
    Ok(dist)
}

/// Drives the robot to `target` (see the module docs); the firmware ends in teleop mode.
pub fn reset_drive<T: Transport>(
    sim: &mut HilSim<T>,
    fw: &mut dyn FirmwareSide,
    target: Point2,
    max_ticks: u32,
    checks: &mut TickChecks,
) -> HilResult<u32> {
    sim.send_fw(&FwMessage::SetMode(Mode::Teleop))?;
    let mut k = 0;
    loop {
        let dist = reset_command(sim, target)?;
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, is_running(sim, &seen), None);
        k += 1;
        if dist < 0.002 && sim.nodes.velocities().iter().all(|v| v.abs() < 0.01) {
            break;
        }
        if k >= max_ticks {
            let p = sim.plant.position();
            let firmware = format!(
                "{:?}, {:?}, sim {:?}, wheel velocities {:?}",
                sim.last_status,
                sim.last_counters,
                sim.stats(),
                sim.nodes.velocities()
            );
            return Err(HilError::ResetFailed { x: target.x, y: target.y, rx: p.x, ry: p.y, ticks: k, firmware });
        }
    }
    sim.send_fw(&FwMessage::TeleopAction(4))?;
    for _ in 0..3 {
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, is_running(sim, &seen), None);
        k += 1;
    }
    Ok(k)
}

/// Result of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    /// Task name.
    pub task: &'static str,
    /// Seed.
    pub seed: u64,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Agent steps.
    pub steps: u32,
    /// Refused moves.
    pub bumps: u32,
    /// Agent steps that did not finish within the step timeout.
    pub step_timeouts: u32,
    /// Agent steps in which the wheels never turned although no move was refused: the
    /// firmware took no decision (no frame reached its model) or stood still. Always 0
    /// for a healthy camera-driven run (the student has no "stay" action).
    pub idle_steps: u32,
    /// True robot position after each step (first = start).
    pub robot: Vec<Point2>,
    /// Object (target / chaser) after each step.
    pub object: Vec<Point2>,
    /// Control ticks of the episode (reset drive included).
    pub ticks: u64,
    /// Ticks of the reset drive.
    pub reset_ticks: u32,
    /// Largest distance between the firmware's odometry and the true pose at a step end
    /// (in-process only), m.
    pub max_odometry_error_m: f64,
}

/// Runs one episode of `env` (see the module docs). The firmware must be armed.
pub fn run_episode<T: Transport>(
    sim: &mut HilSim<T>,
    fw: &mut dyn FirmwareSide,
    env: &mut Env,
    driver: &mut Driver<'_>,
    opts: &EpisodeOptions,
    rng: &mut SimRng,
    checks: &mut TickChecks,
) -> HilResult<EpisodeResult> {
    let task = env.config().task;
    let start = env.world().commanded.pos;
    let ticks0 = sim.stats().ticks;
    let reset_ticks = reset_drive(sim, fw, start, opts.reset_timeout_ticks, checks)?;
    // The world starts where the robot really is (within the reset tolerance).
    let yaw = f64::from(sim.plant.pose().yaw);
    env.world_mut().set_commanded(Pose { pos: sim.plant.position(), yaw });
    if let Driver::Camera { .. } = driver {
        sim.send_fw(&FwMessage::SetMode(Mode::Auto))?;
    }
    let mut oracle = Oracle::new(task);
    let max_steps = opts.max_steps.unwrap_or(u32::MAX);
    let mut res = EpisodeResult {
        task: task.name(),
        seed: env.seed(),
        total_reward: 0.0,
        steps: 0,
        bumps: 0,
        step_timeouts: 0,
        idle_steps: 0,
        robot: vec![sim.plant.position()],
        object: vec![env.world().object],
        ticks: 0,
        reset_ticks,
        max_odometry_error_m: 0.0,
    };
    while !env.is_done() && res.steps < max_steps {
        let here = sim.plant.position();
        // 1. decide
        let mut dir = None;
        let mut refused = false;
        match driver {
            Driver::Oracle { selection } => {
                let probs = oracle.probabilities(env);
                let a = select(&probs, *selection, rng);
                dir = Some(unit(a));
                if arena::would_bump(here, a.delta()) {
                    refused = true; // robotics-rl-srl refuses it; the firmware never sees it
                } else {
                    sim.send_fw(&FwMessage::TeleopAction(a.index() as u8))?;
                }
            }
            Driver::Camera { link, renderer, frame } => {
                let scene = scene_of(env, 1.0);
                renderer.render(&scene, rng, frame);
                link.send(frame.width as u16, frame.height as u16, sim.now_us(), &frame.data)?;
            }
        }
        // 2. execute
        let mut moved = false;
        let mut zero_run = 0;
        let mut k = 0;
        // Ticks since the firmware's decision for this step was seen (the teleop action
        // is the decision for the oracle; a camera step waits for the model's answer,
        // which a slow firmware — a debug build in an emulated VM — gives ticks later).
        let mut since_decision: Option<u32> = match driver {
            Driver::Oracle { .. } => Some(0),
            Driver::Camera { .. } => None,
        };
        let mut timed_out = false;
        let mut odom;
        loop {
            let seen = sim.tick(fw)?;
            odom = seen.report.map(|r| r.pose);
            let running = is_running(sim, &seen);
            if let (None, Some(r)) = (dir, seen.report.and_then(|r| r.decision)) {
                dir = Action::from_index(i64::from(r.action)).ok().map(unit);
            }
            if dir.is_none() && seen.report.is_none() {
                // A firmware binary on a real bus: no tick report, so the decision is read
                // from its Fw_Action_Probs frame. Without it a move the firmware refused at
                // the arena's edge would count as an idle step, not as a bump.
                dir = decided_action(&sim.tick_frames).map(unit);
            }
            checks.observe(sim, &seen, running, dir);
            k += 1;
            if since_decision.is_none()
                && (seen.report.is_some_and(|r| r.decision.is_some())
                    || sim.tick_frames.iter().any(|f| f.raw_id() == u32::from(ids::ACTION_PROBS)))
            {
                since_decision = Some(0);
            }
            let sp = all_setpoints(&seen).unwrap_or([0.0; NUM_WHEELS]);
            if sp.iter().any(|v| *v != 0.0) {
                moved = true;
                zero_run = 0;
            } else {
                zero_run += 1;
            }
            let still = sim.nodes.velocities().iter().all(|v| v.abs() < 1e-3);
            let decided_long_ago = since_decision.is_some_and(|t| t >= 6);
            if let Some(t) = since_decision.as_mut() {
                *t += 1;
            }
            if (moved && zero_run >= 2 && still) || (!moved && decided_long_ago) || refused {
                break;
            }
            if k >= opts.step_timeout_ticks {
                timed_out = true;
                break;
            }
        }
        // 3. score at the true pose
        let after = sim.plant.position();
        let bumped = refused || (!moved && dir.is_some_and(|d| arena::would_bump(here, d * arena::STEP_DISTANCE)));
        let yaw = f64::from(sim.plant.pose().yaw);
        let r = env.step_with(|w| {
            w.set_commanded(Pose { pos: after, yaw });
            bumped
        })?;
        if let Some(p) = odom {
            let e = (f64::from(p.x) - after.x).hypot(f64::from(p.y) - after.y);
            res.max_odometry_error_m = res.max_odometry_error_m.max(e);
        }
        res.total_reward += r.reward;
        res.steps += 1;
        res.bumps += u32::from(bumped);
        res.step_timeouts += u32::from(timed_out);
        res.idle_steps += u32::from(!moved && !bumped);
        res.robot.push(after);
        res.object.push(env.world().object);
    }
    res.ticks = sim.stats().ticks - ticks0;
    Ok(res)
}

/// The action the firmware took this tick, from its `Fw_Action_Probs` frame: the argmax
/// (first of equal maxima, as the runtime's). Quantisation to 1/65535 could tie two
/// probabilities the model told apart; the direction only decides bump vs idle.
fn decided_action(frames: &[CanFrame]) -> Option<Action> {
    let probs = frames.iter().filter(|f| f.raw_id() == u32::from(ids::ACTION_PROBS)).find_map(|f| {
        match firmware::decode(f) {
            Ok(FwMessage::ActionProbs(p)) => Some(p.q),
            _ => None,
        }
    })?;
    let best = (0..probs.len()).fold(0, |b, i| if probs[i] > probs[b] { i } else { b });
    Action::from_index(best as i64).ok()
}

fn unit(a: Action) -> Point2 {
    let d = a.delta();
    d * (1.0 / arena::STEP_DISTANCE)
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnidrive_wheel_control::protocol::firmware::ActionProbs;

    fn probs_frame(p: [f32; 4]) -> CanFrame {
        firmware::encode(&FwMessage::ActionProbs(ActionProbs::from_probs(p).unwrap())).unwrap()
    }

    #[test]
    fn the_decision_on_the_bus_is_the_argmax_of_fw_action_probs() {
        let other: CanFrame = firmware::encode(&FwMessage::SetMode(Mode::Auto)).unwrap();
        assert_eq!(decided_action(&[other, probs_frame([0.1, 0.2, 0.6, 0.1])]), Action::from_index(2).ok());
        assert_eq!(decided_action(&[probs_frame([0.4, 0.4, 0.1, 0.1])]), Action::from_index(0).ok(), "first of equal maxima");
        assert_eq!(decided_action(&[other]), None);
    }
}
