//! CIE L*a*b* (D65, sRGB) in OpenCV's 8-bit encoding (L·255/100, a+128, b+128), for the
//! original's "environment luminosity noise": convert to LAB, multiply each encoded
//! channel by N(1, 0.03), convert back. The back conversion runs on every output pixel
//! every frame, so the sRGB gamma goes through a lookup table.

const XN: f32 = 0.950456;
const ZN: f32 = 1.088754;
const DELTA: f32 = 6.0 / 29.0;

/// sRGB (0..255) → linear, exact per 8-bit input.
fn srgb_to_linear(v: f32) -> f32 {
    let c = v / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn f_lab(t: f32) -> f32 {
    if t > DELTA * DELTA * DELTA {
        t.cbrt()
    } else {
        t / (3.0 * DELTA * DELTA) + 4.0 / 29.0
    }
}

fn f_inv(t: f32) -> f32 {
    if t > DELTA {
        t * t * t
    } else {
        3.0 * DELTA * DELTA * (t - 4.0 / 29.0)
    }
}

/// Tables for fast conversions.
#[derive(Debug, Clone)]
pub struct LabTables {
    to_linear: [f32; 256],
    /// linear (0..1, `GAMMA_BINS` steps) → sRGB 8-bit.
    to_srgb: Vec<u8>,
}

const GAMMA_BINS: usize = 16384;

impl Default for LabTables {
    fn default() -> Self {
        Self::new()
    }
}

impl LabTables {
    /// Builds the tables (once per renderer).
    pub fn new() -> Self {
        let mut to_linear = [0f32; 256];
        for (i, v) in to_linear.iter_mut().enumerate() {
            *v = srgb_to_linear(i as f32);
        }
        let to_srgb = (0..=GAMMA_BINS)
            .map(|i| {
                let l = i as f32 / GAMMA_BINS as f32;
                let s = if l <= 0.0031308 {
                    12.92 * l
                } else {
                    1.055 * l.powf(1.0 / 2.4) - 0.055
                };
                (s * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        LabTables { to_linear, to_srgb }
    }

    /// RGB8 → encoded LAB (floats, not rounded).
    pub fn rgb_to_lab8(&self, rgb: [u8; 3]) -> [f32; 3] {
        let r = self.to_linear[rgb[0] as usize];
        let g = self.to_linear[rgb[1] as usize];
        let b = self.to_linear[rgb[2] as usize];
        lab8_from_linear(r, g, b)
    }

    /// Float RGB (0..255, not quantised) → encoded LAB; used on precomputed backgrounds.
    pub fn rgbf_to_lab8(&self, rgb: [f32; 3]) -> [f32; 3] {
        lab8_from_linear(
            srgb_to_linear(rgb[0]),
            srgb_to_linear(rgb[1]),
            srgb_to_linear(rgb[2]),
        )
    }

    #[inline]
    fn gamma(&self, l: f32) -> u8 {
        let i = (l.clamp(0.0, 1.0) * GAMMA_BINS as f32 + 0.5) as usize;
        self.to_srgb[i.min(GAMMA_BINS)]
    }

    /// Encoded LAB → RGB8, each encoded channel first multiplied by `gain` and clamped
    /// to 0..255 (the original stores the product back into an 8-bit array).
    #[inline]
    pub fn lab8_to_rgb(&self, lab: [f32; 3], gain: [f32; 3]) -> [u8; 3] {
        let l8 = (lab[0] * gain[0]).clamp(0.0, 255.0);
        let a8 = (lab[1] * gain[1]).clamp(0.0, 255.0);
        let b8 = (lab[2] * gain[2]).clamp(0.0, 255.0);
        let l = l8 * (100.0 / 255.0);
        let a = a8 - 128.0;
        let b = b8 - 128.0;
        let fy = (l + 16.0) / 116.0;
        let x = XN * f_inv(fy + a / 500.0);
        let y = f_inv(fy);
        let z = ZN * f_inv(fy - b / 200.0);
        let r = 3.240479 * x - 1.53715 * y - 0.498535 * z;
        let g = -0.969256 * x + 1.875991 * y + 0.041556 * z;
        let bl = 0.055648 * x - 0.204043 * y + 1.057311 * z;
        [self.gamma(r), self.gamma(g), self.gamma(bl)]
    }
}

/// Converts whole planes of encoded LAB to RGB8 with per-channel gains, in two passes:
/// a branch-free arithmetic pass the compiler vectorises (LAB → linear RGB, clamped to
/// 0..1, → gamma-table index) into `lin`, held as three planes (R, G, B: unit-stride
/// stores, which is what lets it vectorise, float → index conversion included), then the
/// table lookups that interleave them. The same operations per pixel as before the split,
/// so the same bytes; within one grey level of [`LabTables::lab8_to_rgb`].
pub fn planes_to_rgb(
    t: &LabTables,
    l: &[f32],
    a: &[f32],
    b: &[f32],
    gain: [f32; 3],
    lin: &mut [u32],
    out: &mut [u8],
) {
    let n = l.len();
    debug_assert!(a.len() == n && b.len() == n && lin.len() == 3 * n && out.len() == 3 * n);
    let k = 3.0 * DELTA * DELTA;
    let finv = |t: f32| {
        let c = t * t * t;
        let s = k * (t - 4.0 / 29.0);
        if t > DELTA { c } else { s }
    };
    let bins = GAMMA_BINS as f32;
    // v = clamp(x, 0, 1)·bins + 0.5 lies in [0.5, bins + 0.5] (NaN converts to 0), so the
    // index truncates to 0..=GAMMA_BINS
    let index = |x: f32| ((x.clamp(0.0, 1.0) * bins + 0.5) as u32).min(GAMMA_BINS as u32);
    let (lin_r, rest) = lin.split_at_mut(n);
    let (lin_g, lin_b) = rest.split_at_mut(n);
    let (a, b) = (&a[..n], &b[..n]);
    for i in 0..n {
        let l8 = (l[i] * gain[0]).clamp(0.0, 255.0);
        let a8 = (a[i] * gain[1]).clamp(0.0, 255.0);
        let b8 = (b[i] * gain[2]).clamp(0.0, 255.0);
        let fy = (l8 * (100.0 / 255.0) + 16.0) / 116.0;
        let x = XN * finv(fy + (a8 - 128.0) / 500.0);
        let y = finv(fy);
        let z = ZN * finv(fy - (b8 - 128.0) / 200.0);
        lin_r[i] = index(3.240479 * x - 1.53715 * y - 0.498535 * z);
        lin_g[i] = index(-0.969256 * x + 1.875991 * y + 0.041556 * z);
        lin_b[i] = index(0.055648 * x - 0.204043 * y + 1.057311 * z);
    }
    let srgb = |i: u32| t.to_srgb[i as usize];
    for (((o, r), g), bl) in out.chunks_exact_mut(3).zip(lin_r.iter()).zip(lin_g.iter()).zip(lin_b.iter()) {
        o[0] = srgb(*r);
        o[1] = srgb(*g);
        o[2] = srgb(*bl);
    }
}

fn lab8_from_linear(r: f32, g: f32, b: f32) -> [f32; 3] {
    let x = (0.412453 * r + 0.357580 * g + 0.180423 * b) / XN;
    let y = 0.212671 * r + 0.715160 * g + 0.072169 * b;
    let z = (0.019334 * r + 0.119193 * g + 0.950227 * b) / ZN;
    let (fx, fy, fz) = (f_lab(x), f_lab(y), f_lab(z));
    let l = 116.0 * fy - 16.0;
    let a = 500.0 * (fx - fy);
    let bb = 200.0 * (fy - fz);
    [l * 255.0 / 100.0, a + 128.0, bb + 128.0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_is_within_one_level() {
        let t = LabTables::new();
        let mut worst = 0i32;
        for r in (0..=255).step_by(15) {
            for g in (0..=255).step_by(15) {
                for b in (0..=255).step_by(15) {
                    let lab = t.rgb_to_lab8([r as u8, g as u8, b as u8]);
                    let back = t.lab8_to_rgb(lab, [1.0; 3]);
                    for (o, i) in back.iter().zip([r, g, b]) {
                        worst = worst.max((*o as i32 - i).abs());
                    }
                }
            }
        }
        assert!(worst <= 1, "worst round-trip error {worst}");
    }

    #[test]
    fn planes_match_per_pixel_conversion() {
        let t = LabTables::new();
        let px: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                t.rgb_to_lab8([
                    (i * 7 % 256) as u8,
                    (i * 13 % 256) as u8,
                    (i * 29 % 256) as u8,
                ])
            })
            .collect();
        let (l, a, b): (Vec<f32>, Vec<f32>, Vec<f32>) = (
            px.iter().map(|p| p[0]).collect(),
            px.iter().map(|p| p[1]).collect(),
            px.iter().map(|p| p[2]).collect(),
        );
        let gain = [1.04, 0.97, 1.02];
        let mut lin = vec![0u32; 1500];
        let mut out = vec![0u8; 1500];
        planes_to_rgb(&t, &l, &a, &b, gain, &mut lin, &mut out);
        for (i, p) in px.iter().enumerate() {
            let e = t.lab8_to_rgb(*p, gain);
            for c in 0..3 {
                assert!(
                    (e[c] as i32 - out[3 * i + c] as i32).abs() <= 1,
                    "pixel {i}: {e:?} vs {:?}",
                    &out[3 * i..3 * i + 3]
                );
            }
        }
    }

    #[test]
    fn white_and_red_match_opencv_encoding() {
        let t = LabTables::new();
        let w = t.rgb_to_lab8([255, 255, 255]);
        assert!(
            (w[0] - 255.0).abs() < 0.5 && (w[1] - 128.0).abs() < 0.5 && (w[2] - 128.0).abs() < 0.5
        );
        // OpenCV: red (255,0,0) → L=53.24 → 136, a=80.09 → 208, b=67.2 → 195
        let r = t.rgb_to_lab8([255, 0, 0]);
        assert!(
            (r[0] - 135.8).abs() < 1.0 && (r[1] - 208.1).abs() < 1.0 && (r[2] - 195.2).abs() < 1.0,
            "{r:?}"
        );
    }
}
