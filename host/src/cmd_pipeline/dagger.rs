//! One DAgger round after the last stage of `omnidrive pipeline` (`--dagger-tasks`,
//! `--dagger-episodes`).
//!
//! Distillation shows the student the states its teacher visits. A student that errs
//! drifts into states the teacher never reaches (in TE: cornered by the chaser, or late in
//! turning away), and there it has no example to follow — behaviour cloning's compounding
//! error. DAgger (Ross et al., 2011) closes that gap: the student drives, the teacher labels
//! every state the student reaches, and the student is trained again on the union. Here one
//! round: for each listed task, the final stage's compiled student drives
//! `--dagger-episodes` episodes in the simulator on the frames it would see (the same look
//! and domain randomisation as the datasets), the task's teacher labels them
//! (`SamplingMode::Driven`), and the final student is fine-tuned from its own weights on
//! every dataset plus these, for `--dagger-epochs` epochs. The result goes to `OUT/dagger/`
//! and is the pipeline's final student.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use omnidrive_sim::dataset::SamplingMode;
use omnidrive_sim::{Look, Task};

use super::record::{Recording, record};
use super::{Choice, RuntimePolicy, TaskTeachers, compile_stage, dataset_dir, distill_command, run_cmd};

/// Base episode seed of task `index`'s DAgger dataset (the on-policy sets use
/// 1000·(i+1)·(seed+1), the walker sets 7000·(i+1)·(seed+1)).
pub fn episode_seed_base(index: usize, seed: u64) -> u64 {
    9000 * (index as u64 + 1) * (seed + 1)
}

/// What one round needs from the pipeline.
pub struct Round<'a> {
    /// The pipeline's output folder.
    pub out: &'a Path,
    /// The pipeline's tasks in order (their index fixes the episode seeds).
    pub tasks: &'a [Task],
    /// Tasks that get a student-driven dataset.
    pub dagger_tasks: &'a [Task],
    pub episodes: u32,
    pub epochs: u32,
    /// The final stage's folder: its `student.odm` drives, its `student.pt` is the start.
    pub last_stage: &'a Path,
    /// Every dataset the final stage trained on.
    pub datasets: &'a [PathBuf],
    pub teachers: &'a TaskTeachers,
    pub look: &'a Look,
    pub randomization: Option<omnidrive_sim::randomize::Randomization>,
    pub size: u32,
    pub seed: u64,
    pub loss: &'a str,
    pub norm: &'a str,
    pub python: &'a Path,
    pub omnidrive: &'a Path,
    pub resume: bool,
}

/// What the round made.
pub struct Outcome {
    /// `OUT/dagger`: student.pt/.onnx/.odm, train_log.json, loss_curve.png.
    pub stage: PathBuf,
    pub dataset_s: f64,
    pub train_s: f64,
}

/// Records the student-driven datasets, fine-tunes, compiles.
pub fn run(r: &Round) -> Result<Outcome> {
    let t0 = Instant::now();
    let driver_blob = r.last_stage.join("student.odm");
    let mut datasets = Vec::new();
    for task in r.dagger_tasks {
        let index = r.tasks.iter().position(|t| t == task).unwrap_or(r.tasks.len());
        let rec = Recording {
            dir: dataset_dir(r.out, *task, "_dagger"),
            task: *task,
            episodes: r.episodes,
            seed: episode_seed_base(index, r.seed),
            mode: SamplingMode::Driven,
            size: r.size,
            randomization: r.randomization,
            look: r.look,
            resume: r.resume,
            label: "dagger".into(),
        };
        let mut driver = RuntimePolicy::load(&driver_blob, Choice::Argmax, r.seed)?.named("final stage student");
        let ds = record(&rec, r.teachers.get(*task).build(*task)?.as_mut(), Some(&mut driver))?;
        datasets.push(ds);
    }
    let dataset_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let stage = r.out.join("dagger");
    if r.resume && stage.join("student.odm").exists() && stage.join("train_log.json").exists() {
        println!("dagger: reusing {}", stage.join("student.odm").display());
    } else {
        let all: Vec<PathBuf> = r.datasets.iter().chain(&datasets).cloned().collect();
        let init = r.last_stage.join("student.pt");
        let c = distill_command(r.python, &stage, &all, r.size, r.epochs, r.seed, r.loss, r.norm, Some(&init));
        println!(
            "dagger: fine-tuning {} for {} epoch(s) on {} datasets into {}",
            init.display(),
            r.epochs,
            all.len(),
            stage.display()
        );
        run_cmd(c, "DAgger fine-tuning (python -m omnidrive.distill train --init)")?;
        compile_stage(r.omnidrive, &stage)?;
    }
    Ok(Outcome { stage, dataset_s, train_s: t0.elapsed().as_secs_f64() })
}
