//! The x86_64 path of [`super::preprocess`]: the same box filter with SSE2 (the x86_64
//! baseline, so no run-time check) on 16-bit column sums, bit for bit the portable result.
//!
//! Every weight along an axis is a multiple of `g = gcd(n_in, n_out)` (each window end is a
//! multiple of `n_in` or of `n_out`, in units of 1/n_out source pixel), so dividing both by
//! `g` gives the same windows with weights `g` times smaller, summing to `n_in / g`. With
//! the vertical weights reduced so, a column sum is at most `(ch / gy) · 255`, which fits
//! u16 when `ch / gy ≤ 257` (640×480 → 64×64 or 224×224: 15; 1920×1080 → 224: 135). The
//! horizontal pass multiplies pairs of 16-bit column sums by pairs of 16-bit reduced
//! weights (`pmaddwd`) into i32 lanes (R, G, B, –): the exact window sum divided by
//! `gx · gy`. Multiplying that back by `gx · gy` in f64 is exact, so the value is the same
//! `sum as f64 · scale + offset`, rounded once to f32, as the portable path's.
//!
//! Sizes outside these bounds (`resize` returns `false`) take the portable path.

use core::arch::x86_64::*;

use super::{Axis, CHUNK_SRC, Image, Geometry, Span};

/// Output pixels per chunk (the tap tables below hold one entry each).
const CHUNK_OUT: usize = 256;

/// Weight pairs per chunk: each output pixel of a chunk takes `pairs` of them.
const PAIR_CAP: usize = 512;

/// Taps per output pixel the fast path takes (a window of at most 128 source columns, i.e.
/// a horizontal downscale below about 127:1).
const MAX_TAPS: usize = 128;

/// Column sums per chunk: `CHUNK_SRC` columns, and room for the reads past a chunk's last
/// column (zero-weighted taps that pad a window to whole pairs, and the 4th lane of each
/// 4-value load). The chunk is cut before a pixel whose reads would not fit.
const C16_LEN: usize = 3 * CHUNK_SRC + 16;

/// `0x8000` in every 16-bit lane: `c ^ 0x8000` = `c − 32768` as i16, the signed form of a
/// u16 column sum that `pmaddwd` takes (undone per window with `32768 · Σ weights`).
const FLIP: i16 = i16::MIN;

fn gcd(mut a: usize, mut b: usize) -> usize {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// Resizes, normalises and stores as [`super::resize_portable`] does, or returns `false`
/// (having written nothing) when the sums do not fit its 16-bit lanes.
///
/// (Safe to call on any x86_64 CPU: SSE2 is part of the architecture's baseline.)
#[target_feature(enable = "sse2")]
pub(super) fn resize(frame: &Image<'_>, g: &Geometry, out: &mut [f32]) -> bool {
    let (gy, gx) = (gcd(g.ch, g.oh), gcd(g.cw, g.ow));
    // Reduced axes: rows weigh at most `uy` each and `ty` in all per output row; columns
    // at most `ux`, `tx` in all per output column.
    let (ty, uy) = (g.ch / gy, g.oh / gy);
    let (tx, ux) = (g.cw / gx, g.ow / gx);
    if ty > 257 || uy > u16::MAX as usize || tx > i16::MAX as usize || ux > i16::MAX as usize {
        return false;
    }
    // The widest window in columns, rounded up to whole pairs of taps.
    let mut taps = 0;
    let mut a = Axis::new(tx, ux);
    for _ in 0..g.ow {
        let s = a.next_span();
        taps = taps.max(s.hi - s.lo);
    }
    if taps > MAX_TAPS {
        return false;
    }
    let pairs = taps.div_ceil(2);
    // (gx·gy ≤ cw·ch < 2^28 and a reduced window sum < 2^31 are exact in f64, and so is
    // their product, the portable path's window sum ≤ 255·cw·ch < 2^36.)
    let k = Finish::new(g, (gx * gy) as f64, tx);
    let mut c16 = [0i16; C16_LEN];
    let mut lo3 = [0u16; CHUNK_OUT];
    let mut wpairs = [0i32; PAIR_CAP];
    let mut columns = Axis::new(tx, ux);
    let mut ox0 = 0;
    while ox0 < g.ow {
        // The chunk: the run of output columns whose source columns and reads fit the
        // buffers, with each one's first column sum (`lo3`, relative to the chunk's first
        // column, times 3) and weights (`pairs` pairs, zero past its window).
        let (mut n, mut xlo0, mut xhi) = (0, 0, 0);
        while ox0 + n < g.ow && n < CHUNK_OUT && (n + 1) * pairs <= PAIR_CAP {
            let mut next = columns;
            let s = next.next_span();
            if n == 0 {
                xlo0 = s.lo;
            }
            let rel = s.lo - xlo0;
            // (Never true for the first pixel: its window is ≤ MAX_TAPS columns.)
            if s.hi - xlo0 > CHUNK_SRC || 3 * (rel + 2 * pairs) + 1 > C16_LEN {
                break;
            }
            columns = next;
            lo3[n] = (3 * rel) as u16;
            let w = |t: usize| tap_weight(&s, t, ux as u64) as u32;
            for (p, wp) in wpairs[n * pairs..(n + 1) * pairs].iter_mut().enumerate() {
                *wp = (w(2 * p) | (w(2 * p + 1) << 16)) as i32;
            }
            xhi = s.hi;
            n += 1;
        }
        let len = 3 * (xhi - xlo0);
        let mut rows = Axis::new(ty, uy);
        for oy in 0..g.oh {
            let r = rows.next_span();
            vertical(frame, g, 3 * (g.x0 + xlo0), r, uy as u16, &mut c16[..len]);
            let row = Row {
                c16: &c16,
                lo3: &lo3[..n],
                wpairs: &wpairs,
                pairs,
                ox0,
                oy,
            };
            // Windows of up to 2, 4 or 6 columns (upscales, downscales up to 5:1) with the
            // pair loop unrolled; wider ones with it rolled.
            match pairs {
                1 => row.run::<1>(g, &k, out),
                2 => row.run::<2>(g, &k, out),
                3 => row.run::<3>(g, &k, out),
                _ => row.run::<0>(g, &k, out),
            }
        }
        ox0 += n;
    }
    true
}

/// The horizontal pass and store of one output row over one chunk.
struct Row<'a> {
    c16: &'a [i16; C16_LEN],
    lo3: &'a [u16],
    wpairs: &'a [i32; PAIR_CAP],
    pairs: usize,
    ox0: usize,
    oy: usize,
}

