//! An episode: world + task + reward state + termination rules, stepped either by
//! discrete actions (training drive model) or by an external drive (physical model).
use crate::arena::{Action, CHASER_STEP, EPISODE_STEPS, INIT_HALF, Point2};
use crate::error::{SimError, SimResult};
use crate::rng::SimRng;
use crate::task::{RewardState, TC_SHORT_STEPS, TR_SHORT_CONTACTS, Task};
use crate::world::{NoiseConfig, World};

/// Episode configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvConfig {
    /// The task scored.
    pub task: Task,
    /// Position/yaw noise.
    pub noise: NoiseConfig,
    /// DisCoRL's `--short-episodes`: TR ends after 15 contacts, TC after 76 steps.
    pub short_episodes: bool,
    /// Episode length in steps (251 in the original).
    pub max_steps: u32,
}

impl EnvConfig {
    /// The original's settings for `task`.
    pub fn new(task: Task) -> EnvConfig {
        EnvConfig {
            task,
            noise: NoiseConfig::default(),
            short_episodes: false,
            max_steps: EPISODE_STEPS,
        }
    }

    /// Checks ranges; every field must be finite and sensible.
    pub fn validate(&self) -> SimResult<()> {
        if self.max_steps == 0 || self.max_steps > 100_000 {
            return Err(SimError::range(
                "max_steps",
                self.max_steps,
                "1..=100000 steps",
            ));
        }
        let n = self.noise;
        if !(n.pos_std.is_finite() && (0.0..=0.2).contains(&n.pos_std)) {
            return Err(SimError::range("noise.pos_std", n.pos_std, "0..=0.2 m"));
        }
        if !(n.yaw_std.is_finite() && (0.0..=1.0).contains(&n.yaw_std)) {
            return Err(SimError::range("noise.yaw_std", n.yaw_std, "0..=1 rad"));
        }
        Ok(())
    }
}

/// Outcome of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Reward of this step.
    pub reward: f64,
    /// Whether the episode ended with this step.
    pub done: bool,
    /// Whether the move was refused by the arena.
    pub bumped: bool,
}

/// One running episode.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: EnvConfig,
    world: World,
    rewards: RewardState,
    steps: u32,
    done: bool,
    seed: u64,
}

impl Env {
    /// Starts an episode from an explicit seed: start position, task object and every
    /// noise sample follow from it, so the same seed gives the same episode bit for bit.
    pub fn new(cfg: EnvConfig, seed: u64) -> SimResult<Env> {
        cfg.validate()?;
        let mut rng = SimRng::from_seed(seed);
        let start = World::sample_init(&mut rng);
        let (object, yaw) = match cfg.task {
            Task::Reach | Task::Escape(_) => {
                let o = Point2::new(
                    rng.uniform(-INIT_HALF, INIT_HALF),
                    rng.uniform(-INIT_HALF, INIT_HALF),
                );
                (o, rng.uniform(-std::f64::consts::PI, std::f64::consts::PI))
            }
            Task::Circle => (
                Point2::new(0.0, 0.0),
                rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            ),
        };
        let world_rng = rng.fork(1);
        let world = World::new(start, object, yaw, cfg.noise, world_rng);
        Ok(Env {
            cfg,
            world,
            rewards: RewardState::new(),
            steps: 0,
            done: false,
            seed,
        })
    }

    /// Starts with explicit robot and object positions (tests, HIL scenarios).
    pub fn with_positions(
        cfg: EnvConfig,
        seed: u64,
        robot: Point2,
        object: Point2,
    ) -> SimResult<Env> {
        let mut e = Env::new(cfg, seed)?;
        for (name, p) in [("robot", robot), ("object", object)] {
            if !(p.x.is_finite() && p.y.is_finite() && crate::arena::inside_box(p)) {
                let _ = name;
                return Err(SimError::range(
                    "start position",
                    format!("({}, {})", p.x, p.y),
                    "inside the arena [-0.85, 0.85]²",
                ));
            }
        }
        e.world.object = object;
        e.world.set_commanded(crate::world::Pose {
            pos: robot,
            yaw: 0.0,
        });
        Ok(e)
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
    /// The seed this episode was started from.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// The world (read-only).
    pub fn world(&self) -> &World {
        &self.world
    }
    /// The world, mutable (the physical drive model moves the robot through it).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }
    /// Steps taken so far.
    pub fn steps(&self) -> u32 {
        self.steps
    }
    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Training drive model: one discrete action.
    pub fn step(&mut self, action: Action) -> SimResult<StepResult> {
        self.step_with(|w| w.apply_action(action))
    }

    /// Continuous action (dx, dy) ∈ [−0.1, 0.1]².
    pub fn step_continuous(&mut self, dx: f64, dy: f64) -> SimResult<StepResult> {
        let ok = |v: f64| v.is_finite() && (-0.1..=0.1).contains(&v);
        if !ok(dx) || !ok(dy) {
            return Err(SimError::range(
                "continuous action",
                format!("({dx}, {dy})"),
                "each component in [-0.1, 0.1] m",
            ));
        }
        self.step_with(|w| w.apply_displacement(Point2::new(dx, dy)))
    }

    /// One step with any drive: `drive` moves the robot and says whether it bumped.
    /// Then the chaser moves (TE), the reward is computed and termination checked.
    pub fn step_with(&mut self, drive: impl FnOnce(&mut World) -> bool) -> SimResult<StepResult> {
        if self.done {
            return Err(SimError::EpisodeOver(self.steps));
        }
        let contacts_before = self.rewards.contacts;
        let bumped = drive(&mut self.world);
        if let Task::Escape(_) = self.cfg.task {
            self.world.chaser_step(CHASER_STEP);
        }
        self.steps += 1;
        let reward = self.rewards.step(
            self.cfg.task,
            self.world.reported.pos,
            self.world.object,
            bumped,
        );
        let mut done = self.steps >= self.cfg.max_steps;
        if self.cfg.short_episodes {
            match self.cfg.task {
                Task::Reach => done |= contacts_before >= TR_SHORT_CONTACTS,
                Task::Circle => done |= self.steps >= TC_SHORT_STEPS,
                Task::Escape(_) => {}
            }
        }
        self.done = done;
        Ok(StepResult {
            reward,
            done,
            bumped,
        })
    }
}
