//! `omnidrive sim …`: the OmniRobot simulator from the command line — run episodes with
//! a teacher (trajectory plot + frame strip PNGs), record datasets in robotics-rl-srl's
//! layout (progress bar), merge task datasets, write sample frames.
//!
//! ```text
//! omnidrive sim episode --task TC --seed 3 --out /tmp/tc          # reward + PNGs
//! omnidrive sim dataset --task TR --episodes 50 --out data/tr_oracle [--mode walker] [--assets ../shared/discorl]
//! omnidrive sim dataset --task TR --episodes 50 --out data/tr_rl --teacher onnx:tr_teacher.onnx
//! omnidrive sim merge --out data/merged data/tr_oracle data/tc_oracle data/te_oracle
//! omnidrive sim dataset --task TE --episodes 30 --size 64 --assets ../shared/discorl --randomize --out data/te_dr
//! omnidrive sim dataset --task TE --episodes 20 --size 64 --mode driven --driver models/student.odm --out data/te_dagger
//! omnidrive sim frames --out docs/sim [--assets ../shared/discorl]   # + randomised and perturbed sheets
//! omnidrive sim robot --can vcan0                                  # virtual ODrives in real time
//! ```
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use omnidrive_sim::dataset::{DatasetConfig, SamplingMode, merge_datasets, write_dataset_driven, write_dataset_with};
use omnidrive_sim::env_scene::scene_of;
use omnidrive_sim::plot::{contact_sheet, frame_strip_png, trajectory_png};
use omnidrive_sim::perturb::{Perturbation, PerturbationKind};
use omnidrive_sim::progress::Progress;
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::render::ImageEffects;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::runner::run_episode;
use omnidrive_sim::teacher::{self, Selection};
use omnidrive_sim::{Action, Env, EnvConfig, Look, RenderConfig, Renderer, Task};

use crate::cmd_pipeline::{Choice, RuntimePolicy, TeacherSpec};

/// `omnidrive sim` arguments.
#[derive(Args, Debug)]
pub struct SimArgs {
    #[command(subcommand)]
    cmd: SimCmd,
}

#[derive(Subcommand, Debug)]
enum SimCmd {
    /// Run seeded episodes with a teacher; print rewards, save trajectory + frame-strip PNGs.
    Episode(EpisodeArgs),
    /// Record a dataset (record_%03d/frame%06d.jpg + npz files) with a progress bar.
    Dataset(DatasetArgs),
    /// Concatenate task datasets into one (sources listed in dataset_config.json).
    Merge(MergeArgs),
    /// Write one sample frame per task (64 and 224 px) in the procedural look and, with
    /// --assets, in the original look.
    Frames(FramesArgs),
    /// The simulated robot on a CAN bus in real time (three virtual ODrive nodes + the
    /// robot they drive), for the firmware with `--clock monotonic` and host tools.
    Robot(crate::cmd_sim_robot::RobotArgs),
}

#[derive(Args, Debug)]
struct Common {
    /// Task: TR, TC, TE (paper reward) or TE-late.
    #[arg(long, default_value = "TR")]
    task: String,
    /// Base seed (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image size (square), px.
    #[arg(long, default_value_t = 224)]
    size: u32,
    /// Folder with robotics-rl-srl's back_ground.jpg and marker images (default: procedural look).
    #[arg(long)]
    assets: Option<PathBuf>,
    /// DisCoRL short episodes (TR: 15 contacts, TC: 76 steps).
    #[arg(long)]
    short_episodes: bool,
}

#[derive(Args, Debug)]
struct EpisodeArgs {
    #[command(flatten)]
    common: Common,
    /// Policy: oracle, random, walker or onnx:PATH (an ONNX policy on the ground-truth
    /// state; see docs/pipeline/teachers.md).
    #[arg(long, visible_alias = "teacher", default_value = "oracle")]
    policy: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 1)]
    episodes: u32,
    /// Sample actions from the teacher's distribution instead of taking the argmax.
    #[arg(long)]
    sample: bool,
    /// Output folder for trajectory_<task>_<seed>.png and frames_<task>_<seed>.png.
    #[arg(long, default_value = "sim-out")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct DatasetArgs {
    #[command(flatten)]
    common: Common,
    /// Episodes to record.
    #[arg(long, default_value_t = 10)]
    episodes: u32,
    /// Sampling: on-policy (the teacher acts), walker (grid walker acts, the teacher labels),
    /// random, driven (the --driver model acts on the frames, the teacher labels: DAgger).
    #[arg(long, default_value = "on-policy")]
    mode: String,
    /// With --mode driven: the model blob (.odm, e.g. a student) that drives, greedy on its
    /// logits. Its input size must equal --size.
    #[arg(long)]
    driver: Option<PathBuf>,
    /// Teacher that labels (and on-policy drives): oracle (the task's), random, walker, or
    /// onnx:PATH (an ONNX policy on the ground-truth state; onnx-logits:/onnx-probs: say
    /// what it outputs). Recorded as `teacher` in dataset_config.json.
    #[arg(long, default_value = "oracle")]
    teacher: String,
    /// Take the teacher's argmax instead of sampling (on-policy mode).
    #[arg(long)]
    greedy: bool,
    #[command(flatten)]
    randomization: crate::randomize_args::RandomizeArgs,
    /// Dataset folder (its name prefixes images_path); must not exist or be empty.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct MergeArgs {
    /// Merged dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Source datasets, in order.
    #[arg(required = true, num_args = 2..)]
    sources: Vec<PathBuf>,
}

