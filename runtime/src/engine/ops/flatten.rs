//! `Flatten`: HWC order is a copy (or nothing when planned in place), CHW a transpose.

use crate::engine::arena::Split;
use crate::engine::{RunError, SPLIT, range};
use crate::format::{FlattenOrder, Op};
use crate::kernels::dense;

/// Runs a `Flatten` producing `order`.
pub(in crate::engine) fn exec(
    op: &Op,
    order: FlattenOrder,
    arena: &mut [f32],
) -> Result<(), RunError> {
    let ins = op.input.shape;
    let (inr, outr) = (range(&op.input), range(&op.output));
    match order {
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
    }
}
