//! `Conv2d`: convolution with fused bias / ReLU and optional fused max pool.

use crate::Model;
use crate::engine::arena::{Split, disjoint_mut};
use crate::engine::{RunError, SPLIT, range};
use crate::format::{Conv2d, Op, conv_out_shape};
use crate::kernels::conv::ConvGeom;
use crate::kernels::pool::PoolGeom;
use crate::kernels::{self, Isa};

/// Runs `c` (the kind of `op`) with `isa`'s kernels.
pub(in crate::engine) fn exec(
    model: &Model<'_>,
    isa: Isa,
    op: &Op,
    c: &Conv2d,
    arena: &mut [f32],
) -> Result<(), RunError> {
    let (ins, outs) = (op.input.shape, op.output.shape);
    let (inr, outr) = (range(&op.input), range(&op.output));
    let kernel_err = |_| RunError::Internal("kernel slice lengths do not match the geometry");
    let co = conv_out_shape(ins, c, outs.c).ok_or(RunError::Internal("conv geometry"))?;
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
    let w = model.weight(&c.weights)?;
    let b = model.bias(&c.bias)?;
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
            kernels::conv2d(isa, &g, x, w, b, c.relu, Some((&pg, ring)), o).map_err(kernel_err)
        }
    }
}
