//! Recording one of the pipeline's datasets (on-policy, grid walker or student-driven), or
//! reusing it with `--resume`: one place for the configuration, the progress bar and the
//! summary line, whatever drives.
use std::path::PathBuf;

use anyhow::Result;
use omnidrive_sim::dataset::{DatasetConfig, SamplingMode, write_dataset_driven, write_dataset_with};
use omnidrive_sim::eval::EvalPolicy;
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::teacher::Teacher;
use omnidrive_sim::{EnvConfig, Look, RenderConfig, Task};

use super::dataset_bar;

/// One dataset to record.
pub struct Recording<'a> {
    /// `OUT/datasets/omnirobot_<task>[_walker|_dagger]`.
    pub dir: PathBuf,
    pub task: Task,
    pub episodes: u32,
    /// Episode i uses `seed + i`.
    pub seed: u64,
    pub mode: SamplingMode,
    /// Square frame size (the student's input).
    pub size: u32,
    /// Domain randomisation of the frames (`None`: clean renders).
    pub randomization: Option<Randomization>,
    pub look: &'a Look,
    /// Reuse the folder when it already holds a dataset.
    pub resume: bool,
    /// Prefix of the progress bar and the log line, e.g. "stage 1/3".
    pub label: String,
}

/// Records `r` with `teacher` labelling (and driving, on-policy) and `driver` driving in
/// `SamplingMode::Driven`; returns the folder.
pub fn record(r: &Recording, teacher: &mut dyn Teacher, driver: Option<&mut dyn EvalPolicy>) -> Result<PathBuf> {
    if r.resume && r.dir.join("preprocessed_data.npz").exists() {
        println!("{}: reusing dataset {}", r.label, r.dir.display());
        return Ok(r.dir.clone());
    }
    let mut cfg = DatasetConfig::new(&r.dir, r.task, r.episodes, r.seed);
    cfg.mode = r.mode;
    cfg.render = RenderConfig::new(r.size, r.size);
    cfg.randomization = r.randomization;
    let total = u64::from(r.episodes) * u64::from(EnvConfig::new(r.task).max_steps);
    let pb = dataset_bar(total, &format!("{} {} {}", r.label, r.mode.name(), r.task.name()));
    let mut progress = |done, _| pb.set_position(done);
    let driver_name = driver.as_ref().map(|d| d.name());
    let s = match driver {
        Some(d) => write_dataset_driven(&cfg, r.look, teacher, d, &mut progress)?,
        None => write_dataset_with(&cfg, r.look, teacher, &mut progress)?,
    };
    pb.finish_and_clear();
    println!(
        "{}: dataset {} ({} frames, {} episodes, {}{}, labelled by {}, mean reward {:.1})",
        r.label,
        r.dir.display(),
        s.rows,
        s.episodes,
        r.mode.name(),
        driver_name.map(|n| format!(" by {n}")).unwrap_or_default(),
        teacher.name(),
        s.mean_reward
    );
    Ok(r.dir.clone())
}
