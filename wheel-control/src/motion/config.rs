//! Tuning of the motion controller (serde, so the firmware reads it from TOML).

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::limits::SlewLimits;

/// Speed, acceleration and step-mode settings. Every field has a default, so a TOML table
/// may name only what it changes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionConfig {
    /// Bound on the robot's linear speed |(vx, vy)|, m/s.
    pub max_speed_mps: f32,
    /// Bound on |Δ(vx, vy)| per second (body frame), m/s².
    pub max_linear_accel_mps2: f32,
    /// Bound on |ω|, rad/s.
    pub max_omega_radps: f32,
    /// Bound on |Δω| per second, rad/s².
    pub max_angular_accel_radps2: f32,
    /// Per-wheel bound on the motor velocity sent to the controllers, rev/s.
    pub max_motor_rev_s: f32,
    /// Step mode: speed per metre of remaining error near the target, 1/s. The commanded speed
    /// is `min(max_speed, √(2·a·0.8·d), position_gain·d)`; keep `position_gain·dt < 1`.
    pub position_gain: f32,
    /// Keep the heading at [`MotionConfig::heading_rad`] (robotics-rl-srl: always north).
    pub hold_heading: bool,
    /// Heading to hold, rad (0 = north = body front along ground +x).
    pub heading_rad: f32,
    /// Yaw-rate per radian of heading error, 1/s.
    pub heading_gain: f32,
    /// A step is done when the remaining distance is at most this, m.
    pub position_tolerance_m: f32,
    /// A step not done after this long is abandoned (`StepTimedOut`), s.
    pub step_timeout_s: f32,
    /// A step whose remaining distance has not shrunk by `stall_min_progress_m` for this long
    /// is abandoned (`StepStalled`), s.
    pub stall_window_s: f32,
    /// See `stall_window_s`, m.
    pub stall_min_progress_m: f32,
    /// Refuse steps whose target is outside [`MotionConfig::arena`] (robotics-rl-srl's bump).
    pub enforce_arena: bool,
    /// The box the robot centre must stay in (strictly inside), ground frame.
    pub arena: ArenaBounds,
}

/// An axis-aligned box in the ground frame, m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArenaBounds {
    /// Lower x bound, m.
    pub min_x: f32,
    /// Upper x bound, m.
    pub max_x: f32,
    /// Lower y bound, m.
    pub min_y: f32,
    /// Upper y bound, m.
    pub max_y: f32,
}

impl ArenaBounds {
    /// robotics-rl-srl's `MIN_X..MAX_X`, `MIN_Y..MAX_Y`: ±0.85 m.
    pub const RL_SRL: Self = Self {
        min_x: -0.85,
        max_x: 0.85,
        min_y: -0.85,
        max_y: 0.85,
    };

    /// `(x, y)` strictly inside, as robotics-rl-srl tests it (`MIN_X < x < MAX_X`).
    pub fn contains(&self, x: f32, y: f32) -> bool {
        self.min_x < x && x < self.max_x && self.min_y < y && y < self.max_y
    }
}

impl Default for ArenaBounds {
    fn default() -> Self {
        Self::RL_SRL
    }
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.25,
            max_linear_accel_mps2: 1.0,
            max_omega_radps: 1.5,
            max_angular_accel_radps2: 6.0,
            max_motor_rev_s: 5.0,
            position_gain: 8.0,
            hold_heading: true,
            heading_rad: 0.0,
            heading_gain: 3.0,
            position_tolerance_m: 0.001,
            step_timeout_s: 2.0,
            stall_window_s: 0.5,
            stall_min_progress_m: 0.0005,
            enforce_arena: true,
            arena: ArenaBounds::RL_SRL,
        }
    }
}

/// A [`MotionConfig`] field that is out of range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConfigError {
    /// The field name as in TOML.
    pub field: &'static str,
    /// Its value.
    pub value: f32,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "motion config {} = {} is out of range: it must be finite and > 0 \
             (for the arena: max - min)",
            self.field, self.value
        )
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}

impl MotionConfig {
    /// Every numeric field must be finite and > 0 (`heading_rad`: finite).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("max_speed_mps", self.max_speed_mps),
            ("max_linear_accel_mps2", self.max_linear_accel_mps2),
            ("max_omega_radps", self.max_omega_radps),
            ("max_angular_accel_radps2", self.max_angular_accel_radps2),
            ("max_motor_rev_s", self.max_motor_rev_s),
            ("position_gain", self.position_gain),
            ("heading_gain", self.heading_gain),
            ("position_tolerance_m", self.position_tolerance_m),
            ("step_timeout_s", self.step_timeout_s),
            ("stall_window_s", self.stall_window_s),
            ("stall_min_progress_m", self.stall_min_progress_m),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError { field, value });
            }
        }
        let a = &self.arena;
        let finite = [a.min_x, a.max_x, a.min_y, a.max_y]
            .iter()
            .all(|v| v.is_finite());
        if !finite || a.min_x >= a.max_x {
            return Err(ConfigError {
                field: "arena.min_x/max_x",
                value: a.max_x - a.min_x,
            });
        }
        if a.min_y >= a.max_y {
            return Err(ConfigError {
                field: "arena.min_y/max_y",
                value: a.max_y - a.min_y,
            });
        }
        if !self.heading_rad.is_finite() {
            return Err(ConfigError {
                field: "heading_rad",
                value: self.heading_rad,
            });
        }
        Ok(())
    }

    /// The slew bounds of this configuration.
    pub fn slew_limits(&self) -> SlewLimits {
        SlewLimits {
            max_linear_accel: self.max_linear_accel_mps2,
            max_angular_accel: self.max_angular_accel_radps2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_fields_named() {
        assert_eq!(MotionConfig::default().validate(), Ok(()));
        let c = MotionConfig {
            max_speed_mps: -1.0,
            ..MotionConfig::default()
        };
        assert_eq!(
            c.validate(),
            Err(ConfigError {
                field: "max_speed_mps",
                value: -1.0
            })
        );
        let c = MotionConfig {
            step_timeout_s: f32::INFINITY,
            ..MotionConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "step_timeout_s");
        let mut c = MotionConfig::default();
        c.arena.min_y = 1.0;
        assert_eq!(c.validate().unwrap_err().field, "arena.min_y/max_y");
        assert!(ArenaBounds::RL_SRL.contains(0.84, -0.84));
        assert!(!ArenaBounds::RL_SRL.contains(0.85, 0.0));
        let c = MotionConfig {
            heading_rad: f32::NAN,
            ..MotionConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "heading_rad");
    }
}
