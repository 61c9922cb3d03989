//! Fully connected layer and the element-wise ops.

/// `out[o] = bias[o] + Σ_i w[o·n + i]·x[i]`, optional ReLU. Eight partial sums per row so the
/// reduction vectorises without reassociation flags; the summation order is fixed, so the
/// result is deterministic.
pub(crate) fn dense(x: &[f32], w: &[f32], bias: Option<&[f32]>, relu: bool, out: &mut [f32]) {
    let n = x.len();
    for (o, (ov, wrow)) in out.iter_mut().zip(w.chunks_exact(n)).enumerate() {
        let mut acc = [0.0f32; 8];
        let (xc, xr) = x.as_chunks::<8>();
        let (wc, wr) = wrow.as_chunks::<8>();
        for (xa, wa) in xc.iter().zip(wc) {
            for k in 0..8 {
                acc[k] += xa[k] * wa[k];
            }
        }
        let mut s =
            ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        for (a, b) in xr.iter().zip(wr) {
            s += a * b;
        }
        if let Some(b) = bias {
            s += b[o];
        }
        *ov = if relu && s < 0.0 { 0.0 } else { s };
    }
}

/// Numerically stable softmax of `x` into `out` (same length; may be the same data via
/// [`softmax_in_place`]).
pub(crate) fn softmax_in_place(v: &mut [f32]) {
    let m = v
        .iter()
        .fold(f32::NEG_INFINITY, |m, &x| if x > m { x } else { m });
    let mut sum = 0.0f32;
    for x in v.iter_mut() {
        *x = libm::expf(*x - m);
        sum += *x;
    }
    let inv = 1.0 / sum;
    for x in v.iter_mut() {
        *x *= inv;
    }
}

/// Element-wise unary ops (in place).
#[derive(Clone, Copy)]
pub(crate) enum Unary {
    Relu,
    Tanh,
    Clip(f32, f32),
}

pub(crate) fn unary_in_place(op: Unary, v: &mut [f32]) {
    match op {
        Unary::Relu => v
            .iter_mut()
            .for_each(|x| *x = if *x > 0.0 { *x } else { 0.0 }),
        Unary::Tanh => v.iter_mut().for_each(|x| *x = libm::tanhf(*x)),
        Unary::Clip(lo, hi) => v.iter_mut().for_each(|x| *x = x.clamp(lo, hi)),
    }
}

/// CHW flatten: `out[k·h·w + y·w + x] = in[(y·w + x)·c + k]`.
pub(crate) fn flatten_chw(c: usize, pixels: usize, input: &[f32], out: &mut [f32]) {
    for (p, px) in input[..pixels * c].chunks_exact(c).enumerate() {
        for (k, &v) in px.iter().enumerate() {
            out[k * pixels + p] = v;
        }
    }
}
