//! Wheel and body limits applied to every setpoint before it reaches the bus.
//!
//! * [`desaturate`]: per-wheel speed clamp with *proportional* desaturation. Clamping each
//!   wheel on its own would change the direction the robot drives in (an omni robot's motion is
//!   the combination of all three wheels); scaling the whole vector so the fastest wheel sits
//!   exactly at the limit keeps the direction and only slows the robot down. Because the
//!   kinematics are linear, the same scale applied to the body velocity gives the same result.
//! * [`slew_limit`] / [`SlewLimiter`]: bounds the change of the body velocity per tick to
//!   `max_linear_accel·dt` (Euclidean norm of the (vx, vy) change, direction of the change kept)
//!   and `max_angular_accel·dt`, so a new action never jerks the wheels.
//!
//! Non-finite inputs are rejected with [`LimitError`]; the limit functions never produce a
//! NaN. The motion controller turns such an error into a zero setpoint plus a flag (see
//! [`crate::motion`]).

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::kinematics::{BodyVelocity, MotorVelocities};

/// Why a limit could not be applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LimitError {
    /// An input velocity component is NaN or infinite.
    NonFiniteInput,
    /// A limit parameter (name given) is NaN, infinite or not > 0.
    BadLimit(&'static str),
    /// `dt` is NaN, infinite or negative.
    BadDt(f32),
}

impl fmt::Display for LimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteInput => {
                f.write_str("velocity setpoint is NaN or infinite; it was rejected (send zero)")
            }
            Self::BadLimit(name) => write!(f, "limit {name} must be a finite number > 0"),
            Self::BadDt(dt) => write!(f, "dt = {dt} s must be finite and >= 0"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LimitError {}

/// The result of [`desaturate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Desaturated {
    /// The scaled motor velocities; every |value| ≤ the limit.
    pub motor: MotorVelocities,
    /// The factor applied, in (0, 1]; 1 when no wheel was over the limit.
    pub scale: f32,
}

/// Scale `m` so that its largest |component| is at most `max_rev_s` (motor rev/s).
pub fn desaturate(m: MotorVelocities, max_rev_s: f32) -> Result<Desaturated, LimitError> {
    if !(max_rev_s.is_finite() && max_rev_s > 0.0) {
        return Err(LimitError::BadLimit("max_motor_rev_s"));
    }
    if !m.is_finite() {
        return Err(LimitError::NonFiniteInput);
    }
    let peak = m.max_abs();
    if peak <= max_rev_s {
        return Ok(Desaturated {
            motor: m,
            scale: 1.0,
        });
    }
    let scale = max_rev_s / peak;
    let mut out = MotorVelocities(m.0.map(|v| v * scale));
    // Rounding may leave the peak one ulp above the limit; clamp that ulp away (the direction
    // changes by at most one ulp).
    for v in &mut out.0 {
        *v = v.clamp(-max_rev_s, max_rev_s);
    }
    Ok(Desaturated { motor: out, scale })
}

/// Acceleration bounds of the body velocity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlewLimits {
    /// Bound on |Δ(vx, vy)| per second, m/s².
    pub max_linear_accel: f32,
    /// Bound on |Δω| per second, rad/s².
    pub max_angular_accel: f32,
}

impl SlewLimits {
    /// Check that both bounds are finite and > 0.
    pub fn validate(&self) -> Result<(), LimitError> {
        if !(self.max_linear_accel.is_finite() && self.max_linear_accel > 0.0) {
            return Err(LimitError::BadLimit("max_linear_accel"));
        }
        if !(self.max_angular_accel.is_finite() && self.max_angular_accel > 0.0) {
            return Err(LimitError::BadLimit("max_angular_accel"));
        }
        Ok(())
    }
}

/// Move from `prev` toward `target` by at most the slew bounds over `dt` seconds.
///
/// The linear part moves along the straight line from `prev` to `target` (so the result is
/// always between them and never faster than the faster of the two), the angular part
/// independently.
pub fn slew_limit(
    prev: BodyVelocity,
    target: BodyVelocity,
    limits: &SlewLimits,
    dt: f32,
) -> Result<BodyVelocity, LimitError> {
    limits.validate()?;
    if !(dt.is_finite() && dt >= 0.0) {
        return Err(LimitError::BadDt(dt));
    }
    if !prev.is_finite() || !target.is_finite() {
        return Err(LimitError::NonFiniteInput);
    }
    let (dvx, dvy) = (target.vx - prev.vx, target.vy - prev.vy);
    let dv = libm::hypotf(dvx, dvy);
    let max_dv = limits.max_linear_accel * dt;
    let (vx, vy) = if dv <= max_dv {
        (target.vx, target.vy)
    } else {
        let k = max_dv / dv;
        (prev.vx + dvx * k, prev.vy + dvy * k)
    };
    let max_dw = limits.max_angular_accel * dt;
    let dw = target.omega - prev.omega;
    // Within reach: take the target exactly (prev + dw can differ from it by rounding).
    let omega = if libm::fabsf(dw) <= max_dw {
        target.omega
    } else {
        prev.omega + dw.clamp(-max_dw, max_dw)
    };
    Ok(BodyVelocity { vx, vy, omega })
}

/// [`slew_limit`] with the previous output remembered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlewLimiter {
    limits: SlewLimits,
    last: BodyVelocity,
}

