//! `omnidrive eval` and `omnidrive pipeline`: the DisCoRL pipeline end to end.
//!
//! ```text
//! omnidrive eval --model student.odm --task TR --episodes 20 --seed 0
//! omnidrive eval --teacher oracle --task TC --episodes 20
//! omnidrive eval --teacher onnx:tr_teacher.onnx --task TR --episodes 20   # a policy on ground truth
//! omnidrive eval --model student.odm --task TR --assets ../shared/discorl --perturb shift=24
//! omnidrive eval --model student.odm --assets ../shared/discorl --robustness out/robust   # all tasks × conditions
//! omnidrive pipeline --quick                # CI: tiny datasets, 1 epoch, sanity checks
//! omnidrive pipeline --out out/pipeline     # full: the bundled student
//! omnidrive pipeline --teacher TR=onnx:tr.onnx,TE=onnx:te.onnx   # plug in RL teachers
//! omnidrive pipeline --dagger-tasks TE --dagger-episodes 30 …     # + one DAgger round
//! ```
//!
//! The pipeline is DisCoRL's continual sequence: tasks arrive one at a time (TR, TC, TE);
//! for task i the simulator records a dataset D_i with task i's teacher, then
//! `python -m omnidrive.distill` distils D_1 ∪ … ∪ D_i into student i (no task label
//! anywhere), `omnidrive compile` turns its ONNX export into a model blob, and every
//! student and the teacher are evaluated on every task with the blob running in the
//! omnidrive runtime inside the simulator: the forgetting matrix.
//!
//! With `--dagger-episodes N`, one DAgger round follows the last stage ([`dagger`]): the
//! final student drives N episodes of each `--dagger-tasks` task, its teacher labels them,
//! and the student is fine-tuned on everything; that refined student is the final one.
//!
//! Each task's teacher is its oracle unless `--teacher TASK=SPEC` names another one, e.g.
//! an ONNX policy on the ground-truth state (`teacher_onnx`, layout in `omnidrive_sim::ground_truth`).
mod dagger;
mod policy;
mod record;
mod report;
pub mod robustness;
pub mod teacher_onnx;
pub mod teacher_spec;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use omnidrive_sim::dataset::SamplingMode;
use omnidrive_sim::eval::{EvalPolicy, EvalReport, episode_seed, evaluate_with_effects};
use omnidrive_sim::perturb::Perturbation;
use omnidrive_sim::render::FrameEffects;
use omnidrive_sim::{EnvConfig, Look, RenderConfig, Renderer, Task};

pub use policy::{Choice, RuntimePolicy, TeacherPolicy};
pub use report::Matrix;
pub use teacher_spec::{TaskTeachers, TeacherSpec};

/// `omnidrive eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Compiled student (.odm) to run in the runtime.
    #[arg(long, conflicts_with = "teacher")]
    pub model: Option<PathBuf>,
    /// Evaluate a ground-truth policy instead: oracle, random, walker, or onnx:PATH (an ONNX
    /// policy on the ground-truth state float32 [1, 6] = robot x,y, object x,y, robot−object;
    /// onnx-logits:PATH / onnx-probs:PATH say what it outputs; see docs/pipeline/teachers.md).
    #[arg(long)]
    pub teacher: Option<String>,
    /// Task: TR, TC, TE (paper reward) or TE-late. Not needed with --robustness (all three).
    #[arg(long, required_unless_present = "robustness")]
    pub task: Option<String>,
    /// Apply one held-out camera perturbation to every frame: brightness=GAIN, noise=SIGMA,
    /// shift=CAMERA_PX or roll=DEGREES (see omnidrive_sim::perturb).
    #[arg(long, value_name = "KIND=LEVEL")]
    pub perturb: Option<Perturbation>,
    /// Robustness table instead of one cell: the policy and the task oracles on TR, TC, TE in
    /// the --assets look, the procedural look, and under the twelve held-out perturbations;
    /// writes robustness.{json,md,png} into this folder.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["perturb", "json"])]
    pub robustness: Option<PathBuf>,
    /// Seeded episodes.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Base seed (episode i uses omnidrive_sim::eval::episode_seed(seed, i)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Render with robotics-rl-srl's images from this folder (e.g. ../shared/discorl).
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Render size (default: the model's input size; 64 for teachers).
    #[arg(long)]
    pub render_size: Option<u32>,
    /// How the action is chosen from the policy's distribution.
    #[arg(long, value_enum, default_value_t = Choice::Argmax)]
    pub choice: Choice,
    /// Also write the per-episode results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn look(assets: &Option<PathBuf>) -> Result<Look> {
    Ok(match assets {
        Some(d) => Look::from_dir(d)?,
        None => Look::procedural(),
    })
}

