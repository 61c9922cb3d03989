//! How a teacher is named on the command line, the same everywhere `--teacher` is taken
//! (`omnidrive eval`, `omnidrive sim episode|dataset`, `omnidrive pipeline`):
//!
//! ```text
//! oracle | random | walker      the simulator's ground-truth policies (oracle: the task's own)
//! onnx:PATH                     an ONNX policy on the ground-truth state (teacher_onnx.rs);
//!                               the file's metadata says logits or probabilities
//! onnx-logits:PATH              … whose output is logits (softmax applied)
//! onnx-probs:PATH               … whose output is already probabilities
//! ```
//!
//! The pipeline takes one per task: `--teacher TR=onnx:tr.onnx,TE=onnx:te.onnx` (tasks not
//! named keep the oracle; the flag may also be repeated).
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::str::FromStr;

use omnidrive_sim::Task;
use omnidrive_sim::teacher::{self, Teacher};

use super::teacher_onnx::{OnnxStateTeacher, OnnxTeacherError, OutputKind};

/// A bad `--teacher` value.
#[derive(Debug, thiserror::Error)]
pub enum TeacherSpecError {
    /// Neither a built-in name nor an `onnx…:` prefix.
    #[error(
        "unknown teacher `{0}`: use oracle, random, walker, onnx:PATH, onnx-logits:PATH or onnx-probs:PATH"
    )]
    Unknown(String),
    /// `onnx:` with nothing after it.
    #[error("teacher `{0}` has no file after the colon: write onnx:path/to/teacher.onnx")]
    EmptyPath(String),
    /// A pipeline entry without `TASK=`.
    #[error(
        "pipeline teacher `{0}` must be TASK=TEACHER, e.g. TR=onnx:tr.onnx (tasks: TR, TC, TE)"
    )]
    NoTask(String),
    /// A task name that is not a task.
    #[error("pipeline teacher `{entry}`: {error}")]
    Task {
        /// The entry.
        entry: String,
        /// The parse error.
        error: omnidrive_sim::SimError,
    },
    /// The same task twice.
    #[error("task {0} is given two teachers")]
    Duplicate(String),
    /// A task the pipeline does not run.
    #[error("task {0} is not in the pipeline (it runs TR, TC, TE with the paper reward)")]
    NotInPipeline(String),
    /// The ONNX file was refused.
    #[error("ONNX teacher {path}: {error}")]
    Onnx {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        error: OnnxTeacherError,
    },
    /// The simulator refused a built-in name (cannot happen after parsing; kept typed).
    #[error(transparent)]
    Sim(#[from] omnidrive_sim::SimError),
}

/// One teacher as named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TeacherSpec {
    /// `oracle`, `random` or `walker`.
    Builtin(String),
    /// An ONNX policy on the ground-truth state.
    Onnx {
        /// The file.
        path: PathBuf,
        /// What its output is, when the spec says (else the file's metadata does).
        output: Option<OutputKind>,
    },
}

impl Default for TeacherSpec {
    fn default() -> Self {
        TeacherSpec::Builtin("oracle".into())
    }
}

impl FromStr for TeacherSpec {
    type Err = TeacherSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if matches!(s, "oracle" | "random" | "walker") {
            return Ok(TeacherSpec::Builtin(s.into()));
        }
        let (output, path) = if let Some(p) = s.strip_prefix("onnx:") {
            (None, p)
        } else if let Some(p) = s.strip_prefix("onnx-logits:") {
            (Some(OutputKind::Logits), p)
        } else if let Some(p) = s.strip_prefix("onnx-probs:") {
            (Some(OutputKind::Probabilities), p)
        } else {
            return Err(TeacherSpecError::Unknown(s.into()));
        };
        if path.is_empty() {
            return Err(TeacherSpecError::EmptyPath(s.into()));
        }
        Ok(TeacherSpec::Onnx {
            path: path.into(),
            output,
        })
    }
}

impl std::fmt::Display for TeacherSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TeacherSpec::Builtin(n) => f.write_str(n),
            TeacherSpec::Onnx { path, output } => {
                let prefix = match output {
                    None => "onnx",
                    Some(OutputKind::Logits) => "onnx-logits",
                    Some(OutputKind::Probabilities) => "onnx-probs",
                };
                write!(f, "{prefix}:{}", path.display())
            }
        }
    }
}

impl TeacherSpec {
    /// Short name for tables: the built-in name, or `onnx:FILE_NAME` (as the loaded teacher
    /// names itself).
    pub fn short(&self) -> String {
        match self {
            TeacherSpec::Builtin(n) => n.clone(),
            TeacherSpec::Onnx { path, .. } => format!(
                "onnx:{}",
                path.file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_else(|| path.display().to_string())
            ),
        }
    }

    /// Whether this is the task's oracle.
    pub fn is_oracle(&self) -> bool {
        matches!(self, TeacherSpec::Builtin(n) if n == "oracle")
    }

