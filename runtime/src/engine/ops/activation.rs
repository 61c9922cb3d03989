//! `Relu`, `Tanh`, `Clip` and `Softmax`: in place on the output (after copying the input
//! there unless the planner put both at the same place).

use crate::engine::arena::Split;
use crate::engine::{RunError, SPLIT, range};
use crate::format::Op;
use crate::kernels::dense::{self, Unary};

/// Which activation to apply.
#[derive(Clone, Copy)]
pub(in crate::engine) enum Activation {
    /// Element-wise `Relu`, `Tanh` or `Clip`.
    Unary(Unary),
    /// Softmax over the whole tensor.
    Softmax,
}

/// Runs activation `a` from `op.input` into `op.output`.
pub(in crate::engine) fn exec(op: &Op, a: Activation, arena: &mut [f32]) -> Result<(), RunError> {
    let (inr, outr) = (range(&op.input), range(&op.output));
    let s = Split::new(arena, outr.clone()).ok_or(SPLIT)?;
    if inr != outr {
        s.out.copy_from_slice(s.read(inr).ok_or(SPLIT)?);
    }
    match a {
        Activation::Unary(u) => dense::unary_in_place(u, s.out),
        Activation::Softmax => dense::softmax_in_place(s.out),
    }
    Ok(())
}