fn episode_bar(n: usize, label: &str) -> ProgressBar {
    let pb = ProgressBar::new(n as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>28} [{bar:30}] {pos}/{len} episodes {msg} ({elapsed})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// Evaluates `policy` on `task` with a progress bar.
fn run_eval(
    policy: &mut dyn EvalPolicy,
    task: Task,
    episodes: usize,
    seed: u64,
    look: &Look,
    size: u32,
) -> Result<EvalReport> {
    run_eval_with(policy, task, episodes, seed, look, size, &FrameEffects::NONE)
}

/// [`run_eval`] with camera effects on every frame.
fn run_eval_with(
    policy: &mut dyn EvalPolicy,
    task: Task,
    episodes: usize,
    seed: u64,
    look: &Look,
    size: u32,
    effects: &FrameEffects,
) -> Result<EvalReport> {
    let mut renderer = Renderer::new(look, RenderConfig::new(size, size))?;
    let pb = episode_bar(episodes, &format!("{} on {}", policy.name(), task.name()));
    let mut sum = 0.0;
    let r = evaluate_with_effects(
        EnvConfig::new(task),
        episodes,
        seed,
        &mut renderer,
        effects,
        policy,
        |i, o| {
            sum += o.reward;
            pb.set_message(format!("mean {:.1}", sum / (i + 1) as f64));
            pb.inc(1);
        },
    )?;
    pb.finish_and_clear();
    Ok(r)
}

fn report_json(r: &EvalReport, model: &str) -> serde_json::Value {
    serde_json::json!({
        "policy": r.policy, "model": model, "task": r.task.name(), "seed": r.seed,
        "episodes": r.reward.n, "mean": r.reward.mean, "std": r.reward.std,
        "min": r.reward.min, "max": r.reward.max,
        "rewards": r.episodes.iter().map(|e| e.reward).collect::<Vec<_>>(),
        "bumps": r.episodes.iter().map(|e| e.bumps).collect::<Vec<_>>(),
    })
}

/// `omnidrive eval --robustness DIR`.
fn eval_robustness(a: &EvalArgs, dir: &Path) -> Result<()> {
    let primary = look(&a.assets)?;
    let procedural = Look::procedural();
    let mut looks: Vec<(&str, &Look)> = Vec::new();
    if a.assets.is_some() {
        looks.push(("original", &primary));
    }
    looks.push(("procedural", &procedural));
    let (name, size, mut entrants) = match (&a.model, &a.teacher) {
        (Some(m), None) => {
            let probe = RuntimePolicy::load(m, a.choice, a.seed)?;
            let size = a.render_size.unwrap_or(probe.input_hw().1);
            let name = m.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "student".into());
            let path = m.clone();
            let (choice, seed) = (a.choice, a.seed);
            let student = robustness::Entrant {
                name: name.clone(),
                is_teacher: false,
                build: Box::new(move |_| Ok(Box::new(RuntimePolicy::load(&path, choice, seed)?.named(name_of(&path))) as Box<dyn EvalPolicy>)),
            };
            (name, size, vec![student])
        }
        _ => bail!("--robustness needs --model FILE.odm (the task oracles are the reference rows)"),
    };
    let (choice, seed) = (a.choice, a.seed);
    entrants.push(robustness::Entrant {
        name: "teacher (oracle)".into(),
        is_teacher: true,
        build: Box::new(move |task| Ok(Box::new(TeacherPolicy::new(TeacherSpec::Builtin("oracle".into()).build(task)?, choice, seed)) as Box<dyn EvalPolicy>)),
    });
    let r = robustness::run(&mut entrants, &looks, &Task::PAPER, a.episodes, a.seed, size)?;
    let mut r = r;
    r.meta.insert("model".into(), a.model.as_ref().map(|m| m.display().to_string()).into());
    r.meta.insert("assets".into(), a.assets.as_ref().map(|p| p.display().to_string()).into());
    r.write(dir)?;
    println!("{}", r.to_markdown(&name));
    println!(
        "{name}: targets (original ≥ 95 %, procedural ≥ 90 %, middle perturbation levels ≥ 80 % of the oracle) {}",
        if r.meets_targets(&name) { "met" } else { "NOT met" }
    );
    println!("wrote {}/robustness.{{json,md,png}}", dir.display());
    Ok(())
}

