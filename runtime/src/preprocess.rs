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

#[cfg(target_arch = "x86_64")]
mod sse2;

/// Largest frame side accepted, pixels.
pub const MAX_IMAGE_SIDE: usize = 16384;

/// An RGB8 image borrowed from a camera buffer: row `y` starts at byte `y · stride`, pixel
/// `x` of it at `3·x` (R, G, B).
#[derive(Debug, Clone, Copy)]
pub struct Image<'a> {
    /// Pixel bytes.
    pub data: &'a [u8],
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bytes from one row to the next (≥ 3·width; V4L2 `bytesperline`).
    pub stride: usize,
}

impl<'a> Image<'a> {
    /// A tightly packed RGB8 frame (`stride = 3·width`).
    pub fn rgb8(data: &'a [u8], width: usize, height: usize) -> Self {
        Image {
            data,
            width,
            height,
            stride: 3 * width,
        }
    }
}

/// Why a frame cannot be preprocessed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageError {
    /// Width or height is zero or above [`MAX_IMAGE_SIDE`].
    BadSize {
        /// Image width.
        width: usize,
        /// Image height.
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

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ImageError::BadSize { width, height } => write!(
                f,
                "frame is {width}x{height}: each side must be 1..={MAX_IMAGE_SIDE} pixels"
            ),
            ImageError::StrideTooSmall { stride, min } => write!(
                f,
                "frame stride {stride} bytes is below 3 bytes x width = {min}: pass the camera's bytes-per-line"
            ),
            ImageError::BufferTooSmall { needed, got } => write!(
                f,
                "frame buffer has {got} bytes, an RGB8 frame of this size and stride needs {needed}: is the pixel format RGB24?"
            ),
            ImageError::OutputSize { needed, got } => write!(
                f,
                "input tensor slice has {got} elements, the model needs {needed}"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ImageError {}

/// Checks a frame's size, stride and buffer length.
pub fn check_image(frame: &Image<'_>) -> Result<(), ImageError> {
    let (w, h) = (frame.width, frame.height);
    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(ImageError::BadSize {
            width: w,
            height: h,
        });
    }
    if frame.stride < 3 * w {
        return Err(ImageError::StrideTooSmall {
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
        _ => Err(ImageError::BufferTooSmall {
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

/// Bytes of a source row the vertical pass sums at once, in registers (16-bit lanes).
const BLOCK: usize = 16;

/// Interior source rows the 16-bit vertical sums can take: 257 · 255 = `u16::MAX`.
const MAX_MID_ROWS_U16: usize = 257;

/// The crop and output sizes of one preprocessing call.
struct Geometry {
    /// Crop: first column and row, columns and rows.
    x0: usize,
    y0: usize,
    cw: usize,
    ch: usize,
    /// Output rows and columns.
    oh: usize,
    ow: usize,
    /// Model channel `k` is frame channel `order[k]`.
    order: [usize; 3],
    /// Per model channel: value = weighted sum · `scale[k]` + `offset[k]` in f64, rounded
    /// once to f32 (the box mean and the normalisation folded into one affine map: no
    /// division per pixel).
    scale: [f64; 3],
    offset: [f64; 3],
    /// Output pixel `(oy, ox)` is tensor element `ox · sx + oy · sy` (times 3 channels).
    sx: usize,
    sy: usize,
}

/// One output pixel's source window along one axis, in units of 1/n_out source pixel:
/// source pixels `lo..hi`; when `hi − lo = 1` the one pixel weighs `first` (= n_in),
/// otherwise the first weighs `first`, the last `last` and those between `unit`.
#[derive(Clone, Copy)]
struct Span {
    lo: usize,
    hi: usize,
    first: u64,
    last: u64,
}

/// The output pixels' windows along one axis, in order, without a division per pixel:
/// output pixel `o` covers `[o·n_in, (o+1)·n_in)`, whose start is kept as quotient and
/// remainder by `unit` (= n_out) and advanced by `n_in` each step. The same integers as
/// `overlap`, so the sums are exactly the per-window ones.
#[derive(Clone, Copy)]
struct Axis {
    n_in: u64,
    unit: u64,
    /// Start of the current window: `q · unit + r`.
    q: u64,
    r: u64,
    dq: u64,
    dr: u64,
}

impl Axis {
    fn new(n_in: usize, n_out: usize) -> Self {
        let (n_in, unit) = (n_in as u64, n_out as u64);
        Axis {
            n_in,
            unit,
            q: 0,
            r: 0,
            dq: n_in / unit,
            dr: n_in % unit,
        }
    }

    /// The current output pixel's window; then steps to the next pixel.
    #[inline(always)]
    fn next_span(&mut self) -> Span {
        let (lo, r) = (self.q, self.r);
        let (mut q, mut e) = (lo + self.dq, r + self.dr);
        if e >= self.unit {
            e -= self.unit;
            q += 1;
        }
        self.q = q;
        self.r = e;
        let hi = q + u64::from(e != 0);
        let (first, last) = if hi - lo == 1 {
            (self.n_in, self.n_in)
        } else {
            (self.unit - r, if e == 0 { self.unit } else { e })
        };
        Span {
            lo: lo as usize,
            hi: hi as usize,
            first,
            last,
        }
    }
}

/// The weighted sums (R, G, B) of output pixel `(row, ox)`'s source window, pixel by pixel:
/// the path for output pixels wider than [`CHUNK_SRC`] source columns.
fn window_sum(
    frame: &Image<'_>,
    g: &Geometry,
    row: (u64, u64, usize, usize),
    ox: usize,
) -> [u64; 3] {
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
fn write_pixel(g: &Geometry, out: &mut [f32], oy: usize, ox: usize, acc: [u64; 3]) {
    let dst = 3 * (ox * g.sx + oy * g.sy);
    let px = &mut out[dst..dst + 3];
    for (k, &src_k) in g.order.iter().enumerate() {
        // `acc < 2^63`: the signed conversion is the same value, and one instruction.
        px[k] = (acc[src_k] as i64 as f64 * g.scale[k] + g.offset[k]) as f32;
    }
}

/// Vertical pass of one output row over one chunk: `cols[i]` = the weighted sum, over the
/// row's source rows `rows`, of byte `byte0 + i` of each (frame row `y0 + y`). A column sum
/// is at most `ch · 255`, so u32 holds it.
#[inline(always)]
fn vertical_pass(
    frame: &Image<'_>,
    y0: usize,
    byte0: usize,
    rows: Span,
    uy: u64,
    cols: &mut [u32],
) {
    let len = cols.len();
    let row = |y: usize| {
        let start = (y0 + y) * frame.stride + byte0;
        &frame.data[start..start + len]
    };
    if rows.hi - rows.lo == 1 {
        let w = rows.first as u32;
        for (c, &p) in cols.iter_mut().zip(row(rows.lo)) {
            *c = w * p as u32;
        }
        return;
    }
    // Rows strictly inside the span all weigh `uy`: they are added first and multiplied
    // once; only the first and last rows carry their own (partial) weights.
    let (top, bot) = (row(rows.lo), row(rows.hi - 1));
    let mid = rows.lo + 1..rows.hi - 1;
    if mid.len() <= MAX_MID_ROWS_U16 && uy <= u64::from(u16::MAX) {
        // Block by block, the interior rows summed in 16-bit lanes in registers (at most
        // 257 · 255), then one weighted combination per byte (weights ≤ `uy` < 2^16).
        let (wm, wt, wb) = (uy as u16, rows.first as u16, rows.last as u16);
        let mut j = 0;
        while j + BLOCK <= len {
            let mut m = [0u16; BLOCK];
            for y in mid.clone() {
                let r: &[u8; BLOCK] = row(y)[j..j + BLOCK].try_into().unwrap();
                for i in 0..BLOCK {
                    m[i] += r[i] as u16;
                }
            }
            let t: &[u8; BLOCK] = top[j..j + BLOCK].try_into().unwrap();
            let b: &[u8; BLOCK] = bot[j..j + BLOCK].try_into().unwrap();
            let c: &mut [u32; BLOCK] = (&mut cols[j..j + BLOCK]).try_into().unwrap();
            for i in 0..BLOCK {
                c[i] = m[i] as u32 * wm as u32 + t[i] as u32 * wt as u32 + b[i] as u32 * wb as u32;
            }
            j += BLOCK;
        }
        for i in j..len {
            let m: u32 = mid.clone().map(|y| row(y)[i] as u32).sum();
            cols[i] = m * wm as u32 + top[i] as u32 * wt as u32 + bot[i] as u32 * wb as u32;
        }
    } else {
        cols.fill(0);
        for y in mid {
            for (c, &p) in cols.iter_mut().zip(row(y)) {
                *c += p as u32;
            }
        }
        let (wt, wb) = (rows.first as u32, rows.last as u32);
        for ((c, &t), &b) in cols.iter_mut().zip(top).zip(bot) {
            *c = *c * uy as u32 + wt * t as u32 + wb * b as u32;
        }
    }
}

/// Horizontal pass of one output pixel over the chunk's column sums (`span` relative to
/// the chunk's first column): first and last column with their weights, the ones between
/// with `ux`.
#[inline(always)]
fn horizontal_sum(cols: &[u32], span: Span, ux: u64) -> [u64; 3] {
    let at = |x: usize| -> [u64; 3] {
        let c = &cols[3 * x..3 * x + 3];
        [c[0] as u64, c[1] as u64, c[2] as u64]
    };
    let f = at(span.lo);
    if span.hi - span.lo == 1 {
        return [span.first * f[0], span.first * f[1], span.first * f[2]];
    }
    let l = at(span.hi - 1);
    let mut m = [0u64; 3];
    for x in span.lo + 1..span.hi - 1 {
        let c = at(x);
        m[0] += c[0];
        m[1] += c[1];
        m[2] += c[2];
    }
    let (wf, wl) = (span.first, span.last);
    [
        m[0] * ux + wf * f[0] + wl * l[0],
        m[1] * ux + wf * f[1] + wl * l[1],
        m[2] * ux + wf * f[2] + wl * l[2],
    ]
}

/// Writes the model input for `frame` into `out` (`spec.tensor_shape()` elements).
///
/// One pass over the frame, chunk of source columns by chunk: for each output row, the
/// chunk's part of its source rows is summed column by column with the vertical weights
/// into a small stack buffer, then each output pixel of the chunk takes its horizontal
/// weights over those column sums, is normalised (one f64 multiply-add per value) and
/// stored in the model's layout. The windows are stepped with integer quotient and
/// remainder (no division per pixel), and integer weights make every sum exactly the
/// per-window box filter. On x86_64 an SSE2 path (`preprocess/sse2.rs`) does this in 16-bit
/// SIMD lanes whenever the sums fit (every common camera and model size); otherwise, and on
/// other targets, the portable path. Both give the same bits.
pub fn preprocess(spec: &InputSpec, frame: &Image<'_>, out: &mut [f32]) -> Result<(), ImageError> {
    preprocess_on(Path::Fastest, spec, frame, out)
}

/// Which resize implementation [`preprocess_on`] may use (tests compare the two).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Path {
    /// SIMD where the target and the sizes allow it, else portable.
    Fastest,
    /// Portable only.
    #[cfg(test)]
    Portable,
}

fn preprocess_on(path: Path, spec: &InputSpec, frame: &Image<'_>, out: &mut [f32]) -> Result<(), ImageError> {
    check_image(frame)?;
    let (oh, ow) = (spec.height as usize, spec.width as usize);
    let needed = oh * ow * 3;
    if out.len() != needed {
        return Err(ImageError::OutputSize {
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
    let order: [usize; 3] = match spec.channel_order {
        ChannelOrder::Rgb => [0, 1, 2],
        ChannelOrder::Bgr => [2, 1, 0],
    };
    let (scale, offset) = affine(&spec.normalisation, inv_total);
    let (sx, sy) = if spec.transpose_hw { (oh, 1) } else { (1, ow) };
    let geo = Geometry {
        x0,
        y0,
        cw,
        ch,
        oh,
        ow,
        order,
        scale,
        offset,
        sx,
        sy,
    };
    if oh > 0 && ow > 0 {
        // SAFETY: SSE2 is part of the x86_64 baseline: every x86_64 CPU has it.
        #[cfg(target_arch = "x86_64")]
        let done = path == Path::Fastest && unsafe { sse2::resize(frame, &geo, out) };
        #[cfg(not(target_arch = "x86_64"))]
        let done = { let _ = path; false };
        if !done {
            resize_portable(frame, &geo, out);
        }
    }
    if let Normalisation::PerFrame { eps } = spec.normalisation {
        standardise_channels(out, eps);
    }
    Ok(())
}

/// The resize, layout and affine map of [`preprocess`], portable: u32 column sums, u64
/// window sums.
fn resize_portable(frame: &Image<'_>, geo: &Geometry, out: &mut [f32]) {
    let (cw, ch, oh, ow, x0, y0) = (geo.cw, geo.ch, geo.oh, geo.ow, geo.x0, geo.y0);
    // Output pixel o of n_out covers source [o·n_in, (o+1)·n_in) in units of 1/n_out, so all
    // weights are integers and their sum per output pixel is exactly ch·cw.
    let (uy, ux) = (oh as u64, ow as u64);
    let mut colsum = [0u32; 3 * CHUNK_SRC];
    let mut columns = Axis::new(cw, ow);
    let mut ox0 = 0;
    while ox0 < ow {
        let chunk_start = columns;
        let first = columns.next_span();
        let xlo0 = first.lo;
        if first.hi - xlo0 > CHUNK_SRC {
            // One output pixel wider than the scratch (a > 256:1 downscale).
            for oy in 0..oh {
                let ay = (oy * ch) as u64;
                let by = ay + ch as u64;
                let (ylo, yhi) = ((ay / uy) as usize, by.div_ceil(uy) as usize);
                let acc = window_sum(frame, geo, (ay, by, ylo, yhi), ox0);
                write_pixel(geo, out, oy, ox0, acc);
            }
            ox0 += 1;
            continue;
        }
        // The widest run of output columns whose source columns fit the scratch.
        let (mut ox1, mut xhi) = (ox0 + 1, first.hi);
        while ox1 < ow {
            let mut next = columns;
            let s = next.next_span();
            if s.hi - xlo0 > CHUNK_SRC {
                break;
            }
            columns = next;
            xhi = s.hi;
            ox1 += 1;
        }
        let cols = &mut colsum[..3 * (xhi - xlo0)];
        let mut rows = Axis::new(ch, oh);
        for oy in 0..oh {
            let r = rows.next_span();
            vertical_pass(frame, y0, 3 * (x0 + xlo0), r, uy, cols);
            let mut c = chunk_start;
            for ox in ox0..ox1 {
                let mut s = c.next_span();
                s.lo -= xlo0;
                s.hi -= xlo0;
                write_pixel(geo, out, oy, ox, horizontal_sum(cols, s, ux));
            }
        }
        ox0 = ox1;
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{ChannelOrder, Crop, InputSpec, Normalisation};
    use proptest::prelude::*;

    const NORMS: [Normalisation; 4] = [
        Normalisation::Raw255,
        Normalisation::Unit,
        Normalisation::IMAGENET,
        Normalisation::PerFrame { eps: 1e-3 },
    ];

    /// Both paths on one case; the first output index where their bits differ.
    fn first_difference(frame: &Image<'_>, spec: &InputSpec) -> Option<usize> {
        let n = (spec.height * spec.width * 3) as usize;
        let (mut fast, mut portable) = (std::vec![0f32; n], std::vec![0f32; n]);
        preprocess_on(Path::Fastest, spec, frame, &mut fast).unwrap();
        preprocess_on(Path::Portable, spec, frame, &mut portable).unwrap();
        fast.iter().zip(&portable).position(|(a, b)| a.to_bits() != b.to_bits())
    }

    fn spec(oh: u32, ow: u32, bgr: bool, square: bool, transpose_hw: bool, norm: usize) -> InputSpec {
        InputSpec {
            height: oh,
            width: ow,
            channels: 3,
            channel_order: if bgr { ChannelOrder::Bgr } else { ChannelOrder::Rgb },
            crop: if square { Crop::CentreSquare } else { Crop::None },
            transpose_hw,
            normalisation: NORMS[norm],
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// The SIMD resize gives the portable path's bits: random frame sizes and strides
        /// (down- and upscales), crops, channel orders, layouts and every normalisation.
        #[test]
        fn fastest_path_equals_portable_bit_for_bit(
            (w, h, pad, pixels) in (1usize..100, 1usize..90, 0usize..8).prop_flat_map(|(w, h, pad)| {
                (Just(w), Just(h), Just(pad), proptest::collection::vec(any::<u8>(), (3 * w + pad) * h))
            }),
            (oh, ow) in (1u32..40, 1u32..40),
            (bgr, square, transpose_hw, norm) in (any::<bool>(), any::<bool>(), any::<bool>(), 0usize..4),
        ) {
            let frame = Image { data: &pixels, width: w, height: h, stride: 3 * w + pad };
            let spec = spec(oh, ow, bgr, square, transpose_hw, norm);
            prop_assert_eq!(first_difference(&frame, &spec), None, "{}x{} +{} -> {:?}", w, h, pad, spec);
        }
    }

    /// The robot's camera to both students' inputs, every layout and normalisation.
    #[test]
    fn camera_to_student_sizes_bit_for_bit() {
        let pixels: std::vec::Vec<u8> = (0..640 * 480 * 3u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
        let frame = Image::rgb8(&pixels, 640, 480);
        for side in [64, 224] {
            for norm in 0..4 {
                for (square, transpose_hw) in [(false, false), (true, true)] {
                    let spec = spec(side, side, false, square, transpose_hw, norm);
                    assert_eq!(first_difference(&frame, &spec), None, "{spec:?}");
                }
            }
        }
    }
}
