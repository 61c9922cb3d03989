//! Max / average / global-average pooling over channel-last tensors, vectorised along the
//! channels (the innermost, contiguous axis).

use crate::format::{Pool2d, Shape};

/// Geometry of one pooling window (validated: padding < kernel, floor output size).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PoolGeom {
    pub ih: usize,
    pub iw: usize,
    pub c: usize,
    pub oh: usize,
    pub ow: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub pt: usize,
    pub pl: usize,
    pub count_include_pad: bool,
}

impl PoolGeom {
    pub(crate) fn new(p: &Pool2d, input: Shape, output: Shape) -> Self {
        PoolGeom {
            ih: input.h as usize,
            iw: input.w as usize,
            c: input.c as usize,
            oh: output.h as usize,
            ow: output.w as usize,
            kh: p.kernel[0] as usize,
            kw: p.kernel[1] as usize,
            sh: p.stride[0] as usize,
            sw: p.stride[1] as usize,
            pt: p.pad[0] as usize,
            pl: p.pad[1] as usize,
            count_include_pad: p.count_include_pad,
        }
    }

    /// Input columns `[lo, hi)` of output column `px` (padding excluded).
    fn cols(&self, px: usize) -> (usize, usize) {
        let c0 = (px * self.sw) as isize - self.pl as isize;
        let lo = c0.max(0) as usize;
        let hi = ((c0 + self.kw as isize).max(0) as usize).min(self.iw);
        (lo, hi)
    }

    /// Input rows `[lo, hi)` of output row `py` (padding excluded).
    pub(crate) fn rows(&self, py: usize) -> (usize, usize) {
        let r0 = (py * self.sh) as isize - self.pt as isize;
        let lo = r0.max(0) as usize;
        let hi = ((r0 + self.kh as isize).max(0) as usize).min(self.ih);
        (lo, hi)
    }
}

/// One output row of a max pool over input rows `lo..hi`, `row(r)` giving input row `r`
/// (`iw·c` values). Padding never wins (it acts as −∞).
#[inline(always)]
pub(crate) fn max_pool_row<'a>(
    p: &PoolGeom,
    row: impl Fn(usize) -> &'a [f32],
    lo: usize,
    hi: usize,
    out_row: &mut [f32],
) {
    for (px, o) in out_row.chunks_exact_mut(p.c).enumerate().take(p.ow) {
        o.fill(f32::NEG_INFINITY);
        let (c_lo, c_hi) = p.cols(px);
        for r in lo..hi {
            let src_row = row(r);
            for s in src_row[c_lo * p.c..c_hi * p.c].chunks_exact(p.c) {
                for (ov, &sv) in o.iter_mut().zip(s) {
                    *ov = if sv > *ov { sv } else { *ov };
                }
            }
        }
    }
}

/// Max pool of a whole tensor.
pub(crate) fn max_pool(p: &PoolGeom, input: &[f32], out: &mut [f32]) {
    let in_row = p.iw * p.c;
    for (py, out_row) in out.chunks_exact_mut(p.ow * p.c).enumerate().take(p.oh) {
        let (lo, hi) = p.rows(py);
        max_pool_row(p, |r| &input[r * in_row..(r + 1) * in_row], lo, hi, out_row);
    }
}

/// Average pool of a whole tensor (divisor: full window or real pixels only).
pub(crate) fn avg_pool(p: &PoolGeom, input: &[f32], out: &mut [f32]) {
    let in_row = p.iw * p.c;
    for (py, out_row) in out.chunks_exact_mut(p.ow * p.c).enumerate().take(p.oh) {
        let (lo, hi) = p.rows(py);
        for (px, o) in out_row.chunks_exact_mut(p.c).enumerate() {
            o.fill(0.0);
            let (c_lo, c_hi) = p.cols(px);
            for r in lo..hi {
                let src = &input[r * in_row + c_lo * p.c..r * in_row + c_hi * p.c];
                for s in src.chunks_exact(p.c) {
                    for (ov, &sv) in o.iter_mut().zip(s) {
                        *ov += sv;
                    }
                }
            }
            let n = if p.count_include_pad {
                p.kh * p.kw
            } else {
                (hi - lo) * (c_hi - c_lo)
            };
            let inv = 1.0 / n as f32;
            for ov in o.iter_mut() {
                *ov *= inv;
            }
        }
    }
}

/// Mean over all pixels, per channel.
pub(crate) fn global_avg_pool(c: usize, pixels: usize, input: &[f32], out: &mut [f32]) {
    let out = &mut out[..c];
    out.fill(0.0);
    for s in input[..pixels * c].chunks_exact(c) {
        for (ov, &sv) in out.iter_mut().zip(s) {
            *ov += sv;
        }
    }
    let inv = 1.0 / pixels as f32;
    for ov in out.iter_mut() {
        *ov *= inv;
    }
}
