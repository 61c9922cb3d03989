//! Held-out camera perturbations for the robustness evaluation: darker light, stronger
//! sensor noise, a shifted camera and a rolled camera, each at three levels that lie
//! outside what domain randomisation ([`Randomization::STANDARD`]) ever samples, so the
//! evaluation measures generalisation rather than recall. The unit tests check that.
//!
//! [`Randomization::STANDARD`]: crate::randomize::Randomization::STANDARD
use crate::error::{SimError, SimResult};
use crate::render::{CameraJitter, ImageEffects};

/// What is perturbed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PerturbationKind {
    /// Brightness gain below the training range (the level is the gain).
    Brightness,
    /// Sensor noise above the training range (the level is σ in grey levels).
    SensorNoise,
    /// Camera shifted to the right (the level is the shift in camera px).
    CameraShift,
    /// Camera rolled counter-clockwise (the level is the angle in degrees).
    CameraRoll,
}

impl PerturbationKind {
    /// All kinds, in table order.
    pub const ALL: [PerturbationKind; 4] = [
        PerturbationKind::Brightness,
        PerturbationKind::SensorNoise,
        PerturbationKind::CameraShift,
        PerturbationKind::CameraRoll,
    ];

    /// Name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            PerturbationKind::Brightness => "brightness",
            PerturbationKind::SensorNoise => "noise",
            PerturbationKind::CameraShift => "shift",
            PerturbationKind::CameraRoll => "roll",
        }
    }

    /// Unit of the level, for tables and axes.
    pub fn unit(self) -> &'static str {
        match self {
            PerturbationKind::Brightness => "× gain",
            PerturbationKind::SensorNoise => "σ grey levels",
            PerturbationKind::CameraShift => "camera px",
            PerturbationKind::CameraRoll => "degrees",
        }
    }

    /// The three held-out levels (mild, middle, strong).
    pub fn levels(self) -> [f32; 3] {
        match self {
            PerturbationKind::Brightness => [0.6, 0.5, 0.4],
            PerturbationKind::SensorNoise => [9.0, 12.0, 18.0],
            PerturbationKind::CameraShift => [12.0, 24.0, 36.0],
            PerturbationKind::CameraRoll => [2.0, 4.0, 6.0],
        }
    }

    /// The level where nothing is perturbed (the x-axis origin of the plots).
    pub fn identity(self) -> f32 {
        match self {
            PerturbationKind::Brightness => 1.0,
            _ => 0.0,
        }
    }
}

impl std::str::FromStr for PerturbationKind {
    type Err = SimError;
    fn from_str(s: &str) -> SimResult<Self> {
        PerturbationKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| SimError::range("perturbation", s, "brightness, noise, shift or roll"))
    }
}

/// One perturbation at one level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// What.
    pub kind: PerturbationKind,
    /// How much (unit: [`PerturbationKind::unit`]).
    pub level: f32,
}

impl Perturbation {
    /// The twelve held-out perturbations (four kinds × three levels).
    pub fn held_out() -> Vec<Perturbation> {
        PerturbationKind::ALL
            .iter()
            .flat_map(|&kind| kind.levels().map(|level| Perturbation { kind, level }))
            .collect()
    }

    /// `kind=level`, e.g. `shift=24`.
    pub fn label(&self) -> String {
        format!("{}={}", self.kind.name(), self.level)
    }

    /// The camera effects of this perturbation (everything else as calibrated).
    pub fn effects(&self) -> ImageEffects {
        let l = self.level;
        match self.kind {
            PerturbationKind::Brightness => ImageEffects { gain: [l; 3], ..ImageEffects::NONE },
            PerturbationKind::SensorNoise => ImageEffects { noise_std: l, ..ImageEffects::NONE },
            PerturbationKind::CameraShift => ImageEffects {
                camera: CameraJitter { shift_x: l, ..CameraJitter::NONE },
                ..ImageEffects::NONE
            },
            PerturbationKind::CameraRoll => ImageEffects {
                camera: CameraJitter { roll_deg: l, ..CameraJitter::NONE },
                ..ImageEffects::NONE
            },
        }
    }
}

impl std::str::FromStr for Perturbation {
    type Err = SimError;
    /// `kind=level`, e.g. `brightness=0.5`.
    fn from_str(s: &str) -> SimResult<Self> {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| SimError::range("perturbation", s, "KIND=LEVEL, e.g. brightness=0.5 or shift=24"))?;
        let kind: PerturbationKind = k.trim().parse()?;
        let level: f32 = v
            .trim()
            .parse()
            .map_err(|_| SimError::range("perturbation level", v, "a number"))?;
        let p = Perturbation { kind, level };
        p.effects().validate()?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::randomize::Randomization;

    #[test]
    fn every_level_lies_outside_the_training_ranges() {
        let r = Randomization::STANDARD;
        for p in Perturbation::held_out() {
            p.effects().validate().unwrap();
            let l = p.level;
            let outside = match p.kind {
                // darkest trained episode: lowest brightness, lowest flicker (3 σ), and
                // no channel gain pushes it lower than the warmest white balance
                PerturbationKind::Brightness => {
                    let darkest = r.brightness.0 * (1.0 + r.colour_temperature.0.min(r.tint.0)) * (1.0 - 3.0 * r.flicker_std);
                    l < darkest
                }
                PerturbationKind::SensorNoise => l > r.sensor_noise_std.1,
                // a trained shift is at most camera_shift on each axis
                PerturbationKind::CameraShift => l > r.camera_shift * std::f32::consts::SQRT_2,
                PerturbationKind::CameraRoll => l > r.camera_roll_deg,
            };
            assert!(outside, "{} is inside the training range", p.label());
        }
        assert_eq!(Perturbation::held_out().len(), 12);
    }

    #[test]
    fn labels_round_trip_and_bad_ones_are_refused() {
        for p in Perturbation::held_out() {
            assert_eq!(p.label().parse::<Perturbation>().unwrap(), p);
        }
        for bad in ["blur=2", "shift", "noise=x", "roll=400", "brightness=-1"] {
            assert!(bad.parse::<Perturbation>().is_err(), "{bad}");
        }
    }
}