fn name_of(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "student".into())
}

/// `omnidrive eval`: prints `TASK policy: mean ± std over N episodes`.
pub fn eval(a: &EvalArgs) -> Result<()> {
    if let Some(dir) = &a.robustness {
        return eval_robustness(a, dir);
    }
    let task: Task = a
        .task
        .as_deref()
        .context("--task TR|TC|TE is required (or --robustness DIR for all tasks)")?
        .parse()?;
    let look = look(&a.assets)?;
    let (mut policy, size, model): (Box<dyn EvalPolicy>, u32, String) = match (&a.model, &a.teacher)
    {
        (Some(m), None) => {
            let p = RuntimePolicy::load(m, a.choice, a.seed)?;
            let size = a.render_size.unwrap_or(p.input_hw().1);
            (Box::new(p), size, m.display().to_string())
        }
        (None, Some(t)) => {
            let spec: TeacherSpec = t.parse()?;
            let p = TeacherPolicy::new(spec.build(task)?, a.choice, a.seed);
            (Box::new(p), a.render_size.unwrap_or(64), t.clone())
        }
        _ => bail!(
            "give exactly one of --model FILE.odm or --teacher oracle|random|walker|onnx:PATH"
        ),
    };
    let effects = a.perturb.map_or(FrameEffects::NONE, |p| p.effects());
    let r = run_eval_with(policy.as_mut(), task, a.episodes, a.seed, &look, size, &effects)?;
    println!(
        "{}{} {}: {:.2} ± {:.2} over {} episodes (seed {}, min {:.1}, max {:.1})",
        task.name(),
        a.perturb.map(|p| format!(" [{}]", p.label())).unwrap_or_default(),
        r.policy,
        r.reward.mean,
        r.reward.std,
        r.reward.n,
        a.seed,
        r.reward.min,
        r.reward.max
    );
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&report_json(&r, &model))?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// `omnidrive pipeline`.
#[derive(Args, Debug)]
pub struct PipelineArgs {
    /// CI size: 2 episodes per task, 1 epoch, 2 evaluation episodes, then sanity checks.
    #[arg(long)]
    pub quick: bool,
    /// Output folder (datasets, stages, forgetting matrix); must not hold datasets yet.
    #[arg(long, default_value = "out/pipeline")]
    pub out: PathBuf,
    /// Dataset episodes per task (default 20; quick 2).
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Distillation epochs of the final stage (default 8; quick 1).
    #[arg(long)]
    pub epochs: Option<u32>,
    /// Epochs of the earlier stages (students 1..2, only used for the forgetting matrix);
    /// default: --epochs.
    #[arg(long)]
    pub early_epochs: Option<u32>,
    /// Evaluation episodes per policy and task (default 20; quick 2).
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Student input size (square).
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    /// Seed of datasets (task i's episodes start at 1000·(i+1)·(seed+1)), training and evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How dataset actions are chosen: on-policy (the teacher drives), walker, random.
    #[arg(long, default_value = "on-policy")]
    pub sampling: String,
    /// Distillation loss: rlsrl (robotics-rl-srl's), rlsrl-plain, kl.
    #[arg(long, default_value = "rlsrl")]
    pub loss: String,
    /// Student input normalisation, recorded in its blob and applied by the runtime:
    /// imagenet (fixed mean/std), perframe (each channel standardised over the frame, which
    /// removes the camera's exposure and white balance), raw255, unit.
    #[arg(long, default_value = "imagenet", value_parser = ["imagenet", "perframe", "raw255", "unit"])]
    pub norm: String,
    /// Render with robotics-rl-srl's images from this folder.
    #[arg(long)]
    pub assets: Option<PathBuf>,
    /// Python with the omnidrive package (default: $OMNIDRIVE_PYTHON, then .venv/bin/python
    /// of the first ancestor folder that has one, then python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Resume after an interruption: reuse datasets and compiled stages already in OUT
    /// (whatever teacher recorded them).
    #[arg(long)]
    pub resume: bool,
    /// Teacher of a task, TASK=SPEC with SPEC one of oracle, random, walker, onnx:PATH,
    /// onnx-logits:PATH, onnx-probs:PATH (a policy on the ground-truth state; see
    /// docs/pipeline/teachers.md). Comma-separated or repeated, e.g.
    /// --teacher TR=onnx:tr.onnx,TE=onnx:te.onnx; tasks not named keep their oracle. The
    /// teacher records the task's dataset and is the reference row of the forgetting matrix.
    #[arg(long = "teacher", value_name = "TASK=SPEC")]
    pub teachers: Vec<String>,
    /// Off-policy data on top of the on-policy set: for each task listed (comma-separated),
    /// also record this many episodes driven by robotics-rl-srl's grid walker and labelled
    /// by the task's teacher (DisCoRL's off-policy sampling), added to that task's stage.
    /// On-policy TR data never shows the walls, so a student that meets one keeps bumping;
    /// the bundled student uses `--walker-tasks TR --walker-episodes 10`.
    #[arg(long, default_value_t = 0)]
    pub walker_episodes: u32,
    /// Tasks that get the extra grid-walker episodes (with --walker-episodes).
    #[arg(long, value_delimiter = ',', default_value = "TR")]
    pub walker_tasks: Vec<Task>,
    /// One DAgger round after the last stage: for each of --dagger-tasks, the final
    /// student drives this many episodes (same look and randomisation as the datasets),
    /// the task's teacher labels every state, and the student is fine-tuned from its own
    /// weights on every dataset plus these into OUT/dagger, the final student. 0: no round.
    #[arg(long, default_value_t = 0)]
    pub dagger_episodes: u32,
    /// Tasks that get a student-driven DAgger dataset (with --dagger-episodes).
    #[arg(long, value_delimiter = ',', default_value = "TE")]
    pub dagger_tasks: Vec<Task>,
    /// Fine-tuning epochs of the DAgger round (≥ 1).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub dagger_epochs: u32,
    #[command(flatten)]
    pub randomization: crate::randomize_args::RandomizeArgs,
    /// Base seed of the evaluation episodes (default: --seed). Evaluation episode seeds are
    /// checked to be disjoint from every dataset episode seed.
    #[arg(long)]
    pub eval_seed: Option<u64>,
    /// Also evaluate every student and the teacher under the robustness conditions (looks
    /// and held-out perturbations): robustness.{json,md,png} in OUT.
    #[arg(long)]
    pub robustness: bool,
}

