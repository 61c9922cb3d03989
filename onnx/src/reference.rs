//! A deliberately naive `f64` interpreter of the [`Graph`] in ONNX's `C,H,W` layout.
//!
//! It is the ground truth the tests hold the compiler to: running it before and after the
//! passes shows that folding and fusion are exact, and comparing it with the runtime on the
//! compiled blob checks the layout mapping end to end, without tract or Python.

use crate::ir::{Dims, Graph, LayerKind, Window};

/// Why the interpreter could not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReferenceError {
    /// The input does not have the graph input's element count.
    #[error("input has {got} elements, the graph input {dims} needs {want}")]
    InputSize {
        /// Elements given.
        got: usize,
        /// Elements needed.
        want: usize,
        /// The input's shape.
        dims: String,
    },
    /// A layer the interpreter does not execute (BatchNorm and AddConst run, all do).
    #[error("layer '{0}' has inconsistent shapes")]
    Inconsistent(String),
}

fn map_dims(d: Dims) -> (usize, usize, usize) {
    match d {
        Dims::Map { c, h, w } => (c as usize, h as usize, w as usize),
        Dims::Vector(n) => (n as usize, 1, 1),
    }
}

fn pool(x: &[f64], (c, h, w): (usize, usize, usize), win: &Window, max: bool, include_pad: bool) -> (Vec<f64>, (usize, usize, usize)) {
    let (oh, ow) = win.out_hw(h as u32, w as u32).unwrap_or((0, 0));
    let (oh, ow) = (oh as usize, ow as usize);
    let mut y = vec![0.0; c * oh * ow];
    for k in 0..c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = if max { f64::NEG_INFINITY } else { 0.0 };
                let mut n = 0usize;
                for ky in 0..win.kernel[0] as usize {
                    for kx in 0..win.kernel[1] as usize {
                        let iy = (oy * win.stride[0] as usize + ky) as isize - win.pad[0] as isize;
                        let ix = (ox * win.stride[1] as usize + kx) as isize - win.pad[1] as isize;
                        let inside = iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w;
                        let in_padded = iy < (h + win.pad[2] as usize) as isize && ix < (w + win.pad[3] as usize) as isize;
                        if inside {
                            let v = x[(k * h + iy as usize) * w + ix as usize];
                            acc = if max { acc.max(v) } else { acc + v };
                            n += 1;
                        } else if include_pad && in_padded {
                            n += 1;
                        }
                    }
                }
                y[(k * oh + oy) * ow + ox] = if max { acc } else { acc / n.max(1) as f64 };
            }
        }
    }
    (y, (c, oh, ow))
}

/// Runs the graph on `input` (the model's input tensor in `C,H,W` order) and returns the
/// logits.
pub fn run(g: &Graph, input: &[f64]) -> Result<Vec<f64>, ReferenceError> {
    let want = g.values[g.input].numel() as usize;
    if input.len() != want {
        return Err(ReferenceError::InputSize { got: input.len(), want, dims: g.values[g.input].to_string() });
    }
    let mut vals: Vec<Option<Vec<f64>>> = vec![None; g.values.len()];
    vals[g.input] = Some(input.to_vec());
    for l in &g.layers {
        let bad = || ReferenceError::Inconsistent(l.node.clone());
        let x = vals[l.inputs[0]].as_ref().ok_or_else(bad)?;
        let xd = map_dims(g.values[l.inputs[0]]);
        let y: Vec<f64> = match &l.kind {
            LayerKind::Conv { weights, cout, cin, bias, window, relu, pool: fused } => {
                let (c, h, w) = xd;
                let (cout, cin) = (*cout as usize, *cin as usize);
                if c != cin {
                    return Err(bad());
                }
                let (oh, ow) = window.out_hw(h as u32, w as u32).ok_or_else(bad)?;
                let (oh, ow) = (oh as usize, ow as usize);
                let (kh, kw) = (window.kernel[0] as usize, window.kernel[1] as usize);
                let mut y = vec![0.0; cout * oh * ow];
                for o in 0..cout {
                    for oy in 0..oh {
                        for ox in 0..ow {
                            let mut acc = bias.as_ref().map_or(0.0, |b| b[o]);
                            for i in 0..cin {
                                for ky in 0..kh {
                                    let iy = (oy * window.stride[0] as usize + ky) as isize - window.pad[0] as isize;
                                    if iy < 0 || iy as usize >= h {
                                        continue;
                                    }
                                    for kx in 0..kw {
                                        let ix = (ox * window.stride[1] as usize + kx) as isize - window.pad[1] as isize;
                                        if ix < 0 || ix as usize >= w {
                                            continue;
                                        }
                                        acc += weights[((o * cin + i) * kh + ky) * kw + kx] * x[(i * h + iy as usize) * w + ix as usize];
                                    }
                                }
                            }
                            y[(o * oh + oy) * ow + ox] = if *relu { acc.max(0.0) } else { acc };
                        }
                    }
                }
                match fused {
                    None => y,
                    Some(p) => pool(&y, (cout, oh, ow), p, true, false).0,
                }
            }
            LayerKind::BatchNorm { scale, shift } => {
                let (c, h, w) = xd;
                (0..c * h * w).map(|i| x[i] * scale[i / (h * w)] + shift[i / (h * w)]).collect()
            }
            LayerKind::AddConst { value } => {
                let (c, h, w) = xd;
                (0..c * h * w).map(|i| x[i] + value[i / (h * w)]).collect()
            }
            LayerKind::MaxPool(win) => pool(x, xd, win, true, false).0,
            LayerKind::AvgPool { window, count_include_pad } => pool(x, xd, window, false, *count_include_pad).0,
            LayerKind::GlobalAvgPool => {
                let (c, h, w) = xd;
                (0..c).map(|k| x[k * h * w..(k + 1) * h * w].iter().sum::<f64>() / (h * w) as f64).collect()
            }
            LayerKind::Dense { weights, out, bias, relu } => {
                let n = x.len();
                (0..*out as usize)
                    .map(|o| {
                        let acc = bias.as_ref().map_or(0.0, |b| b[o]) + (0..n).map(|i| weights[o * n + i] * x[i]).sum::<f64>();
                        if *relu { acc.max(0.0) } else { acc }
                    })
                    .collect()
            }
            LayerKind::Flatten => x.clone(),
            LayerKind::Add => {
                let r = vals[l.inputs[1]].as_ref().ok_or_else(bad)?;
                x.iter().zip(r).map(|(a, b)| a + b).collect()
            }
            LayerKind::Relu => x.iter().map(|v| v.max(0.0)).collect(),
            LayerKind::Tanh => x.iter().map(|v| v.tanh()).collect(),
            LayerKind::Clip { min, max } => x.iter().map(|v| v.max(*min as f64).min(*max as f64)).collect(),
            LayerKind::Softmax => {
                let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = x.iter().map(|v| (v - m).exp()).collect();
                let s: f64 = e.iter().sum();
                e.iter().map(|v| v / s).collect()
            }
        };
        if y.len() as u64 != g.values[l.output].numel() {
            return Err(bad());
        }
        vals[l.output] = Some(y);
    }
    vals[g.output].clone().ok_or_else(|| ReferenceError::Inconsistent("<output>".into()))
}
