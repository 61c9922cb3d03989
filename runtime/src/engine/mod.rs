//! Executes a loaded [`Model`] in a caller-provided arena: no allocation, no global state,
//! the same output for the same input and ISA.

mod arena;
mod output;

use core::fmt;
use core::ops::Range;

pub use output::{Output, UniformSource};

use crate::Model;
use crate::format::{FlattenOrder, Op, OpKind, TensorRef, WeightRef, conv_out_shape};
use crate::kernels::conv::ConvGeom;
use crate::kernels::dense::{self, Unary};
use crate::kernels::pool::{self, PoolGeom};
use crate::kernels::{self, Isa};
use crate::preprocess::{self, Frame, FrameError};
use arena::{Split, disjoint_mut};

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
    Frame(FrameError),
    /// A logit is NaN or infinite (bad weights or input); never act on it.
    NonFiniteOutput,
    /// An internal consistency check failed (a loader bug; please report it).
    Internal(&'static str),
}

impl From<FrameError> for RunError {
    fn from(e: FrameError) -> Self {
        RunError::Frame(e)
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
            RunError::Frame(e) => write!(f, "{e}"),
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
    pub fn preprocess(&self, frame: &Frame<'_>, arena: &mut [f32]) -> Result<(), RunError> {
        let spec = self.header().input_spec;
        let input = self.input_mut(arena)?;
        preprocess::preprocess(&spec, frame, input)?;
        Ok(())
    }

    /// Preprocess + run with the best ISA of this CPU.
    pub fn infer(&self, frame: &Frame<'_>, arena: &mut [f32]) -> Result<Output, RunError> {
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
        self.check_arena(arena)?;
        if !isa.available() {
            return Err(RunError::IsaUnavailable(isa));
        }
        for op in self.header().ops.iter() {
            self.exec(isa, op, arena)?;
        }
        let logits = arena.get(range(&self.header().logits)).ok_or(SPLIT)?;
        if logits.iter().any(|x| !x.is_finite()) {
            return Err(RunError::NonFiniteOutput);
        }
        Ok(Output::from_logits(logits))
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
        self.check_arena(arena)?;
        if !isa.available() {
            return Err(RunError::IsaUnavailable(isa));
        }
        for (i, op) in self.header().ops.iter().enumerate() {
            let t = clock();
            self.exec(isa, op, arena)?;
            if let Some(s) = op_seconds.get_mut(i) {
                *s = clock() - t;
            }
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

    fn exec(&self, isa: Isa, op: &Op, arena: &mut [f32]) -> Result<(), RunError> {
        let (ins, outs) = (op.input.shape, op.output.shape);
        let (inr, outr) = (range(&op.input), range(&op.output));
        let kernel_err = |_| RunError::Internal("kernel slice lengths do not match the geometry");
        match &op.kind {
            OpKind::Conv2d(c) => {
                let co =
                    conv_out_shape(ins, c, outs.c).ok_or(RunError::Internal("conv geometry"))?;
                let g = ConvGeom {
                    ih: ins.h as usize,
                    iw: ins.w as usize,
                    cin: ins.c as usize,
                    oh: co.h as usize,
                    ow: co.w as usize,
                    cout: co.c as usize,
                    kh: c.kernel[0] as usize,
                    kw: c.kernel[1] as usize,
                    sh: c.stride[0] as usize,
                    sw: c.stride[1] as usize,
                    pt: c.pad[0] as usize,
                    pl: c.pad[1] as usize,
                };
                let w = self.weight(&c.weights)?;
                let b = match &c.bias {
                    Some(b) => Some(self.weight(b)?),
                    None => None,
                };
                match &c.pool {
                    None => {
                        let s = Split::new(arena, outr).ok_or(SPLIT)?;
                        let x = s.read(inr).ok_or(SPLIT)?;
                        kernels::conv2d(isa, &g, x, w, b, c.relu, None, s.out).map_err(kernel_err)
                    }
                    Some(fp) => {
                        let pg = PoolGeom::new(&fp.pool, co, outs);
                        let sc = fp.scratch as usize;
                        let scr = sc..sc + pg.kh * g.ow * g.cout;
                        let [x, o, ring] = disjoint_mut(arena, [inr, outr, scr]).ok_or(SPLIT)?;
                        kernels::conv2d(isa, &g, x, w, b, c.relu, Some((&pg, ring)), o)
                            .map_err(kernel_err)
                    }
                }
            }
            OpKind::MaxPool(p) | OpKind::AvgPool(p) => {
                let pg = PoolGeom::new(p, ins, outs);
                let s = Split::new(arena, outr).ok_or(SPLIT)?;
                let x = s.read(inr).ok_or(SPLIT)?;
                if matches!(op.kind, OpKind::MaxPool(_)) {
                    pool::max_pool(&pg, x, s.out);
                } else {
                    pool::avg_pool(&pg, x, s.out);
                }
                Ok(())
            }
            OpKind::GlobalAvgPool => {
                let s = Split::new(arena, outr).ok_or(SPLIT)?;
                let x = s.read(inr).ok_or(SPLIT)?;
                pool::global_avg_pool(ins.c as usize, (ins.h * ins.w) as usize, x, s.out);
                Ok(())
            }
            OpKind::Dense(d) => {
                let w = self.weight(&d.weights)?;
                let b = match &d.bias {
                    Some(b) => Some(self.weight(b)?),
                    None => None,
                };
                let s = Split::new(arena, outr).ok_or(SPLIT)?;
                let x = s.read(inr).ok_or(SPLIT)?;
                dense::dense(x, w, b, d.relu, s.out);
                Ok(())
            }
            OpKind::Flatten { order } => match order {
                FlattenOrder::Hwc if inr == outr => Ok(()),
                FlattenOrder::Hwc => {
                    let s = Split::new(arena, outr).ok_or(SPLIT)?;
                    s.out.copy_from_slice(s.read(inr).ok_or(SPLIT)?);
                    Ok(())
                }
                FlattenOrder::Chw => {
                    let s = Split::new(arena, outr).ok_or(SPLIT)?;
                    let x = s.read(inr).ok_or(SPLIT)?;
                    dense::flatten_chw(ins.c as usize, (ins.h * ins.w) as usize, x, s.out);
                    Ok(())
                }
            },
            OpKind::Add { rhs } => {
                let rr = range(rhs);
                let s = Split::new(arena, outr.clone()).ok_or(SPLIT)?;
                let other = match (inr == outr, rr == outr) {
                    (true, true) => None,
                    (true, false) => Some(s.read(rr).ok_or(SPLIT)?),
                    (false, true) => Some(s.read(inr).ok_or(SPLIT)?),
                    (false, false) => {
                        let (a, b) = (s.read(inr).ok_or(SPLIT)?, s.read(rr).ok_or(SPLIT)?);
                        for ((o, &x), &y) in s.out.iter_mut().zip(a).zip(b) {
                            *o = x + y;
                        }
                        return Ok(());
                    }
                };
                match other {
                    None => s.out.iter_mut().for_each(|o| *o += *o),
                    Some(y) => s.out.iter_mut().zip(y).for_each(|(o, &y)| *o += y),
                }
                Ok(())
            }
            OpKind::Relu | OpKind::Tanh | OpKind::Clip { .. } | OpKind::Softmax => {
                let s = Split::new(arena, outr.clone()).ok_or(SPLIT)?;
                if inr != outr {
                    s.out.copy_from_slice(s.read(inr).ok_or(SPLIT)?);
                }
                match op.kind {
                    OpKind::Relu => dense::unary_in_place(Unary::Relu, s.out),
                    OpKind::Tanh => dense::unary_in_place(Unary::Tanh, s.out),
                    OpKind::Clip { min, max } => {
                        dense::unary_in_place(Unary::Clip(min, max), s.out)
                    }
                    _ => dense::softmax_in_place(s.out),
                }
                Ok(())
            }
        }
    }
}
