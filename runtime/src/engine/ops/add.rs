//! `Add`: element-wise sum of two same-shape tensors, either of which may share the output.

use crate::engine::arena::Split;
use crate::engine::{RunError, SPLIT, range};
use crate::format::{Op, TensorRef};

/// Runs `op.input + rhs` into `op.output`.
pub(in crate::engine) fn exec(op: &Op, rhs: &TensorRef, arena: &mut [f32]) -> Result<(), RunError> {
    let (inr, outr) = (range(&op.input), range(&op.output));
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
