//! Closed-loop tests of the motion controller against a simulated robot in virtual time.

use super::*;
use crate::geometry::RobotGeometry;
use crate::odometry::Odometry;

const DT: f32 = 0.01;

fn kin() -> Kinematics {
    Kinematics::new(&RobotGeometry::rl_srl_omnirobot()).unwrap()
}

/// A robot whose motors follow their setpoints through a first-order lag `tau` (0 = ideal),
/// observed through wheel odometry.
struct Plant {
    kin: Kinematics,
    odo: Odometry,
    motor: MotorVelocities,
    tau: f32,
}

impl Plant {
    fn new(pose: Pose2, tau: f32) -> Self {
        Self {
            kin: kin(),
            odo: Odometry::new(pose),
            motor: MotorVelocities::ZERO,
            tau,
        }
    }
    fn apply(&mut self, out: &MotionOutput, dt: f32) {
        let a = if self.tau > 0.0 {
            1.0 - libm::expf(-dt / self.tau)
        } else {
            1.0
        };
        for i in 0..3 {
            self.motor.0[i] += a * (out.motor.0[i] - self.motor.0[i]);
        }
        self.odo
            .update_from_velocities(&self.kin, self.motor, dt)
            .unwrap();
    }
    fn pose(&self) -> Pose2 {
        self.odo.pose()
    }
}

struct Trace {
    ticks: usize,
    max_speed: f32,
    max_dv: f32,
    max_dw: f32,
    max_motor: f32,
    status: MotionStatus,
}

/// Run until the step finishes (or `max_ticks`), then `settle` more ticks of ramp-down.
fn run_step(
    ctl: &mut MotionController,
    plant: &mut Plant,
    cmd: MotionCommand,
    max_ticks: usize,
    settle: usize,
) -> Trace {
    let mut t = Trace {
        ticks: 0,
        max_speed: 0.0,
        max_dv: 0.0,
        max_dw: 0.0,
        max_motor: 0.0,
        status: MotionStatus::Idle,
    };
    let mut prev = BodyVelocity::ZERO;
    let mut cmd = Some(cmd);
    let mut finished_at = None;
    for tick in 0..max_ticks + settle {
        let out = ctl.update(DT, plant.pose(), cmd.take());
        assert_eq!(out.rejected, None);
        t.max_speed = t.max_speed.max(out.body.linear_speed());
        t.max_dv = t
            .max_dv
            .max(libm::hypotf(out.body.vx - prev.vx, out.body.vy - prev.vy));
        t.max_dw = t.max_dw.max(libm::fabsf(out.body.omega - prev.omega));
        t.max_motor = t.max_motor.max(out.motor.max_abs());
        prev = out.body;
        plant.apply(&out, DT);
        if finished_at.is_none() && out.status.step_finished() {
            finished_at = Some(tick);
            t.ticks = tick + 1;
            t.status = out.status;
        }
        match finished_at {
            Some(f) if tick >= f + settle => break,
            None if tick + 1 >= max_ticks => {
                t.ticks = max_ticks;
                t.status = out.status;
                break;
            }
            _ => {}
        }
    }
    t
}

fn assert_bounds(t: &Trace, c: &MotionConfig) {
    assert!(
        t.max_speed <= c.max_speed_mps + 1e-6,
        "speed {} > {}",
        t.max_speed,
        c.max_speed_mps
    );
    assert!(
        t.max_dv <= c.max_linear_accel_mps2 * DT + 1e-6,
        "dv {} per tick",
        t.max_dv
    );
    assert!(
        t.max_dw <= c.max_angular_accel_radps2 * DT + 1e-6,
        "dw {} per tick",
        t.max_dw
    );
    assert!(t.max_motor <= c.max_motor_rev_s + 1e-6);
}