struct Sizes {
    episodes: u32,
    epochs: u32,
    early_epochs: u32,
    eval_episodes: usize,
}

impl PipelineArgs {
    fn sizes(&self) -> Sizes {
        let (e, p, v) = if self.quick { (2, 1, 2) } else { (20, 8, 20) };
        let epochs = self.epochs.unwrap_or(p);
        Sizes {
            episodes: self.episodes.unwrap_or(e),
            epochs,
            early_epochs: self.early_epochs.unwrap_or(epochs),
            eval_episodes: self.eval_episodes.unwrap_or(v),
        }
    }
}

/// The Python interpreter that has `omnidrive.distill`.
fn python(explicit: &Option<PathBuf>) -> PathBuf {
    if let Some(p) = explicit {
        return p.clone();
    }
    if let Some(p) = std::env::var_os("OMNIDRIVE_PYTHON") {
        return PathBuf::from(p);
    }
    let mut dir = std::env::current_dir().ok();
    while let Some(d) = dir {
        let cand = d.join(".venv/bin/python");
        if cand.exists() {
            return cand;
        }
        dir = d.parent().map(Path::to_path_buf);
    }
    PathBuf::from("python3")
}

fn run_cmd(mut c: Command, what: &str) -> Result<()> {
    let status = c
        .status()
        .with_context(|| format!("{what}: cannot start {:?}", c.get_program()))?;
    ensure!(
        status.success(),
        "{what} failed ({status}); its output is above"
    );
    Ok(())
}

