//! The OmniRobot world: robot pose, the task object (target or chaser) and the
//! noise model of robotics-rl-srl's `OmniRobotEnvRender`.
//!
//! The original keeps a *commanded* position (`robot_pos_cmd`, exact multiples of
//! the step from the start) and a *real/reported* position (`robot_pos`) that is the
//! commanded one plus fresh noise N(0, 0.01 m) on x, y and N(0, 2.5°) on yaw each time
//! the robot is moved. The noise never accumulates. The reported position is what the
//! camera sees, what the bump check and rewards use and what datasets store as ground
//! truth; we do exactly the same.
use crate::arena::{self, Action, INIT_HALF, POS_NOISE_STD, Point2, YAW_NOISE_STD};
use crate::rng::SimRng;

/// Noise settings; defaults are the original's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseConfig {
    /// Std-dev of x, y noise (m).
    pub pos_std: f64,
    /// Std-dev of yaw noise (rad).
    pub yaw_std: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            pos_std: POS_NOISE_STD,
            yaw_std: YAW_NOISE_STD,
        }
    }
}

impl NoiseConfig {
    /// No noise at all (hand-computed reward tests).
    pub const NONE: NoiseConfig = NoiseConfig {
        pos_std: 0.0,
        yaw_std: 0.0,
    };
}

/// Robot pose in the ground frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position (m).
    pub pos: Point2,
    /// Heading (rad), 0 = facing +x.
    pub yaw: f64,
}

/// State of the world: what is true, what is reported, and the task object.
#[derive(Debug, Clone)]
pub struct World {
    /// Commanded (noise-free) robot pose.
    pub commanded: Pose,
    /// Reported robot pose = commanded + non-accumulating noise.
    pub reported: Pose,
    /// Position of the task object: TR target, TC centre marker, TE chaser.
    pub object: Point2,
    /// Yaw of the task object marker (rad), drawn once per episode.
    pub object_yaw: f64,
    noise: NoiseConfig,
    rng: SimRng,
}

impl World {
    /// A world with the robot at `start` (noise applied), object at `object`.
    pub fn new(
        start: Point2,
        object: Point2,
        object_yaw: f64,
        noise: NoiseConfig,
        rng: SimRng,
    ) -> World {
        let mut w = World {
            commanded: Pose {
                pos: start,
                yaw: 0.0,
            },
            reported: Pose {
                pos: start,
                yaw: 0.0,
            },
            object,
            object_yaw,
            noise,
            rng,
        };
        w.set_commanded(Pose {
            pos: start,
            yaw: 0.0,
        });
        w
    }

    /// Samples a start position uniformly in the init box, like `sampleRobotInitalPosition`.
    pub fn sample_init(rng: &mut SimRng) -> Point2 {
        Point2::new(
            rng.uniform(-INIT_HALF, INIT_HALF),
            rng.uniform(-INIT_HALF, INIT_HALF),
        )
    }

    /// Sets the commanded pose and redraws the reported pose (`setRobotCmd`).
    pub fn set_commanded(&mut self, pose: Pose) {
        self.commanded = Pose {
            pos: pose.pos,
            yaw: normalize_angle(pose.yaw),
        };
        let nx = self.rng.normal() * self.noise.pos_std;
        let ny = self.rng.normal() * self.noise.pos_std;
        let nyaw = self.rng.normal() * self.noise.yaw_std;
        self.reported = Pose {
            pos: self.commanded.pos + Point2::new(nx, ny),
            yaw: normalize_angle(self.commanded.yaw + nyaw),
        };
    }

    /// Training drive model: one discrete action moves the commanded position by
    /// 0.1 m at once, unless the bump rule refuses it. Returns `true` on a bump
    /// (robot unchanged, noise not redrawn, as in the original).
    pub fn apply_action(&mut self, action: Action) -> bool {
        self.apply_displacement(action.delta())
    }

    /// Continuous variant: displacement (dx, dy) ∈ [−0.1, 0.1]² (`moveContinous`).
    /// The original refuses the whole move if the result leaves the box on either axis.
    pub fn apply_displacement(&mut self, delta: Point2) -> bool {
        if arena::would_bump(self.reported.pos, delta) {
            return true;
        }
        let p = self.commanded;
        self.set_commanded(Pose {
            pos: p.pos + delta,
            yaw: p.yaw,
        });
        false
    }

    /// One chaser step of the escape task: 0.05 m along the axis with the larger
    /// separation, toward the reported robot position; no boundary check.
    pub fn chaser_step(&mut self, step: f64) {
        self.object = chaser_next(self.object, self.reported.pos, step);
    }
}

/// Pure chaser rule (used by the world and by teachers' look-ahead).
pub fn chaser_next(chaser: Point2, robot: Point2, step: f64) -> Point2 {
    let d = robot - chaser;
    if d.x.abs() > d.y.abs() {
        Point2::new(chaser.x + step.copysign(d.x), chaser.y)
    } else if d.y != 0.0 {
        Point2::new(chaser.x, chaser.y + step.copysign(d.y))
    } else {
        chaser
    }
}

/// Wraps an angle into [−π, π].
pub fn normalize_angle(mut a: f64) -> f64 {
    use std::f64::consts::PI;
    if !a.is_finite() {
        return 0.0;
    }
    while a > PI {
        a -= 2.0 * PI;
    }
    while a < -PI {
        a += 2.0 * PI;
    }
    a
}