#[test]
fn each_action_moves_one_step_distance_in_ground_frame() {
    let c = MotionConfig::default();
    for action in [
        DiscreteAction::PlusX,
        DiscreteAction::MinusX,
        DiscreteAction::PlusY,
        DiscreteAction::MinusY,
    ] {
        let start = Pose2::new(0.2, -0.3, 0.0);
        let mut plant = Plant::new(start, 0.0);
        let mut ctl = MotionController::new(kin(), c).unwrap();
        let t = run_step(&mut ctl, &mut plant, MotionCommand::Step(action), 400, 30);
        assert!(
            matches!(t.status, MotionStatus::StepDone { error_m } if error_m <= 0.001),
            "{action:?}: {:?}",
            t.status
        );
        let (dx, dy) = action.ground_displacement();
        let p = plant.pose();
        let err = libm::hypotf(p.x - (start.x + dx), p.y - (start.y + dy));
        assert!(err < 0.002, "{action:?}: ended at {p:?}, error {err} m");
        assert!(libm::fabsf(p.yaw) < 1e-4, "heading drifted: {p:?}");
        assert_bounds(&t, &c);
        // The step needs at least the trapezoid time: 0.1 m at 0.25 m/s, 1 m/s² ≈ 0.65 s.
        assert!(
            t.ticks >= 60 && t.ticks <= 150,
            "{action:?} took {} ticks",
            t.ticks
        );
        assert!(
            t.max_speed > 0.2,
            "never reached cruise speed: {}",
            t.max_speed
        );
    }
}

#[test]
fn step_while_rotated_still_moves_in_ground_frame() {
    // Heading hold off: the robot stays rotated by 0.6 rad and must still go ground +y.
    let c = MotionConfig {
        hold_heading: false,
        ..MotionConfig::default()
    };
    let start = Pose2::new(0.0, 0.0, 0.6);
    let mut plant = Plant::new(start, 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::PlusY),
        400,
        30,
    );
    assert!(
        matches!(t.status, MotionStatus::StepDone { .. }),
        "{:?}",
        t.status
    );
    let p = plant.pose();
    assert!(
        libm::fabsf(p.x) < 0.002 && libm::fabsf(p.y - 0.1) < 0.002,
        "{p:?}"
    );
    assert!(libm::fabsf(p.yaw - 0.6) < 1e-4);

    // Heading hold on: same step, and the robot turns back to face north on the way.
    let c = MotionConfig::default();
    let mut plant = Plant::new(start, 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::PlusY),
        400,
        100,
    );
    assert!(
        matches!(t.status, MotionStatus::StepDone { .. }),
        "{:?}",
        t.status
    );
    assert_bounds(&t, &c);
    let p = plant.pose();
    assert!(
        libm::fabsf(p.x) < 0.002 && libm::fabsf(p.y - 0.1) < 0.002,
        "{p:?}"
    );
    assert!(
        libm::fabsf(p.yaw) < 0.1,
        "yaw {} not back toward north",
        p.yaw
    );
}

#[test]
fn lagging_motors_still_land_within_tolerance() {
    let c = MotionConfig::default();
    let mut plant = Plant::new(Pose2::default(), 0.03);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::PlusX),
        400,
        50,
    );
    assert!(
        matches!(t.status, MotionStatus::StepDone { .. }),
        "{:?}",
        t.status
    );
    let p = plant.pose();
    assert!(
        libm::fabsf(p.x - 0.1) < 0.002 && libm::fabsf(p.y) < 0.002,
        "{p:?}"
    );
}

#[test]
fn consecutive_steps_stay_on_the_grid() {
    let c = MotionConfig::default();
    let mut plant = Plant::new(Pose2::new(-0.5, 0.0, 0.0), 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    for _ in 0..10 {
        // No settle ticks: the next action comes as soon as StepDone is reported.
        let t = run_step(
            &mut ctl,
            &mut plant,
            MotionCommand::Step(DiscreteAction::PlusX),
            400,
            0,
        );
        assert!(matches!(t.status, MotionStatus::StepDone { .. }));
    }
    assert_eq!(ctl.step_target(), None);
    for _ in 0..30 {
        let out = ctl.update(DT, plant.pose(), None);
        plant.apply(&out, DT);
    }
    let p = plant.pose();
    assert!(
        libm::fabsf(p.x - 0.5) < 0.002 && libm::fabsf(p.y) < 0.002,
        "{p:?}"
    );
    // STOP after a done step: zero-length step, done at once, no motion.
    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::Step(DiscreteAction::Stop)),
    );
    assert!(
        matches!(out.status, MotionStatus::StepDone { .. }),
        "{:?}",
        out.status
    );
    assert_eq!(out.body, BodyVelocity::ZERO);
}

