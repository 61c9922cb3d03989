//! Closed-loop evaluation: a policy drives the robot through N seeded episodes of a task
//! and the episode rewards are summarised (mean ± std), as robotics-rl-srl evaluates its
//! students and teachers.
//!
//! The policy is anything implementing [`EvalPolicy`]: it is handed the rendered camera
//! frame *and* the episode (ground truth), so the same loop scores a CNN student (which
//! must only look at the frame; the host plugs in the omnidrive runtime running a compiled
//! `.odm`) and a ground-truth teacher. This module knows nothing about the runtime, so the
//! simulator stays independent of it.
//!
//! Episode `i` of an evaluation with base seed `S` runs [`Env::new`] with
//! [`episode_seed`]`(S, i)`; frames are rendered with a renderer RNG forked from the same
//! seed, so an evaluation is reproducible bit for bit and two policies evaluated with the
//! same seed face exactly the same start positions.
use crate::arena::Action;
use crate::env::{Env, EnvConfig};
use crate::error::SimError;
use crate::env_scene::scene_of;
use crate::render::{Image, ImageEffects, Renderer};
use crate::rng::SimRng;
use crate::task::Task;

/// Why an evaluation could not be completed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The simulator refused a configuration or a step.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The policy failed (e.g. the runtime rejected the frame); the message says why.
    #[error("policy `{policy}` failed at episode {episode}, step {step}: {reason}")]
    Policy {
        /// Policy name.
        policy: String,
        /// Episode index (0-based).
        episode: usize,
        /// Step within the episode.
        step: u32,
        /// The policy's own message.
        reason: String,
    },
    /// Zero episodes were asked for.
    #[error("an evaluation needs at least one episode (got --episodes 0)")]
    NoEpisodes,
}

/// A policy under evaluation: one action per step.
pub trait EvalPolicy {
    /// Name shown in tables.
    fn name(&self) -> String;
    /// Chooses the action for the current step. `frame` is the camera image of the current
    /// state at the evaluation's render size; `env` is the ground truth (teachers only).
    fn act(&mut self, frame: &Image, env: &Env) -> Result<Action, String>;
    /// Called at the start of each episode (policies with memory reset it here).
    fn reset(&mut self) {}
}

/// Seed of episode `index` of an evaluation with base `seed` (SplitMix64 of both, so
/// nearby base seeds do not share episodes).
pub fn episode_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Result of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeOutcome {
    /// Seed the episode ran with.
    pub seed: u64,
    /// Sum of the step rewards.
    pub reward: f64,
    /// Steps taken.
    pub steps: u32,
    /// Moves refused by the arena.
    pub bumps: u32,
}

/// Mean, population std-dev (numpy's default, as robotics-rl-srl reports), min, max.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// Summarises `values` (`None` when empty or when a value is not finite).
pub fn summarize(values: &[f64]) -> Option<Summary> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(Summary { n: values.len(), mean, std: var.sqrt(), min, max })
}

/// An evaluation's episodes and their summary.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// Task evaluated.
    pub task: Task,
    /// Policy name.
    pub policy: String,
    /// Base seed.
    pub seed: u64,
    /// Per-episode outcomes, in order.
    pub episodes: Vec<EpisodeOutcome>,
    /// Summary of the episode rewards.
    pub reward: Summary,
}

/// Runs one episode of `cfg` with `seed`, rendering every state with `renderer` and then
/// applying `effects` to the frame (a held-out camera perturbation, or
/// [`ImageEffects::NONE`]). The effects draw from their own stream, so a perturbed and an
/// unperturbed evaluation of the same seed start from the same states and scenes.
pub fn run_episode(
    cfg: EnvConfig,
    seed: u64,
    renderer: &mut Renderer,
    effects: &ImageEffects,
    frame: &mut Image,
    policy: &mut dyn EvalPolicy,
    episode: usize,
) -> Result<EpisodeOutcome, EvalError> {
    let mut env = Env::new(cfg, seed)?;
    let mut render_rng = SimRng::from_seed(seed).fork(0x7265_6e64); // "rend"
    let mut effects_rng = SimRng::from_seed(seed).fork(0x7065_7274); // "pert"
    // The original draws the target marker's size once per episode: N(1, 0.05).
    let object_scale = (1.0 + 0.05 * render_rng.normal()).clamp(0.8, 1.2);
    policy.reset();
    let (mut reward, mut bumps) = (0.0, 0u32);
    while !env.is_done() {
        renderer.render(&scene_of(&env, object_scale), &mut render_rng, frame);
        effects.apply(frame, &mut effects_rng)?;
        let action = policy.act(frame, &env).map_err(|reason| EvalError::Policy {
            policy: policy.name(),
            episode,
            step: env.steps(),
            reason,
        })?;
        let r = env.step(action)?;
        reward += r.reward;
        bumps += u32::from(r.bumped);
    }
    Ok(EpisodeOutcome { seed, reward, steps: env.steps(), bumps })
}

/// Evaluates `policy` on `episodes` seeded episodes of `cfg`; `on_episode` is called after
/// each one (progress bars, logs).
pub fn evaluate(
    cfg: EnvConfig,
    episodes: usize,
    seed: u64,
    renderer: &mut Renderer,
    policy: &mut dyn EvalPolicy,
    on_episode: impl FnMut(usize, &EpisodeOutcome),
) -> Result<EvalReport, EvalError> {
    evaluate_with_effects(cfg, episodes, seed, renderer, &ImageEffects::NONE, policy, on_episode)
}

