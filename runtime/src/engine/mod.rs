//! Executes a loaded [`Model`] in a caller-provided arena: no allocation, no global state,
//! the same output for the same input and ISA.

mod arena;
mod ops;
mod output;

use core::fmt;
use core::ops::Range;

pub use output::{Output, UniformSource};

use crate::Model;
use crate::format::{Op, OpKind, TensorRef, WeightRef};
use crate::kernels::Isa;
use crate::kernels::dense::Unary;
use crate::preprocess::{self, Image, ImageError};
use ops::activation::Activation;

/// Why an inference did not produce an output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunError {
    /// The arena is smaller than [`Model::required_arena_len`] (a zero-sized arena included).
    ArenaTooSmall {
        /// `f32` elements needed.
        needed: usize,
        /// `f32` elements given.
        got: usize,
    },
    /// The requested kernel ISA is not available on this CPU.
    IsaUnavailable(Isa),
    /// The camera frame cannot be used.
    Image(ImageError),
    /// A logit is NaN or infinite (bad weights or input); never act on it.
    NonFiniteOutput,
    /// An internal consistency check failed (a loader bug; please report it).
    Internal(&'static str),
}

impl From<ImageError> for RunError {
    fn from(e: ImageError) -> Self {
        RunError::Image(e)
    }
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::ArenaTooSmall { needed, got } => write!(
                f,
                "arena has {got} f32 elements, the model needs {needed}: size it with Model::required_arena_len()"
            ),
            RunError::IsaUnavailable(i) => write!(
                f,
                "this CPU cannot run the {i:?} kernels; use Isa::detect()"
            ),
            RunError::Image(e) => write!(f, "{e}"),
            RunError::NonFiniteOutput => {
                write!(
                    f,
                    "the model produced a NaN/infinite logit: check the input frame and the weights"
                )
            }
            RunError::Internal(why) => write!(f, "internal runtime error: {why}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for RunError {}

fn range(t: &TensorRef) -> Range<usize> {
    let s = t.offset as usize;
    s..s + t.shape.numel() as usize
}

const SPLIT: RunError = RunError::Internal("tensor ranges overlap or leave the arena");

/// Where [`Model::run_ops`] is around one op when it calls its hook.
#[derive(Clone, Copy)]
enum OpEdge {
    /// The op is about to run.
    Start,
    /// The op ran without error.
    End,
}

impl Model<'_> {
    fn check_arena(&self, arena: &[f32]) -> Result<(), RunError> {
        let needed = self.required_arena_len();
        if arena.len() < needed {
            return Err(RunError::ArenaTooSmall {
                needed,
                got: arena.len(),
            });
        }
        Ok(())
    }

    /// The input tensor inside `arena`, to fill directly (channel-last, `input.shape`).
    pub fn input_mut<'b>(&self, arena: &'b mut [f32]) -> Result<&'b mut [f32], RunError> {
        self.check_arena(arena)?;
        arena.get_mut(range(&self.header().input)).ok_or(SPLIT)
    }

    /// Preprocesses `frame` into the arena's input tensor as the blob's `InputSpec` says.
    pub fn preprocess(&self, frame: &Image<'_>, arena: &mut [f32]) -> Result<(), RunError> {
        let spec = self.header().input_spec;
        let input = self.input_mut(arena)?;
        preprocess::preprocess(&spec, frame, input)?;
        Ok(())
    }

    /// Preprocess + run with the best ISA of this CPU.
    pub fn infer(&self, frame: &Image<'_>, arena: &mut [f32]) -> Result<Output, RunError> {
        self.preprocess(frame, arena)?;
        self.run(arena)
    }

    /// Runs the graph on the input already in the arena (see [`Model::input_mut`]) with the
    /// best ISA of this CPU ([`Isa::detect`]).
    ///
    /// **Consumes the input:** the arena planner lets later tensors reuse the input's memory
    /// (the bundled student's first op writes where the input sat), so after `run` the input
    /// tensor holds intermediate values. Fill it again ([`Model::preprocess`] or
    /// [`Model::input_mut`]) before the next run; [`Model::infer`] does both.
    pub fn run(&self, arena: &mut [f32]) -> Result<Output, RunError> {
        self.run_with_isa(Isa::detect(), arena)
    }

    /// Runs the graph with the given kernel ISA (benchmarks, cross-ISA tests). Consumes the
    /// input like [`Model::run`].
    pub fn run_with_isa(&self, isa: Isa, arena: &mut [f32]) -> Result<Output, RunError> {
        self.run_ops(isa, arena, |_, _| {})
    }

    /// Like [`Model::run_with_isa`], also storing each op's wall time (seconds) into
    /// `op_seconds[i]` (profiling; `std` only).
    #[cfg(feature = "std")]
    pub fn run_profiled(
        &self,
        isa: Isa,
        arena: &mut [f32],
        op_seconds: &mut [f64],
    ) -> Result<Output, RunError> {
        let t0 = std::time::Instant::now();
        self.run_timed(isa, arena, op_seconds, || t0.elapsed().as_secs_f64())
    }

    /// Like [`Model::run_with_isa`], storing `clock()` differences around each op into
    /// `op_seconds[i]` (profiling with any clock, e.g. thread CPU time).
    pub fn run_timed(
        &self,
        isa: Isa,
        arena: &mut [f32],
        op_seconds: &mut [f64],
        mut clock: impl FnMut() -> f64,
    ) -> Result<Output, RunError> {
        let mut t = 0.0;
        self.run_ops(isa, arena, |i, at| match at {
            OpEdge::Start => t = clock(),
            OpEdge::End => {
                if let Some(s) = op_seconds.get_mut(i) {
                    *s = clock() - t;
                }
            }
        })
    }

    /// The one run loop: checks the arena and `isa`, executes every op (calling
    /// `on_op(i, Start)` before and `on_op(i, End)` after op `i` succeeds), then reads and
    /// checks the logits. Generic, so an empty `on_op` compiles away.
    fn run_ops(
        &self,
        isa: Isa,
        arena: &mut [f32],
        mut on_op: impl FnMut(usize, OpEdge),
    ) -> Result<Output, RunError> {
        self.check_arena(arena)?;
        if !isa.available() {
            return Err(RunError::IsaUnavailable(isa));
        }
        for (i, op) in self.header().ops.iter().enumerate() {
            on_op(i, OpEdge::Start);
            self.exec(isa, op, arena)?;
            on_op(i, OpEdge::End);
        }
        let logits = arena.get(range(&self.header().logits)).ok_or(SPLIT)?;
        if logits.iter().any(|x| !x.is_finite()) {
            return Err(RunError::NonFiniteOutput);
        }
        Ok(Output::from_logits(logits))
    }

    fn weight(&self, w: &WeightRef) -> Result<&[f32], RunError> {
        let s = w.offset as usize;
        self.weights()
            .get(s..s + w.len as usize)
            .ok_or(RunError::Internal("weight out of bounds"))
    }

    /// [`Model::weight`] of an optional bias.
    fn bias(&self, b: &Option<WeightRef>) -> Result<Option<&[f32]>, RunError> {
        match b {
            Some(b) => Ok(Some(self.weight(b)?)),
            None => Ok(None),
        }
    }

    /// Executes one op: dispatches on its kind to the file in `ops/` that runs it.
    fn exec(&self, isa: Isa, op: &Op, arena: &mut [f32]) -> Result<(), RunError> {
        match &op.kind {
            OpKind::Conv2d(c) => ops::conv::exec(self, isa, op, c, arena),
            OpKind::MaxPool(p) => ops::pool::exec_max(op, p, arena),
            OpKind::AvgPool(p) => ops::pool::exec_avg(op, p, arena),
            OpKind::GlobalAvgPool => ops::pool::exec_global(op, arena),
            OpKind::Dense(d) => ops::dense::exec(self, op, d, arena),
            OpKind::Flatten { order } => ops::flatten::exec(op, *order, arena),
            OpKind::Add { rhs } => ops::add::exec(op, rhs, arena),
            OpKind::Relu => ops::activation::exec(op, Activation::Unary(Unary::Relu), arena),
            OpKind::Tanh => ops::activation::exec(op, Activation::Unary(Unary::Tanh), arena),
            OpKind::Clip { min, max } => {
                ops::activation::exec(op, Activation::Unary(Unary::Clip(*min, *max)), arena)
            }
            OpKind::Softmax => ops::activation::exec(op, Activation::Softmax, arena),
        }
    }
}
