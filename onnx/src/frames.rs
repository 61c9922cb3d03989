//! Test frames and the tensors made from them, plus the parity criterion.
//!
//! Frames are RGB8 images exactly the model's input size (resizing is the firmware's job
//! and tested there). [`model_input`] builds the model's input tensor (after any layout
//! transpose, `C,H,W` order) for the reference interpreter; [`onnx_input`] builds what the
//! ONNX file's own input expects (NHWC when the file starts with the layout Transpose), for
//! tract and onnxruntime.

use std::path::Path;

use ndarray::{Array2, Array4};
use ndarray_npy::NpzReader;
use omnidrive_runtime::format::{ChannelOrder, InputSpec, Normalisation};

use crate::ir::InputLayout;

/// One RGB8 test image (a camera frame at the model's input size), row-major `height × width × 3`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// `(y·width + x)·3 + k`, RGB.
    pub rgb: Vec<u8>,
}

/// Why frames or logits could not be read.
#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    /// File missing or not an npz.
    #[error("cannot read {path}: {why}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        why: String,
    },
    /// Array with an unexpected shape.
    #[error("{path}: array '{key}' has shape {shape:?}, expected {want}")]
    Shape {
        /// File.
        path: String,
        /// Array name.
        key: String,
        /// Found.
        shape: Vec<usize>,
        /// Expected.
        want: &'static str,
    },
}

fn npz(path: &Path) -> Result<NpzReader<std::fs::File>, FramesError> {
    let f = std::fs::File::open(path).map_err(|e| FramesError::Read { path: path.display().to_string(), why: e.to_string() })?;
    NpzReader::new(f).map_err(|e| FramesError::Read { path: path.display().to_string(), why: e.to_string() })
}

/// `(N, H, W, 3)` uint8 frames from an npz array (e.g. `frames_hwc_rgb_u8`).
pub fn read_npz_frames(path: &Path, key: &str) -> Result<Vec<Image>, FramesError> {
    let a: Array4<u8> = npz(path)?
        .by_name(key)
        .map_err(|e| FramesError::Read { path: path.display().to_string(), why: format!("array '{key}': {e}") })?;
    let sh = a.shape().to_vec();
    if sh[3] != 3 {
        return Err(FramesError::Shape { path: path.display().to_string(), key: key.into(), shape: sh, want: "(N, H, W, 3)" });
    }
    Ok(a.outer_iter()
        .map(|f| Image { height: sh[1], width: sh[2], rgb: f.iter().copied().collect() })
        .collect())
}

/// `(N, K)` float32 logits from an npz array.
pub fn read_npz_logits(path: &Path, key: &str) -> Result<Vec<Vec<f32>>, FramesError> {
    let a: Array2<f32> = npz(path)?
        .by_name(key)
        .map_err(|e| FramesError::Read { path: path.display().to_string(), why: format!("array '{key}': {e}") })?;
    Ok(a.outer_iter().map(|r| r.to_vec()).collect())
}

/// Deterministic test frames: uniform noise for the first half, 8×8-block noise after
/// (blocks give the convolutions structure to respond to).
pub fn noise_frames(height: usize, width: usize, n: usize, seed: u64) -> Vec<Image> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1);
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 24) as u8
    };
    (0..n)
        .map(|i| {
            let mut rgb = vec![0u8; height * width * 3];
            if i < n.div_ceil(2) {
                rgb.iter_mut().for_each(|p| *p = next());
            } else {
                let (bh, bw) = (height.div_ceil(8), width.div_ceil(8));
                let blocks: Vec<u8> = (0..bh * bw * 3).map(|_| next()).collect();
                for y in 0..height {
                    for x in 0..width {
                        for k in 0..3 {
                            rgb[(y * width + x) * 3 + k] = blocks[((y / 8) * bw + x / 8) * 3 + k];
                        }
                    }
                }
            }
            Image { height, width, rgb }
        })
        .collect()
}