/// [`evaluate`] with camera `effects` applied to every frame (the robustness evaluation).
pub fn evaluate_with_effects(
    cfg: EnvConfig,
    episodes: usize,
    seed: u64,
    renderer: &mut Renderer,
    effects: &ImageEffects,
    policy: &mut dyn EvalPolicy,
    mut on_episode: impl FnMut(usize, &EpisodeOutcome),
) -> Result<EvalReport, EvalError> {
    effects.validate()?;
    if episodes == 0 {
        return Err(EvalError::NoEpisodes);
    }
    cfg.validate()?;
    let mut frame = renderer.new_frame();
    let mut out = Vec::with_capacity(episodes);
    for i in 0..episodes {
        let o = run_episode(cfg, episode_seed(seed, i), renderer, effects, &mut frame, policy, i)?;
        on_episode(i, &o);
        out.push(o);
    }
    let rewards: Vec<f64> = out.iter().map(|o| o.reward).collect();
    let reward = summarize(&rewards).ok_or(EvalError::Sim(SimError::range(
        "episode reward",
        "non-finite",
        "finite rewards (a task reward produced NaN/inf)",
    )))?;
    Ok(EvalReport { task: cfg.task, policy: policy.name(), seed, episodes: out, reward })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arena::Point2;
    use crate::render::{Look, RenderConfig};

    /// Walks straight at the object, from ground truth (an oracle of the simplest kind).
    struct Greedy;
    impl EvalPolicy for Greedy {
        fn name(&self) -> String {
            "greedy".into()
        }
        fn act(&mut self, _f: &Image, env: &Env) -> Result<Action, String> {
            let d: Point2 = env.world().object - env.world().reported.pos;
            Ok(if d.x.abs() > d.y.abs() {
                if d.x > 0.0 { Action::Forward } else { Action::Backward }
            } else if d.y > 0.0 {
                Action::Left
            } else {
                Action::Right
            })
        }
    }

    /// Always the same action: bumps into a wall and stays there.
    struct Constant(Action);
    impl EvalPolicy for Constant {
        fn name(&self) -> String {
            format!("constant {:?}", self.0)
        }
        fn act(&mut self, f: &Image, _env: &Env) -> Result<Action, String> {
            if f.data.len() != (f.width * f.height * 3) as usize {
                return Err("frame size mismatch".into());
            }
            Ok(self.0)
        }
    }

    struct Failing;
    impl EvalPolicy for Failing {
        fn name(&self) -> String {
            "failing".into()
        }
        fn act(&mut self, _f: &Image, env: &Env) -> Result<Action, String> {
            if env.steps() == 3 { Err("no decision".into()) } else { Ok(Action::Left) }
        }
    }

    fn renderer() -> Renderer {
        Renderer::new(&Look::procedural(), RenderConfig::new(32, 32)).unwrap()
    }

    fn short(task: Task) -> EnvConfig {
        EnvConfig { max_steps: 40, ..EnvConfig::new(task) }
    }

    #[test]
    fn summary_is_numpy_mean_and_population_std() {
        let s = summarize(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((s.n, s.mean, s.min, s.max), (4, 2.5, 1.0, 4.0));
        assert!((s.std - 1.118_033_988_749_895).abs() < 1e-12);
        assert!(summarize(&[]).is_none());
        assert!(summarize(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn episode_seeds_are_distinct_and_stable() {
        let a: Vec<u64> = (0..100).map(|i| episode_seed(7, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(b.len(), 100);
        assert_eq!(episode_seed(7, 3), a[3]);
        assert_ne!(episode_seed(8, 0), episode_seed(7, 1));
    }

    #[test]
    fn greedy_reacher_scores_and_a_wall_hugger_is_punished() {
        let mut r = renderer();
        let g = evaluate(short(Task::Reach), 5, 1, &mut r, &mut Greedy, |_, _| {}).unwrap();
        assert_eq!(g.episodes.len(), 5);
        assert!(g.episodes.iter().all(|e| e.steps == 40));
        // Starts are at most 1.98 m apart: 20 steps reach the target, then +1 per step.
        assert!(g.reward.mean > 10.0, "greedy TR mean {}", g.reward.mean);
        let w = evaluate(short(Task::Reach), 5, 1, &mut r, &mut Constant(Action::Left), |_, _| {}).unwrap();
        assert!(w.episodes.iter().all(|e| e.bumps >= 40 - 16), "{:?}", w.episodes);
        assert!(w.reward.mean < g.reward.mean);
    }

    #[test]
    fn same_seed_same_report_and_callback_sees_every_episode() {
        let mut r = renderer();
        let mut seen = Vec::new();
        let a = evaluate(short(Task::Escape(crate::task::EscapeVariant::Paper)), 3, 9, &mut r, &mut Greedy, |i, o| {
            seen.push((i, o.reward))
        })
        .unwrap();
        let b = evaluate(short(Task::Escape(crate::task::EscapeVariant::Paper)), 3, 9, &mut r, &mut Greedy, |_, _| {}).unwrap();
        assert_eq!(a, b);
        assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(seen[1].1, a.episodes[1].reward);
    }

    #[test]
    fn errors_are_typed() {
        let mut r = renderer();
        assert!(matches!(evaluate(short(Task::Circle), 0, 0, &mut r, &mut Greedy, |_, _| {}), Err(EvalError::NoEpisodes)));
        let e = evaluate(short(Task::Circle), 2, 0, &mut r, &mut Failing, |_, _| {}).unwrap_err();
        match e {
            EvalError::Policy { episode, step, ref reason, .. } => {
                assert_eq!((episode, step, reason.as_str()), (0, 3, "no decision"));
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(e.to_string().contains("step 3"));
        let bad = EnvConfig { max_steps: 0, ..EnvConfig::new(Task::Circle) };
        assert!(matches!(evaluate(bad, 1, 0, &mut r, &mut Greedy, |_, _| {}), Err(EvalError::Sim(_))));
    }
}
