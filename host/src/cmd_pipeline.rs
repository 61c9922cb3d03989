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
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::render::ImageEffects;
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
    run_eval_with(policy, task, episodes, seed, look, size, &ImageEffects::NONE)
}

/// [`run_eval`] with camera effects on every frame.
fn run_eval_with(
    policy: &mut dyn EvalPolicy,
    task: Task,
    episodes: usize,
    seed: u64,
    look: &Look,
    size: u32,
    effects: &ImageEffects,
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
    let effects = a.perturb.map_or(ImageEffects::NONE, |p| p.effects());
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

/// Seconds spent per step of a run, keyed as in forgetting.json's `meta.timings`.
type Timings = serde_json::Map<String, serde_json::Value>;

/// What every stage of one pipeline run reads: the arguments and what [`prepare`] resolved
/// from them before any work started.
struct Run<'a> {
    a: &'a PipelineArgs,
    sz: Sizes,
    tasks: [Task; 3],
    mode: SamplingMode,
    teachers: TaskTeachers,
    look: Look,
    /// The Python with `omnidrive.distill`.
    py: PathBuf,
    /// This binary, for `omnidrive compile`.
    exe: PathBuf,
    eval_seed: u64,
    /// Every dataset's episode seeds `lo..hi`, in recording order.
    training_seeds: Vec<(u64, u64)>,
    randomization: Option<Randomization>,
}

impl Run<'_> {
    /// (row name in the forgetting matrix, short name) of stage `i`; the stage after the
    /// last task is the DAgger round's.
    fn stage_label(&self, i: usize) -> (String, String) {
        let tasks = &self.tasks;
        if i < tasks.len() {
            let seen = tasks[..=i].iter().map(|t| t.name()).collect::<Vec<_>>().join("+");
            (format!("student after stage {} ({seen})", i + 1), format!("student {}", i + 1))
        } else {
            let d = self.a.dagger_tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(",");
            (format!("student after stage {} + DAgger ({d})", tasks.len()), format!("student {}+dagger", tasks.len()))
        }
    }
}

