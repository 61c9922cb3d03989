//! The OmniRobot arena of robotics-rl-srl (`real_robots/constants.py`): box, start
//! region, discrete actions and the bump rule, as plain constants and pure functions.
use crate::error::SimError;

/// Robot centre is kept in `[MIN, MAX]` on both axes (m).
pub const ARENA_MIN: f64 = -0.85;
/// See [`ARENA_MIN`].
pub const ARENA_MAX: f64 = 0.85;
/// Robot start and random targets are uniform in `[-INIT_HALF, INIT_HALF]²` (m).
pub const INIT_HALF: f64 = 0.7;
/// One discrete action moves the robot this far in the ground frame (m).
pub const STEP_DISTANCE: f64 = 0.1;
/// The TE chaser moves this far per agent step (m), `STEP_DISTANCE_TARGET`.
pub const CHASER_STEP: f64 = 0.05;
/// Steps per episode: the original ends when its step counter exceeds `MAX_STEPS` = 250.
pub const EPISODE_STEPS: u32 = 251;
/// Policy rate of the original (`RL_CONTROL_FREQ`), Hz.
pub const CONTROL_HZ: f64 = 20.0;
/// Distance from the robot centre to a wheel, `OMNIROBOT_L` (m).
pub const OMNIROBOT_L: f64 = 0.12;
/// Std-dev of the position noise on x and y (m), `NOISE_VAR_ROBOT_POS`.
pub const POS_NOISE_STD: f64 = 0.01;
/// Std-dev of the yaw noise (rad), `NOISE_VAR_ROBOT_YAW` = 2.5°.
pub const YAW_NOISE_STD: f64 = 2.5 * std::f64::consts::PI / 180.0;

/// A point or displacement on the floor, ground frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point2 {
    /// x (m), "north" / forward.
    pub x: f64,
    /// y (m), left.
    pub y: f64,
}

impl Point2 {
    /// Builds a point.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// Euclidean norm.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    /// Euclidean distance to `o`.
    pub fn dist(self, o: Point2) -> f64 {
        (self - o).norm()
    }
}

impl std::ops::Add for Point2 {
    type Output = Point2;
    fn add(self, o: Point2) -> Point2 {
        Point2::new(self.x + o.x, self.y + o.y)
    }
}
impl std::ops::Sub for Point2 {
    type Output = Point2;
    fn sub(self, o: Point2) -> Point2 {
        Point2::new(self.x - o.x, self.y - o.y)
    }
}
impl std::ops::Mul<f64> for Point2 {
    type Output = Point2;
    fn mul(self, k: f64) -> Point2 {
        Point2::new(self.x * k, self.y * k)
    }
}

/// The 4 discrete actions (robot always faces north): `Move` of robotics-rl-srl.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    /// 0 = +x ("FORWARD").
    Forward = 0,
    /// 1 = −x ("BACKWARD").
    Backward = 1,
    /// 2 = +y ("LEFT").
    Left = 2,
    /// 3 = −y ("RIGHT").
    Right = 3,
}

impl Action {
    /// All actions in index order.
    pub const ALL: [Action; 4] = [
        Action::Forward,
        Action::Backward,
        Action::Left,
        Action::Right,
    ];

    /// Index 0..4 as stored in datasets.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Action from a dataset/policy index; anything outside 0..4 is an error.
    pub fn from_index(i: i64) -> Result<Action, SimError> {
        match i {
            0 => Ok(Action::Forward),
            1 => Ok(Action::Backward),
            2 => Ok(Action::Left),
            3 => Ok(Action::Right),
            _ => Err(SimError::BadAction(i)),
        }
    }

    /// Ground-frame displacement of one step.
    pub fn delta(self) -> Point2 {
        match self {
            Action::Forward => Point2::new(STEP_DISTANCE, 0.0),
            Action::Backward => Point2::new(-STEP_DISTANCE, 0.0),
            Action::Left => Point2::new(0.0, STEP_DISTANCE),
            Action::Right => Point2::new(0.0, -STEP_DISTANCE),
        }
    }
}

/// The bump rule of `OmnirobotManagerBase`: a move is allowed only if the position it
/// leads to, computed from the robot's (noisy) reported position, is strictly inside
/// the box on the axis it moves along. Returns `true` if the move is refused (a bump).
pub fn would_bump(reported: Point2, delta: Point2) -> bool {
    let next = reported + delta;
    let inside = |v: f64| v > ARENA_MIN && v < ARENA_MAX;
    (delta.x != 0.0 && !inside(next.x)) || (delta.y != 0.0 && !inside(next.y))
}

/// Whether a position lies inside the box (inclusive), used by the physical drive.
pub fn inside_box(p: Point2) -> bool {
    (ARENA_MIN..=ARENA_MAX).contains(&p.x) && (ARENA_MIN..=ARENA_MAX).contains(&p.y)
}
