//! Domain randomisation of the camera images that datasets are recorded with, so that a
//! student trained in simulation keeps working on the real arena's camera.
//!
//! Every episode draws its own look (the original floor photo or, with some probability,
//! the procedural floor), luminosity noise level, exposure and white balance, camera
//! mounting, focus, sensor noise level, JPEG quality and distractors on the floor; every
//! frame then draws its exposure flicker, sensor noise and JPEG round trip from those.
//! All draws come from one RNG seeded by the episode seed, separate from the world's
//! and the renderer's streams, so switching randomisation on changes the pixels but not
//! the trajectory, and the same seed gives the same frames bit for bit.
//!
//! [`Randomization::STANDARD`] is what the bundled student is trained with; its ranges are
//! listed by [`Randomization::table`] (the model card prints that table). The held-out
//! perturbations of the robustness evaluation (`crate::perturb`) lie outside them.
use crate::arena::Point2;
use crate::error::{SimError, SimResult};
use crate::render::{CameraJitter, Distractor, DistractorShape, ImageEffects, Paint};
use crate::rng::SimRng;

/// Ranges of the randomisation (uniform draws in `[lo, hi]` unless said otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Randomization {
    /// Probability that an episode is rendered in the procedural look instead of the
    /// original one (only when the dataset's look is not already the procedural one).
    pub procedural_mix: f64,
    /// σ of robotics-rl-srl's LAB luminosity noise (`renderEnvLuminosityNoise`, each LAB
    /// channel × N(1, σ) per frame), per episode. The original uses 0.03; the function's
    /// own default is 0.1.
    pub lab_noise_std: (f32, f32),
    /// Brightness gain, per episode.
    pub brightness: (f32, f32),
    /// σ of a per-frame brightness flicker, N(1, σ) (mains-powered lights, auto-exposure).
    pub flicker_std: f32,
    /// Contrast about mid-grey, per episode.
    pub contrast: (f32, f32),
    /// White balance: R gain 1 + t, B gain 1 − t, per episode.
    pub colour_temperature: (f32, f32),
    /// Green tint: G gain 1 + g, per episode.
    pub tint: (f32, f32),
    /// Sensor noise σ (grey levels per output pixel), per episode; fresh noise per frame.
    pub sensor_noise_std: (f32, f32),
    /// Camera shift, each axis (camera px, ±), per episode.
    pub camera_shift: f32,
    /// Camera roll (degrees, ±), per episode.
    pub camera_roll_deg: f32,
    /// Focal-length change (fraction, ±), per episode.
    pub camera_zoom: f32,
    /// Probability that an episode is out of focus.
    pub blur_probability: f64,
    /// Defocus σ (camera px) of an out-of-focus episode.
    pub blur_sigma: (f32, f32),
    /// Probability that an episode's frames go through a JPEG round trip.
    pub jpeg_probability: f64,
    /// JPEG quality of such an episode.
    pub jpeg_quality: (u8, u8),
    /// Distractors on the floor per episode (inclusive).
    pub distractors: (u32, u32),
}

impl Randomization {
    /// The randomisation of the bundled student.
    pub const STANDARD: Randomization = Randomization {
        procedural_mix: 0.25,
        lab_noise_std: (0.03, 0.10),
        brightness: (0.75, 1.3),
        flicker_std: 0.03,
        contrast: (0.8, 1.2),
        colour_temperature: (-0.08, 0.08),
        tint: (-0.04, 0.04),
        sensor_noise_std: (0.0, 6.0),
        camera_shift: 6.0,
        camera_roll_deg: 1.0,
        camera_zoom: 0.02,
        blur_probability: 0.5,
        blur_sigma: (2.0, 8.0),
        jpeg_probability: 0.5,
        jpeg_quality: (30, 90),
        distractors: (0, 4),
    };

