//! Datasets in robotics-rl-srl's layout (`state_representation/episode_saver.py`):
//!
//! ```text
//! NAME/record_000/frame000000.jpg …   one folder per episode, one jpg per observation
//! NAME/preprocessed_data.npz          actions int64 (N,), actions_proba float32 (N,4),
//!                                     rewards int64 (N,) for TR/TE, float64 for TC,
//!                                     episode_starts bool (N,)
//! NAME/ground_truth.npz               target_positions float64 (E,2),
//!                                     ground_truth_states float64 (N,2),
//!                                     object_positions float64 (N,2),
//!                                     images_path <U (N,) "NAME/record_000/frame000000"
//! NAME/dataset_config.json            relative_pos, max_dist + what made the dataset
//! NAME/env_globals.json               the environment constants
//! ```
//!
//! As in the saver, an episode of T steps stores T observations (the reset frame and the
//! frames after steps 1..T−1; the frame after the last step is not kept) and T actions.
//! Sampling modes: on-policy (the teacher acts), grid walker (the walker acts, the
//! teacher's action and probabilities are recorded, robot starts at (−0.65, 0.65)),
//! random (uniform random actions, recorded with uniform probabilities), driven (an image
//! policy — typically the student being trained — drives on the frames it would see, the
//! teacher's action and probabilities are recorded: one round of DAgger, which shows the
//! student the states its own mistakes lead to; [`write_dataset_driven`]).
//!
//! `object_positions` is omnidrive's addition (robotics-rl-srl's loaders ignore unknown
//! keys): the task object at each observation (TR target, TC centre, TE chaser). The saver
//! only keeps the object's position at reset (`target_positions`), which is stale for the
//! moving TE chaser; a ground-truth teacher fitted on a dataset needs the per-step value.
//! The teacher is the task's oracle by default; [`write_dataset_with`] takes any
//! [`Teacher`] (e.g. an ONNX policy on ground-truth state) and records its name.
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2};
use ndarray_npy::{NpzReader, NpzWriter};
use serde_json::json;

use crate::arena::{Action, Point2};
use crate::env::{Env, EnvConfig};
use crate::error::{SimError, SimResult};
use crate::eval::EvalPolicy;
use crate::image_env::{ImageEnv, ImageEnvConfig};
use crate::npy_text::UnicodeArray;
use crate::render::{Image, Look, RenderConfig};
use crate::randomize::Randomization;
use crate::rng::SimRng;
use crate::task::Task;
use crate::teacher::{GridWalker, Oracle, RandomPolicy, Selection, Teacher, WALKER_START, select};

/// How actions are chosen while recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplingMode {
    /// The teacher drives (actions sampled from its distribution).
    OnPolicy,
    /// robotics-rl-srl's grid walker drives; the teacher's choice is recorded.
    GridWalker,
    /// Uniform random actions.
    Random,
    /// An image policy (the driver, e.g. the student) drives; the teacher's choice is
    /// recorded (DAgger). Needs [`write_dataset_driven`].
    Driven,
}

impl std::str::FromStr for SamplingMode {
    type Err = SimError;
    fn from_str(s: &str) -> SimResult<Self> {
        match s {
            "on-policy" | "onpolicy" | "oracle" => Ok(SamplingMode::OnPolicy),
            "walker" | "grid-walker" => Ok(SamplingMode::GridWalker),
            "random" => Ok(SamplingMode::Random),
            "driven" | "dagger" => Ok(SamplingMode::Driven),
            other => Err(SimError::UnknownPolicy(other.to_string())),
        }
    }
}

impl SamplingMode {
    /// The mode's name as `dataset_config.json` records it (`policy`).
    pub fn name(self) -> &'static str {
        match self {
            SamplingMode::OnPolicy => "on-policy",
            SamplingMode::GridWalker => "walker",
            SamplingMode::Random => "random",
            SamplingMode::Driven => "driven",
        }
    }
}

