//! `MaxPool`, `AvgPool` and `GlobalAvgPool`.

use crate::engine::arena::Split;
use crate::engine::{RunError, SPLIT, range};
use crate::format::{Op, Pool2d};
use crate::kernels::pool::{self, PoolGeom};

/// Runs a `MaxPool` with window `p`.
pub(in crate::engine) fn exec_max(op: &Op, p: &Pool2d, arena: &mut [f32]) -> Result<(), RunError> {
    window(op, p, arena, pool::max_pool)
}

/// Runs an `AvgPool` with window `p`.
pub(in crate::engine) fn exec_avg(op: &Op, p: &Pool2d, arena: &mut [f32]) -> Result<(), RunError> {
    window(op, p, arena, pool::avg_pool)
}

/// Runs a `GlobalAvgPool`.
pub(in crate::engine) fn exec_global(op: &Op, arena: &mut [f32]) -> Result<(), RunError> {
    let ins = op.input.shape;
    let s = Split::new(arena, range(&op.output)).ok_or(SPLIT)?;
    let x = s.read(range(&op.input)).ok_or(SPLIT)?;
    pool::global_avg_pool(ins.c as usize, (ins.h * ins.w) as usize, x, s.out);
    Ok(())
}

/// A windowed pool of `op.input` into `op.output` with `kernel`.
fn window(
    op: &Op,
    p: &Pool2d,
    arena: &mut [f32],
    kernel: impl FnOnce(&PoolGeom, &[f32], &mut [f32]),
) -> Result<(), RunError> {
    let pg = PoolGeom::new(p, op.input.shape, op.output.shape);
    let s = Split::new(arena, range(&op.output)).ok_or(SPLIT)?;
    let x = s.read(range(&op.input)).ok_or(SPLIT)?;
    kernel(&pg, x, s.out);
    Ok(())
}