    /// Checks every range (ordered, finite, within what the effects accept).
    pub fn validate(&self) -> SimResult<()> {
        let pairs: [(&'static str, (f32, f32), f32, f32); 8] = [
            ("lab_noise_std", self.lab_noise_std, 0.0, 0.5),
            ("brightness", self.brightness, 0.0, 4.0),
            ("contrast", self.contrast, 0.0, 4.0),
            ("colour_temperature", self.colour_temperature, -0.5, 0.5),
            ("tint", self.tint, -0.5, 0.5),
            ("sensor_noise_std", self.sensor_noise_std, 0.0, 128.0),
            ("blur_sigma", self.blur_sigma, 0.0, 60.0),
            (
                "jpeg_quality",
                (self.jpeg_quality.0 as f32, self.jpeg_quality.1 as f32),
                1.0,
                100.0,
            ),
        ];
        for (name, (lo, hi), min, max) in pairs {
            if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                return Err(SimError::range(name, format!("{lo}..{hi} (allowed {min}..={max})"), "an ordered range lo <= hi within the allowed bounds"));
            }
        }
        let scalars: [(&'static str, f64, f64); 6] = [
            ("procedural_mix", self.procedural_mix, 1.0),
            ("blur_probability", self.blur_probability, 1.0),
            ("jpeg_probability", self.jpeg_probability, 1.0),
            ("flicker_std", f64::from(self.flicker_std), 0.5),
            ("camera_roll_deg", f64::from(self.camera_roll_deg), 45.0),
            ("camera_zoom", f64::from(self.camera_zoom), 0.5),
        ];
        for (name, v, max) in scalars {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(SimError::range(name, format!("{v} (allowed 0..={max})"), "a finite value within the allowed bounds"));
            }
        }
        if !(self.camera_shift.is_finite() && (0.0..=240.0).contains(&self.camera_shift)) {
            return Err(SimError::range("camera_shift", self.camera_shift, "0..=240 camera px"));
        }
        if self.distractors.0 > self.distractors.1 || self.distractors.1 > 32 {
            return Err(SimError::range("distractors", format!("{:?}", self.distractors), "an ordered range within 0..=32"));
        }
        Ok(())
    }

    /// Draws one episode's randomisation from `rng`.
    pub fn draw_episode(&self, rng: &mut SimRng, may_use_procedural: bool) -> EpisodeRandomization {
        let u = |rng: &mut SimRng, (lo, hi): (f32, f32)| rng.uniform(f64::from(lo), f64::from(hi)) as f32;
        let sym = |rng: &mut SimRng, m: f32| rng.uniform(-f64::from(m), f64::from(m)) as f32;
        // fixed draw order: adding a field at the end keeps older draws unchanged
        let procedural = rng.unit() < self.procedural_mix;
        let lab_noise_std = u(rng, self.lab_noise_std);
        let brightness = u(rng, self.brightness);
        let contrast = u(rng, self.contrast);
        let t = u(rng, self.colour_temperature);
        let g = u(rng, self.tint);
        let sensor_noise_std = u(rng, self.sensor_noise_std);
        let camera = CameraJitter {
            shift_x: sym(rng, self.camera_shift),
            shift_y: sym(rng, self.camera_shift),
            roll_deg: sym(rng, self.camera_roll_deg),
            zoom: 1.0 + sym(rng, self.camera_zoom),
        };
        let blurred = rng.unit() < self.blur_probability;
        let blur = u(rng, self.blur_sigma);
        let jpeg = rng.unit() < self.jpeg_probability;
        let (q0, q1) = self.jpeg_quality;
        let quality = q0 + rng.below(usize::from(q1 - q0) + 1) as u8;
        let (d0, d1) = self.distractors;
        let n = d0 + rng.below((d1 - d0) as usize + 1) as u32;
        let distractors = (0..n).map(|_| draw_distractor(rng)).collect();
        EpisodeRandomization {
            procedural: procedural && may_use_procedural,
            lab_noise_std,
            base: ImageEffects {
                camera,
                contrast,
                gain: [brightness * (1.0 + t), brightness * (1.0 + g), brightness * (1.0 - t)],
                blur_sigma: if blurred { blur } else { 0.0 },
                noise_std: sensor_noise_std,
                jpeg_quality: jpeg.then_some(quality),
            },
            flicker_std: self.flicker_std,
            distractors,
        }
    }