/// What to record.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Output folder (created; must not exist yet or be empty).
    pub dir: PathBuf,
    /// The task.
    pub task: Task,
    /// Episodes to record (1..=100000).
    pub episodes: u32,
    /// Base seed; episode i uses `seed + i`.
    pub seed: u64,
    /// Sampling mode.
    pub mode: SamplingMode,
    /// Image size.
    pub render: RenderConfig,
    /// Action selection of the teacher in on-policy mode.
    pub selection: Selection,
    /// Short episodes (DisCoRL `--short-episodes`).
    pub short_episodes: bool,
    /// JPEG quality 1..=100 (cv2.imwrite's default is 95).
    pub jpeg_quality: u8,
    /// Domain randomisation of the frames (`None`: the look exactly as configured).
    pub randomization: Option<Randomization>,
}

impl DatasetConfig {
    /// Defaults: 224×224 frames, on-policy with sampling, quality 95.
    pub fn new(dir: impl Into<PathBuf>, task: Task, episodes: u32, seed: u64) -> Self {
        DatasetConfig {
            dir: dir.into(),
            task,
            episodes,
            seed,
            mode: SamplingMode::OnPolicy,
            render: RenderConfig::new(224, 224),
            selection: Selection::Sample,
            short_episodes: false,
            jpeg_quality: 95,
            randomization: None,
        }
    }
    fn validate(&self) -> SimResult<()> {
        if !(1..=100_000).contains(&self.episodes) {
            return Err(SimError::range("episodes", self.episodes, "1..=100000"));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(SimError::range(
                "jpeg_quality",
                self.jpeg_quality,
                "1..=100",
            ));
        }
        if let Some(r) = &self.randomization {
            r.validate()?;
        }
        self.render.validate()
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Dataset folder.
    pub dir: PathBuf,
    /// Rows (= frames = actions).
    pub rows: usize,
    /// Episodes.
    pub episodes: usize,
    /// Mean episode reward.
    pub mean_reward: f64,
}

#[derive(Default)]
struct Columns {
    actions: Vec<i64>,
    proba: Vec<[f32; 4]>,
    rewards: Vec<f64>,
    starts: Vec<bool>,
    targets: Vec<Point2>,
    states: Vec<Point2>,
    /// Per-step task object; empty for merged datasets whose sources lack it.
    objects: Vec<Point2>,
    paths: Vec<String>,
}

fn dataset_name(dir: &Path) -> String {
    dir.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into())
}

fn prepare_dir(dir: &Path) -> SimResult<()> {
    if dir.exists() {
        let mut it = fs::read_dir(dir).map_err(|e| SimError::io(dir, e))?;
        if it.next().is_some() {
            return Err(SimError::Dataset {
                path: dir.into(),
                reason: "folder exists and is not empty; choose a new name or remove it".into(),
            });
        }
    }
    fs::create_dir_all(dir).map_err(|e| SimError::io(dir, e))
}

fn save_jpeg(frame: &Image, path: &Path, quality: u8) -> SimResult<()> {
    let f = fs::File::create(path).map_err(|e| SimError::io(path, e))?;
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(BufWriter::new(f), quality);
    enc.encode(
        &frame.data,
        frame.width,
        frame.height,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| SimError::Dataset {
        path: path.into(),
        reason: e.to_string(),
    })
}

/// Records a dataset with the task's oracle as teacher. `progress(done_steps,
/// total_steps)` is called after every step.
pub fn write_dataset(
    cfg: &DatasetConfig,
    look: &Look,
    progress: &mut dyn FnMut(u64, u64),
) -> SimResult<DatasetSummary> {
    write_dataset_with(cfg, look, &mut Oracle::new(cfg.task), progress)
}

/// What one episode's randomisation drew (`randomization.json`).
fn draw_json(ep: u32, seed: u64, d: &crate::randomize::EpisodeRandomization) -> serde_json::Value {
    let b = &d.base;
    json!({
        "episode": ep, "seed": seed, "look": if d.procedural { "procedural" } else { "dataset" },
        "lab_noise_std": d.lab_noise_std, "gain": b.gain, "contrast": b.contrast,
        "camera": { "shift_x": b.camera.shift_x, "shift_y": b.camera.shift_y,
                    "roll_deg": b.camera.roll_deg, "zoom": b.camera.zoom },
        "blur_sigma": b.blur_sigma, "noise_std": b.noise_std, "jpeg_quality": b.jpeg_quality,
        "distractors": d.distractors.len(),
    })
}

