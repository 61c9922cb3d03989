//! Channel-last direct convolution with register blocking and fused bias / ReLU / max pool.
//!
//! The micro-kernel keeps `PB` output pixels × `NV` vectors of output channels in registers
//! and walks the receptive field as `kh` contiguous runs of `kw·cin` input values (for the
//! 3-channel first layer of a 7×7 conv that is 7 rows × 21 values), broadcasting each input
//! value against a contiguous vector of HWIO weights. Border pixels take the same kernel with
//! a clipped run; no padded copy of the input is made.

use super::pool::{PoolGeom, max_pool_row};
use super::simd::Simd;

/// Geometry of one convolution (all in elements), derived from a validated op.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ConvGeom {
    pub ih: usize,
    pub iw: usize,
    pub cin: usize,
    pub oh: usize,
    pub ow: usize,
    pub cout: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub pt: usize,
    pub pl: usize,
}

/// `PB` pixels × `NV·LANES` channels of one output row.
///
/// # Safety
/// `x` points at the first input value of pixel 0's run in the first kernel row; for every
/// `p < PB`, `r < rows`, `j < row_len`: `x + r·xrs + p·xps + j` is readable; likewise
/// `w + r·wrs + j·cout + v·LANES + lane`, `bias + v·LANES + lane` (if non-null) and
/// `out + p·cout + v·LANES + lane` (writable).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn micro<S: Simd, const PB: usize, const NV: usize>(
    x: *const f32,
    xps: usize,
    xrs: usize,
    rows: usize,
    row_len: usize,
    w: *const f32,
    wrs: usize,
    cout: usize,
    bias: *const f32,
    relu: bool,
    out: *mut f32,
) {
    unsafe {
        let mut acc = [[S::zero(); NV]; PB];
        if !bias.is_null() {
            for v in 0..NV {
                let b = S::load(bias.add(v * S::LANES));
                for a in acc.iter_mut() {
                    a[v] = b;
                }
            }
        }
        for r in 0..rows {
            let xr = x.add(r * xrs);
            let wr = w.add(r * wrs);
            for j in 0..row_len {
                let wj = wr.add(j * cout);
                let mut wv = [S::zero(); NV];
                for (v, wvv) in wv.iter_mut().enumerate() {
                    *wvv = S::load(wj.add(v * S::LANES));
                }
                for (p, a) in acc.iter_mut().enumerate() {
                    let xv = S::splat(*xr.add(p * xps + j));
                    for v in 0..NV {
                        a[v] = S::fma(xv, wv[v], a[v]);
                    }
                }
            }
        }
        for (p, a) in acc.iter().enumerate() {
            for (v, &val) in a.iter().enumerate() {
                let val = if relu { S::max(val, S::zero()) } else { val };
                S::store(out.add(p * cout + v * S::LANES), val);
            }
        }
    }
}

/// Channels `co..cout` of one pixel, scalar (the part that does not fill a vector).
///
/// # Safety
/// As [`micro`] with `PB = 1` over channels `co..cout`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn micro_tail(
    x: *const f32,
    xrs: usize,
    rows: usize,
    row_len: usize,
    w: *const f32,
    wrs: usize,
    cout: usize,
    co: usize,
    bias: *const f32,
    relu: bool,
    out: *mut f32,
) {
    unsafe {
        for c in co..cout {
            let mut a = if bias.is_null() { 0.0 } else { *bias.add(c) };
            for r in 0..rows {
                for j in 0..row_len {
                    a += *x.add(r * xrs + j) * *w.add(r * wrs + j * cout + c);
                }
            }
            *out.add(c) = if relu && a < 0.0 { 0.0 } else { a };
        }
    }
}

/// All channels of `PB` pixels whose runs start at `x` (`xps` apart).
///
/// # Safety
/// As [`micro`] for every channel block of `0..cout`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn pixels<S: Simd, const PB: usize, const NV: usize>(
    x: *const f32,
    xps: usize,
    xrs: usize,
    rows: usize,
    row_len: usize,
    w: *const f32,
    wrs: usize,
    cout: usize,
    bias: *const f32,
    relu: bool,
    out: *mut f32,
) {
    unsafe {
        let b = |co: usize| if bias.is_null() { bias } else { bias.add(co) };
        let mut co = 0;
        while co + NV * S::LANES <= cout {
            micro::<S, PB, NV>(
                x,
                xps,
                xrs,
                rows,
                row_len,
                w.add(co),
                wrs,
                cout,
                b(co),
                relu,
                out.add(co),
            );
            co += NV * S::LANES;
        }
        while co + S::LANES <= cout {
            micro::<S, PB, 1>(
                x,
                xps,
                xrs,
                rows,
                row_len,
                w.add(co),
                wrs,
                cout,
                b(co),
                relu,
                out.add(co),
            );
            co += S::LANES;
        }
        if co < cout {
            for p in 0..PB {
                micro_tail(
                    x.add(p * xps),
                    xrs,
                    rows,
                    row_len,
                    w,
                    wrs,
                    cout,
                    co,
                    bias,
                    relu,
                    out.add(p * cout),
                );
            }
        }
    }
}