    /// The teacher for `task` (an ONNX file is loaded and validated here).
    pub fn build(&self, task: Task) -> Result<Box<dyn Teacher>, TeacherSpecError> {
        match self {
            TeacherSpec::Builtin(n) => Ok(teacher::by_name(n, task)?),
            TeacherSpec::Onnx { path, output } => OnnxStateTeacher::load(path, *output)
                .map(|t| Box::new(t) as Box<dyn Teacher>)
                .map_err(|error| TeacherSpecError::Onnx {
                    path: path.clone(),
                    error,
                }),
        }
    }
}

/// The pipeline's teacher per task (task name → spec; absent = oracle).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TaskTeachers(BTreeMap<String, TeacherSpec>);

impl TaskTeachers {
    /// Parses `TASK=SPEC` entries (each may itself be a comma-separated list), checking
    /// every task is one of `tasks`.
    pub fn parse(entries: &[String], tasks: &[Task]) -> Result<TaskTeachers, TeacherSpecError> {
        let mut m = BTreeMap::new();
        for entry in entries.iter().flat_map(|e| e.split(',')).map(str::trim) {
            if entry.is_empty() {
                continue;
            }
            let (task, spec) = entry
                .split_once('=')
                .ok_or_else(|| TeacherSpecError::NoTask(entry.into()))?;
            let task: Task = task
                .trim()
                .parse()
                .map_err(|error| TeacherSpecError::Task {
                    entry: entry.into(),
                    error,
                })?;
            if !tasks.contains(&task) {
                return Err(TeacherSpecError::NotInPipeline(task.name().into()));
            }
            let spec: TeacherSpec = spec.trim().parse()?;
            if m.insert(task.name().to_string(), spec).is_some() {
                return Err(TeacherSpecError::Duplicate(task.name().into()));
            }
        }
        Ok(TaskTeachers(m))
    }

    /// The spec for `task` (the oracle unless one was given).
    pub fn get(&self, task: Task) -> TeacherSpec {
        self.0.get(task.name()).cloned().unwrap_or_default()
    }

    /// Whether every task keeps its oracle.
    pub fn all_oracle(&self) -> bool {
        self.0.values().all(TeacherSpec::is_oracle)
    }

    /// `TR …, TC …, TE …` (short names) for `tasks`, for table rows and progress lines.
    pub fn describe(&self, tasks: &[Task]) -> String {
        tasks
            .iter()
            .map(|t| format!("{} {}", t.name(), self.get(*t).short()))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print_back() {
        for s in [
            "oracle",
            "random",
            "walker",
            "onnx:a/b.onnx",
            "onnx-logits:x.onnx",
            "onnx-probs:/abs/y.onnx",
        ] {
            let spec: TeacherSpec = s.parse().expect(s);
            assert_eq!(spec.to_string(), s);
        }
        assert_eq!(
            "onnx-probs:t.onnx".parse::<TeacherSpec>().expect("probs"),
            TeacherSpec::Onnx {
                path: "t.onnx".into(),
                output: Some(OutputKind::Probabilities)
            }
        );
        assert!(matches!(
            "onnx:".parse::<TeacherSpec>(),
            Err(TeacherSpecError::EmptyPath(_))
        ));
        assert!(matches!(
            "ppo".parse::<TeacherSpec>(),
            Err(TeacherSpecError::Unknown(_))
        ));
    }

    #[test]
    fn pipeline_teachers_per_task_default_to_the_oracle() {
        let tasks = Task::PAPER;
        let t = TaskTeachers::parse(
            &[
                "TR=onnx:a/tr.onnx,TE=onnx-logits:te.onnx".into(),
                "TC=oracle".into(),
            ],
            &tasks,
        )
        .expect("parse");
        assert_eq!(t.get(Task::Reach).to_string(), "onnx:a/tr.onnx");
        assert!(t.get(Task::Circle).is_oracle());
        assert!(!t.all_oracle());
        assert_eq!(
            t.describe(&tasks),
            "TR onnx:tr.onnx, TC oracle, TE onnx:te.onnx"
        );
        let none = TaskTeachers::parse(&[], &tasks).expect("empty");
        assert!(none.all_oracle() && none.get(tasks[2]).is_oracle());
        for (bad, want) in [
            ("onnx:tr.onnx", "TASK=TEACHER"),
            ("TX=oracle", "unknown task"),
            ("TE-late=oracle", "not in the pipeline"),
            ("TR=oracle,TR=random", "two teachers"),
            ("TR=ppo", "unknown teacher"),
        ] {
            let e = TaskTeachers::parse(&[bad.into()], &tasks).expect_err(bad);
            assert!(e.to_string().contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn building_a_missing_onnx_file_names_it() {
        let spec: TeacherSpec = "onnx:/nonexistent/teacher.onnx".parse().expect("spec");
        let e = spec.build(Task::Reach).err().expect("missing file");
        let msg = e.to_string();
        assert!(
            msg.contains("/nonexistent/teacher.onnx") && msg.contains("cannot read"),
            "{msg}"
        );
        assert_eq!(
            TeacherSpec::default()
                .build(Task::Circle)
                .expect("oracle")
                .name(),
            "oracle-TC"
        );
    }
}