fn dataset_bar(total: u64, label: &str) -> ProgressBar {
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix:>28} [{bar:30}] {pos}/{len} steps ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// `python -m omnidrive.distill train` distilling `datasets` into `stage` (from `init`'s
/// weights when given).
#[allow(clippy::too_many_arguments)]
fn distill_command(
    py: &Path,
    stage: &Path,
    datasets: &[PathBuf],
    size: u32,
    epochs: u32,
    seed: u64,
    loss: &str,
    norm: &str,
    init: Option<&Path>,
) -> Command {
    let mut c = Command::new(py);
    c.args(["-m", "omnidrive.distill", "train", "--out"])
        .arg(stage)
        .arg("--data")
        .args(datasets);
    c.args([
        "--size",
        &size.to_string(),
        "--epochs",
        &epochs.to_string(),
        "--seed",
        &seed.to_string(),
        "--loss",
        loss,
        "--norm",
        norm,
    ]);
    if let Some(p) = init {
        c.arg("--init").arg(p);
    }
    c
}

/// `omnidrive compile STAGE/student.onnx -o STAGE/student.odm`.
fn compile_stage(omnidrive: &Path, stage: &Path) -> Result<()> {
    let mut c = Command::new(omnidrive);
    c.arg("compile")
        .arg(stage.join("student.onnx"))
        .arg("-o")
        .arg(stage.join("student.odm"));
    run_cmd(c, "omnidrive compile")
}

/// Checks what the quick pipeline promises: files present, losses finite, blobs load,
/// evaluations ran every episode with finite rewards.
fn sanity(out: &Path, stages: &[PathBuf], m: &Matrix, eval_episodes: usize) -> Result<()> {
    for s in stages {
        for f in [
            "student.pt",
            "student.onnx",
            "student.odm",
            "loss_curve.png",
            "train_log.json",
        ] {
            let p = s.join(f);
            let len = std::fs::metadata(&p)
                .with_context(|| format!("sanity: {} missing", p.display()))?
                .len();
            ensure!(len > 0, "sanity: {} is empty", p.display());
        }
        let log: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(s.join("train_log.json"))?)?;
        let hist = log["history"]
            .as_array()
            .context("sanity: train_log.json has no history")?;
        ensure!(!hist.is_empty(), "sanity: no epoch in {}", s.display());
        for h in hist {
            for k in ["train_loss", "val_loss"] {
                let v = h[k]
                    .as_f64()
                    .with_context(|| format!("sanity: {k} missing in {}", s.display()))?;
                ensure!(
                    v.is_finite() && v >= 0.0,
                    "sanity: {k} = {v} in {}",
                    s.display()
                );
            }
        }
        RuntimePolicy::load(&s.join("student.odm"), Choice::Argmax, 0)?;
    }
    for f in ["forgetting.json", "forgetting.md", "forgetting.png"] {
        ensure!(
            out.join(f).exists(),
            "sanity: {} missing",
            out.join(f).display()
        );
    }
    ensure!(
        m.rows.len() == stages.len() + 1,
        "sanity: forgetting matrix has {} rows",
        m.rows.len()
    );
    for r in &m.rows {
        for t in &m.tasks {
            let c = r
                .results
                .get(t)
                .with_context(|| format!("sanity: {} not evaluated on {t}", r.name))?;
            ensure!(
                c.episodes == eval_episodes && c.mean.is_finite(),
                "sanity: {} on {t}: {c:?}",
                r.name
            );
        }
    }
    Ok(())
}