#[test]
fn continuous_step_and_out_of_range_rejection() {
    let c = MotionConfig::default();
    let mut plant = Plant::new(Pose2::new(0.1, 0.1, 0.0), 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::StepBy {
            dx: 0.05,
            dy: -0.08,
        },
        400,
        30,
    );
    assert!(matches!(t.status, MotionStatus::StepDone { .. }));
    assert_bounds(&t, &c);
    let p = plant.pose();
    assert!(libm::hypotf(p.x - 0.15, p.y - 0.02) < 0.002, "{p:?}");

    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::StepBy { dx: 0.2, dy: 0.0 }),
    );
    assert_eq!(
        out.rejected,
        Some(MotionError::StepOutOfRange { dx: 0.2, dy: 0.0 })
    );
    assert_eq!(out.status, MotionStatus::Idle);
    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::StepBy {
            dx: f32::NAN,
            dy: 0.0,
        }),
    );
    assert_eq!(out.rejected, Some(MotionError::NonFiniteCommand));
    assert_eq!(out.body, BodyVelocity::ZERO);
}

#[test]
fn blocked_robot_reports_stall_then_stops() {
    let c = MotionConfig::default();
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let pose = Pose2::default(); // the wheels turn, the robot does not move
    let mut status = MotionStatus::Idle;
    let mut ticks = 0;
    for i in 0..200 {
        let cmd = (i == 0).then_some(MotionCommand::Step(DiscreteAction::MinusY));
        status = ctl.update(DT, pose, cmd).status;
        if status.step_finished() {
            ticks = i + 1;
            break;
        }
    }
    assert!(
        matches!(status, MotionStatus::StepStalled { remaining_m } if (remaining_m - 0.1).abs() < 1e-6),
        "{status:?}"
    );
    // stall_window_s = 0.5 s at 10 ms ticks.
    assert!((50..=52).contains(&ticks), "stalled after {ticks} ticks");
    // Then it ramps to zero within max_speed / (accel·dt) = 25 ticks and stays there.
    let mut last = None;
    for _ in 0..30 {
        last = Some(ctl.update(DT, pose, None));
    }
    let last = last.unwrap();
    assert_eq!(last.body, BodyVelocity::ZERO);
    assert_eq!(last.motor, MotorVelocities::ZERO);
    assert!(matches!(last.status, MotionStatus::StepStalled { .. }));
}

#[test]
fn slow_robot_times_out() {
    let c = MotionConfig {
        step_timeout_s: 0.3,
        ..MotionConfig::default()
    };
    let mut plant = Plant::new(Pose2::default(), 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::PlusX),
        400,
        0,
    );
    assert!(
        matches!(t.status, MotionStatus::StepTimedOut { remaining_m } if remaining_m > 0.01),
        "{:?}",
        t.status
    );
    assert!((30..=32).contains(&t.ticks), "{}", t.ticks);
}

#[test]
fn bad_pose_or_dt_zeroes_at_once() {
    let c = MotionConfig::default();
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let mut out = ctl.update(
        DT,
        Pose2::default(),
        Some(MotionCommand::VelocityBody(BodyVelocity::new(
            0.2, 0.0, 0.0,
        ))),
    );
    for _ in 0..30 {
        out = ctl.update(DT, Pose2::default(), None);
    }
    assert!((out.body.vx - 0.2).abs() < 1e-6);
    let bad = Pose2 {
        x: f32::NAN,
        y: 0.0,
        yaw: 0.0,
    };
    let out = ctl.update(DT, bad, None);
    assert_eq!(out.rejected, Some(MotionError::NonFinitePose));
    assert_eq!(out.motor, MotorVelocities::ZERO);
    assert_eq!(out.status, MotionStatus::Idle);
    let out = ctl.update(f32::NAN, Pose2::default(), None);
    assert!(matches!(out.rejected, Some(MotionError::BadDt(_))));
    // Restarting ramps up from zero again (the slew state was reset).
    let out = ctl.update(
        DT,
        Pose2::default(),
        Some(MotionCommand::VelocityBody(BodyVelocity::new(
            0.2, 0.0, 0.0,
        ))),
    );
    assert!((out.body.vx - 0.01).abs() < 1e-6, "{:?}", out.body);
}

