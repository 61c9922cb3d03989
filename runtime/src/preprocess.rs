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

/// Source columns one pass over an output row handles at once: the column sums live in a
/// stack buffer of `3 · CHUNK_SRC` u32 (3 KiB, small enough for a microcontroller's stack).
const CHUNK_SRC: usize = 256;

/// The crop and output sizes of one preprocessing call.
struct Geometry {
    x0: usize,
    y0: usize,
    cw: usize,
    oh: usize,
    ow: usize,
    /// Per model channel: value = weighted sum · `scale[k]` + `offset[k]` in f64, rounded
    /// once to f32 (the box mean and the normalisation folded into one affine map: no
    /// division per pixel).
    scale: [f64; 3],
    offset: [f64; 3],
}

/// The weighted sums (R, G, B) of output pixel `(row, ox)`'s source window, pixel by pixel:
/// the path for output pixels wider than [`CHUNK_SRC`] source columns.
fn window_sum(frame: &Frame<'_>, g: &Geometry, row: (u64, u64, usize, usize), ox: usize) -> [u64; 3] {
    let (ay, by, ylo, yhi) = row;
    let (uy, ux) = (g.oh as u64, g.ow as u64);
    let ax = (ox * g.cw) as u64;
    let bx = ax + g.cw as u64;
    let (xlo, xhi) = ((ax / ux) as usize, bx.div_ceil(ux) as usize);
    let mut acc = [0u64; 3];
    for y in ylo..yhi {
        let wy = overlap(y, uy, ay, by);
        let row_start = (g.y0 + y) * frame.stride + 3 * (g.x0 + xlo);
        let px = &frame.data[row_start..row_start + 3 * (xhi - xlo)];
        for (i, p) in px.chunks_exact(3).enumerate() {
            let w = wy * overlap(xlo + i, ux, ax, bx);
            for k in 0..3 {
                acc[k] += w * p[k] as u64;
            }
        }
    }
    acc
}

/// Normalises output pixel `(oy, ox)` from its weighted sums and stores it in the model's
/// layout and channel order.
#[inline(always)]
fn write_pixel(spec: &InputSpec, order: &[usize; 3], g: &Geometry, out: &mut [f32], oy: usize, ox: usize, acc: [u64; 3]) {
    let dst = if spec.transpose_hw { ox * g.oh + oy } else { oy * g.ow + ox };
    for (k, &src_k) in order.iter().enumerate() {
        out[dst * 3 + k] = (acc[src_k] as f64 * g.scale[k] + g.offset[k]) as f32;
    }
}

/// Writes the model input for `frame` into `out` (`spec.tensor_shape()` elements).
///
/// Two passes per output row, both over contiguous memory: the source rows of the row are
/// summed column by column with their vertical weights into a small stack buffer (this
/// loop vectorises), then each output pixel takes its horizontal weights over those column
/// sums. Integer weights make this exactly the per-window box filter.
pub fn preprocess(spec: &InputSpec, frame: &Frame<'_>, out: &mut [f32]) -> Result<(), FrameError> {
    preprocess_impl(spec, frame, out)
}