/// A teacher distribution that cannot be stored as `actions_proba`.
fn check_probabilities(p: &[f64; 4]) -> Result<(), String> {
    if p.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(format!("non-finite or negative probabilities {p:?}"));
    }
    let s: f64 = p.iter().sum();
    if (s - 1.0).abs() > 1e-4 {
        return Err(format!("probabilities {p:?} sum to {s}, not 1"));
    }
    Ok(())
}

/// Records a dataset labelled (and, on-policy, driven) by `teacher`; its
/// [`Teacher::name`] is stored as `teacher` in `dataset_config.json`.
pub fn write_dataset_with(
    cfg: &DatasetConfig,
    look: &Look,
    teacher: &mut dyn Teacher,
    progress: &mut dyn FnMut(u64, u64),
) -> SimResult<DatasetSummary> {
    record(cfg, look, teacher, None, progress)
}

/// Records a dataset in [`SamplingMode::Driven`]: `driver` chooses every action from the
/// frame it is shown (the dataset's frame after domain randomisation, before JPEG — what a
/// policy sees in `omnidrive eval`), `teacher` labels each state with its greedy action and
/// probabilities. `cfg.mode` must be `Driven`; the driver's name goes to
/// `dataset_config.json` (`driver`).
pub fn write_dataset_driven(
    cfg: &DatasetConfig,
    look: &Look,
    teacher: &mut dyn Teacher,
    driver: &mut dyn EvalPolicy,
    progress: &mut dyn FnMut(u64, u64),
) -> SimResult<DatasetSummary> {
    record(cfg, look, teacher, Some(driver), progress)
}