/// `omnidrive pipeline`: datasets → distillation → export → compile → evaluation.
pub fn pipeline(a: &PipelineArgs) -> Result<()> {
    let t_all = Instant::now();
    let run = prepare(a)?;
    let mut timings = Timings::new();
    let (datasets, mut stages) = continual_stages(&run, &mut timings)?;
    if a.dagger_episodes > 0 {
        stages.push(dagger_round(&run, &stages, &datasets, &mut timings)?);
    }
    let (mut m, teacher_row) = forgetting_matrix(&run, &stages, &mut timings)?;
    if a.robustness {
        robustness_table(&run, &stages, &teacher_row, &mut timings)?;
    }
    timings.insert("total_s".into(), t_all.elapsed().as_secs_f64().into());
    describe_run(&mut m, &run, timings);
    write_report(&run, &m)?;
    if a.quick {
        quick_checks(&run, &stages, &m)?;
    }
    println!(
        "pipeline: done in {:.0} s; results in {}",
        t_all.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Everything that can fail cheaply, before hours of recording and training: sampling mode,
/// teachers (every ONNX file loaded), assets, the output folder, the seed check, the
/// randomisation; prints the banner and writes OUT/randomization.md.
fn prepare(a: &PipelineArgs) -> Result<Run<'_>> {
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
    println!("{}", banner(a, &sz, &teachers, &tasks));
    let eval_seed = a.eval_seed.unwrap_or(a.seed);
    let training_seeds = training_seeds(a, &sz, mode, &tasks, eval_seed)?;
    let randomization = a.randomization.resolve()?;
    if let Some(r) = &randomization {
        let p = a.out.join("randomization.md");
        std::fs::write(&p, r.to_markdown()).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(Run { a, sz, tasks, mode, teachers, look, py, exe, eval_seed, training_seeds, randomization })
}

/// The first line of a run: what it will do.
fn banner(a: &PipelineArgs, sz: &Sizes, teachers: &TaskTeachers, tasks: &[Task]) -> String {
    format!(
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
        teachers.describe(tasks),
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
    )
}

/// Every dataset episode seed range `lo..hi` in recording order (DAgger's after its task's
/// others), once no evaluation episode is found among them: a student evaluated on the
/// episodes it was trained on would look better than it is.
fn training_seeds(
    a: &PipelineArgs,
    sz: &Sizes,
    mode: SamplingMode,
    tasks: &[Task],
    eval_seed: u64,
) -> Result<Vec<(u64, u64)>> {
    let mut seeds = Vec::new();
    for (i, task) in tasks.iter().enumerate() {
        for d in task_datasets(a, sz, mode, i, *task) {
            seeds.push((d.seed, d.seed + u64::from(d.episodes)));
        }
        if a.dagger_episodes > 0 && a.dagger_tasks.contains(task) {
            let d = dagger::episode_seed_base(i, a.seed);
            seeds.push((d, d + u64::from(a.dagger_episodes)));
        }
    }
    if let Some(t) = a.dagger_tasks.iter().find(|t| !tasks.contains(t)) {
        bail!("--dagger-tasks {t}: not one of the pipeline's tasks ({})", tasks.iter().map(|t| t.name()).collect::<Vec<_>>().join(", "));
    }
    let eval_seeds: Vec<u64> = (0..sz.eval_episodes).map(|i| episode_seed(eval_seed, i)).collect();
    if let Some(s) = eval_seeds.iter().find(|s| seeds.iter().any(|(lo, hi)| (*lo..*hi).contains(*s))) {
        bail!("evaluation episode seed {s} (base --eval-seed {eval_seed}) was also used to record a dataset; pick another --eval-seed");
    }
    Ok(seeds)
}

/// One dataset that task i's stage trains on, recorded before the stage.
struct TaskDataset {
    /// After `omnirobot_<task>` in the folder name.
    suffix: &'static str,
    episodes: u32,
    /// Episode k uses `seed + k`.
    seed: u64,
    mode: SamplingMode,
}

/// The datasets of task `index`, in recording order: the `--sampling` set, then the grid
/// walker's when the task is in `--walker-tasks`. The seed check ([`training_seeds`]) and
/// the recorder ([`record_task`]) both read this one list, so the seeds checked against the
/// evaluation's are the seeds recorded.
fn task_datasets(a: &PipelineArgs, sz: &Sizes, mode: SamplingMode, index: usize, task: Task) -> Vec<TaskDataset> {
    let stream = (index as u64 + 1) * (a.seed + 1);
    let mut sets = vec![TaskDataset { suffix: "", episodes: sz.episodes, seed: 1000 * stream, mode }];
    if a.walker_episodes > 0 && a.walker_tasks.contains(&task) {
        sets.push(TaskDataset {
            suffix: "_walker",
            episodes: a.walker_episodes,
            seed: 7000 * stream,
            mode: SamplingMode::GridWalker,
        });
    }
    sets
}

/// `OUT/datasets/omnirobot_<task><suffix>`: robotics-rl-srl's dataset names.
fn dataset_dir(out: &Path, task: Task, suffix: &str) -> PathBuf {
    out.join("datasets").join(format!("omnirobot_{}{suffix}", task.name().to_ascii_lowercase()))
}

/// Records task `index`'s datasets ([`task_datasets`]), or reuses them with --resume, each
/// labelled by a fresh instance of the task's teacher; returns their folders.
fn record_task(run: &Run, index: usize, task: Task) -> Result<Vec<PathBuf>> {
    let a = run.a;
    let mut dirs = Vec::new();
    for d in task_datasets(a, &run.sz, run.mode, index, task) {
        let rec = record::Recording {
            dir: dataset_dir(&a.out, task, d.suffix),
            task,
            episodes: d.episodes,
            seed: d.seed,
            mode: d.mode,
            size: a.size,
            randomization: run.randomization,
            look: &run.look,
            resume: a.resume,
            label: format!("stage {}/3", index + 1),
        };
        dirs.push(record::record(&rec, run.teachers.get(task).build(task)?.as_mut(), None)?);
    }
    Ok(dirs)
}

/// DisCoRL's continual sequence: for task i, record D_i with its teacher, then distil
/// D_1 ∪ … ∪ D_i into student i. Returns every dataset in order and the stage folders.
fn continual_stages(run: &Run, timings: &mut Timings) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let mut datasets = Vec::new();
    let mut stages = Vec::new();
    for (i, task) in run.tasks.iter().enumerate() {
        let t0 = Instant::now();
        datasets.extend(record_task(run, i, *task)?);
        timings.insert(format!("dataset_{}_s", task.name()), t0.elapsed().as_secs_f64().into());
        stages.push(distill_stage(run, i + 1, &datasets, timings)?);
    }
    Ok((datasets, stages))
}

/// Stage `n`: distils `datasets` into OUT/stage<n> and compiles its ONNX export into a
/// runtime blob; with --resume a stage that has its blob and train log is kept as it is.
fn distill_stage(run: &Run, n: usize, datasets: &[PathBuf], timings: &mut Timings) -> Result<PathBuf> {
    let a = run.a;
    let stage = a.out.join(format!("stage{n}"));
    if a.resume && stage.join("student.odm").exists() && stage.join("train_log.json").exists() {
        println!("stage {n}/3: reusing {}", stage.join("student.odm").display());
        return Ok(stage);
    }
    let t0 = Instant::now();
    // the earlier students only feed the forgetting matrix: --early-epochs may cut them short
    let epochs = if n == run.tasks.len() { run.sz.epochs } else { run.sz.early_epochs };
    let c = distill_command(&run.py, &stage, datasets, a.size, epochs, a.seed, &a.loss, &a.norm, None);
    println!(
        "stage {n}/3: distilling {} into {}",
        datasets.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(" + "),
        stage.display()
    );
    run_cmd(c, "distillation (python -m omnidrive.distill train)")?;
    timings.insert(format!("train_stage{n}_s"), t0.elapsed().as_secs_f64().into());
    compile_stage(&run.exe, &stage)?;
    Ok(stage)
}

/// One DAgger round after the last stage ([`dagger`]): the final student drives, the
/// teachers label, the student is fine-tuned; returns the refined stage, the final student.
fn dagger_round(run: &Run, stages: &[PathBuf], datasets: &[PathBuf], timings: &mut Timings) -> Result<PathBuf> {
    let a = run.a;
    let last = stages.last().cloned().context("no stage to refine")?;
    let d = dagger::run(&dagger::Round {
        out: &a.out,
        tasks: &run.tasks,
        dagger_tasks: &a.dagger_tasks,
        episodes: a.dagger_episodes,
        epochs: a.dagger_epochs,
        last_stage: &last,
        datasets,
        teachers: &run.teachers,
        look: &run.look,
        randomization: run.randomization,
        size: a.size,
        seed: a.seed,
        loss: &a.loss,
        norm: &a.norm,
        python: &run.py,
        omnidrive: &run.exe,
        resume: a.resume,
    })?;
    timings.insert("dataset_dagger_s".into(), d.dataset_s.into());
    timings.insert("train_dagger_s".into(), d.train_s.into());
    Ok(d.stage)
}

/// The forgetting matrix: every student (in the runtime) and each task's own teacher (the
/// reference of the % table) on every task. Returns it and the teacher row's name.
fn forgetting_matrix(run: &Run, stages: &[PathBuf], timings: &mut Timings) -> Result<(Matrix, String)> {
    let (a, sz) = (run.a, &run.sz);
    let t0 = Instant::now();
    let mut m = Matrix::new(&["TR", "TC", "TE"]);
    for (i, s) in stages.iter().enumerate() {
        let (name, short) = run.stage_label(i);
        for task in run.tasks {
            let mut p = RuntimePolicy::load(&s.join("student.odm"), Choice::Argmax, a.seed)?
                .named(short.clone());
            let r = run_eval(&mut p, task, sz.eval_episodes, run.eval_seed, &run.look, a.size)?;
            println!("eval: {name} on {}: {:.1} ± {:.1}", task.name(), r.reward.mean, r.reward.std);
            m.put(&name, task.name(), &r);
        }
    }
    let teacher_row = if run.teachers.all_oracle() {
        "teacher (oracle)".to_string()
    } else {
        format!("teacher ({})", run.teachers.describe(&run.tasks))
    };
    for task in run.tasks {
        let mut p = TeacherPolicy::new(run.teachers.get(task).build(task)?, Choice::Argmax, a.seed);
        let r = run_eval(&mut p, task, sz.eval_episodes, run.eval_seed, &run.look, a.size)?;
        println!("eval: {} on {}: {:.1} ± {:.1}", p.name(), task.name(), r.reward.mean, r.reward.std);
        m.put(&teacher_row, task.name(), &r);
    }
    m.set_teacher(&teacher_row);
    timings.insert("eval_s".into(), t0.elapsed().as_secs_f64().into());
    Ok((m, teacher_row))
}

/// --robustness: the students and the teachers under the robustness conditions (looks and
/// held-out perturbations) into OUT/robustness.{json,md,png}; prints the final student's
/// table and whether it meets the targets.
fn robustness_table(run: &Run, stages: &[PathBuf], teacher_row: &str, timings: &mut Timings) -> Result<()> {
    let a = run.a;
    let t0 = Instant::now();
    let procedural = Look::procedural();
    let mut looks: Vec<(&str, &Look)> = Vec::new();
    if a.assets.is_some() {
        looks.push(("original", &run.look));
    }
    looks.push(("procedural", &procedural));
    let mut entrants: Vec<robustness::Entrant> = Vec::new();
    // --quick: the final student only, one episode per cell (CI checks the plumbing)
    let first_stage = if a.quick { stages.len() - 1 } else { 0 };
    for (i, s) in stages.iter().enumerate().skip(first_stage) {
        let path = s.join("student.odm");
        let name = run.stage_label(i).1;
        let seed = a.seed;
        entrants.push(robustness::Entrant {
            name: name.clone(),
            is_teacher: false,
            build: Box::new(move |_| Ok(Box::new(RuntimePolicy::load(&path, Choice::Argmax, seed)?.named(name.clone())) as Box<dyn EvalPolicy>)),
        });
    }
    let tt = &run.teachers;
    let seed = a.seed;
    entrants.push(robustness::Entrant {
        name: teacher_row.to_string(),
        is_teacher: true,
        build: Box::new(move |task| Ok(Box::new(TeacherPolicy::new(tt.get(task).build(task)?, Choice::Argmax, seed)) as Box<dyn EvalPolicy>)),
    });
    let episodes = if a.quick { 1 } else { run.sz.eval_episodes };
    let mut r = robustness::run(&mut entrants, &looks, &run.tasks, episodes, run.eval_seed, a.size)?;
    r.meta.insert("pipeline_out".into(), a.out.display().to_string().into());
    r.meta.insert("assets".into(), a.assets.as_ref().map(|p| p.display().to_string()).into());
    r.write(&a.out)?;
    let last = run.stage_label(stages.len() - 1).1;
    println!("\nrobustness of the final student:\n{}", r.to_markdown(&last));
    println!(
        "final student: targets (original ≥ 95 %, procedural ≥ 90 %, middle perturbation levels ≥ 80 % of the teacher) {}",
        if r.meets_targets(&last) { "met" } else { "NOT met" }
    );
    timings.insert("robustness_s".into(), t0.elapsed().as_secs_f64().into());
    Ok(())
}

/// How the matrix was made, into its meta (forgetting.json): sizes, seeds, sampling, loss,
/// teachers, look, machine and timings, enough to tell two runs apart and rerun one.
fn describe_run(m: &mut Matrix, run: &Run, timings: Timings) {
    let (a, sz) = (run.a, &run.sz);
    let names = |ts: &[Task]| ts.iter().map(|t| t.name()).collect::<Vec<_>>().join(",");
    m.meta.insert("episodes_per_task".into(), sz.episodes.into());
    m.meta.insert("epochs".into(), sz.epochs.into());
    m.meta.insert("early_epochs".into(), sz.early_epochs.into());
    m.meta.insert("eval_episodes".into(), sz.eval_episodes.into());
    m.meta.insert("seed".into(), a.seed.into());
    m.meta.insert("size".into(), a.size.into());
    m.meta.insert("sampling".into(), a.sampling.clone().into());
    m.meta.insert("walker_episodes".into(), a.walker_episodes.into());
    m.meta.insert("walker_tasks".into(), names(&a.walker_tasks).into());
    m.meta.insert(
        "dagger".into(),
        (a.dagger_episodes > 0)
            .then(|| {
                serde_json::json!({
                    "tasks": names(&a.dagger_tasks),
                    "episodes": a.dagger_episodes,
                    "epochs": a.dagger_epochs,
                })
            })
            .into(),
    );
    m.meta.insert("loss".into(), a.loss.clone().into());
    m.meta.insert("norm".into(), a.norm.clone().into());
    m.meta.insert("randomization".into(), run.randomization.map(|r| r.to_json()).into());
    m.meta.insert("eval_seed".into(), run.eval_seed.into());
    m.meta.insert(
        "training_episode_seeds".into(),
        run.training_seeds.iter().map(|(lo, hi)| format!("{lo}..{hi}")).collect::<Vec<_>>().into(),
    );
    m.meta.insert("machine".into(), crate::machine::describe().into());
    m.meta.insert(
        "teachers".into(),
        run.tasks
            .iter()
            .map(|t| (t.name().to_string(), run.teachers.get(*t).to_string().into()))
            .collect::<serde_json::Map<_, _>>()
            .into(),
    );
    let look = a.assets.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "procedural".into());
    m.meta.insert("look".into(), look.into());
    m.meta.insert("timings".into(), timings.into());
}

