//! Policies that drive episodes: oracle teachers computed from ground truth (one per
//! task), robotics-rl-srl's random policy and its grid walker.
//!
//! Every policy returns a *distribution* over the 4 actions (datasets store it as
//! `actions_proba`, the distillation target). The oracles score each action and turn
//! the scores into probabilities with a softmax at a documented temperature, so the
//! argmax is the oracle's choice and the rest of the mass says how much worse the
//! other moves are:
//!
//! * **TR**: score = −‖p + δₐ − target‖ (−1 m more if the move would bump), τ = 0.03 m.
//!   Greedy descent; at the target it oscillates within 0.11 m, inside the 0.2 m radius.
//! * **TC**: desired heading v = counter-clockwise tangent + 3·(0.6125 − ‖p‖)·radial;
//!   score = cos(δₐ, v) (−2 if it would bump), τ = 0.2. Axis-aligned moves follow the
//!   circle as a staircase.
//! * **TE**: depth-3 look-ahead over all 64 action sequences with the exact task model
//!   (bump rule, chaser rule, reward), plus a potential at the leaf: −|d − 0.45| and a
//!   wall term −4·Σ max(0, 0.25 − distance to wall) and a centre pull −0.3·‖p‖
//!   (ring 0.45 m for the paper variant, 0.6 m for the late one); score of an action = best
//!   sequence starting with it, τ = 0.25.
use crate::arena::{self, ARENA_MAX, Action, CHASER_STEP, Point2};
use crate::env::Env;
use crate::error::{SimError, SimResult};
use crate::rng::SimRng;
use crate::task::{self, EscapeVariant, TC_RADIUS, Task};
use crate::world::chaser_next;

/// A policy over the 4 discrete actions.
pub trait Teacher {
    /// Name recorded in datasets.
    fn name(&self) -> String;
    /// Probabilities of actions 0..4 in the current state (they sum to 1).
    fn probabilities(&mut self, env: &Env) -> [f64; 4];
}

/// How an action is drawn from a teacher's distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// Most probable action (ties → lowest index).
    Greedy,
    /// Sampled from the distribution.
    Sample,
}

/// Draws an action from `probs`.
pub fn select(probs: &[f64; 4], sel: Selection, rng: &mut SimRng) -> Action {
    let i = match sel {
        Selection::Greedy => {
            let mut best = 0;
            for i in 1..4 {
                if probs[i] > probs[best] {
                    best = i;
                }
            }
            best
        }
        Selection::Sample => {
            let u = rng.unit();
            let mut acc = 0.0;
            let mut pick = 3;
            for (i, p) in probs.iter().enumerate() {
                acc += p;
                if u < acc {
                    pick = i;
                    break;
                }
            }
            pick
        }
    };
    Action::ALL[i]
}

/// Softmax of scores at temperature `tau`.
pub fn softmax(scores: &[f64; 4], tau: f64) -> [f64; 4] {
    let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut e = [0.0; 4];
    let mut s = 0.0;
    for i in 0..4 {
        e[i] = ((scores[i] - m) / tau).exp();
        s += e[i];
    }
    for v in &mut e {
        *v /= s;
    }
    e
}

/// The ground-truth oracle of a task.
#[derive(Debug, Clone)]
pub struct Oracle {
    task: Task,
}

impl Oracle {
    /// Oracle for `task`.
    pub fn new(task: Task) -> Oracle {
        Oracle { task }
    }

    /// Raw scores and temperature (exposed for tests and docs).
    pub fn scores(&self, robot: Point2, object: Point2) -> ([f64; 4], f64) {
        match self.task {
            Task::Reach => {
                let mut s = [0.0; 4];
                for a in Action::ALL {
                    let bump = arena::would_bump(robot, a.delta());
                    let next = if bump { robot } else { robot + a.delta() };
                    s[a.index()] = -next.dist(object) - if bump { 1.0 } else { 0.0 };
                }
                (s, 0.03)
            }
            Task::Circle => {
                let r = robot.norm();
                let radial = if r > 1e-6 {
                    robot * (1.0 / r)
                } else {
                    Point2::new(1.0, 0.0)
                };
                let tangent = Point2::new(-radial.y, radial.x);
                let v = tangent + radial * (3.0 * (TC_RADIUS - r));
                let vn = v.norm().max(1e-9);
                let mut s = [0.0; 4];
                for a in Action::ALL {
                    let d = a.delta() * (1.0 / arena::STEP_DISTANCE);
                    let mut sc = (d.x * v.x + d.y * v.y) / vn;
                    if arena::would_bump(robot, a.delta()) {
                        sc -= 2.0;
                    }
                    s[a.index()] = sc;
                }
                (s, 0.2)
            }
            Task::Escape(variant) => {
                let mut s = [0.0; 4];
                for a in Action::ALL {
                    s[a.index()] = escape_value(variant, robot, object, a, ESCAPE_DEPTH);
                }
                (s, 0.25)
            }
        }
    }
}