impl Row<'_> {
    /// Each output pixel of the chunk: its window sum ([`horizontal`], `P` pairs of taps,
    /// or `self.pairs` when `P` = 0), normalised and stored.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn run<const P: usize>(&self, g: &Geometry, k: &Finish, out: &mut [f32]) {
        let pairs = if P == 0 { self.pairs } else { P };
        for (j, &base) in self.lo3.iter().enumerate() {
            let base = base as usize;
            let src = &self.c16[base..base + 6 * pairs + 1];
            let acc = horizontal(src, &self.wpairs[j * pairs..(j + 1) * pairs], k.bias);
            let dst = 3 * ((self.ox0 + j) * g.sx + self.oy * g.sy);
            k.store(acc, &mut out[dst..dst + 3]);
        }
    }
}

/// Weight of tap `t` (source column `s.lo + t`) of window `s`: the first, interior and last
/// columns' weights, zero past the window.
fn tap_weight(s: &Span, t: usize, unit: u64) -> u64 {
    let n = s.hi - s.lo;
    match t {
        0 => s.first,
        _ if t + 1 < n => unit,
        _ if t + 1 == n => s.last,
        _ => 0,
    }
}

/// Vertical pass of one output row over one chunk, as the portable `vertical_pass` but
/// with the reduced weights (`rows`, interior rows `uy`) in u16 lanes, stored flipped to
/// i16 ([`FLIP`]): `sums[i]` for byte `byte0 + i` of each source row.
#[target_feature(enable = "sse2")]
#[inline]
fn vertical(frame: &Image<'_>, g: &Geometry, byte0: usize, rows: Span, uy: u16, sums: &mut [i16]) {
    let len = sums.len();
    let stride = frame.stride;
    let top = (g.y0 + rows.lo) * stride + byte0;
    let last = (g.y0 + rows.hi - 1) * stride + byte0;
    // Every row read lies between `top` and `last + len` (each row's bytes, checked once).
    let data = &frame.data[..last + len];
    let bot = last;
    let mids = (rows.hi - rows.lo).saturating_sub(2); // interior rows
    let single = rows.hi - rows.lo == 1;
    // Weights of the top, bottom and interior rows (a one-row window: its own weight,
    // `n_in`, on the top row only). Each ≤ max(uy, ty) < 2^16, and so is every sum.
    let (wt, wb, wm) = if single {
        (rows.first as u16, 0, 0)
    } else {
        (rows.first as u16, rows.last as u16, uy)
    };
    let scalar = |i: usize| -> i16 {
        let m: u32 = (1..=mids).map(|r| data[top + r * stride + i] as u32).sum();
        let b = if single { 0 } else { data[bot + i] as u32 };
        let c = m * wm as u32 + data[top + i] as u32 * wt as u32 + b * wb as u32;
        (c as u16 ^ FLIP as u16) as i16
    };
    if len < 16 {
        for (i, s) in sums.iter_mut().enumerate() {
            *s = scalar(i);
        }
        return;
    }
    let p = data.as_ptr();
    let (zero, flip) = (_mm_setzero_si128(), _mm_set1_epi16(FLIP));
    let (wt, wb, wm) = (
        _mm_set1_epi16(wt as i16),
        _mm_set1_epi16(wb as i16),
        _mm_set1_epi16(wm as i16),
    );
    // 16 bytes at a time; the last block overlaps the one before it when `len` is not a
    // multiple of 16 (the same values are written twice).
    let mut j = 0;
    loop {
        // SAFETY: `j + 16 ≤ len`, so every load reads bytes `j..j + 16` of a source row of
        // this window, all within `data` (checked above); the stores write `sums[j..j + 16]`.
        unsafe {
            let t = _mm_loadu_si128(p.add(top + j).cast());
            let b = if single {
                zero
            } else {
                _mm_loadu_si128(p.add(bot + j).cast())
            };
            let (mut ml, mut mh) = (zero, zero);
            for r in 1..=mids {
                let m = _mm_loadu_si128(p.add(top + r * stride + j).cast());
                ml = _mm_add_epi16(ml, _mm_unpacklo_epi8(m, zero));
                mh = _mm_add_epi16(mh, _mm_unpackhi_epi8(m, zero));
            }
            let lo = _mm_add_epi16(
                _mm_add_epi16(
                    _mm_mullo_epi16(ml, wm),
                    _mm_mullo_epi16(_mm_unpacklo_epi8(t, zero), wt),
                ),
                _mm_mullo_epi16(_mm_unpacklo_epi8(b, zero), wb),
            );
            let hi = _mm_add_epi16(
                _mm_add_epi16(
                    _mm_mullo_epi16(mh, wm),
                    _mm_mullo_epi16(_mm_unpackhi_epi8(t, zero), wt),
                ),
                _mm_mullo_epi16(_mm_unpackhi_epi8(b, zero), wb),
            );
            let q = sums.as_mut_ptr().add(j);
            _mm_storeu_si128(q.cast(), _mm_xor_si128(lo, flip));
            _mm_storeu_si128(q.add(8).cast(), _mm_xor_si128(hi, flip));
        }
        if j + 16 == len {
            break;
        }
        j = (j + 16).min(len - 16);
    }
}

