//! What a real camera does to a frame that the renderer does not: a slightly different
//! mounting (shift, roll, focal length), exposure and white balance, defocus, sensor
//! noise, and a JPEG round trip through the capture pipeline.
//!
//! One [`ImageEffects`] value is a fixed set of these effects; applying it to a rendered
//! [`Image`] is a pure function of the frame, the value and the RNG (only the sensor
//! noise draws from it). Domain randomisation draws a `ImageEffects` per episode and per
//! frame (`crate::randomize`); the robustness evaluation applies fixed, held-out ones
//! (`crate::perturb`).
//!
//! Geometric sizes are in **camera pixels**: pixels of the 480×480 crop of the 640×480
//! ceiling camera that every frame is resized from (one camera pixel is 5.7 mm on the
//! floor, 1/7.5 of an output pixel at 64×64), so one value means the same physical
//! change at every output size.
use super::renderer::{CROP_SIDE, Image};
use crate::error::{SimError, SimResult};
use crate::rng::SimRng;

/// A camera mounted slightly differently from the calibrated one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraJitter {
    /// Image shift to the right (camera px; the scene moves right in the frame).
    pub shift_x: f32,
    /// Image shift down (camera px).
    pub shift_y: f32,
    /// Roll about the optical axis (degrees, counter-clockwise in the image).
    pub roll_deg: f32,
    /// Focal-length factor (1 = calibrated; 1.02 = 2 % longer focal length, scene larger).
    pub zoom: f32,
}

impl CameraJitter {
    /// The calibrated camera.
    pub const NONE: CameraJitter = CameraJitter {
        shift_x: 0.0,
        shift_y: 0.0,
        roll_deg: 0.0,
        zoom: 1.0,
    };

    fn is_identity(&self) -> bool {
        *self == Self::NONE
    }
}

/// A fixed set of camera effects, applied in this order: mounting, exposure/white balance,
/// defocus blur, sensor noise, JPEG round trip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageEffects {
    /// Mounting of the camera.
    pub camera: CameraJitter,
    /// Contrast about mid-grey 128 (1 = unchanged).
    pub contrast: f32,
    /// Per-channel R, G, B gains: brightness × white balance (1 = unchanged).
    pub gain: [f32; 3],
    /// Gaussian defocus blur σ (camera px; 0 = sharp).
    pub blur_sigma: f32,
    /// Additive Gaussian sensor noise σ per output pixel and channel (grey levels).
    pub noise_std: f32,
    /// Re-encode as JPEG at this quality and decode again (`None`: no round trip).
    pub jpeg_quality: Option<u8>,
}

impl Default for ImageEffects {
    fn default() -> Self {
        ImageEffects::NONE
    }
}

impl ImageEffects {
    /// No effect: [`ImageEffects::apply`] leaves the frame unchanged, bit for bit.
    pub const NONE: ImageEffects = ImageEffects {
        camera: CameraJitter::NONE,
        contrast: 1.0,
        gain: [1.0; 3],
        blur_sigma: 0.0,
        noise_std: 0.0,
        jpeg_quality: None,
    };