/// One output row `oy` (`ow × cout` values) into `out`. Interior pixels go `PB` at a time
/// with `NV` vectors of channels; border pixels (clipped window) one at a time with `NS`
/// vectors, enough independent accumulators to hide the FMA latency.
///
/// # Safety
/// `x`, `w`, `out` hold at least `ih·iw·cin`, `kh·kw·cin·cout`, `ow·cout` values, `bias`
/// is null or holds `cout`, and `g` satisfies the format's validation (padding < kernel,
/// output size from the floor formula).
#[inline(always)]
unsafe fn conv_row<S: Simd, const PB: usize, const NV: usize, const NS: usize>(
    g: &ConvGeom,
    x: *const f32,
    w: *const f32,
    bias: *const f32,
    relu: bool,
    oy: usize,
    out: *mut f32,
) {
    unsafe {
        let iy_base = (oy * g.sh) as isize - g.pt as isize;
        let ky0 = (-iy_base).max(0) as usize;
        let ky1 = (g.ih as isize - iy_base)
            .min(g.kh as isize)
            .max(ky0 as isize) as usize;
        let rows = ky1 - ky0;
        let xrs = g.iw * g.cin;
        let wrs = g.kw * g.cin * g.cout;
        let x0 = x.add((iy_base + ky0 as isize) as usize * xrs);
        let w0 = w.add(ky0 * wrs);
        let mut ox = 0;
        while ox < g.ow {
            let ix = (ox * g.sw) as isize - g.pl as isize;
            if ix >= 0 && ox + PB <= g.ow && ix as usize + (PB - 1) * g.sw + g.kw <= g.iw {
                pixels::<S, PB, NV>(
                    x0.add(ix as usize * g.cin),
                    g.sw * g.cin,
                    xrs,
                    rows,
                    g.kw * g.cin,
                    w0,
                    wrs,
                    g.cout,
                    bias,
                    relu,
                    out.add(ox * g.cout),
                );
                ox += PB;
            } else {
                let kx0 = (-ix).max(0) as usize;
                let kx1 = (g.iw as isize - ix).min(g.kw as isize).max(kx0 as isize) as usize;
                pixels::<S, 1, NS>(
                    x0.add((ix + kx0 as isize) as usize * g.cin),
                    0,
                    xrs,
                    rows,
                    (kx1 - kx0) * g.cin,
                    w0.add(kx0 * g.cin * g.cout),
                    wrs,
                    g.cout,
                    bias,
                    relu,
                    out.add(ox * g.cout),
                );
                ox += 1;
            }
        }
    }
}

/// A whole convolution, optionally with a fused max pool through a ring of conv rows.
///
/// # Safety
/// Slice lengths are checked by [`conv2d`]; `g` and `pool` must satisfy the format's
/// validation rules.
#[inline(always)]
pub(crate) unsafe fn conv2d_generic<S: Simd, const PB: usize, const NV: usize, const NS: usize>(
    g: &ConvGeom,
    input: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    relu: bool,
    pool: Option<(&PoolGeom, &mut [f32])>,
    out: &mut [f32],
) {
    let x = input.as_ptr();
    let wp = w.as_ptr();
    let bp = bias.map_or(core::ptr::null(), |b| b.as_ptr());
    let row = g.ow * g.cout;
    match pool {
        None => {
            for oy in 0..g.oh {
                // SAFETY: `out` holds oh·ow·cout values (checked by the caller).
                unsafe {
                    conv_row::<S, PB, NV, NS>(
                        g,
                        x,
                        wp,
                        bp,
                        relu,
                        oy,
                        out.as_mut_ptr().add(oy * row),
                    )
                };
            }
        }
        Some((p, ring)) => {
            let mut next = 0usize; // next conv row to compute
            for py in 0..p.oh {
                let r0 = (py * p.sh) as isize - p.pt as isize;
                let lo = r0.max(0) as usize;
                let hi = ((r0 + p.kh as isize) as usize).min(g.oh);
                while next < hi {
                    let slot = next % p.kh;
                    // SAFETY: the ring holds kh·ow·cout values (checked by the caller).
                    unsafe {
                        conv_row::<S, PB, NV, NS>(
                            g,
                            x,
                            wp,
                            bp,
                            relu,
                            next,
                            ring.as_mut_ptr().add(slot * row),
                        )
                    };
                    next += 1;
                }
                let out_row = &mut out[py * p.ow * p.c..(py + 1) * p.ow * p.c];
                max_pool_row(
                    p,
                    |r| &ring[(r % p.kh) * row..(r % p.kh + 1) * row],
                    lo,
                    hi,
                    out_row,
                );
            }
        }
    }
}
