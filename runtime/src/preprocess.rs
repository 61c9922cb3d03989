//! Camera frame → model input: crop, area-average resize, channel order, normalisation and
//! layout (including robotics-rl-srl's H/W transpose), exactly as the blob's [`InputSpec`]
//! says. No allocation: the result is written straight into the arena's input tensor.
//!
//! The resize is an exact box filter: each output pixel is the area-weighted mean of the
//! source pixels it covers, computed with integer weights (in units of 1/(out·in) pixel), so
//! it is deterministic and identity when the sizes match. For downscaling it equals OpenCV's
//! `INTER_AREA`.

use core::fmt;

use crate::format::{ChannelOrder, Crop, InputSpec, Normalisation};

/// Largest frame side accepted, pixels.
pub const MAX_FRAME_SIDE: usize = 16384;

/// An RGB8 image borrowed from a camera buffer: row `y` starts at byte `y · stride`, pixel
/// `x` of it at `3·x` (R, G, B).
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Pixel bytes.
    pub data: &'a [u8],
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bytes from one row to the next (≥ 3·width; V4L2 `bytesperline`).
    pub stride: usize,
}

impl<'a> Frame<'a> {
    /// A tightly packed RGB8 frame (`stride = 3·width`).
    pub fn rgb8(data: &'a [u8], width: usize, height: usize) -> Self {
        Frame {
            data,
            width,
            height,
            stride: 3 * width,
        }
    }
}