    /// Whether this is [`ImageEffects::NONE`].
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    /// Checks that every value is finite and physically sensible.
    pub fn validate(&self) -> SimResult<()> {
        let c = self.camera;
        let finite = [
            c.shift_x,
            c.shift_y,
            c.roll_deg,
            c.zoom,
            self.contrast,
            self.gain[0],
            self.gain[1],
            self.gain[2],
            self.blur_sigma,
            self.noise_std,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(SimError::range(
                "frame effects",
                format!("{self:?}"),
                "finite values (NaN or infinity given)",
            ));
        }
        let checks: [(&str, f32, f32, f32, &str); 8] = [
            ("camera shift x", c.shift_x, -240.0, 240.0, "-240..=240 camera px"),
            ("camera shift y", c.shift_y, -240.0, 240.0, "-240..=240 camera px"),
            ("camera roll", c.roll_deg, -180.0, 180.0, "-180..=180 degrees"),
            ("camera zoom", c.zoom, 0.5, 2.0, "0.5..=2"),
            ("contrast", self.contrast, 0.0, 4.0, "0..=4"),
            ("blur sigma", self.blur_sigma, 0.0, 60.0, "0..=60 camera px"),
            ("sensor noise", self.noise_std, 0.0, 128.0, "0..=128 grey levels"),
            ("gain", self.gain.iter().copied().fold(0.0, f32::max), 0.0, 4.0, "0..=4 per channel"),
        ];
        for (name, v, lo, hi, expected) in checks {
            if !(lo..=hi).contains(&v) {
                return Err(SimError::range(name, v, expected));
            }
        }
        if self.gain.iter().any(|g| *g < 0.0) {
            return Err(SimError::range("gain", format!("{:?}", self.gain), "0..=4 per channel"));
        }
        if let Some(q) = self.jpeg_quality
            && !(1..=100).contains(&q)
        {
            return Err(SimError::range("jpeg quality", q, "1..=100"));
        }
        Ok(())
    }

    /// Applies the effects to `frame` in place. Only the sensor noise uses `rng` (one
    /// normal sample per byte when `noise_std > 0`, none otherwise), so a frame with the
    /// same effects and the same RNG state comes out the same, bit for bit.
    pub fn apply(&self, frame: &mut Image, rng: &mut SimRng) -> SimResult<()> {
        if self.is_none() {
            return Ok(());
        }
        self.validate()?;
        let (w, h) = (frame.width as usize, frame.height as usize);
        if frame.data.len() != w * h * 3 || w == 0 || h == 0 {
            return Err(SimError::range(
                "frame buffer",
                frame.data.len(),
                "width × height × 3 bytes",
            ));
        }
        // camera px → output px
        let px = w as f32 / CROP_SIDE as f32;
        let mut img: Vec<f32> = if self.camera.is_identity() {
            frame.data.iter().map(|&v| v as f32).collect()
        } else {
            warp(&frame.data, w, h, &self.camera, px)
        };
        let (c, g) = (self.contrast, self.gain);
        if c != 1.0 || g != [1.0; 3] {
            for p in img.chunks_exact_mut(3) {
                for ch in 0..3 {
                    p[ch] = ((p[ch] - 128.0) * c + 128.0) * g[ch];
                }
            }
        }
        let sigma_out = self.blur_sigma * px;
        if sigma_out >= 0.05 {
            gaussian_blur(&mut img, w, h, sigma_out);
        }
        if self.noise_std > 0.0 {
            for v in img.iter_mut() {
                *v += rng.normal_f32() * self.noise_std;
            }
        }
        for (o, v) in frame.data.iter_mut().zip(&img) {
            *o = v.round().clamp(0.0, 255.0) as u8;
        }
        if let Some(q) = self.jpeg_quality {
            jpeg_round_trip(frame, q)?;
        }
        Ok(())
    }
}

/// Resamples the frame as seen by a camera shifted, rolled and zoomed about the image
/// centre (bilinear, edges clamped: a real camera keeps seeing floor/walls there).
fn warp(src: &[u8], w: usize, h: usize, cam: &CameraJitter, px: f32) -> Vec<f32> {
    let (cx, cy) = (w as f32 * 0.5, h as f32 * 0.5);
    let (sn, cs) = cam.roll_deg.to_radians().sin_cos();
    let inv_zoom = 1.0 / cam.zoom;
    let (tx, ty) = (cam.shift_x * px, cam.shift_y * px);
    let sample = |x: f32, y: f32, c: usize| -> f32 {
        let fx = (x - 0.5).clamp(0.0, w as f32 - 1.0);
        let fy = (y - 0.5).clamp(0.0, h as f32 - 1.0);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
        let at = |xx: usize, yy: usize| src[(yy * w + xx) * 3 + c] as f32;
        let a = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
        let b = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
        a * (1.0 - ay) + b * ay
    };
    let mut out = vec![0f32; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            // output pixel centre → where it comes from in the calibrated image: undo the
            // shift, then the roll and zoom about the centre
            let dx = x as f32 + 0.5 - cx - tx;
            let dy = y as f32 + 0.5 - cy - ty;
            // (y points down: a counter-clockwise roll as seen maps (1, 0) to (0, −1))
            let sx = (cs * dx - sn * dy) * inv_zoom + cx;
            let sy = (sn * dx + cs * dy) * inv_zoom + cy;
            for c in 0..3 {
                out[(y * w + x) * 3 + c] = sample(sx, sy, c);
            }
        }
    }
    out
}