/// The frame normalised as `spec` says, `(y·width + x)·3 + k` with `k` in the model's
/// channel order, in `f64` (the reference the runtime's `f32` preprocessing is held to).
fn normalised(spec: &InputSpec, f: &Image) -> Vec<f64> {
    let src = |k: usize| match spec.channel_order {
        ChannelOrder::Rgb => k,
        ChannelOrder::Bgr => 2 - k,
    };
    let n = (f.height * f.width) as f64;
    let mut stats = [(0.0f64, 1.0f64); 3];
    if let Normalisation::PerFrame { eps } = spec.normalisation {
        for (k, st) in stats.iter_mut().enumerate() {
            let ch = f.rgb.chunks_exact(3).map(|p| p[src(k)] as f64);
            let mean = ch.clone().sum::<f64>() / n;
            let var = ch.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
            *st = (mean, var.sqrt() + eps as f64);
        }
    }
    f.rgb
        .chunks_exact(3)
        .flat_map(|px| {
            (0..3).map(move |k| {
                let p = px[src(k)] as f64;
                match spec.normalisation {
                    Normalisation::Raw255 => p,
                    Normalisation::Unit => p / 255.0,
                    Normalisation::MeanStd { mean, std } => (p / 255.0 - mean[k] as f64) / std[k] as f64,
                    Normalisation::PerFrame { .. } => (p - stats[k].0) / stats[k].1,
                }
            })
        })
        .collect()
}

/// The model's input tensor for `f` in `C,H,W` order of the model tensor (with the
/// robotics-rl-srl transpose applied when `spec.transpose_hw`).
pub fn model_input(spec: &InputSpec, f: &Image) -> Vec<f64> {
    let (h, w) = (f.height, f.width);
    let v = normalised(spec, f);
    let value = |y: usize, x: usize, k: usize| v[(y * w + x) * 3 + k];
    let mut out = Vec::with_capacity(3 * h * w);
    for k in 0..3 {
        if spec.transpose_hw {
            // tensor rows are image columns
            for x in 0..w {
                for y in 0..h {
                    out.push(value(y, x, k));
                }
            }
        } else {
            for y in 0..h {
                for x in 0..w {
                    out.push(value(y, x, k));
                }
            }
        }
    }
    out
}

/// What the ONNX file's input expects: `(dims, data)`; NHWC `[1, H, W, 3]` when the file
/// starts with the layout transpose, otherwise the model tensor as `[1, 3, H', W']`.
pub fn onnx_input(spec: &InputSpec, layout: &InputLayout, f: &Image) -> (Vec<usize>, Vec<f32>) {
    if layout.onnx_input_nhwc {
        let out = normalised(spec, f).into_iter().map(|v| v as f32).collect();
        (vec![1, f.height, f.width, 3], out)
    } else {
        let t = spec.tensor_shape();
        (vec![1, 3, t.h as usize, t.w as usize], model_input(spec, f).iter().map(|&v| v as f32).collect())
    }
}

/// How close two logit sets are: per element `|got − want| ≤ max(abs, rel·|want|)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    /// Largest absolute difference.
    pub max_abs: f64,
    /// Largest relative difference.
    pub max_rel: f64,
    /// Fraction of frames with the same argmax.
    pub argmax_agreement: f64,
    /// Every element within tolerance.
    pub within_tolerance: bool,
}

impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "max abs {:.3e}, max rel {:.3e}, argmax agreement {:.1} %, {}",
            self.max_abs,
            self.max_rel,
            100.0 * self.argmax_agreement,
            if self.within_tolerance && self.argmax_agreement == 1.0 { "ok" } else { "FAIL" }
        )
    }
}

fn argmax(v: &[f64]) -> usize {
    v.iter().enumerate().fold(0, |b, (i, &x)| if x > v[b] { i } else { b })
}

/// Compares logit sets frame by frame (the project's parity criterion: rel 1e-4 or abs 1e-3).
pub fn compare(got: &[Vec<f64>], want: &[Vec<f64>], rel: f64, abs: f64) -> Agreement {
    let mut a = Agreement { max_abs: 0.0, max_rel: 0.0, argmax_agreement: 0.0, within_tolerance: got.len() == want.len() };
    let mut same = 0usize;
    for (g, w) in got.iter().zip(want) {
        if g.len() != w.len() {
            a.within_tolerance = false;
            continue;
        }
        for (x, y) in g.iter().zip(w) {
            let e = (x - y).abs();
            a.max_abs = a.max_abs.max(e);
            a.max_rel = a.max_rel.max(e / y.abs().max(1e-12));
            if e.is_nan() || e > abs.max(rel * y.abs()) {
                a.within_tolerance = false;
            }
        }
        same += usize::from(argmax(g) == argmax(w));
    }
    a.argmax_agreement = if want.is_empty() { 0.0 } else { same as f64 / want.len() as f64 };
    a
}

/// Widens `f32` logits for [`compare`].
pub fn widen(v: &[Vec<f32>]) -> Vec<Vec<f64>> {
    v.iter().map(|r| r.iter().map(|&x| x as f64).collect()).collect()
}