/// One output pixel's window sum / (gx·gy), lanes (R, G, B, –): `src` starts at its first
/// column's flipped sums and holds `6 · pairs + 1` values; tap pair `p` weighs columns
/// `2p` and `2p + 1` with the two halves of `wpairs[p]`.
#[target_feature(enable = "sse2")]
#[inline]
fn horizontal(src: &[i16], wpairs: &[i32], bias: __m128i) -> __m128i {
    assert!(src.len() > 6 * wpairs.len());
    let p = src.as_ptr();
    let mut acc = bias;
    for (i, &w) in wpairs.iter().enumerate() {
        // SAFETY: the loads read `src[6i..6i + 4]` and `src[6i + 3..6i + 7]`, within `src`
        // (asserted above: 6i + 7 ≤ 6 · pairs + 1).
        let (a, b) = unsafe {
            (
                _mm_loadl_epi64(p.add(6 * i).cast()),
                _mm_loadl_epi64(p.add(6 * i + 3).cast()),
            )
        };
        // (R0 R1 G0 G1 B0 B1 – –) · (w0 w1 …), summed in pairs: (R, G, B, –).
        acc = _mm_add_epi32(
            acc,
            _mm_madd_epi16(_mm_unpacklo_epi16(a, b), _mm_set1_epi32(w)),
        );
    }
    acc
}

/// The affine map from a window sum to the model's three values, and the store.
struct Finish {
    bgr: bool,
    /// `32768 · tx` in every lane: undoes [`FLIP`] (each window's weights sum to `tx`).
    bias: __m128i,
    /// gx·gy, from a reduced window sum to the portable path's.
    g: __m128d,
    s01: __m128d,
    s2: __m128d,
    o01: __m128d,
    o2: __m128d,
}

impl Finish {
    #[target_feature(enable = "sse2")]
    fn new(g: &Geometry, gxy: f64, tx: usize) -> Self {
        Finish {
            bgr: g.order[0] == 2,
            bias: _mm_set1_epi32((32768 * tx) as i32),
            g: _mm_set1_pd(gxy),
            s01: _mm_set_pd(g.scale[1], g.scale[0]),
            s2: _mm_set_pd(0.0, g.scale[2]),
            o01: _mm_set_pd(g.offset[1], g.offset[0]),
            o2: _mm_set_pd(0.0, g.offset[2]),
        }
    }

    /// `px[k] = (sum[order[k]] as f64 · scale[k] + offset[k]) as f32`, as `write_pixel`:
    /// the same f64 multiply, add and rounding, two lanes at a time.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn store(&self, acc: __m128i, px: &mut [f32]) {
        assert!(px.len() == 3);
        let acc = if self.bgr {
            _mm_shuffle_epi32::<0b11_00_01_10>(acc)
        } else {
            acc
        };
        let lo = _mm_mul_pd(_mm_cvtepi32_pd(acc), self.g);
        let hi = _mm_mul_pd(_mm_cvtepi32_pd(_mm_unpackhi_epi64(acc, acc)), self.g);
        let lo = _mm_cvtpd_ps(_mm_add_pd(_mm_mul_pd(lo, self.s01), self.o01));
        let hi = _mm_cvtpd_ps(_mm_add_pd(_mm_mul_pd(hi, self.s2), self.o2));
        // SAFETY: `px` holds 3 f32 (asserted): 8 bytes at `px[0]`, 4 at `px[2]`.
        unsafe {
            _mm_storel_epi64(px.as_mut_ptr().cast(), _mm_castps_si128(lo));
            _mm_store_ss(px.as_mut_ptr().add(2), hi);
        }
    }
}
