//! The policies `omnidrive eval` and the pipeline score: a compiled student running in the
//! omnidrive runtime (exactly the code the robot runs) and a ground-truth teacher (an oracle
//! or an ONNX policy on the ground-truth state, see `teacher_onnx`).
use std::path::Path;

use anyhow::{Context, Result, bail};
use omnidrive_runtime::{Image as RtImage, Model};
use omnidrive_sim::Env;
use omnidrive_sim::arena::Action;
use omnidrive_sim::eval::EvalPolicy;
use omnidrive_sim::render::Image;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::teacher::{Selection, Teacher, select};

/// How a policy turns its action distribution into one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Choice {
    /// The most probable action (robotics-rl-srl's `getAction` default for students).
    Argmax,
    /// Sampled from the distribution (seeded per evaluation).
    Sample,
}

/// A compiled `.odm` student run by the omnidrive runtime on the rendered frame.
///
/// The blob is leaked to get the `'static` borrow `Model` needs (a CLI loads a handful of
/// small models per process; freeing them at exit is the OS's job).
pub struct RuntimePolicy {
    name: String,
    model: Model<'static>,
    arena: Vec<f32>,
    choice: Choice,
    rng: SimRng,
    input_hw: (u32, u32),
}

impl RuntimePolicy {
    /// Loads and validates `path` (typed runtime errors are reported with the file name).
    pub fn load(path: &Path, choice: Choice, seed: u64) -> Result<RuntimePolicy> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("reading model blob {}", path.display()))?;
        if bytes.as_ptr() as usize % 4 != 0 {
            bail!(
                "model blob buffer of {} is not 4-byte aligned (allocator quirk); please report",
                path.display()
            );
        }
        let blob: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        let model = Model::load(blob)
            .map_err(|e| anyhow::anyhow!("{}: not a valid omnidrive model blob: {e:?}; recompile it with `omnidrive compile`", path.display()))?;
        let n = model.actions().len();
        if n != 4 {
            bail!(
                "{}: the model has {n} actions, the OmniRobot tasks need 4 (+x, -x, +y, -y)",
                path.display()
            );
        }
        let spec = model.header().input_spec;
        let input_hw = (spec.height as u32, spec.width as u32);
        let arena = vec![0.0f32; model.required_arena_len()];
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "student".into());
        Ok(RuntimePolicy {
            name,
            model,
            arena,
            choice,
            rng: SimRng::from_seed(seed ^ 0x5EED),
            input_hw,
        })
    }

    /// The model's input size (height, width), which the renderer should produce.
    pub fn input_hw(&self) -> (u32, u32) {
        self.input_hw
    }

    /// Renames the policy in tables.
    pub fn named(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
}

impl EvalPolicy for RuntimePolicy {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn act(&mut self, frame: &Image, _env: &Env) -> Result<Action, String> {
        let f = RtImage::rgb8(&frame.data, frame.width as usize, frame.height as usize);
        let out = self
            .model
            .infer(&f, &mut self.arena)
            .map_err(|e| e.to_string())?;
        let i = match self.choice {
            Choice::Argmax => out.action,
            Choice::Sample => out.sample(self.rng.unit() as f32),
        };
        Action::from_index(i as i64).map_err(|e| e.to_string())
    }
}

/// A ground-truth teacher (the sim's oracle, or any `Teacher`), acting on its distribution.
pub struct TeacherPolicy {
    teacher: Box<dyn Teacher>,
    selection: Selection,
    rng: SimRng,
}

impl TeacherPolicy {
    /// Wraps `teacher`; `choice` as for students.
    pub fn new(teacher: Box<dyn Teacher>, choice: Choice, seed: u64) -> TeacherPolicy {
        let selection = match choice {
            Choice::Argmax => Selection::Greedy,
            Choice::Sample => Selection::Sample,
        };
        TeacherPolicy {
            teacher,
            selection,
            rng: SimRng::from_seed(seed ^ 0x7EAC),
        }
    }
}

impl EvalPolicy for TeacherPolicy {
    fn name(&self) -> String {
        format!("teacher ({})", self.teacher.name())
    }
    fn act(&mut self, _frame: &Image, env: &Env) -> Result<Action, String> {
        let p = self.teacher.probabilities(env);
        if p.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "teacher `{}` returned non-finite probabilities {p:?} (an ONNX teacher logs why)",
                self.teacher.name()
            ));
        }
        Ok(select(&p, self.selection, &mut self.rng))
    }
}
