//! An episode as a learning agent sees it: the [`Env`] plus its camera image, rendered and
//! randomised exactly as the datasets record it.
//!
//! The dataset recorder ([`crate::dataset`]) and the Python bindings (`omnidrive.sim`, the
//! gymnasium env) both step through this type, so an RL teacher trained from Python sees
//! the same pixels, for the same seed, as the datasets a student is distilled from:
//! the episode seed fixes the world (start, object, position noise), the renderer's
//! stream (marker size, marker and luminosity noise) and the randomisation's stream (the
//! episode's look, camera and floor clutter, each frame's flicker and sensor noise), each
//! from its own fork so that switching randomisation on changes pixels, never the
//! trajectory.
use crate::arena::{Action, Point2};
use crate::env::{Env, EnvConfig, StepResult};
use crate::env_scene::scene_of;
use crate::error::SimResult;
use crate::ground_truth::GroundTruthState;
use crate::randomize::{EpisodeRandomization, Randomization};
use crate::render::{Image, Look, RenderConfig, Renderer};
use crate::rng::SimRng;

/// Fork of the episode seed that the renderer draws from (marker size, pixel noise).
const RENDER_STREAM: u64 = 0xF4A3;
/// Fork of the episode seed that the randomisation draws from.
const RANDOMIZATION_STREAM: u64 = 0xD0_4A11;

/// How episodes are set up and shown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageEnvConfig {
    /// Task, episode length, position noise.
    pub env: EnvConfig,
    /// Image size and the renderer's own noise.
    pub render: RenderConfig,
    /// Domain randomisation of the images (`None`: the look as it is).
    pub randomization: Option<Randomization>,
}

/// The current episode's rendering state.
#[derive(Debug)]
struct EpisodeView {
    env: Env,
    render_rng: SimRng,
    randomization_rng: SimRng,
    object_scale: f64,
    draw: Option<EpisodeRandomization>,
    /// Index into `ImageEnv::renderers`.
    renderer: usize,
}

/// One environment with image observations, always inside an episode: `new` and `reset`
/// start the episode of a seed and render its first image; `step` moves, scores and
/// renders the next one.
#[derive(Debug)]
pub struct ImageEnv {
    cfg: ImageEnvConfig,
    /// `[0]`: the configured look; `[1]`: the procedural look that randomisation mixes
    /// in, present only when the configured look is another one.
    renderers: Vec<Renderer>,
    frame: Image,
    episode: EpisodeView,
}

impl ImageEnv {
    /// An environment showing `look`, in the episode of `seed`; checks every
    /// configuration value.
    pub fn new(look: &Look, cfg: ImageEnvConfig, seed: u64) -> SimResult<ImageEnv> {
        cfg.env.validate()?;
        if let Some(r) = &cfg.randomization {
            r.validate()?;
        }
        let mut renderers = vec![Renderer::new(look, cfg.render)?];
        if cfg.randomization.is_some_and(|r| r.procedural_mix > 0.0) && look.name != "procedural" {
            renderers.push(Renderer::new(&Look::procedural(), cfg.render)?);
        }
        let frame = renderers[0].new_frame();
        let episode = Self::episode(&cfg, &mut renderers, Env::new(cfg.env, seed)?, seed)?;
        let mut e = ImageEnv { cfg, renderers, frame, episode };
        e.render()?;
        Ok(e)
    }

    /// The configuration.
    pub fn config(&self) -> &ImageEnvConfig {
        &self.cfg
    }

    /// Starts the episode of `seed` (start, object and every draw follow from it) and
    /// renders its first image.
    pub fn reset(&mut self, seed: u64) -> SimResult<&Image> {
        let env = Env::new(self.cfg.env, seed)?;
        self.start(env, seed)
    }

    /// Starts the episode of `seed` with the robot and the object at given positions
    /// (the grid walker's fixed start) and renders its first image.
    pub fn reset_at(&mut self, seed: u64, robot: Point2, object: Point2) -> SimResult<&Image> {
        let env = Env::with_positions(self.cfg.env, seed, robot, object)?;
        self.start(env, seed)
    }

    fn start(&mut self, env: Env, seed: u64) -> SimResult<&Image> {
        self.episode = Self::episode(&self.cfg, &mut self.renderers, env, seed)?;
        self.render()?;
        Ok(&self.frame)
    }

    /// Sets up the rendering of `env`'s episode: the streams of `seed` and the renderer
    /// of the look this episode draws, configured with its draw.
    fn episode(cfg: &ImageEnvConfig, renderers: &mut [Renderer], env: Env, seed: u64) -> SimResult<EpisodeView> {
        let mut render_rng = SimRng::from_seed(seed).fork(RENDER_STREAM);
        let object_scale = 1.0 + render_rng.normal() * 0.05;
        let mut randomization_rng = SimRng::from_seed(seed).fork(RANDOMIZATION_STREAM);
        let mixes_procedural = renderers.len() > 1;
        let draw = cfg.randomization.map(|r| r.draw_episode(&mut randomization_rng, mixes_procedural));
        let renderer = usize::from(draw.as_ref().is_some_and(|d| d.procedural));
        let r = &mut renderers[renderer];
        match &draw {
            Some(d) => {
                r.set_lab_noise_std(d.lab_noise_std)?;
                r.set_distractors(&d.distractors)?;
            }
            None => {
                r.set_lab_noise_std(cfg.render.lab_noise_std)?;
                r.set_distractors(&[])?;
            }
        }
        Ok(EpisodeView { env, render_rng, randomization_rng, object_scale, draw, renderer })
    }