/// Preferred robot–chaser distance: the middle of the +1 ring (paper) or well beyond
/// the 0.4 m threshold (late variant).
fn escape_ring(variant: EscapeVariant) -> f64 {
    match variant {
        EscapeVariant::Paper => 0.45,
        EscapeVariant::Late => 0.6,
    }
}

fn escape_potential(variant: EscapeVariant, robot: Point2, chaser: Point2) -> f64 {
    let d = robot.dist(chaser);
    let wall = |v: f64| (0.25 - (ARENA_MAX - v.abs())).max(0.0);
    -(d - escape_ring(variant)).abs()
        - 4.0 * (wall(robot.x) + wall(robot.y))
        - CENTRE_PULL * robot.norm()
}

/// Weight of the pull toward the arena centre: orbiting the chaser near the centre
/// keeps the whole orbit inside the box, and the chaser, which follows the robot,
/// is drawn to the centre as well.
const CENTRE_PULL: f64 = 0.3;

/// Look-ahead depth of the TE oracle (4^depth leaves).
const ESCAPE_DEPTH: u32 = 5;

fn escape_value(
    variant: EscapeVariant,
    robot: Point2,
    chaser: Point2,
    a: Action,
    depth: u32,
) -> f64 {
    let bump = arena::would_bump(robot, a.delta());
    let next = if bump { robot } else { robot + a.delta() };
    let ch = chaser_next(chaser, next, CHASER_STEP);
    let r = task::reward_escape(variant, next, ch, bump);
    if depth <= 1 {
        return r + escape_potential(variant, next, ch);
    }
    let best = Action::ALL
        .iter()
        .map(|&b| escape_value(variant, next, ch, b, depth - 1))
        .fold(f64::NEG_INFINITY, f64::max);
    r + 0.95 * best
}

impl Teacher for Oracle {
    fn name(&self) -> String {
        format!("oracle-{}", self.task.name())
    }
    fn probabilities(&mut self, env: &Env) -> [f64; 4] {
        let w = env.world();
        let (s, tau) = self.scores(w.reported.pos, w.object);
        softmax(&s, tau)
    }
}

/// robotics-rl-srl's random policy: uniform over the 4 actions.
#[derive(Debug, Clone, Default)]
pub struct RandomPolicy;

impl Teacher for RandomPolicy {
    fn name(&self) -> String {
        "random".into()
    }
    fn probabilities(&mut self, _env: &Env) -> [f64; 4] {
        [0.25; 4]
    }
}

/// Start position of the grid walker: `(MIN_X + 0.2, MAX_X − 0.2)`.
pub const WALKER_START: Point2 = Point2::new(-0.65, 0.65);

/// robotics-rl-srl's `walkerPath()`: 28 rows of 14 moves along x (alternating +x and
/// −x), each followed by one move along y (−y for the first 14 rows, then +y).
pub fn walker_path() -> Vec<Action> {
    let n = 14;
    let mut p = Vec::with_capacity(2 * n * (n + 1));
    for idx in 0..2 * n {
        let a = if idx % 2 == 0 {
            Action::Forward
        } else {
            Action::Backward
        };
        p.extend(std::iter::repeat_n(a, n));
        p.push(if idx < n { Action::Right } else { Action::Left });
    }
    p
}

/// The grid walker as a policy (one-hot on the path's action; the path repeats).
#[derive(Debug, Clone)]
pub struct GridWalker {
    path: Vec<Action>,
}

impl Default for GridWalker {
    fn default() -> Self {
        GridWalker {
            path: walker_path(),
        }
    }
}

impl GridWalker {
    /// The walker's action at step `t` (0-based).
    pub fn action_at(&self, t: u32) -> Action {
        self.path[t as usize % self.path.len()]
    }
}

impl Teacher for GridWalker {
    fn name(&self) -> String {
        "walker".into()
    }
    fn probabilities(&mut self, env: &Env) -> [f64; 4] {
        let mut p = [0.0; 4];
        p[self.action_at(env.steps()).index()] = 1.0;
        p
    }
}

/// A teacher by name: `oracle` (for `task`), `random`, `walker`.
pub fn by_name(name: &str, task: Task) -> SimResult<Box<dyn Teacher>> {
    match name {
        "oracle" => Ok(Box::new(Oracle::new(task))),
        "random" => Ok(Box::new(RandomPolicy)),
        "walker" => Ok(Box::new(GridWalker::default())),
        other => Err(SimError::UnknownPolicy(other.to_string())),
    }
}