    /// (what, range, drawn per) rows for documentation.
    pub fn table(&self) -> Vec<(String, String, &'static str)> {
        let r = |(lo, hi): (f32, f32)| format!("U[{lo}, {hi}]");
        vec![
            ("look".into(), format!("procedural with probability {}, else the dataset's look (--assets)", self.procedural_mix), "episode"),
            ("luminosity noise (robotics-rl-srl renderEnvLuminosityNoise): each LAB channel × N(1, σ)".into(), format!("σ ~ {}", r(self.lab_noise_std)), "episode (noise per frame)"),
            ("brightness gain".into(), r(self.brightness), "episode"),
            ("brightness flicker".into(), format!("× N(1, {})", self.flicker_std), "frame"),
            ("contrast about grey 128".into(), r(self.contrast), "episode"),
            ("colour temperature t: R × (1 + t), B × (1 − t)".into(), r(self.colour_temperature), "episode"),
            ("green tint g: G × (1 + g)".into(), r(self.tint), "episode"),
            ("sensor noise (grey levels per output pixel)".into(), format!("σ ~ {}", r(self.sensor_noise_std)), "episode (noise per frame)"),
            ("camera shift x and y (camera px; 1 px = 5.7 mm on the floor)".into(), format!("U[−{0}, {0}] each", self.camera_shift), "episode"),
            ("camera roll (degrees)".into(), format!("U[−{0}, {0}]", self.camera_roll_deg), "episode"),
            ("focal length (intrinsics)".into(), format!("× U[{}, {}]", 1.0 - self.camera_zoom, 1.0 + self.camera_zoom), "episode"),
            ("defocus blur σ (camera px)".into(), format!("{} with probability {}, else sharp", r(self.blur_sigma), self.blur_probability), "episode"),
            ("JPEG round trip quality".into(), format!("U{{{}..{}}} with probability {}, else none", self.jpeg_quality.0, self.jpeg_quality.1, self.jpeg_probability), "episode (each frame re-encoded)"),
            ("distractors on the floor (tape, cables, sheets, stains, shadows; no marker colours)".into(), format!("U{{{}..{}}} per episode", self.distractors.0, self.distractors.1), "episode"),
        ]
    }

    /// [`Randomization::table`] as a markdown table.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from("| randomisation | range | drawn per |\n|---|---|---|\n");
        for (what, range, per) in self.table() {
            s.push_str(&format!("| {what} | {range} | {per} |\n"));
        }
        s
    }

    /// The ranges as JSON (stored in `dataset_config.json`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "procedural_mix": self.procedural_mix,
            "lab_noise_std": [self.lab_noise_std.0, self.lab_noise_std.1],
            "brightness": [self.brightness.0, self.brightness.1],
            "flicker_std": self.flicker_std,
            "contrast": [self.contrast.0, self.contrast.1],
            "colour_temperature": [self.colour_temperature.0, self.colour_temperature.1],
            "tint": [self.tint.0, self.tint.1],
            "sensor_noise_std": [self.sensor_noise_std.0, self.sensor_noise_std.1],
            "camera_shift_px": self.camera_shift,
            "camera_roll_deg": self.camera_roll_deg,
            "camera_zoom": self.camera_zoom,
            "blur_probability": self.blur_probability,
            "blur_sigma_px": [self.blur_sigma.0, self.blur_sigma.1],
            "jpeg_probability": self.jpeg_probability,
            "jpeg_quality": [self.jpeg_quality.0, self.jpeg_quality.1],
            "distractors": [self.distractors.0, self.distractors.1],
        })
    }
}

/// One episode's draw.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRandomization {
    /// Render this episode in the procedural look.
    pub procedural: bool,
    /// σ of the LAB luminosity noise.
    pub lab_noise_std: f32,
    /// The episode's camera effects before the per-frame flicker.
    pub base: ImageEffects,
    /// σ of the per-frame brightness flicker.
    pub flicker_std: f32,
    /// What lies on the floor.
    pub distractors: Vec<Distractor>,
}

impl EpisodeRandomization {
    /// The effects of the next frame (the episode's, with a fresh flicker).
    pub fn frame_effects(&self, rng: &mut SimRng) -> ImageEffects {
        let f = (1.0 + rng.normal_f32() * self.flicker_std).clamp(0.5, 1.5);
        ImageEffects {
            gain: self.base.gain.map(|g| g * f),
            ..self.base
        }
    }
}