/// Separable Gaussian blur with clamped edges, kernel radius ⌈3σ⌉.
fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f32) {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / s).collect();
    let mut tmp = vec![0f32; img.len()];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                    acc += kv * img[(y * w + xx) * 3 + c];
                }
                tmp[(y * w + x) * 3 + c] = acc;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut acc = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let yy = (y as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
                    acc += kv * tmp[(yy * w + x) * 3 + c];
                }
                img[(y * w + x) * 3 + c] = acc;
            }
        }
    }
}

/// Encodes the frame as a baseline JPEG at `quality` and decodes it again (what a
/// camera's MJPEG stream or a JPEG-saving recorder does to the pixels).
pub fn jpeg_round_trip(frame: &mut Image, quality: u8) -> SimResult<()> {
    let mut buf = Vec::with_capacity(frame.data.len() / 4);
    let fail = |e: image::ImageError| SimError::range("jpeg round trip", e.to_string(), "an encodable RGB8 frame");
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality)
        .encode(&frame.data, frame.width, frame.height, image::ExtendedColorType::Rgb8)
        .map_err(fail)?;
    let img = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg).map_err(fail)?;
    let rgb = img.to_rgb8();
    if rgb.width() != frame.width || rgb.height() != frame.height {
        return Err(SimError::range(
            "jpeg round trip",
            format!("{}x{}", rgb.width(), rgb.height()),
            "the frame's own size back",
        ));
    }
    frame.data.copy_from_slice(rgb.as_raw());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Image {
        let mut f = Image::new(w, h);
        for y in 0..h as usize {
            for x in 0..w as usize {
                let i = (y * w as usize + x) * 3;
                f.data[i] = (x * 255 / (w as usize - 1)) as u8;
                f.data[i + 1] = (y * 255 / (h as usize - 1)) as u8;
                f.data[i + 2] = 100;
            }
        }
        f
    }

    #[test]
    fn none_leaves_the_frame_bit_identical_and_draws_nothing() {
        let f0 = gradient(64, 64);
        let mut f = f0.clone();
        let mut rng = SimRng::from_seed(1);
        let mut probe = rng.clone();
        ImageEffects::NONE.apply(&mut f, &mut rng).unwrap();
        assert_eq!(f, f0);
        assert_eq!(rng.unit(), probe.unit(), "NONE must not consume randomness");
    }

    #[test]
    fn a_shift_of_one_output_pixel_moves_the_image_by_one_column() {
        let f0 = gradient(64, 64);
        let mut f = f0.clone();
        // 7.5 camera px = 1 output px at 64×64
        let e = ImageEffects {
            camera: CameraJitter { shift_x: 7.5, ..CameraJitter::NONE },
            ..ImageEffects::NONE
        };
        e.apply(&mut f, &mut SimRng::from_seed(0)).unwrap();
        for y in 0..64 {
            for x in 1..64 {
                let got = f.data[(y * 64 + x) * 3] as i32;
                let want = f0.data[(y * 64 + x - 1) * 3] as i32;
                assert!((got - want).abs() <= 1, "({x},{y}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn roll_rotates_about_the_centre() {
        // a bright dot right of the centre ends up above it after +90° (counter-clockwise)
        let mut f = Image::new(65, 65);
        let idx = |x: usize, y: usize| (y * 65 + x) * 3;
        f.data[idx(52, 32)] = 255;
        let e = ImageEffects {
            camera: CameraJitter { roll_deg: 90.0, ..CameraJitter::NONE },
            ..ImageEffects::NONE
        };
        e.apply(&mut f, &mut SimRng::from_seed(0)).unwrap();
        let (mut best, mut at) = (0u8, (0, 0));
        for y in 0..65 {
            for x in 0..65 {
                if f.data[idx(x, y)] > best {
                    best = f.data[idx(x, y)];
                    at = (x, y);
                }
            }
        }
        assert_eq!(at, (32, 12), "dot at {at:?}");
    }

    #[test]
    fn gain_contrast_and_noise_have_their_numbers() {
        let mut f = Image::new(64, 64);
        f.data.iter_mut().for_each(|v| *v = 100);
        let e = ImageEffects { gain: [0.5, 1.0, 1.5], contrast: 2.0, ..ImageEffects::NONE };
        e.apply(&mut f, &mut SimRng::from_seed(0)).unwrap();
        // ((100 − 128)·2 + 128)·g = 72·g
        assert_eq!(&f.data[..3], &[36, 72, 108]);
        let mut f = Image::new(64, 64);
        f.data.iter_mut().for_each(|v| *v = 128);
        let e = ImageEffects { noise_std: 10.0, ..ImageEffects::NONE };
        e.apply(&mut f, &mut SimRng::from_seed(3)).unwrap();
        let n = f.data.len() as f64;
        let mean = f.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        let std = (f.data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 128.0).abs() < 0.5, "mean {mean}");
        assert!((std - 10.0).abs() < 0.4, "std {std}");
    }

    #[test]
    fn blur_keeps_the_mean_and_smooths_an_edge() {
        let mut f = Image::new(64, 8);
        for y in 0..8 {
            for x in 32..64 {
                f.data[(y * 64 + x) * 3..(y * 64 + x) * 3 + 3].copy_from_slice(&[200, 200, 200]);
            }
        }
        let sum0: u32 = f.data.iter().map(|&v| v as u32).sum();
        let e = ImageEffects { blur_sigma: 15.0, ..ImageEffects::NONE }; // 2 output px
        e.apply(&mut f, &mut SimRng::from_seed(0)).unwrap();
        let sum1: u32 = f.data.iter().map(|&v| v as u32).sum();
        assert!((sum0 as f64 - sum1 as f64).abs() / (sum0 as f64) < 0.01);
        let row: Vec<u8> = (0..64).map(|x| f.data[x * 3]).collect();
        assert!(row[31] > 50 && row[31] < 150 && row[32] > 50 && row[32] < 150, "{row:?}");
        assert_eq!((row[0], row[63]), (0, 200));
    }

    #[test]
    fn jpeg_round_trip_changes_little_and_low_quality_changes_more() {
        let f0 = gradient(64, 64);
        let err = |q: u8| {
            let mut f = f0.clone();
            jpeg_round_trip(&mut f, q).unwrap();
            f.data.iter().zip(&f0.data).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
                / f.data.len() as f64
        };
        let (hi, lo) = (err(95), err(10));
        assert!(hi < 2.0 && lo > hi, "mean abs error q95 {hi}, q10 {lo}");
    }

    #[test]
    fn bad_values_are_typed_errors() {
        let mut f = gradient(16, 16);
        let mut rng = SimRng::from_seed(0);
        for e in [
            ImageEffects { noise_std: f32::NAN, ..ImageEffects::NONE },
            ImageEffects { gain: [1.0, -1.0, 1.0], ..ImageEffects::NONE },
            ImageEffects { jpeg_quality: Some(0), ..ImageEffects::NONE },
            ImageEffects { camera: CameraJitter { zoom: 0.0, ..CameraJitter::NONE }, ..ImageEffects::NONE },
        ] {
            assert!(e.apply(&mut f, &mut rng).is_err(), "{e:?}");
        }
        let mut bad = Image { width: 4, height: 4, data: vec![0; 5] };
        let e = ImageEffects { contrast: 1.5, ..ImageEffects::NONE };
        assert!(e.apply(&mut bad, &mut rng).is_err());
    }
}