#[derive(Args, Debug)]
struct FramesArgs {
    /// Output folder.
    #[arg(long, default_value = "docs/sim")]
    out: PathBuf,
    /// Also render with the original assets from this folder.
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Seed of the episodes shown.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

fn look(assets: &Option<PathBuf>) -> anyhow::Result<Look> {
    Ok(match assets {
        Some(d) => Look::from_dir(d)?,
        None => Look::procedural(),
    })
}

/// Runs `omnidrive sim …`.
pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    match &args.cmd {
        SimCmd::Episode(a) => episode(a),
        SimCmd::Dataset(a) => dataset(a),
        SimCmd::Merge(a) => {
            let s = merge_datasets(&a.sources, &a.out)?;
            println!(
                "merged {} datasets: {} episodes, {} rows → {}",
                a.sources.len(),
                s.episodes,
                s.rows,
                s.dir.display()
            );
            Ok(())
        }
        SimCmd::Frames(a) => frames(a),
        SimCmd::Robot(a) => crate::cmd_sim_robot::robot(a),
    }
}

fn episode(a: &EpisodeArgs) -> anyhow::Result<()> {
    let task: Task = a.common.task.parse()?;
    let look = look(&a.common.assets)?;
    let mut renderer = Renderer::new(&look, RenderConfig::new(a.common.size, a.common.size))?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let cfg = EnvConfig {
        short_episodes: a.common.short_episodes,
        ..EnvConfig::new(task)
    };
    let sel = if a.sample {
        Selection::Sample
    } else {
        Selection::Greedy
    };
    let spec: TeacherSpec = a.policy.parse()?;
    let mut total = 0.0;
    for i in 0..a.episodes {
        let seed = a.common.seed + i as u64;
        let mut t = spec.build(task)?;
        let ep = run_episode(cfg, seed, t.as_mut(), sel)?;
        total += ep.total_reward;
        println!(
            "{} seed {seed}: reward {:.1} in {} steps ({} bumps)",
            task, ep.total_reward, ep.steps, ep.bumps
        );
        let traj = a.out.join(format!("trajectory_{}_{seed}.png", task.name()));
        trajectory_png(&traj, task, &ep)?;
        // frame strip: replay the same episode, keep 6 frames spread over it
        let mut t = spec.build(task)?;
        let mut env = Env::new(cfg, seed)?;
        let mut rng = SimRng::from_seed(seed ^ 0xA5A5_5A5A_0F0F_F0F0);
        let mut render_rng = SimRng::from_seed(seed).fork(0xF4A3);
        let keep: Vec<u32> = (0..6)
            .map(|k| k * (ep.steps.saturating_sub(1)) / 5)
            .collect();
        let mut strip = Vec::new();
        loop {
            if keep.contains(&env.steps()) {
                let mut f = renderer.new_frame();
                renderer.render(&scene_of(&env, 1.0), &mut render_rng, &mut f);
                strip.push(f);
            }
            if env.is_done() {
                break;
            }
            let p = t.probabilities(&env);
            let act: Action = teacher::select(&p, sel, &mut rng);
            env.step(act)?;
        }
        let fpath = a.out.join(format!("frames_{}_{seed}.png", task.name()));
        frame_strip_png(&fpath, &strip)?;
        println!("  wrote {} and {}", traj.display(), fpath.display());
    }
    println!(
        "mean reward over {} episodes: {:.1}",
        a.episodes,
        total / a.episodes as f64
    );
    Ok(())
}