/// Neutral floor clutter: no red, blue or yellow, which are the task markers' colours.
fn draw_distractor(rng: &mut SimRng) -> Distractor {
    const PALETTE: [[f32; 3]; 8] = [
        [235.0, 235.0, 230.0], // paper
        [30.0, 30.0, 32.0],    // black cable / tape
        [110.0, 110.0, 112.0], // grey tape
        [175.0, 175.0, 170.0], // light grey
        [120.0, 90.0, 62.0],   // cardboard
        [70.0, 115.0, 72.0],   // green
        [150.0, 128.0, 105.0], // wood
        [60.0, 60.0, 70.0],    // dark grey
    ];
    let centre = Point2::new(rng.uniform(-1.1, 1.1), rng.uniform(-1.1, 1.1));
    let angle = rng.uniform(0.0, std::f64::consts::PI);
    let colour = PALETTE[rng.below(PALETTE.len())];
    match rng.below(4) {
        // tape or cable: long and thin
        0 => Distractor {
            shape: DistractorShape::Rectangle,
            centre,
            half_length: rng.uniform(0.05, 0.3),
            half_width: rng.uniform(0.006, 0.02),
            angle,
            paint: Paint::Colour(colour),
            opacity: 1.0,
        },
        // sheet / box lid
        1 => Distractor {
            shape: DistractorShape::Rectangle,
            centre,
            half_length: rng.uniform(0.04, 0.15),
            half_width: rng.uniform(0.03, 0.11),
            angle,
            paint: Paint::Colour(colour),
            opacity: 1.0,
        },
        // stain
        2 => Distractor {
            shape: DistractorShape::Ellipse,
            centre,
            half_length: rng.uniform(0.02, 0.08),
            half_width: rng.uniform(0.02, 0.08),
            angle,
            paint: Paint::Colour(colour),
            opacity: rng.uniform(0.3, 0.8) as f32,
        },
        // shadow
        _ => Distractor {
            shape: DistractorShape::Ellipse,
            centre,
            half_length: rng.uniform(0.1, 0.4),
            half_width: rng.uniform(0.05, 0.25),
            angle,
            paint: Paint::Shadow(rng.uniform(0.55, 0.85) as f32),
            opacity: rng.uniform(0.5, 0.9) as f32,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_is_valid_and_draws_within_its_ranges() {
        let r = Randomization::STANDARD;
        r.validate().unwrap();
        let mut rng = SimRng::from_seed(5);
        let mut procedural = 0;
        let mut jpeg = 0;
        for _ in 0..2000 {
            let e = r.draw_episode(&mut rng, true);
            e.base.validate().unwrap();
            procedural += usize::from(e.procedural);
            jpeg += usize::from(e.base.jpeg_quality.is_some());
            assert!((0.03..=0.10).contains(&e.lab_noise_std));
            assert!(e.base.camera.shift_x.abs() <= 6.0 && e.base.camera.roll_deg.abs() <= 1.0);
            assert!((0.0..=6.0).contains(&e.base.noise_std));
            assert!(e.distractors.len() <= 4);
            for d in &e.distractors {
                d.validate().unwrap();
            }
            if let Some(q) = e.base.jpeg_quality {
                assert!((30..=90).contains(&q));
            }
            let f = e.frame_effects(&mut rng);
            f.validate().unwrap();
        }
        // 2000 Bernoulli(0.25) / (0.5): 4 σ bounds
        assert!((420..=580).contains(&procedural), "procedural {procedural}");
        assert!((910..=1090).contains(&jpeg), "jpeg {jpeg}");
        let e = r.draw_episode(&mut SimRng::from_seed(5), false);
        assert!(!e.procedural);
    }

    #[test]
    fn draws_are_seeded() {
        let r = Randomization::STANDARD;
        let a = r.draw_episode(&mut SimRng::from_seed(9), true);
        let b = r.draw_episode(&mut SimRng::from_seed(9), true);
        let c = r.draw_episode(&mut SimRng::from_seed(10), true);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn bad_ranges_are_typed_errors() {
        for bad in [
            Randomization { brightness: (1.3, 0.7), ..Randomization::STANDARD },
            Randomization { procedural_mix: 1.5, ..Randomization::STANDARD },
            Randomization { lab_noise_std: (0.0, f32::NAN), ..Randomization::STANDARD },
            Randomization { distractors: (5, 2), ..Randomization::STANDARD },
            Randomization { jpeg_quality: (0, 90), ..Randomization::STANDARD },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
