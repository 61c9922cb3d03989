//! Tasks of DisCoRL and their exact rewards, as pure functions of positions.
//!
//! * **TR** target reaching (red square, random target): +1 if ‖robot − target‖ < 0.2,
//!   else −1 on a bump, else 0.
//! * **TC** circling (blue square at the origin): `10·(1 − (‖p‖ − 0.6125)²)`, times the
//!   displacement over the last 9 steps ‖p_t − p_{t−9}‖ once 9 past positions exist
//!   (so the first 9 steps are unscaled), and −100 added on a bump.
//! * **TE** escape (yellow-T chaser): paper release: −1 if bumped or d < 0.3, +1 if
//!   0.3 ≤ d < 0.6, 0 beyond; later branch: −1 if bumped or d < 0.4, else +1.
use std::collections::VecDeque;
use std::str::FromStr;

use crate::arena::Point2;
use crate::error::SimError;

/// `DIST_TO_TARGET_THRESHOLD` (m).
pub const TR_REACH_DIST: f64 = 0.2;
/// `RADIUS` of the circling task (m).
pub const TC_RADIUS: f64 = 0.6125;
/// Scale of the circling reward (`lambda_c`).
pub const TC_SCALE: f64 = 10.0;
/// Penalty added on a bump in TC.
pub const TC_BUMP: f64 = -100.0;
/// History length of the TC displacement factor.
pub const TC_HISTORY: usize = 9;
/// Short episodes: TR ends after this many target contacts (`N_CONTACTS_BEFORE_TERMINATION`).
pub const TR_SHORT_CONTACTS: u32 = 15;
/// Short episodes: TC ends after this many steps (`MAX_STEPS_CIRCULAR_TASK_SHORT_EPISODES` + 1).
pub const TC_SHORT_STEPS: u32 = 76;

/// Which reward the escape task uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EscapeVariant {
    /// Paper release: ring reward (−1 / +1 / 0 at 0.3 and 0.6 m). The default.
    Paper,
    /// Later branch: −1 if closer than 0.4 m, else +1.
    Late,
}

/// One of the three DisCoRL tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    /// Target reaching.
    Reach,
    /// Circling around the origin.
    Circle,
    /// Escaping a chaser.
    Escape(EscapeVariant),
}

impl Task {
    /// Short name used on the command line and in dataset configs.
    pub fn name(self) -> &'static str {
        match self {
            Task::Reach => "TR",
            Task::Circle => "TC",
            Task::Escape(EscapeVariant::Paper) => "TE",
            Task::Escape(EscapeVariant::Late) => "TE-late",
        }
    }
    /// robotics-rl-srl's flag for this task (`-sc`, `-cc`, `-esc`).
    pub fn srl_flag(self) -> &'static str {
        match self {
            Task::Reach => "simple_continual_target",
            Task::Circle => "circular_continual_move",
            Task::Escape(_) => "escape_continual_move",
        }
    }
    /// All tasks with the paper's TE variant.
    pub const PAPER: [Task; 3] = [
        Task::Reach,
        Task::Circle,
        Task::Escape(EscapeVariant::Paper),
    ];
}

impl FromStr for Task {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Task, SimError> {
        match s.to_ascii_lowercase().as_str() {
            "tr" | "sc" | "reach" => Ok(Task::Reach),
            "tc" | "cc" | "circle" => Ok(Task::Circle),
            "te" | "esc" | "escape" | "te-paper" => Ok(Task::Escape(EscapeVariant::Paper)),
            "te-late" | "escape-late" => Ok(Task::Escape(EscapeVariant::Late)),
            _ => Err(SimError::UnknownTask(s.to_string())),
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// TR reward.
pub fn reward_reach(robot: Point2, target: Point2, bumped: bool) -> f64 {
    if robot.dist(target) < TR_REACH_DIST {
        1.0
    } else if bumped {
        -1.0
    } else {
        0.0
    }
}

/// TC reward given the position 9 steps ago (`None` while the history is short).
pub fn reward_circle(robot: Point2, nine_ago: Option<Point2>, bumped: bool) -> f64 {
    let e = robot.norm() - TC_RADIUS;
    let mut r = TC_SCALE * (1.0 - e * e);
    if let Some(old) = nine_ago {
        r *= robot.dist(old);
    }
    if bumped {
        r += TC_BUMP;
    }
    r
}

/// TE reward from the robot–chaser distance.
pub fn reward_escape(variant: EscapeVariant, robot: Point2, chaser: Point2, bumped: bool) -> f64 {
    let d = robot.dist(chaser);
    match variant {
        EscapeVariant::Paper => {
            if bumped || d < 0.3 {
                -1.0
            } else if d < 0.6 {
                1.0
            } else {
                0.0
            }
        }
        EscapeVariant::Late => {
            if bumped || d < 0.4 {
                -1.0
            } else {
                1.0
            }
        }
    }
}

/// The per-episode reward state: the TC position history and the TR contact count.
#[derive(Debug, Clone, Default)]
pub struct RewardState {
    history: VecDeque<Point2>,
    /// Steps whose TR reward was +1 (contacts, for short episodes).
    pub contacts: u32,
}

impl RewardState {
    /// Fresh state at episode start.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reward of one step, updating the history (TC) and the contact count (TR).
    /// `robot` is the reported position after the move; `object` the task object after
    /// its own move (chaser).
    pub fn step(&mut self, task: Task, robot: Point2, object: Point2, bumped: bool) -> f64 {
        match task {
            Task::Reach => {
                let r = reward_reach(robot, object, bumped);
                if r == 1.0 {
                    self.contacts += 1;
                }
                r
            }
            Task::Circle => {
                let old = if self.history.len() == TC_HISTORY {
                    self.history.pop_front()
                } else {
                    None
                };
                let r = reward_circle(robot, old, bumped);
                self.history.push_back(robot);
                r
            }
            Task::Escape(v) => reward_escape(v, robot, object, bumped),
        }
    }
}