    /// One discrete action: moves, scores, and renders the image of the new state (also
    /// after the last step, so a learner sees the final observation).
    pub fn step(&mut self, action: Action) -> SimResult<StepResult> {
        let r = self.episode.env.step(action)?;
        self.render()?;
        Ok(r)
    }

    fn render(&mut self) -> SimResult<()> {
        let ep = &mut self.episode;
        let renderer = &mut self.renderers[ep.renderer];
        renderer.render(&scene_of(&ep.env, ep.object_scale), &mut ep.render_rng, &mut self.frame);
        if let Some(d) = &ep.draw {
            d.frame_effects(&mut ep.randomization_rng).apply(&mut self.frame, &mut ep.randomization_rng)?;
        }
        Ok(())
    }

    /// The image of the current state.
    pub fn frame(&self) -> &Image {
        &self.frame
    }

    /// The running episode.
    pub fn env(&self) -> &Env {
        &self.episode.env
    }

    /// This episode's randomisation draw (`None` without randomisation).
    pub fn randomization_draw(&self) -> Option<&EpisodeRandomization> {
        self.episode.draw.as_ref()
    }

    /// Ground truth of the current state in layout `omnidrive-state-v1` (reported robot
    /// position, task object, robot − object): what the oracle, the ONNX teachers and the
    /// datasets' `ground_truth_states` see.
    pub fn state(&self) -> GroundTruthState {
        GroundTruthState::of_env(&self.episode.env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Task;

    fn cfg(task: Task, randomization: Option<Randomization>) -> ImageEnvConfig {
        ImageEnvConfig { env: EnvConfig::new(task), render: RenderConfig::new(32, 32), randomization }
    }

    fn rollout(e: &mut ImageEnv, seed: u64, steps: usize) -> (Vec<u8>, f64) {
        let mut pixels = e.reset(seed).unwrap().data.clone();
        let mut reward = 0.0;
        for i in 0..steps {
            let r = e.step(Action::ALL[i % 4]).unwrap();
            reward += r.reward;
            pixels.extend_from_slice(&e.frame().data);
        }
        (pixels, reward)
    }

    #[test]
    fn same_seed_same_pixels_and_rewards_other_seed_differs() {
        let look = Look::procedural();
        let mut a = ImageEnv::new(&look, cfg(Task::Reach, Some(Randomization::STANDARD)), 0).unwrap();
        let mut b = ImageEnv::new(&look, cfg(Task::Reach, Some(Randomization::STANDARD)), 0).unwrap();
        let first = rollout(&mut a, 11, 20);
        rollout(&mut a, 12, 5); // another episode in between must not leak into the next
        assert_eq!(first, rollout(&mut b, 11, 20));
        assert_eq!(first, rollout(&mut a, 11, 20));
        assert_ne!(first.0, rollout(&mut b, 13, 20).0);
    }

    #[test]
    fn randomisation_changes_pixels_not_the_trajectory() {
        let look = Look::procedural();
        let mut plain = ImageEnv::new(&look, cfg(Task::Escape(crate::task::EscapeVariant::Paper), None), 0).unwrap();
        let mut dr = ImageEnv::new(&look, cfg(Task::Escape(crate::task::EscapeVariant::Paper), Some(Randomization::STANDARD)), 0).unwrap();
        plain.reset(5).unwrap();
        dr.reset(5).unwrap();
        let mut differing_frames = 0;
        for i in 0..30 {
            let (rp, rd) = (plain.step(Action::ALL[i % 4]).unwrap(), dr.step(Action::ALL[i % 4]).unwrap());
            assert_eq!(rp, rd);
            assert_eq!(plain.state(), dr.state());
            differing_frames += usize::from(plain.frame().data != dr.frame().data);
        }
        assert_eq!(differing_frames, 30);
    }

    #[test]
    fn runs_to_the_episode_end_then_asks_for_a_reset() {
        let mut e = ImageEnv::new(&Look::procedural(), cfg(Task::Circle, None), 3).unwrap();
        let mut n = 0;
        while !e.step(Action::ALL[n % 4]).unwrap().done {
            n += 1;
        }
        assert_eq!(n + 1, crate::arena::EPISODE_STEPS as usize);
        assert!(matches!(e.step(Action::Forward), Err(crate::error::SimError::EpisodeOver(251))));
        let s = e.state().0;
        assert!(s.iter().all(|v| v.is_finite() && v.abs() <= 2.0), "{s:?}");
        assert_eq!((s[2], s[3]), (0.0, 0.0), "TC's object is the centre marker");
    }
}