fn record(
    cfg: &DatasetConfig,
    look: &Look,
    teacher: &mut dyn Teacher,
    mut driver: Option<&mut dyn EvalPolicy>,
    progress: &mut dyn FnMut(u64, u64),
) -> SimResult<DatasetSummary> {
    cfg.validate()?;
    if (cfg.mode == SamplingMode::Driven) != driver.is_some() {
        return Err(SimError::Dataset {
            path: cfg.dir.clone(),
            reason: if driver.is_some() {
                format!("a driver policy was given but the sampling mode is {}; use mode driven", cfg.mode.name())
            } else {
                "sampling mode driven needs a driver policy (write_dataset_driven; \
                 `omnidrive sim dataset --mode driven --driver MODEL.odm`)"
                    .to_string()
            },
        });
    }
    prepare_dir(&cfg.dir)?;
    let name = dataset_name(&cfg.dir);
    let env_cfg = EnvConfig {
        short_episodes: cfg.short_episodes,
        ..EnvConfig::new(cfg.task)
    };
    let view_cfg = ImageEnvConfig { env: env_cfg, render: cfg.render, randomization: cfg.randomization };
    let mut view = ImageEnv::new(look, view_cfg, cfg.seed)?;
    let mut episode_draws = Vec::new();
    let mut random = RandomPolicy;
    let walker = GridWalker::default();
    let mut cols = Columns::default();
    let total = cfg.episodes as u64 * env_cfg.max_steps as u64;
    let mut done_steps = 0u64;
    let mut reward_sum = 0.0;
    for ep in 0..cfg.episodes {
        let seed = cfg.seed.wrapping_add(ep as u64);
        if cfg.mode == SamplingMode::GridWalker {
            let object = Env::new(env_cfg, seed)?.world().object;
            view.reset_at(seed, WALKER_START, object)?;
        } else {
            view.reset(seed)?;
        }
        if let Some(d) = driver.as_deref_mut() {
            d.reset();
        }
        let mut rng = SimRng::from_seed(seed).fork(0xDA7A);
        if let Some(d) = view.randomization_draw() {
            episode_draws.push(draw_json(ep, seed, d));
        }
        let record = format!("record_{ep:03}");
        let rec_dir = cfg.dir.join(&record);
        fs::create_dir_all(&rec_dir).map_err(|e| SimError::io(&rec_dir, e))?;
        let write_obs = |view: &ImageEnv, step: u32, cols: &mut Columns| -> SimResult<()> {
            save_jpeg(view.frame(), &rec_dir.join(format!("frame{step:06}.jpg")), cfg.jpeg_quality)?;
            let env = view.env();
            cols.paths.push(format!("{name}/{record}/frame{step:06}"));
            cols.states.push(env.world().reported.pos);
            cols.objects.push(env.world().object);
            Ok(())
        };
        cols.starts.push(true);
        cols.targets.push(view.env().world().object);
        write_obs(&view, 0, &mut cols)?;
        let mut step = 0u32;
        loop {
            let env = view.env();
            let (probs, act) = match cfg.mode {
                SamplingMode::OnPolicy => {
                    let p = teacher.probabilities(env);
                    (p, select(&p, cfg.selection, &mut rng))
                }
                SamplingMode::GridWalker => {
                    let p = teacher.probabilities(env);
                    (p, walker.action_at(env.steps()))
                }
                SamplingMode::Random => {
                    let p = random.probabilities(env);
                    (p, select(&p, Selection::Sample, &mut rng))
                }
                SamplingMode::Driven => {
                    let p = teacher.probabilities(env);
                    let Some(d) = driver.as_deref_mut() else {
                        unreachable!("checked at the top: mode Driven comes with a driver")
                    };
                    let a = d.act(view.frame(), env).map_err(|why| SimError::Dataset {
                        path: cfg.dir.clone(),
                        reason: format!("driver `{}` at episode {ep}, step {step}: {why}", d.name()),
                    })?;
                    (p, a)
                }
            };
            check_probabilities(&probs).map_err(|why| SimError::Dataset {
                path: cfg.dir.clone(),
                reason: format!(
                    "teacher `{}` at episode {ep}, step {step}: {why}",
                    teacher.name()
                ),
            })?;
            let recorded: Action = if matches!(cfg.mode, SamplingMode::GridWalker | SamplingMode::Driven) {
                select(&probs, Selection::Greedy, &mut rng)
            } else {
                act
            };
            let r = view.step(act)?;
            step += 1;
            done_steps += 1;
            progress(done_steps, total);
            reward_sum += r.reward;
            cols.actions.push(recorded.index() as i64);
            cols.proba.push(probs.map(|v| v as f32));
            cols.rewards.push(r.reward);
            if r.done {
                break;
            }
            cols.starts.push(false);
            write_obs(&view, step, &mut cols)?;
        }
    }
    write_arrays(&cfg.dir, cfg.task, &cols)?;
    if let Some(r) = &cfg.randomization {
        write_json(
            &cfg.dir.join("randomization.json"),
            &json!({ "ranges": r.to_json(), "episodes": episode_draws }),
        )?;
    }
    let labeller = match cfg.mode {
        SamplingMode::Random => random.name(),
        _ => teacher.name(),
    };
    write_config(cfg, &name, &labeller, driver.map(|d| d.name()))?;
    Ok(DatasetSummary {
        dir: cfg.dir.clone(),
        rows: cols.actions.len(),
        episodes: cfg.episodes as usize,
        mean_reward: reward_sum / cfg.episodes as f64,
    })
}

fn npz_err(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Dataset {
        path: path.into(),
        reason: e.to_string(),
    }
}

fn points(v: &[Point2]) -> Array2<f64> {
    Array2::from_shape_fn((v.len(), 2), |(i, j)| if j == 0 { v[i].x } else { v[i].y })
}

/// Rewards are integers for TR and TE (the original's rewards are Python ints there).
fn integer_rewards(task: Task) -> bool {
    !matches!(task, Task::Circle)
}

fn write_arrays(dir: &Path, task: Task, c: &Columns) -> SimResult<()> {
    write_npz_files(dir, c, integer_rewards(task))
}

