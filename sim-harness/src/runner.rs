//! Runs whole episodes with a teacher and collects what plots and tests need.
use crate::arena::Point2;
use crate::env::{Env, EnvConfig};
use crate::error::SimResult;
use crate::rng::SimRng;
use crate::teacher::{Selection, Teacher, select};

/// Summary of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Seed the episode started from.
    pub seed: u64,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Steps taken.
    pub steps: u32,
    /// Bumps.
    pub bumps: u32,
    /// Reported robot positions, start first.
    pub robot: Vec<Point2>,
    /// Task object positions, start first.
    pub object: Vec<Point2>,
}

/// Runs one episode of `cfg` from `seed` with `teacher` (training drive model).
pub fn run_episode(
    cfg: EnvConfig,
    seed: u64,
    teacher: &mut dyn Teacher,
    sel: Selection,
) -> SimResult<EpisodeSummary> {
    let mut env = Env::new(cfg, seed)?;
    let mut rng = SimRng::from_seed(seed ^ 0xA5A5_5A5A_0F0F_F0F0);
    let w = env.world();
    let mut s = EpisodeSummary {
        seed,
        total_reward: 0.0,
        steps: 0,
        bumps: 0,
        robot: vec![w.reported.pos],
        object: vec![w.object],
    };
    while !env.is_done() {
        let p = teacher.probabilities(&env);
        let a = select(&p, sel, &mut rng);
        let r = env.step(a)?;
        s.total_reward += r.reward;
        s.bumps += r.bumped as u32;
        s.robot.push(env.world().reported.pos);
        s.object.push(env.world().object);
    }
    s.steps = env.steps();
    Ok(s)
}
