//! The physical drive model: the three axes' motor velocities (rev/s, as the virtual
//! ODrives report them) go through wheel-control's forward kinematics
//! ([`Kinematics::body_from_motor`]) to a body velocity, are rotated into the ground
//! frame and integrated at a fixed physics step. The arena walls stop the robot: a
//! sub-step that would leave the box is clipped to it and the policy step counts as a
//! bump. The integrated pose is the world's *commanded* (true) pose; at the end of each
//! policy step the reported pose is redrawn with the usual non-accumulating noise, so a
//! task is scored exactly as with the training drive model.
use omnidrive_wheel_control::geometry::{NUM_WHEELS, RobotGeometry};
use omnidrive_wheel_control::kinematics::{Kinematics, MotorVelocities};

use crate::arena::{ARENA_MAX, ARENA_MIN, Point2};
use crate::error::{SimError, SimResult};
use crate::world::{Pose, World};

/// Integrates wheel motion into the world pose.
#[derive(Debug, Clone)]
pub struct PhysicalDrive {
    kin: Kinematics,
    step_s: f64,
}

impl PhysicalDrive {
    /// A drive for `geometry`, integrating in steps of `physics_step_s` (1e-4..=0.05 s).
    pub fn new(geometry: &RobotGeometry, physics_step_s: f64) -> SimResult<PhysicalDrive> {
        if !(physics_step_s.is_finite() && (1e-4..=0.05).contains(&physics_step_s)) {
            return Err(SimError::range(
                "physics_step_s",
                physics_step_s,
                "1e-4..=0.05 s",
            ));
        }
        let kin = Kinematics::new(geometry).map_err(|e| {
            SimError::range("robot geometry", format!("{e:?}"), "a valid wheel layout")
        })?;
        Ok(PhysicalDrive {
            kin,
            step_s: physics_step_s,
        })
    }

    /// The robotics-rl-srl OmniRobot geometry at a 1 ms physics step.
    pub fn omnirobot() -> SimResult<PhysicalDrive> {
        PhysicalDrive::new(&RobotGeometry::rl_srl_omnirobot(), 1e-3)
    }

    /// The kinematics used.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// Moves the robot for `duration_s` with constant motor velocities (rev/s, wheel
    /// order); returns whether a wall stopped it. Non-finite velocities stop the robot
    /// (treated as 0) rather than corrupting the pose.
    pub fn advance(
        &self,
        world: &mut World,
        motor_rev_s: [f32; NUM_WHEELS],
        duration_s: f64,
    ) -> bool {
        let m = if motor_rev_s.iter().all(|v| v.is_finite()) {
            motor_rev_s
        } else {
            [0.0; NUM_WHEELS]
        };
        let body = self.kin.body_from_motor(MotorVelocities(m));
        let mut pose = world.commanded;
        let mut bumped = false;
        let mut t = 0.0;
        while t < duration_s - 1e-12 {
            let dt = self.step_s.min(duration_s - t);
            let g = body.to_ground(pose.yaw as f32);
            let next = Point2::new(pose.pos.x + g.vx as f64 * dt, pose.pos.y + g.vy as f64 * dt);
            let clip = |v: f64| v.clamp(ARENA_MIN, ARENA_MAX);
            let clipped = Point2::new(clip(next.x), clip(next.y));
            bumped |= clipped != next;
            pose = Pose {
                pos: clipped,
                yaw: pose.yaw + g.omega as f64 * dt,
            };
            t += dt;
        }
        world.set_commanded(pose);
        bumped
    }
}
