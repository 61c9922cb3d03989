//! `Dense`: fully connected layer with optional bias and ReLU.

use crate::Model;
use crate::engine::arena::Split;
use crate::engine::{RunError, SPLIT, range};
use crate::format::{Dense, Op};
use crate::kernels::dense;

/// Runs `d` (the kind of `op`).
pub(in crate::engine) fn exec(
    model: &Model<'_>,
    op: &Op,
    d: &Dense,
    arena: &mut [f32],
) -> Result<(), RunError> {
    let w = model.weight(&d.weights)?;
    let b = model.bias(&d.bias)?;
    let s = Split::new(arena, range(&op.output)).ok_or(SPLIT)?;
    let x = s.read(range(&op.input)).ok_or(SPLIT)?;
    dense::dense(x, w, b, d.relu, s.out);
    Ok(())
}