fn write_npz_files(dir: &Path, c: &Columns, int_rewards: bool) -> SimResult<()> {
    let p = dir.join("preprocessed_data.npz");
    let f = fs::File::create(&p).map_err(|e| SimError::io(&p, e))?;
    let mut npz = NpzWriter::new(BufWriter::new(f));
    npz.add_array("actions", &Array1::from(c.actions.clone()))
        .map_err(|e| npz_err(&p, e))?;
    let proba = Array2::from_shape_fn((c.proba.len(), 4), |(i, j)| c.proba[i][j]);
    npz.add_array("actions_proba", &proba)
        .map_err(|e| npz_err(&p, e))?;
    if int_rewards {
        npz.add_array(
            "rewards",
            &Array1::from(
                c.rewards
                    .iter()
                    .map(|&r| r.round() as i64)
                    .collect::<Vec<_>>(),
            ),
        )
        .map_err(|e| npz_err(&p, e))?;
    } else {
        npz.add_array("rewards", &Array1::from(c.rewards.clone()))
            .map_err(|e| npz_err(&p, e))?;
    }
    npz.add_array("episode_starts", &Array1::from(c.starts.clone()))
        .map_err(|e| npz_err(&p, e))?;
    npz.finish().map_err(|e| npz_err(&p, e))?;

    let p = dir.join("ground_truth.npz");
    let f = fs::File::create(&p).map_err(|e| SimError::io(&p, e))?;
    let mut npz = NpzWriter::new(BufWriter::new(f));
    npz.add_array("target_positions", &points(&c.targets))
        .map_err(|e| npz_err(&p, e))?;
    npz.add_array("ground_truth_states", &points(&c.states))
        .map_err(|e| npz_err(&p, e))?;
    if !c.objects.is_empty() {
        npz.add_array("object_positions", &points(&c.objects))
            .map_err(|e| npz_err(&p, e))?;
    }
    npz.add_array("images_path", &UnicodeArray(c.paths.clone()))
        .map_err(|e| npz_err(&p, e))?;
    npz.finish().map_err(|e| npz_err(&p, e))?;
    Ok(())
}

fn write_json(path: &Path, v: &serde_json::Value) -> SimResult<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| npz_err(path, e))?;
    fs::write(path, s).map_err(|e| SimError::io(path, e))
}

fn write_config(cfg: &DatasetConfig, name: &str, teacher: &str, driver: Option<String>) -> SimResult<()> {
    let mut conf = json!({
        "relative_pos": false,
        "max_dist": "0",
        "name": name,
        "task": cfg.task.name(),
        "policy": cfg.mode.name(),
        "teacher": teacher,
        "seed": cfg.seed,
        "episodes": cfg.episodes,
        "img_shape": [cfg.render.height, cfg.render.width, 3],
        "short_episodes": cfg.short_episodes,
        "randomization": cfg.randomization.map(|r| r.to_json()),
        "episode_seeds": [cfg.seed, cfg.seed + u64::from(cfg.episodes) - 1],
        "generator": concat!("omnidrive-sim ", env!("CARGO_PKG_VERSION")),
    });
    if let Some(d) = driver {
        conf["driver"] = d.into();
    }
    write_json(&cfg.dir.join("dataset_config.json"), &conf)?;
    let globals = json!({
        "MAX_STEPS": 250, "STEP_DISTANCE": 0.1, "STEP_DISTANCE_TARGET": 0.05,
        "MIN_X": -0.85, "MAX_X": 0.85, "MIN_Y": -0.85, "MAX_Y": 0.85,
        "INIT_MIN_X": -0.7, "INIT_MAX_X": 0.7, "INIT_MIN_Y": -0.7, "INIT_MAX_Y": 0.7,
        "DIST_TO_TARGET_THRESHOLD": 0.2, "RADIUS": 0.6125, "RL_CONTROL_FREQ": 20.0,
        "N_DISCRETE_ACTIONS": 4, "RENDER_HEIGHT": cfg.render.height, "RENDER_WIDTH": cfg.render.width,
        "simple_continual_target": cfg.task == Task::Reach,
        "circular_continual_move": cfg.task == Task::Circle,
        "escape_continual_move": matches!(cfg.task, Task::Escape(_)),
        "short_episodes": cfg.short_episodes, "is_discrete": true,
    });
    write_json(&cfg.dir.join("env_globals.json"), &globals)
}

fn read_npz(path: &Path) -> SimResult<NpzReader<fs::File>> {
    let f = fs::File::open(path).map_err(|e| SimError::io(path, e))?;
    NpzReader::new(f).map_err(|e| npz_err(path, e))
}