fn dataset(a: &DatasetArgs) -> anyhow::Result<()> {
    let task: Task = a.common.task.parse()?;
    let mode: SamplingMode = a.mode.parse()?;
    let mut teacher = a.teacher.parse::<TeacherSpec>()?.build(task)?;
    let look = look(&a.common.assets)?;
    let cfg = DatasetConfig {
        mode,
        render: RenderConfig::new(a.common.size, a.common.size),
        selection: if a.greedy {
            Selection::Greedy
        } else {
            Selection::Sample
        },
        short_episodes: a.common.short_episodes,
        randomization: a.randomization.resolve()?,
        ..DatasetConfig::new(a.out.clone(), task, a.episodes, a.common.seed)
    };
    let bar = Progress::new(format!("{task} {} {}", a.mode, teacher.name()));
    let mut progress = |done, total| bar.update(done, total);
    let s = match (&a.driver, mode) {
        (Some(path), SamplingMode::Driven) => {
            let mut driver = RuntimePolicy::load(path, Choice::Argmax, a.common.seed)?;
            anyhow::ensure!(
                driver.input_hw() == (a.common.size, a.common.size),
                "--driver {} takes {:?} (height, width) frames but --size is {}; pass --size {}",
                path.display(),
                driver.input_hw(),
                a.common.size,
                driver.input_hw().1
            );
            write_dataset_driven(&cfg, &look, teacher.as_mut(), &mut driver, &mut progress)?
        }
        (None, SamplingMode::Driven) => anyhow::bail!("--mode driven needs --driver MODEL.odm (the policy that drives)"),
        (Some(_), _) => anyhow::bail!("--driver only applies to --mode driven (got --mode {})", a.mode),
        (None, _) => write_dataset_with(&cfg, &look, teacher.as_mut(), &mut progress)?,
    };
    bar.finish();
    println!(
        "{}: {} episodes, {} rows, mean episode reward {:.1}",
        s.dir.display(),
        s.episodes,
        s.rows,
        s.mean_reward
    );
    Ok(())
}

fn frames(a: &FramesArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut looks = vec![("procedural", Look::procedural())];
    if a.assets.is_some() {
        looks.push(("original", look(&a.assets)?));
    }
    for (name, look) in &looks {
        for size in [224u32, 64] {
            let mut r = Renderer::new(look, RenderConfig::new(size, size))?;
            for task in Task::PAPER {
                let env = Env::new(EnvConfig::new(task), a.seed)?;
                let mut f = r.new_frame();
                r.render(&scene_of(&env, 1.0), &mut SimRng::from_seed(a.seed), &mut f);
                let p = a.out.join(format!("{}_{}_{}.png", task.name(), name, size));
                f.to_image()
                    .save(&p)
                    .with_context(|| format!("writing {}", p.display()))?;
                println!("{}", p.display());
            }
        }
        for p in contact_sheets(look, name, a.seed, &a.out)? {
            println!("{}", p.display());
        }
    }
    Ok(())
}

/// `randomized_<look>.png`: one TR state under 16 draws of the training randomisation;
/// `perturbed_<look>.png`: the same state under the held-out perturbations, one row per
/// kind (unperturbed, then the three levels).
fn contact_sheets(look: &Look, name: &str, seed: u64, out: &std::path::Path) -> anyhow::Result<Vec<PathBuf>> {
    let size = 224;
    let env = Env::new(EnvConfig::new(Task::Reach), seed)?;
    let scene = scene_of(&env, 1.0);
    let mut plain = Renderer::new(look, RenderConfig::new(size, size))?;
    let mut procedural = Renderer::new(&Look::procedural(), RenderConfig::new(size, size))?;
    let mut shots = Vec::new();
    for k in 0..16u64 {
        let mut rng = SimRng::from_seed(seed * 1000 + k);
        let d = Randomization::STANDARD.draw_episode(&mut rng, look.name != "procedural");
        let r = if d.procedural { &mut procedural } else { &mut plain };
        r.set_lab_noise_std(d.lab_noise_std)?;
        r.set_distractors(&d.distractors)?;
        let mut f = r.new_frame();
        r.render(&scene, &mut SimRng::from_seed(seed), &mut f);
        d.frame_effects(&mut rng).apply(&mut f, &mut rng)?;
        shots.push(f);
    }
    for r in [&mut plain, &mut procedural] {
        r.set_lab_noise_std(RenderConfig::new(size, size).lab_noise_std)?;
        r.set_distractors(&[])?;
    }
    let p1 = out.join(format!("randomized_{name}.png"));
    contact_sheet(&shots, 4).save(&p1).with_context(|| format!("writing {}", p1.display()))?;
    let mut rows = Vec::new();
    for kind in PerturbationKind::ALL {
        let mut f = plain.new_frame();
        plain.render(&scene, &mut SimRng::from_seed(seed), &mut f);
        rows.push(f);
        for level in kind.levels() {
            let mut f = plain.new_frame();
            plain.render(&scene, &mut SimRng::from_seed(seed), &mut f);
            let e: ImageEffects = Perturbation { kind, level }.effects();
            e.apply(&mut f, &mut SimRng::from_seed(seed))?;
            rows.push(f);
        }
    }
    let p2 = out.join(format!("perturbed_{name}.png"));
    contact_sheet(&rows, 4).save(&p2).with_context(|| format!("writing {}", p2.display()))?;
    Ok(vec![p1, p2])
}
