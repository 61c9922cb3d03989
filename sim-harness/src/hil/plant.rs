//! The physical robot in HIL: integrates the axes' *measured* motor velocities through
//! the robot's forward kinematics into a ground pose, and keeps the robot inside the
//! arena walls (a robot pushing into a wall stays at the wall; the contact is counted).
//! The firmware never sees this pose — only the encoders — so odometry error, drive lag
//! and wall contacts show up in the episode exactly as on the real robot.

use omnidrive_wheel_control::geometry::NUM_WHEELS;
use omnidrive_wheel_control::kinematics::{BodyVelocity, Kinematics, MotorVelocities};
use omnidrive_wheel_control::odometry::{Pose2, integrate_arc};

use crate::arena::{ARENA_MAX, ARENA_MIN, Point2};

/// See the module docs.
#[derive(Debug, Clone)]
pub struct Plant {
    kin: Kinematics,
    pose: Pose2,
    body: BodyVelocity,
    /// Ticks on which the robot was stopped by a wall.
    pub wall_contacts: u32,
    /// Distance travelled, m.
    pub odometer_m: f64,
}

impl Plant {
    /// A robot at `pose`.
    pub fn new(kin: Kinematics, pose: Pose2) -> Self {
        Self {
            kin,
            pose,
            body: BodyVelocity::ZERO,
            wall_contacts: 0,
            odometer_m: 0.0,
        }
    }

    /// Moves the robot by the motors' turn since the last call (rev, wheel order): the
    /// forward kinematics are linear, so FK(Δrev) is the body displacement.
    pub fn advance_by_motor_rev(&mut self, delta_rev: [f32; NUM_WHEELS]) {
        if delta_rev.iter().any(|v| !v.is_finite()) {
            return;
        }
        let d = self.kin.body_from_motor(MotorVelocities(delta_rev));
        let next = integrate_arc(self.pose, d.vx, d.vy, d.omega);
        let body = d;
        let clamp = |v: f32| v.clamp(ARENA_MIN as f32, ARENA_MAX as f32);
        let (cx, cy) = (clamp(next.x), clamp(next.y));
        if cx != next.x || cy != next.y {
            self.wall_contacts += 1;
        }
        self.odometer_m += f64::from((cx - self.pose.x).hypot(cy - self.pose.y));
        self.pose = Pose2 { x: cx, y: cy, yaw: next.yaw };
        self.body = body;
    }

    /// Ground pose.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }
    /// Ground position as the simulator's point type.
    pub fn position(&self) -> Point2 {
        Point2::new(f64::from(self.pose.x), f64::from(self.pose.y))
    }
    /// Body displacement of the last advance (m, m, rad).
    pub fn last_displacement(&self) -> BodyVelocity {
        self.body
    }
    /// Puts the robot at `pose` (the very first start only: episodes drive there).
    pub fn place(&mut self, pose: Pose2) {
        self.pose = pose;
    }
    /// The kinematics in use.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }
}