#[test]
fn velocity_mode_rotates_ground_command_by_yaw() {
    let c = MotionConfig {
        hold_heading: false,
        ..MotionConfig::default()
    };
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let pose = Pose2::new(0.0, 0.0, core::f32::consts::FRAC_PI_2); // facing ground +y
    let cmd = MotionCommand::VelocityGround(DiscreteAction::PlusX.ground_velocity(0.25));
    let mut out = ctl.update(DT, pose, Some(cmd));
    assert_eq!(out.status, MotionStatus::Velocity);
    for _ in 0..40 {
        out = ctl.update(DT, pose, None);
    }
    // Ground +x seen from a robot facing +y is the robot's right: body (0, −0.25).
    assert!(
        out.body.vx.abs() < 1e-6 && (out.body.vy + 0.25).abs() < 1e-6,
        "{:?}",
        out.body
    );
    // Over-fast commands are scaled to max_speed, direction kept.
    let cmd = MotionCommand::VelocityBody(BodyVelocity::new(0.6, 0.8, 0.0));
    out = ctl.update(DT, pose, Some(cmd));
    for _ in 0..60 {
        out = ctl.update(DT, pose, None);
    }
    assert!((out.body.linear_speed() - 0.25).abs() < 1e-5);
    assert!((out.body.vx / out.body.vy - 0.75).abs() < 1e-4);
}

#[test]
fn desaturation_caps_wheels_and_keeps_direction() {
    // A tight wheel limit: 0.25 m/s pure rotation-free motion needs 1.1486 rev/s on two wheels.
    let c = MotionConfig {
        max_motor_rev_s: 0.5,
        hold_heading: false,
        ..MotionConfig::default()
    };
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let mut out = ctl.update(
        DT,
        Pose2::default(),
        Some(MotionCommand::VelocityBody(BodyVelocity::new(
            0.25, 0.0, 0.0,
        ))),
    );
    for _ in 0..40 {
        out = ctl.update(DT, Pose2::default(), None);
    }
    assert!(out.motor.max_abs() <= 0.5 + 1e-6);
    assert!(
        (out.motor.0[0] - 0.5).abs() < 1e-5 && (out.motor.0[2] + 0.5).abs() < 1e-5,
        "{:?}",
        out.motor
    );
    // The slew limiter remembers the desaturated value, so in steady state each tick only
    // trims the small slew increment above it (no wind-up): scale just below 1.
    assert!(out.desaturation_scale < 1.0);
    assert!(
        (out.body.vx - 0.25 * 0.5 / 1.148_601_9).abs() < 1e-4,
        "{:?}",
        out.body
    );
    assert!(out.body.vy.abs() < 1e-6 && out.body.vx > 0.0);
}