/// Concatenates task datasets into `out` (robotics-rl-srl's `dataset_merger.py`):
/// episodes keep their order, record folders are renumbered and copied, `images_path`
/// is rewritten to the new name, `dataset_config.json` lists the sources, and the first
/// source's `env_globals.json` is copied as the merger does (without it, merging the merged
/// folder again — DisCoRL's way of joining three tasks — fails in robotics-rl-srl).
pub fn merge_datasets(sources: &[PathBuf], out: &Path) -> SimResult<DatasetSummary> {
    if sources.len() < 2 {
        return Err(SimError::range(
            "merge sources",
            sources.len(),
            "at least 2 datasets",
        ));
    }
    let globals = sources[0].join("env_globals.json");
    if !globals.is_file() {
        return Err(SimError::Dataset {
            path: sources[0].clone(),
            reason: "no env_globals.json; a merged dataset takes the first source's \
                     (re-record the source with `omnidrive sim dataset`, or copy one in)"
                .into(),
        });
    }
    prepare_dir(out)?;
    let name = dataset_name(out);
    let mut c = Columns::default();
    let mut int_rewards = true;
    let mut all_objects = true;
    let mut record_base = 0usize;
    let mut src_info = Vec::new();
    for src in sources {
        let pre = src.join("preprocessed_data.npz");
        let mut npz = read_npz(&pre)?;
        let actions: Array1<i64> = npz.by_name("actions.npy").map_err(|e| npz_err(&pre, e))?;
        let proba: Array2<f32> = npz
            .by_name("actions_proba.npy")
            .map_err(|e| npz_err(&pre, e))?;
        let starts: Array1<bool> = npz
            .by_name("episode_starts.npy")
            .map_err(|e| npz_err(&pre, e))?;
        let rewards: Vec<f64> = match npz
            .by_name::<ndarray::OwnedRepr<i64>, ndarray::Ix1>("rewards.npy")
        {
            Ok(r) => r.iter().map(|&v| v as f64).collect(),
            Err(_) => {
                int_rewards = false;
                let r: Array1<f64> = npz.by_name("rewards.npy").map_err(|e| npz_err(&pre, e))?;
                r.to_vec()
            }
        };
        let gt = src.join("ground_truth.npz");
        let mut g = read_npz(&gt)?;
        let targets: Array2<f64> = g
            .by_name("target_positions.npy")
            .map_err(|e| npz_err(&gt, e))?;
        let states: Array2<f64> = g
            .by_name("ground_truth_states.npy")
            .map_err(|e| npz_err(&gt, e))?;
        // optional (robotics-rl-srl's own datasets lack it): kept only if every source has it
        let objects: Option<Array2<f64>> = g.by_name("object_positions.npy").ok();
        let n = actions.len();
        if proba.nrows() != n
            || starts.len() != n
            || rewards.len() != n
            || states.nrows() != n
            || objects.as_ref().is_some_and(|o| o.nrows() != n)
        {
            return Err(SimError::Dataset {
                path: src.clone(),
                reason: format!("column lengths differ ({n} actions)"),
            });
        }
        // records and frames in order
        let mut records: Vec<PathBuf> = fs::read_dir(src)
            .map_err(|e| SimError::io(src, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_dir()
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with("record_"))
            })
            .collect();
        records.sort();
        if records.len() != targets.nrows() {
            return Err(SimError::Dataset {
                path: src.clone(),
                reason: format!(
                    "{} record folders but {} episodes",
                    records.len(),
                    targets.nrows()
                ),
            });
        }
        let mut frames = 0usize;
        for (k, rec) in records.iter().enumerate() {
            let new_rec = format!("record_{:03}", record_base + k);
            let dst = out.join(&new_rec);
            fs::create_dir_all(&dst).map_err(|e| SimError::io(&dst, e))?;
            let mut files: Vec<PathBuf> = fs::read_dir(rec)
                .map_err(|e| SimError::io(rec, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            files.sort();
            for f in files {
                let fname = f
                    .file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                fs::copy(&f, dst.join(&fname)).map_err(|e| SimError::io(&f, e))?;
                let stem = fname.trim_end_matches(".jpg");
                c.paths.push(format!("{name}/{new_rec}/{stem}"));
                frames += 1;
            }
        }
        if frames != n {
            return Err(SimError::Dataset {
                path: src.clone(),
                reason: format!("{frames} frames but {n} rows"),
            });
        }
        record_base += records.len();
        c.actions.extend(actions.iter());
        c.proba
            .extend(proba.rows().into_iter().map(|r| [r[0], r[1], r[2], r[3]]));
        c.rewards.extend(rewards);
        c.starts.extend(starts.iter());
        c.targets
            .extend(targets.rows().into_iter().map(|r| Point2::new(r[0], r[1])));
        c.states
            .extend(states.rows().into_iter().map(|r| Point2::new(r[0], r[1])));
        match objects {
            Some(o) if all_objects => c
                .objects
                .extend(o.rows().into_iter().map(|r| Point2::new(r[0], r[1]))),
            _ => all_objects = false,
        }
        src_info.push(
            json!({ "path": src.display().to_string(), "rows": n, "episodes": records.len() }),
        );
    }
    if !all_objects {
        c.objects.clear();
    }
    write_npz_files(out, &c, int_rewards)?;
    write_json(
        &out.join("dataset_config.json"),
        &json!({ "relative_pos": false, "max_dist": "0", "name": name, "merged_from": src_info }),
    )?;
    let dst = out.join("env_globals.json");
    fs::copy(&globals, &dst).map_err(|e| SimError::io(&dst, e))?;
    let episodes = c.targets.len();
    let mean = c.rewards.iter().sum::<f64>() / episodes.max(1) as f64;
    Ok(DatasetSummary {
        dir: out.into(),
        rows: c.actions.len(),
        episodes,
        mean_reward: mean,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A teacher that always prefers +x, or returns NaN when `broken`.
    struct Fixed {
        broken: bool,
    }

    impl Teacher for Fixed {
        fn name(&self) -> String {
            "fixed-test".into()
        }
        fn probabilities(&mut self, _env: &Env) -> [f64; 4] {
            if self.broken {
                [f64::NAN; 4]
            } else {
                [0.7, 0.1, 0.1, 0.1]
            }
        }
    }

    fn cfg(dir: &Path, task: Task) -> DatasetConfig {
        DatasetConfig {
            render: RenderConfig::new(16, 16),
            selection: Selection::Greedy,
            short_episodes: true,
            ..DatasetConfig::new(dir, task, 1, 3)
        }
    }

    #[test]
    fn records_the_moving_chaser_and_the_teacher_name() {
        let dir = std::env::temp_dir().join(format!("omnidrive-ds-te-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let s = write_dataset_with(
            &cfg(&dir, Task::Escape(crate::task::EscapeVariant::Paper)),
            &Look::procedural(),
            &mut Fixed { broken: false },
            &mut |_, _| {},
        )
        .expect("dataset");
        let mut g = read_npz(&dir.join("ground_truth.npz")).expect("npz");
        let objects: Array2<f64> = g.by_name("object_positions.npy").expect("object_positions");
        let targets: Array2<f64> = g.by_name("target_positions.npy").expect("targets");
        assert_eq!(objects.nrows(), s.rows);
        // row 0 is the reset position (= target_positions), later rows follow the chaser,
        // which takes a 0.05 m step after every agent step
        assert_eq!(objects.row(0), targets.row(0));
        let moved =
            (objects[[1, 0]] - objects[[0, 0]]).abs() + (objects[[1, 1]] - objects[[0, 1]]).abs();
        assert!(
            (moved - 0.05).abs() < 1e-9,
            "chaser moved {moved} m in one step"
        );
        let conf: serde_json::Value = serde_json::from_str(
            &fs::read_to_string(dir.join("dataset_config.json")).expect("config"),
        )
        .expect("json");
        assert_eq!(conf["teacher"], "fixed-test");
        let pre = read_npz(&dir.join("preprocessed_data.npz"));
        let actions: Array1<i64> = pre.expect("npz").by_name("actions.npy").expect("actions");
        assert!(
            actions.iter().all(|&a| a == 0),
            "greedy on [0.7, 0.1, 0.1, 0.1] is always +x"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    /// An image policy that always drives −x and counts the frames and resets it saw.
    struct Backwards {
        frames: usize,
        resets: usize,
        fail_at: Option<usize>,
    }

    impl EvalPolicy for Backwards {
        fn name(&self) -> String {
            "backwards-test".into()
        }
        fn act(&mut self, frame: &Image, _env: &Env) -> Result<Action, String> {
            assert_eq!((frame.width, frame.height), (16, 16), "the driver sees the dataset's frames");
            self.frames += 1;
            if Some(self.frames) == self.fail_at {
                return Err("input has the wrong size".into());
            }
            Ok(Action::Backward)
        }
        fn reset(&mut self) {
            self.resets += 1;
        }
    }

    #[test]
    fn driven_mode_follows_the_driver_and_records_the_teachers_labels() {
        let dir = std::env::temp_dir().join(format!("omnidrive-ds-driven-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let c = DatasetConfig { mode: SamplingMode::Driven, episodes: 2, ..cfg(&dir, Task::Reach) };
        let mut driver = Backwards { frames: 0, resets: 0, fail_at: None };
        let s = write_dataset_driven(&c, &Look::procedural(), &mut Fixed { broken: false }, &mut driver, &mut |_, _| {})
            .expect("dataset");
        assert_eq!(driver.resets, 2, "reset once per episode");
        assert_eq!(driver.frames, s.rows, "one decision per recorded observation");
        let pre = read_npz(&dir.join("preprocessed_data.npz"));
        let actions: Array1<i64> = pre.expect("npz").by_name("actions.npy").expect("actions");
        assert!(actions.iter().all(|&a| a == 0), "the teacher's greedy label (+x) is recorded, not the driver's −x");
        let mut g = read_npz(&dir.join("ground_truth.npz")).expect("npz");
        let states: Array2<f64> = g.by_name("ground_truth_states.npy").expect("states");
        // the driver's −x moves the robot 0.1 m per step to the wall at −0.85 (the teacher's
        // +x would keep it right of its start, x ≥ −0.7)
        let min_x = states.column(0).iter().copied().fold(f64::INFINITY, f64::min);
        assert!(min_x < -0.75, "min x {min_x}: the driver drives");
        let conf: serde_json::Value = serde_json::from_str(&fs::read_to_string(dir.join("dataset_config.json")).expect("config"))
            .expect("json");
        assert_eq!((conf["policy"].as_str(), conf["teacher"].as_str(), conf["driver"].as_str()), (Some("driven"), Some("fixed-test"), Some("backwards-test")));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn driven_mode_errors_are_typed_and_name_the_driver() {
        let dir = std::env::temp_dir().join(format!("omnidrive-ds-driven-err-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let driven = DatasetConfig { mode: SamplingMode::Driven, ..cfg(&dir, Task::Reach) };
        let e = write_dataset_with(&driven, &Look::procedural(), &mut Fixed { broken: false }, &mut |_, _| {})
            .expect_err("driven without a driver");
        assert!(e.to_string().contains("needs a driver"), "{e}");
        let mut driver = Backwards { frames: 0, resets: 0, fail_at: None };
        let e = write_dataset_driven(&cfg(&dir, Task::Reach), &Look::procedural(), &mut Fixed { broken: false }, &mut driver, &mut |_, _| {})
            .expect_err("a driver with mode on-policy");
        assert!(e.to_string().contains("use mode driven"), "{e}");
        let mut driver = Backwards { frames: 0, resets: 0, fail_at: Some(3) };
        let e = write_dataset_driven(&driven, &Look::procedural(), &mut Fixed { broken: false }, &mut driver, &mut |_, _| {})
            .expect_err("a failing driver");
        assert!(e.to_string().contains("backwards-test") && e.to_string().contains("step 2") && e.to_string().contains("wrong size"), "{e}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_teacher_returning_nan_is_a_dataset_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("omnidrive-ds-nan-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let e = write_dataset_with(
            &cfg(&dir, Task::Reach),
            &Look::procedural(),
            &mut Fixed { broken: true },
            &mut |_, _| {},
        )
        .expect_err("NaN must be refused");
        let msg = e.to_string();
        assert!(
            msg.contains("fixed-test") && msg.contains("non-finite"),
            "{msg}"
        );
        let _ = fs::remove_dir_all(&dir);
    }
}