/// Why a frame cannot be preprocessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// Width or height is zero or above [`MAX_FRAME_SIDE`].
    BadSize {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
    },
    /// The stride is smaller than three bytes per pixel.
    StrideTooSmall {
        /// Given stride.
        stride: usize,
        /// Minimum (3·width).
        min: usize,
    },
    /// The buffer holds fewer bytes than `stride·(height−1) + 3·width`.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The output slice is not the model's input size.
    OutputSize {
        /// Elements needed.
        needed: usize,
        /// Elements given.
        got: usize,
    },
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::BadSize { width, height } => write!(
                f,
                "frame is {width}x{height}: each side must be 1..={MAX_FRAME_SIDE} pixels"
            ),
            FrameError::StrideTooSmall { stride, min } => write!(
                f,
                "frame stride {stride} bytes is below 3 bytes x width = {min}: pass the camera's bytes-per-line"
            ),
            FrameError::BufferTooSmall { needed, got } => write!(
                f,
                "frame buffer has {got} bytes, an RGB8 frame of this size and stride needs {needed}: is the pixel format RGB24?"
            ),
            FrameError::OutputSize { needed, got } => write!(
                f,
                "input tensor slice has {got} elements, the model needs {needed}"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FrameError {}

/// Checks a frame's size, stride and buffer length.
pub fn check_frame(frame: &Frame<'_>) -> Result<(), FrameError> {
    let (w, h) = (frame.width, frame.height);
    if w == 0 || h == 0 || w > MAX_FRAME_SIDE || h > MAX_FRAME_SIDE {
        return Err(FrameError::BadSize {
            width: w,
            height: h,
        });
    }
    if frame.stride < 3 * w {
        return Err(FrameError::StrideTooSmall {
            stride: frame.stride,
            min: 3 * w,
        });
    }
    let needed = frame
        .stride
        .checked_mul(h - 1)
        .and_then(|n| n.checked_add(3 * w));
    match needed {
        Some(n) if n <= frame.data.len() => Ok(()),
        _ => Err(FrameError::BufferTooSmall {
            needed: needed.unwrap_or(usize::MAX),
            got: frame.data.len(),
        }),
    }
}

/// Overlap (in units of 1/n_out source pixel) of source pixel `i` — covering
/// `[i·unit, (i+1)·unit)` — with the output pixel's span `[a, b)`.
#[inline(always)]
fn overlap(i: usize, unit: u64, a: u64, b: u64) -> u64 {
    ((i as u64 + 1) * unit).min(b) - (i as u64 * unit).max(a)
}

/// Writes the model input for `frame` into `out` (`spec.tensor_shape()` elements).
pub fn preprocess(spec: &InputSpec, frame: &Frame<'_>, out: &mut [f32]) -> Result<(), FrameError> {
    check_frame(frame)?;
    let (oh, ow) = (spec.height as usize, spec.width as usize);
    let needed = oh * ow * 3;
    if out.len() != needed {
        return Err(FrameError::OutputSize {
            needed,
            got: out.len(),
        });
    }
    let (mut x0, mut y0, mut cw, mut ch) = (0, 0, frame.width, frame.height);
    if spec.crop == Crop::CentreSquare {
        let side = cw.min(ch);
        x0 = (cw - side) / 2;
        y0 = (ch - side) / 2;
        cw = side;
        ch = side;
    }
    let total = (ch as u64) * (cw as u64); // Σ weights = ch·cw in units of 1/(oh·ow)
    let inv_total = 1.0 / total as f64;
    // Output pixel o of n_out covers source [o·n_in, (o+1)·n_in) in units of 1/n_out, so all
    // weights are integers and their sum per output pixel is exactly ch·cw.
    let (uy, ux) = (oh as u64, ow as u64);
    let order: [usize; 3] = match spec.channel_order {
        ChannelOrder::Rgb => [0, 1, 2],
        ChannelOrder::Bgr => [2, 1, 0],
    };
    for oy in 0..oh {
        let ay = (oy * ch) as u64;
        let by = ay + ch as u64;
        let (ylo, yhi) = ((ay / uy) as usize, by.div_ceil(uy) as usize);
        let (mut ax, mut xlo, mut xhi) = (0u64, 0usize, 0usize);
        for ox in 0..ow {
            let bx = ax + cw as u64;
            while (xhi as u64) * ux < bx {
                xhi += 1;
            }
            let mut acc = [0u64; 3];
            for y in ylo..yhi {
                let wy = overlap(y, uy, ay, by);
                let row_start = (y0 + y) * frame.stride + 3 * (x0 + xlo);
                let px = &frame.data[row_start..row_start + 3 * (xhi - xlo)];
                let mut rs = [0u64; 3];
                for (i, p) in px.chunks_exact(3).enumerate() {
                    let wx = overlap(xlo + i, ux, ax, bx);
                    rs[0] += wx * p[0] as u64;
                    rs[1] += wx * p[1] as u64;
                    rs[2] += wx * p[2] as u64;
                }
                for k in 0..3 {
                    acc[k] += wy * rs[k];
                }
            }
            let dst = if spec.transpose_hw {
                ox * oh + oy
            } else {
                oy * ow + ox
            };
            for (k, &src_k) in order.iter().enumerate() {
                let p = (acc[src_k] as f64 * inv_total) as f32;
                out[dst * 3 + k] = normalise(&spec.normalisation, k, p);
            }
            ax = bx;
            while ((xlo + 1) as u64) * ux <= ax {
                xlo += 1;
            }
        }
    }
    if let Normalisation::PerFrame { eps } = spec.normalisation {
        standardise_channels(out, eps);
    }
    Ok(())
}

/// [`Normalisation::PerFrame`], in place on an HWC tensor of grey levels: per channel, the
/// mean and population variance are summed in `f64` (exact enough that the order of the
/// pixels does not matter at `f32` precision), rounded to `f32`, then `(p − μ) / (σ + eps)`
/// in `f32`: the arithmetic of `omnidrive.distill.model_input` and `InputSpec.prepare`.
fn standardise_channels(out: &mut [f32], eps: f32) {
    let n = (out.len() / 3) as f64;
    let mut sum = [0f64; 3];
    for px in out.chunks_exact(3) {
        for k in 0..3 {
            sum[k] += f64::from(px[k]);
        }
    }
    let mean = sum.map(|s| s / n);
    let mut sq = [0f64; 3];
    for px in out.chunks_exact(3) {
        for k in 0..3 {
            let d = f64::from(px[k]) - mean[k];
            sq[k] += d * d;
        }
    }
    let denom = sq.map(|s| libm::sqrt(s / n) as f32 + eps);
    let shift = mean.map(|m| m as f32);
    for px in out.chunks_exact_mut(3) {
        for k in 0..3 {
            px[k] = (px[k] - shift[k]) / denom[k];
        }
    }
}

/// Maps an area-averaged pixel value `p` (0..255) of model channel `k`, computed in the same
/// order of operations as PyTorch's `(x / 255 - mean) / std`.
fn normalise(n: &Normalisation, k: usize, p: f32) -> f32 {
    match n {
        Normalisation::Raw255 => p,
        Normalisation::Unit => p / 255.0,
        Normalisation::MeanStd { mean, std } => (p / 255.0 - mean[k]) / std[k],
        // grey levels now; `standardise_channels` maps them once the whole frame is known
        Normalisation::PerFrame { .. } => p,
    }
}