/// The worked example of docs/conventions.md: action 0 at 0.25 m/s, rl-srl preset
/// (r = 0.03 m, G = 1, signs −1, nodes left = 0, front = 1, right = 2), robot facing north.
#[test]
fn worked_example_set_input_vel_frames() {
    let c = MotionConfig {
        hold_heading: true,
        ..MotionConfig::default()
    };
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let cmd = MotionCommand::VelocityGround(DiscreteAction::PlusX.ground_velocity(0.25));
    let mut out = ctl.update(DT, Pose2::default(), Some(cmd));
    for _ in 0..40 {
        out = ctl.update(DT, Pose2::default(), None);
    }
    let expect = [1.148_601_9f32, 0.0, -1.148_601_9];
    let lines = [
        "(0.000000) vcan0 00D#6205933F00000000",
        "(0.000000) vcan0 02D#0000000000000000",
        "(0.000000) vcan0 04D#630593BF00000000",
    ];
    for (i, sp) in out.setpoints.iter().enumerate() {
        assert_eq!(sp.node_id, i as u8);
        assert!(
            (sp.velocity_rev_s - expect[i]).abs() < 1e-6,
            "{:?}",
            out.setpoints
        );
        let id = (u16::from(sp.node_id) << 5) | 0x00D;
        let mut data = [0u8; 8];
        data[..4].copy_from_slice(&sp.velocity_rev_s.to_le_bytes());
        data[4..].copy_from_slice(&0.0f32.to_le_bytes());
        let mut line = [0u8; 37];
        let head = b"(0.000000) vcan0 ";
        line[..head.len()].copy_from_slice(head);
        let hex = b"0123456789ABCDEF";
        let mut k = head.len();
        for shift in [8u16, 4, 0] {
            line[k] = hex[usize::from((id >> shift) & 0xF)];
            k += 1;
        }
        line[k] = b'#';
        k += 1;
        for b in data {
            line[k] = hex[usize::from(b >> 4)];
            line[k + 1] = hex[usize::from(b & 0xF)];
            k += 2;
        }
        assert_eq!(core::str::from_utf8(&line[..k]).unwrap(), lines[i]);
    }
}

#[test]
fn steps_leaving_the_arena_are_refused_as_bumps() {
    let c = MotionConfig::default();
    let mut plant = Plant::new(Pose2::new(0.6, -0.2, 0.0), 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    for _ in 0..2 {
        let t = run_step(
            &mut ctl,
            &mut plant,
            MotionCommand::Step(DiscreteAction::PlusX),
            400,
            0,
        );
        assert!(
            matches!(t.status, MotionStatus::StepDone { .. }),
            "{:?}",
            t.status
        );
    }
    // Target 0.9 m ≥ MAX_X = 0.85: refused, robot stays, zero setpoints, step finished.
    let before = plant.pose();
    for _ in 0..20 {
        let out = ctl.update(DT, plant.pose(), None);
        plant.apply(&out, DT);
    }
    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::Step(DiscreteAction::PlusX)),
    );
    assert!(
        matches!(out.status, MotionStatus::StepBumped { target_x, .. } if (target_x - 0.9).abs() < 1e-5),
        "{:?}",
        out.status
    );
    assert!(out.status.step_finished());
    assert_eq!(out.body, BodyVelocity::ZERO);
    assert!(plant.pose().distance_to(&before) < 1e-4);
    // Continuous steps too; STOP never bumps.
    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::StepBy { dx: 0.06, dy: 0.0 }),
    );
    assert!(
        matches!(out.status, MotionStatus::StepBumped { .. }),
        "{:?}",
        out.status
    );
    let out = ctl.update(
        DT,
        plant.pose(),
        Some(MotionCommand::Step(DiscreteAction::Stop)),
    );
    assert!(
        matches!(out.status, MotionStatus::StepDone { .. }),
        "{:?}",
        out.status
    );
    // Going back still uses the grid base 0.8: lands on 0.7.
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::MinusX),
        400,
        30,
    );
    assert!(
        matches!(t.status, MotionStatus::StepDone { .. }),
        "{:?}",
        t.status
    );
    let p = plant.pose();
    assert!(
        (p.x - 0.7).abs() < 0.002 && (p.y + 0.2).abs() < 0.002,
        "{p:?}"
    );

    // With enforce_arena off the same step is executed.
    let c = MotionConfig {
        enforce_arena: false,
        ..MotionConfig::default()
    };
    let mut plant = Plant::new(Pose2::new(0.8, 0.0, 0.0), 0.0);
    let mut ctl = MotionController::new(kin(), c).unwrap();
    let t = run_step(
        &mut ctl,
        &mut plant,
        MotionCommand::Step(DiscreteAction::PlusX),
        400,
        30,
    );
    assert!(matches!(t.status, MotionStatus::StepDone { .. }));
    assert!((plant.pose().x - 0.9).abs() < 0.002);
}
