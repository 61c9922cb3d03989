//! A deliberately naive f64 interpreter of a blob's header: the oracle for the kernels.

use omnidrive_runtime::format::*;

fn numel(s: Shape) -> usize {
    (s.h * s.w * s.c) as usize
}
fn at(s: Shape, y: usize, x: usize, k: usize) -> usize {
    (y * s.w as usize + x) * s.c as usize + k
}

pub fn conv(
    x: &[f64],
    s: Shape,
    c: &Conv2d,
    w: &[f32],
    b: Option<&[f32]>,
    cout: usize,
) -> (Vec<f64>, Shape) {
    let os = conv_out_shape(s, c, cout as u32).unwrap();
    let (kh, kw) = (c.kernel[0] as isize, c.kernel[1] as isize);
    let cin = s.c as usize;
    let mut out = vec![0.0; numel(os)];
    for oy in 0..os.h as usize {
        for ox in 0..os.w as usize {
            for co in 0..cout {
                let mut acc = b.map_or(0.0, |b| b[co] as f64);
                for ky in 0..kh {
                    for kx in 0..kw {
                        let iy = oy as isize * c.stride[0] as isize - c.pad[0] as isize + ky;
                        let ix = ox as isize * c.stride[1] as isize - c.pad[1] as isize + kx;
                        if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize {
                            continue;
                        }
                        for ci in 0..cin {
                            let wi = ((ky * kw + kx) as usize * cin + ci) * cout + co;
                            acc += x[at(s, iy as usize, ix as usize, ci)] * w[wi] as f64;
                        }
                    }
                }
                if c.relu {
                    acc = acc.max(0.0);
                }
                out[at(os, oy, ox, co)] = acc;
            }
        }
    }
    (out, os)
}

pub fn pool(x: &[f64], s: Shape, p: &Pool2d, max: bool) -> (Vec<f64>, Shape) {
    let os = pool_out_shape(s, p).unwrap();
    let mut out = vec![0.0; numel(os)];
    for oy in 0..os.h as usize {
        for ox in 0..os.w as usize {
            for k in 0..s.c as usize {
                let mut m = f64::NEG_INFINITY;
                let mut sum = 0.0;
                let mut n = 0;
                for ky in 0..p.kernel[0] as isize {
                    for kx in 0..p.kernel[1] as isize {
                        let iy = oy as isize * p.stride[0] as isize - p.pad[0] as isize + ky;
                        let ix = ox as isize * p.stride[1] as isize - p.pad[1] as isize + kx;
                        if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize {
                            continue;
                        }
                        let v = x[at(s, iy as usize, ix as usize, k)];
                        m = m.max(v);
                        sum += v;
                        n += 1;
                    }
                }
                let div = if p.count_include_pad {
                    (p.kernel[0] * p.kernel[1]) as f64
                } else {
                    n as f64
                };
                out[at(os, oy, ox, k)] = if max { m } else { sum / div };
            }
        }
    }
    (out, os)
}

/// Runs the header's ops in f64 on `input` (the input tensor) and returns the logits.
pub fn run(h: &Header<'_>, weights: &[f32], input: &[f32]) -> Vec<f64> {
    let mut arena = vec![f64::NAN; h.arena_len as usize];
    let ir = h.input.offset as usize..h.input.offset as usize + numel(h.input.shape);
    for (a, &v) in arena[ir].iter_mut().zip(input) {
        *a = v as f64;
    }
    let wt = |r: &WeightRef| &weights[r.offset as usize..(r.offset + r.len) as usize];
    for op in &h.ops {
        let inr = op.input.offset as usize..op.input.offset as usize + numel(op.input.shape);
        let x: Vec<f64> = arena[inr].to_vec();
        let s = op.input.shape;
        let y: Vec<f64> = match &op.kind {
            OpKind::Conv2d(c) => {
                let (y, ys) = conv(
                    &x,
                    s,
                    c,
                    wt(&c.weights),
                    c.bias.as_ref().map(wt),
                    op.output.shape.c as usize,
                );
                match &c.pool {
                    None => y,
                    Some(fp) => pool(&y, ys, &fp.pool, true).0,
                }
            }
            OpKind::MaxPool(p) => pool(&x, s, p, true).0,
            OpKind::AvgPool(p) => pool(&x, s, p, false).0,
            OpKind::GlobalAvgPool => (0..s.c as usize)
                .map(|k| x.iter().skip(k).step_by(s.c as usize).sum::<f64>() / (s.h * s.w) as f64)
                .collect(),
            OpKind::Dense(d) => {
                let w = wt(&d.weights);
                let n = x.len();
                (0..op.output.shape.c as usize)
                    .map(|o| {
                        let mut a: f64 = (0..n).map(|i| w[o * n + i] as f64 * x[i]).sum();
                        a += d.bias.as_ref().map_or(0.0, |b| wt(b)[o] as f64);
                        if d.relu { a.max(0.0) } else { a }
                    })
                    .collect()
            }
            OpKind::Flatten {
                order: FlattenOrder::Hwc,
            } => x,
            OpKind::Flatten {
                order: FlattenOrder::Chw,
            } => {
                let mut y = vec![0.0; x.len()];
                for yy in 0..s.h as usize {
                    for xx in 0..s.w as usize {
                        for k in 0..s.c as usize {
                            y[(k * s.h as usize + yy) * s.w as usize + xx] = x[at(s, yy, xx, k)];
                        }
                    }
                }
                y
            }
            OpKind::Add { rhs } => {
                let rr = rhs.offset as usize..rhs.offset as usize + numel(rhs.shape);
                x.iter().zip(&arena[rr]).map(|(a, b)| a + b).collect()
            }
            OpKind::Relu => x.iter().map(|v| v.max(0.0)).collect(),
            OpKind::Tanh => x.iter().map(|v| v.tanh()).collect(),
            OpKind::Clip { min, max } => x
                .iter()
                .map(|v| v.clamp(*min as f64, *max as f64))
                .collect(),
            OpKind::Softmax => softmax(&x),
        };
        let outr = op.output.offset as usize..op.output.offset as usize + numel(op.output.shape);
        arena[outr].copy_from_slice(&y);
    }
    let lr = h.logits.offset as usize..h.logits.offset as usize + numel(h.logits.shape);
    arena[lr].to_vec()
}

pub fn softmax(x: &[f64]) -> Vec<f64> {
    let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}