/// Writes OUT/forgetting.{json,md} and the bar chart forgetting.png (drawn by the Python
/// side, which has matplotlib), then prints the markdown table.
fn write_report(run: &Run, m: &Matrix) -> Result<()> {
    let out = &run.a.out;
    let json_path = out.join("forgetting.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&m.to_json())?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let md = m.to_markdown();
    std::fs::write(out.join("forgetting.md"), &md)?;
    let mut c = Command::new(&run.py);
    c.args(["-m", "omnidrive.distill", "bars"])
        .arg(&json_path)
        .arg("-o")
        .arg(out.join("forgetting.png"));
    run_cmd(c, "bar chart (python -m omnidrive.distill bars)")?;
    println!("\n{md}");
    Ok(())
}

/// --quick's promise to CI: every output present and sane ([`sanity`]), the robustness
/// files too when asked for.
fn quick_checks(run: &Run, stages: &[PathBuf], m: &Matrix) -> Result<()> {
    let out = &run.a.out;
    sanity(out, stages, m, run.sz.eval_episodes)?;
    if run.a.robustness {
        for f in ["robustness.json", "robustness.md", "robustness.png"] {
            ensure!(out.join(f).exists(), "sanity: {} missing", out.join(f).display());
        }
    }
    println!("pipeline --quick: all outputs present and sane");
    Ok(())
}