#[inline(always)]
fn preprocess_impl(spec: &InputSpec, frame: &Frame<'_>, out: &mut [f32]) -> Result<(), FrameError> {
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
    let (scale, offset) = affine(&spec.normalisation, inv_total);
    let geo = Geometry { x0, y0, cw, oh, ow, scale, offset };
    let mut colsum = [0u32; 3 * CHUNK_SRC];
    for oy in 0..oh {
        let ay = (oy * ch) as u64;
        let by = ay + ch as u64;
        let (ylo, yhi) = ((ay / uy) as usize, by.div_ceil(uy) as usize);
        let mut ox0 = 0;
        while ox0 < ow {
            // The widest run of output columns whose source columns fit the scratch.
            let xlo0 = ox0 * cw / ow;
            let mut ox1 = ox0 + 1;
            while ox1 < ow && ((ox1 + 1) * cw).div_ceil(ow) - xlo0 <= CHUNK_SRC {
                ox1 += 1;
            }
            let n = (ox1 * cw).div_ceil(ow) - xlo0;
            if n > CHUNK_SRC {
                // One output pixel wider than the scratch (a > 256:1 downscale).
                let acc = window_sum(frame, &geo, (ay, by, ylo, yhi), ox0);
                write_pixel(spec, &order, &geo, out, oy, ox0, acc);
                ox0 += 1;
                continue;
            }
            // Vertical pass: the chunk's source columns summed over this output row's
            // source rows with their weights (u32: a column sum is at most ch·255). Rows
            // strictly inside the span all weigh `uy`: they are added first and multiplied
            // once; only the first and last rows carry their own (partial) weights.
            let cols = &mut colsum[..3 * n];
            let row = |y: usize| {
                let start = (y0 + y) * frame.stride + 3 * (x0 + xlo0);
                &frame.data[start..start + 3 * n]
            };
            if yhi - ylo == 1 {
                let w = (by - ay) as u32;
                for (c, &p) in cols.iter_mut().zip(row(ylo)) {
                    *c = w * p as u32;
                }
            } else {
                cols.fill(0);
                for y in ylo + 1..yhi - 1 {
                    for (c, &p) in cols.iter_mut().zip(row(y)) {
                        *c += p as u32;
                    }
                }
                let (wt, wb) = (overlap(ylo, uy, ay, by) as u32, overlap(yhi - 1, uy, ay, by) as u32);
                let (top, bot) = (row(ylo), row(yhi - 1));
                for ((c, &t), &b) in cols.iter_mut().zip(top).zip(bot) {
                    *c = *c * uy as u32 + wt * t as u32 + wb * b as u32;
                }
            }
            // Horizontal pass over the column sums, the same way: first and last column
            // with their weights, the ones between with `ux`. Integer weights make every
            // sum exactly the per-window one, so the result is bit for bit the same.
            for ox in ox0..ox1 {
                let ax = (ox * cw) as u64;
                let bx = ax + cw as u64;
                let (xlo, xhi) = ((ax / ux) as usize, bx.div_ceil(ux) as usize);
                let at = |x: usize| &cols[3 * (x - xlo0)..3 * (x - xlo0) + 3];
                let mut acc = [0u64; 3];
                if xhi - xlo == 1 {
                    let c = at(xlo);
                    for k in 0..3 {
                        acc[k] = (bx - ax) * c[k] as u64;
                    }
                } else {
                    let mut mid = [0u64; 3];
                    for x in xlo + 1..xhi - 1 {
                        let c = at(x);
                        for k in 0..3 {
                            mid[k] += c[k] as u64;
                        }
                    }
                    let (wf, wl) = (overlap(xlo, ux, ax, bx), overlap(xhi - 1, ux, ax, bx));
                    let (f, l) = (at(xlo), at(xhi - 1));
                    for k in 0..3 {
                        acc[k] = mid[k] * ux + wf * f[k] as u64 + wl * l[k] as u64;
                    }
                }
                write_pixel(spec, &order, &geo, out, oy, ox, acc);
            }
            ox0 = ox1;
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

/// The affine map (scale, offset) per model channel from a window's weighted sum to the
/// model's input value, `inv_total` = 1 / (sum of the weights). Raw grey levels (`Raw255`,
/// and `PerFrame` before [`standardise_channels`]) are `sum · inv_total` exactly as before;
/// `Unit` and `MeanStd` fold `(p / 255 − mean) / std` into the same multiply-add in f64,
/// which rounds once instead of after each f32 operation (within an f32 ulp of PyTorch's
/// `(x / 255 − mean) / std`).
fn affine(n: &Normalisation, inv_total: f64) -> ([f64; 3], [f64; 3]) {
    match n {
        Normalisation::Raw255 | Normalisation::PerFrame { .. } => ([inv_total; 3], [0.0; 3]),
        Normalisation::Unit => ([inv_total / 255.0; 3], [0.0; 3]),
        Normalisation::MeanStd { mean, std } => {
            let mut scale = [0.0; 3];
            let mut offset = [0.0; 3];
            for k in 0..3 {
                let s = f64::from(std[k]);
                scale[k] = inv_total / (255.0 * s);
                offset[k] = -f64::from(mean[k]) / s;
            }
            (scale, offset)
        }
    }
}