/// `omnidrive pipeline`: datasets → distillation → export → compile → evaluation.
pub fn pipeline(a: &PipelineArgs) -> Result<()> {
    let t_all = Instant::now();
    let sz = a.sizes();
    let tasks = Task::PAPER;
    let mode: SamplingMode = a.sampling.parse()?;
    let teachers = TaskTeachers::parse(&a.teachers, &tasks)?;
    // load every ONNX teacher up front: a bad file fails before hours of work
    for task in tasks {
        teachers.get(task).build(task)?;
    }
    let look = look(&a.assets)?;
    let py = python(&a.python);
    let exe =
        std::env::current_exe().context("locating the omnidrive binary for `omnidrive compile`")?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    println!(
        "pipeline: {} · {} episodes/task ({}{}) · teachers {} · {} epochs{} · {}x{} student · {} eval episodes · seed {} · out {}",
        if a.quick { "quick" } else { "full" },
        sz.episodes,
        a.sampling,
        if a.walker_episodes > 0 {
            format!(
                " + {} grid-walker episodes for {}",
                a.walker_episodes,
                a.walker_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(",")
            )
        } else {
            String::new()
        },
        teachers.describe(&tasks),
        sz.epochs,
        if a.dagger_episodes > 0 {
            format!(
                " · DAgger: {} student-driven episodes for {}, {} epoch(s)",
                a.dagger_episodes,
                a.dagger_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(","),
                a.dagger_epochs
            )
        } else {
            String::new()
        },
        a.size,
        a.size,
        sz.eval_episodes,
        a.seed,
        a.out.display()
    );
    // every dataset episode seed, and the evaluation's: they must not meet
    let eval_seed = a.eval_seed.unwrap_or(a.seed);
    let mut training_seeds: Vec<(u64, u64)> = Vec::new();
    for (i, task) in tasks.iter().enumerate() {
        let on = 1000 * (i as u64 + 1) * (a.seed + 1);
        training_seeds.push((on, on + u64::from(sz.episodes)));
        if a.walker_episodes > 0 && a.walker_tasks.contains(task) {
            let w = 7000 * (i as u64 + 1) * (a.seed + 1);
            training_seeds.push((w, w + u64::from(a.walker_episodes)));
        }
        if a.dagger_episodes > 0 && a.dagger_tasks.contains(task) {
            let d = dagger::episode_seed_base(i, a.seed);
            training_seeds.push((d, d + u64::from(a.dagger_episodes)));
        }
    }
    if let Some(t) = a.dagger_tasks.iter().find(|t| !tasks.contains(t)) {
        bail!("--dagger-tasks {t}: not one of the pipeline's tasks ({})", tasks.map(|t| t.name()).join(", "));
    }
    let eval_seeds: Vec<u64> = (0..sz.eval_episodes).map(|i| episode_seed(eval_seed, i)).collect();
    if let Some(s) = eval_seeds.iter().find(|s| training_seeds.iter().any(|(lo, hi)| (*lo..*hi).contains(*s))) {
        bail!("evaluation episode seed {s} (base --eval-seed {eval_seed}) was also used to record a dataset; pick another --eval-seed");
    }
    let randomization = a.randomization.resolve()?;
    if let Some(r) = &randomization {
        let p = a.out.join("randomization.md");
        std::fs::write(&p, r.to_markdown()).with_context(|| format!("writing {}", p.display()))?;
    }
    let mut datasets = Vec::new();
    let mut stages = Vec::new();
    let mut timings = serde_json::Map::new();
    for (i, task) in tasks.iter().enumerate() {
        let n = i + 1;
        // 1. the dataset of task i, recorded with its teacher
        let ds = a
            .out
            .join("datasets")
            .join(format!("omnirobot_{}", task.name().to_ascii_lowercase()));
        let t0 = Instant::now();
        let rec = |dir: PathBuf, episodes: u32, seed: u64, mode: SamplingMode| record::Recording {
            dir,
            task: *task,
            episodes,
            seed,
            mode,
            size: a.size,
            randomization,
            look: &look,
            resume: a.resume,
            label: format!("stage {n}/3"),
        };
        let on_policy = rec(ds, sz.episodes, 1000 * (i as u64 + 1) * (a.seed + 1), mode);
        datasets.push(record::record(&on_policy, teachers.get(*task).build(*task)?.as_mut(), None)?);
        if a.walker_episodes > 0 && a.walker_tasks.contains(task) {
            let wds = a
                .out
                .join("datasets")
                .join(format!("omnirobot_{}_walker", task.name().to_ascii_lowercase()));
            let walker = rec(wds, a.walker_episodes, 7000 * (i as u64 + 1) * (a.seed + 1), SamplingMode::GridWalker);
            datasets.push(record::record(&walker, teachers.get(*task).build(*task)?.as_mut(), None)?);
        }
        timings.insert(
            format!("dataset_{}_s", task.name()),
            t0.elapsed().as_secs_f64().into(),
        );
        // 2. distil D_1 ∪ … ∪ D_i
        let stage = a.out.join(format!("stage{n}"));
        if a.resume && stage.join("student.odm").exists() && stage.join("train_log.json").exists() {
            println!(
                "stage {n}/3: reusing {}",
                stage.join("student.odm").display()
            );
            stages.push(stage);
            continue;
        }
        let t0 = Instant::now();
        let epochs = if n == tasks.len() {
            sz.epochs
        } else {
            sz.early_epochs
        };
        let c = distill_command(&py, &stage, &datasets, a.size, epochs, a.seed, &a.loss, &a.norm, None);
        println!(
            "stage {n}/3: distilling {} into {}",
            datasets
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(" + "),
            stage.display()
        );
        run_cmd(c, "distillation (python -m omnidrive.distill train)")?;
        timings.insert(
            format!("train_stage{n}_s"),
            t0.elapsed().as_secs_f64().into(),
        );
        // 3. compile the ONNX export into a runtime blob
        compile_stage(&exe, &stage)?;
        stages.push(stage);
    }
    // 3b. one DAgger round: the final student drives, the teachers label, fine-tune
    if a.dagger_episodes > 0 {
        let last = stages.last().cloned().context("no stage to refine")?;
        let d = dagger::run(&dagger::Round {
            out: &a.out,
            tasks: &tasks,
            dagger_tasks: &a.dagger_tasks,
            episodes: a.dagger_episodes,
            epochs: a.dagger_epochs,
            last_stage: &last,
            datasets: &datasets,
            teachers: &teachers,
            look: &look,
            randomization,
            size: a.size,
            seed: a.seed,
            loss: &a.loss,
            norm: &a.norm,
            python: &py,
            omnidrive: &exe,
            resume: a.resume,
        })?;
        timings.insert("dataset_dagger_s".into(), d.dataset_s.into());
        timings.insert("train_dagger_s".into(), d.train_s.into());
        stages.push(d.stage);
    }
    let stage_label = |i: usize| -> (String, String) {
        if i < tasks.len() {
            let seen = tasks[..=i].iter().map(|t| t.name()).collect::<Vec<_>>().join("+");
            (format!("student after stage {} ({seen})", i + 1), format!("student {}", i + 1))
        } else {
            let d = a.dagger_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(",");
            (format!("student after stage {} + DAgger ({d})", tasks.len()), format!("student {}+dagger", tasks.len()))
        }
    };
    // 4. every student and the teacher on every task, in the runtime
    let t0 = Instant::now();
    let mut m = Matrix::new(&["TR", "TC", "TE"]);
    for (i, s) in stages.iter().enumerate() {
        let (name, short) = stage_label(i);
        for task in tasks {
            let mut p = RuntimePolicy::load(&s.join("student.odm"), Choice::Argmax, a.seed)?
                .named(short.clone());
            let r = run_eval(&mut p, task, sz.eval_episodes, eval_seed, &look, a.size)?;
            println!(
                "eval: {name} on {}: {:.1} ± {:.1}",
                task.name(),
                r.reward.mean,
                r.reward.std
            );
            m.put(&name, task.name(), &r);
        }
    }
    // each task's own teacher on it (the reference of the % table)
    let teacher_row = if teachers.all_oracle() {
        "teacher (oracle)".to_string()
    } else {
        format!("teacher ({})", teachers.describe(&tasks))
    };
    for task in tasks {
        let mut p = TeacherPolicy::new(teachers.get(task).build(task)?, Choice::Argmax, a.seed);
        let r = run_eval(&mut p, task, sz.eval_episodes, eval_seed, &look, a.size)?;
        println!(
            "eval: {} on {}: {:.1} ± {:.1}",
            p.name(),
            task.name(),
            r.reward.mean,
            r.reward.std
        );
        m.put(&teacher_row, task.name(), &r);
    }
    m.set_teacher(&teacher_row);
    timings.insert("eval_s".into(), t0.elapsed().as_secs_f64().into());
    if a.robustness {
        let t0 = Instant::now();
        let procedural = Look::procedural();
        let mut looks: Vec<(&str, &Look)> = Vec::new();
        if a.assets.is_some() {
            looks.push(("original", &look));
        }
        looks.push(("procedural", &procedural));
        let mut entrants: Vec<robustness::Entrant> = Vec::new();
        // --quick: the final student only, one episode per cell (CI checks the plumbing)
        let first_stage = if a.quick { stages.len() - 1 } else { 0 };
        for (i, s) in stages.iter().enumerate().skip(first_stage) {
            let path = s.join("student.odm");
            let name = stage_label(i).1;
            let seed = a.seed;
            entrants.push(robustness::Entrant {
                name: name.clone(),
                is_teacher: false,
                build: Box::new(move |_| Ok(Box::new(RuntimePolicy::load(&path, Choice::Argmax, seed)?.named(name.clone())) as Box<dyn EvalPolicy>)),
            });
        }
        let tt = &teachers;
        let seed = a.seed;
        entrants.push(robustness::Entrant {
            name: teacher_row.clone(),
            is_teacher: true,
            build: Box::new(move |task| Ok(Box::new(TeacherPolicy::new(tt.get(task).build(task)?, Choice::Argmax, seed)) as Box<dyn EvalPolicy>)),
        });
        let episodes = if a.quick { 1 } else { sz.eval_episodes };
        let mut r = robustness::run(&mut entrants, &looks, &tasks, episodes, eval_seed, a.size)?;
        r.meta.insert("pipeline_out".into(), a.out.display().to_string().into());
        r.meta.insert("assets".into(), a.assets.as_ref().map(|p| p.display().to_string()).into());
        r.write(&a.out)?;
        let last = stage_label(stages.len() - 1).1;
        println!("\nrobustness of the final student:\n{}", r.to_markdown(&last));
        println!(
            "final student: targets (original ≥ 95 %, procedural ≥ 90 %, middle perturbation levels ≥ 80 % of the teacher) {}",
            if r.meets_targets(&last) { "met" } else { "NOT met" }
        );
        timings.insert("robustness_s".into(), t0.elapsed().as_secs_f64().into());
    }
    timings.insert("total_s".into(), t_all.elapsed().as_secs_f64().into());
    m.meta
        .insert("episodes_per_task".into(), sz.episodes.into());
    m.meta.insert("epochs".into(), sz.epochs.into());
    m.meta.insert("early_epochs".into(), sz.early_epochs.into());
    m.meta
        .insert("eval_episodes".into(), sz.eval_episodes.into());
    m.meta.insert("seed".into(), a.seed.into());
    m.meta.insert("size".into(), a.size.into());
    m.meta.insert("sampling".into(), a.sampling.clone().into());
    m.meta.insert("walker_episodes".into(), a.walker_episodes.into());
    m.meta.insert(
        "walker_tasks".into(),
        a.walker_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(",").into(),
    );
    m.meta.insert(
        "dagger".into(),
        (a.dagger_episodes > 0)
            .then(|| {
                serde_json::json!({
                    "tasks": a.dagger_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(","),
                    "episodes": a.dagger_episodes,
                    "epochs": a.dagger_epochs,
                })
            })
            .into(),
    );
    m.meta.insert("loss".into(), a.loss.clone().into());
    m.meta.insert("norm".into(), a.norm.clone().into());
    m.meta.insert("randomization".into(), randomization.map(|r| r.to_json()).into());
    m.meta.insert("eval_seed".into(), eval_seed.into());
    m.meta.insert(
        "training_episode_seeds".into(),
        training_seeds.iter().map(|(lo, hi)| format!("{lo}..{hi}")).collect::<Vec<_>>().into(),
    );
    m.meta.insert("machine".into(), crate::machine::describe().into());
    m.meta.insert(
        "teachers".into(),
        tasks
            .iter()
            .map(|t| (t.name().to_string(), teachers.get(*t).to_string().into()))
            .collect::<serde_json::Map<_, _>>()
            .into(),
    );
    m.meta.insert(
        "look".into(),
        a.assets
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "procedural".into())
            .into(),
    );
    m.meta.insert("timings".into(), timings.into());
    let json_path = a.out.join("forgetting.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&m.to_json())?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let md = m.to_markdown();
    std::fs::write(a.out.join("forgetting.md"), &md)?;
    let mut c = Command::new(&py);
    c.args(["-m", "omnidrive.distill", "bars"])
        .arg(&json_path)
        .arg("-o")
        .arg(a.out.join("forgetting.png"));
    run_cmd(c, "bar chart (python -m omnidrive.distill bars)")?;
    println!("\n{md}");
    if a.quick {
        sanity(&a.out, &stages, &m, sz.eval_episodes)?;
        if a.robustness {
            for f in ["robustness.json", "robustness.md", "robustness.png"] {
                ensure!(a.out.join(f).exists(), "sanity: {} missing", a.out.join(f).display());
            }
        }
        println!("pipeline --quick: all outputs present and sane");
    }
    println!(
        "pipeline: done in {:.0} s; results in {}",
        t_all.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