impl SlewLimiter {
    /// Start at rest with the given bounds.
    pub fn new(limits: SlewLimits) -> Result<Self, LimitError> {
        limits.validate()?;
        Ok(Self {
            limits,
            last: BodyVelocity::ZERO,
        })
    }
    /// The bounds.
    pub fn limits(&self) -> &SlewLimits {
        &self.limits
    }
    /// The last output (what the wheels were last told).
    pub fn last(&self) -> BodyVelocity {
        self.last
    }
    /// Overwrite the remembered output (e.g. after desaturation lowered it, or after the
    /// supervisor forced zero).
    pub fn set_last(&mut self, v: BodyVelocity) {
        if v.is_finite() {
            self.last = v;
        }
    }
    /// Step toward `target`; on error the remembered output is unchanged.
    pub fn step(&mut self, target: BodyVelocity, dt: f32) -> Result<BodyVelocity, LimitError> {
        let v = slew_limit(self.last, target, &self.limits, dt)?;
        self.last = v;
        Ok(v)
    }
}

/// Scale a body velocity so that |(vx, vy)| ≤ `max_linear` and |ω| ≤ `max_angular`, keeping
/// its direction (one common factor). Non-finite input is rejected.
pub fn clamp_body_speed(
    v: BodyVelocity,
    max_linear: f32,
    max_angular: f32,
) -> Result<BodyVelocity, LimitError> {
    if !(max_linear.is_finite() && max_linear > 0.0) {
        return Err(LimitError::BadLimit("max_speed_mps"));
    }
    if !(max_angular.is_finite() && max_angular > 0.0) {
        return Err(LimitError::BadLimit("max_omega_radps"));
    }
    if !v.is_finite() {
        return Err(LimitError::NonFiniteInput);
    }
    let lin = v.linear_speed();
    let mut k = 1.0f32;
    if lin > max_linear {
        k = max_linear / lin;
    }
    let ang = libm::fabsf(v.omega);
    if ang * k > max_angular {
        k = max_angular / ang;
    }
    Ok(BodyVelocity {
        vx: v.vx * k,
        vy: v.vy * k,
        omega: v.omega * k,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn desaturation_scales_whole_vector() {
        let d = desaturate(MotorVelocities([4.0, -8.0, 2.0]), 5.0).unwrap();
        assert_eq!(d.scale, 0.625);
        assert_eq!(d.motor, MotorVelocities([2.5, -5.0, 1.25]));
        let d = desaturate(MotorVelocities([1.0, -2.0, 0.5]), 5.0).unwrap();
        assert_eq!(d.scale, 1.0);
        assert_eq!(d.motor, MotorVelocities([1.0, -2.0, 0.5]));
    }

    #[test]
    fn desaturation_rejects_bad_input() {
        assert_eq!(
            desaturate(MotorVelocities([f32::NAN, 0.0, 0.0]), 5.0),
            Err(LimitError::NonFiniteInput)
        );
        assert_eq!(
            desaturate(MotorVelocities::ZERO, 0.0),
            Err(LimitError::BadLimit("max_motor_rev_s"))
        );
        assert_eq!(
            desaturate(MotorVelocities::ZERO, f32::INFINITY),
            Err(LimitError::BadLimit("max_motor_rev_s"))
        );
    }

    #[test]
    fn slew_bounds_change_per_tick() {
        let lim = SlewLimits {
            max_linear_accel: 1.0,
            max_angular_accel: 2.0,
        };
        let mut s = SlewLimiter::new(lim).unwrap();
        let target = BodyVelocity::new(0.3, 0.4, 1.0); // |v| = 0.5
        let dt = 0.1;
        let v1 = s.step(target, dt).unwrap();
        assert!(
            (v1.vx - 0.06).abs() < 1e-6 && (v1.vy - 0.08).abs() < 1e-6,
            "{v1:?}"
        );
        assert!((v1.omega - 0.2).abs() < 1e-6);
        // Reaches the target after 5 ticks (0.5 m/s at 1 m/s², ω after 5 ticks of 0.2).
        let mut v = v1;
        for _ in 0..4 {
            v = s.step(target, dt).unwrap();
        }
        assert!(
            (v.vx - 0.3).abs() < 1e-5 && (v.vy - 0.4).abs() < 1e-5 && (v.omega - 1.0).abs() < 1e-5
        );
        // Non-finite target: error, state unchanged.
        assert_eq!(
            s.step(BodyVelocity::new(f32::NAN, 0.0, 0.0), dt),
            Err(LimitError::NonFiniteInput)
        );
        assert_eq!(s.last(), v);
        assert_eq!(s.step(target, -0.1), Err(LimitError::BadDt(-0.1)));
    }

    #[test]
    fn body_clamp_keeps_direction() {
        let v = clamp_body_speed(BodyVelocity::new(0.6, 0.8, 0.5), 0.25, 1.0).unwrap();
        assert!((v.linear_speed() - 0.25).abs() < 1e-6);
        assert!((v.vx / v.vy - 0.75).abs() < 1e-6);
        assert!((v.omega - 0.125).abs() < 1e-6);
        let v = clamp_body_speed(BodyVelocity::new(0.0, 0.1, -4.0), 0.25, 1.0).unwrap();
        assert!((v.omega + 1.0).abs() < 1e-6 && (v.vy - 0.025).abs() < 1e-6);
    }
}
