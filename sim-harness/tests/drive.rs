//! Physical drive model: wheel speeds through wheel-control's kinematics, scored by the
//! same task rewards as the training model.
use omnidrive_sim::drive::PhysicalDrive;
use omnidrive_sim::{Env, EnvConfig, NoiseConfig, Point2, Task};
use omnidrive_wheel_control::kinematics::BodyVelocity;

fn motors(d: &PhysicalDrive, vx: f32, vy: f32, w: f32) -> [f32; 3] {
    d.kinematics()
        .motor_velocities(BodyVelocity::new(vx, vy, w))
        .0
}

#[test]
fn one_action_worth_of_wheel_motion_moves_0_1_m() {
    let d = PhysicalDrive::omnirobot().unwrap();
    let cfg = EnvConfig {
        noise: NoiseConfig::NONE,
        ..EnvConfig::new(Task::Reach)
    };
    let mut env =
        Env::with_positions(cfg, 1, Point2::new(0.0, 0.0), Point2::new(0.6, 0.6)).unwrap();
    // 0.25 m/s forward for 0.4 s = one 0.1 m step of action 0 (+x)
    let m = motors(&d, 0.25, 0.0, 0.0);
    let r = env.step_with(|w| d.advance(w, m, 0.4)).unwrap();
    let p = env.world().commanded.pos;
    assert!((p.x - 0.1).abs() < 1e-4 && p.y.abs() < 1e-4, "{p:?}");
    assert!(!r.bumped);
    assert_eq!(r.reward, 0.0);
    // left 0.25 m/s for 0.4 s → +y 0.1 m
    let m = motors(&d, 0.0, 0.25, 0.0);
    env.step_with(|w| d.advance(w, m, 0.4)).unwrap();
    let p = env.world().commanded.pos;
    assert!((p.y - 0.1).abs() < 1e-4, "{p:?}");
}

#[test]
fn rotation_changes_yaw_and_walls_stop_the_robot() {
    let d = PhysicalDrive::omnirobot().unwrap();
    let cfg = EnvConfig {
        noise: NoiseConfig::NONE,
        ..EnvConfig::new(Task::Reach)
    };
    let mut env =
        Env::with_positions(cfg, 1, Point2::new(0.8, 0.0), Point2::new(-0.6, 0.6)).unwrap();
    let r = env
        .step_with(|w| d.advance(w, motors(&d, 0.5, 0.0, 0.0), 0.4))
        .unwrap();
    assert!(r.bumped);
    assert_eq!(r.reward, -1.0);
    assert!((env.world().commanded.pos.x - 0.85).abs() < 1e-9);
    let r = env
        .step_with(|w| d.advance(w, motors(&d, 0.0, 0.0, 1.0), 0.5))
        .unwrap();
    assert!(!r.bumped);
    assert!(
        (env.world().commanded.yaw - 0.5).abs() < 1e-3,
        "{}",
        env.world().commanded.yaw
    );
    assert!(
        PhysicalDrive::new(
            &omnidrive_wheel_control::geometry::RobotGeometry::rl_srl_omnirobot(),
            0.0
        )
        .is_err()
    );
}
