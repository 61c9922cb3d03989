//! Omni-wheel kinematics as fixed-size nalgebra matrices.
//!
//! Three speed spaces, each its own type so they cannot be mixed up:
//!
//! * [`BodyVelocity`] / [`GroundVelocity`]: `(vx, vy, ω)` in m/s and rad/s, in the robot's own
//!   frame or in the ground (arena) frame; [`BodyVelocity::to_ground`] and
//!   [`GroundVelocity::to_body`] rotate by the yaw.
//! * [`WheelSpeeds`]: wheel angular speeds in rad/s, positive = counter-clockwise tangent
//!   `(−sin θᵢ, cos θᵢ)`: `ωᵢ = (−sin θᵢ·vx + cos θᵢ·vy + L·ω)/r`.
//! * [`MotorVelocities`]: what the ODrive sees, motor rev/s = `signᵢ·G·ωᵢ/(2π)`, the unit of
//!   `Set_Input_Vel` and of `Get_Encoder_Estimates`' velocity.
//!
//! [`Kinematics`] builds the matrices once from a validated [`RobotGeometry`]; every conversion
//! afterwards is one 3×3 matrix–vector product, allocation-free and branch-free.

use core::f32::consts::TAU;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::{GeometryError, NUM_WHEELS, RobotGeometry};

/// Rotate the planar vector `(x, y)` counter-clockwise by `angle` radians.
#[inline]
pub fn rotate(angle: f32, x: f32, y: f32) -> (f32, f32) {
    let (s, c) = (libm::sinf(angle), libm::cosf(angle));
    (c * x - s * y, s * x + c * y)
}

/// Velocity in the robot's body frame: `vx` forward (front), `vy` to the left, `omega`
/// counter-clockwise seen from above. m/s, m/s, rad/s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BodyVelocity {
    /// Forward speed, m/s.
    pub vx: f32,
    /// Leftward speed, m/s.
    pub vy: f32,
    /// Yaw rate (counter-clockwise), rad/s.
    pub omega: f32,
}

/// Velocity in the ground (arena) frame of robotics-rl-srl: `vx` along ground +x, `vy` along
/// ground +y, `omega` counter-clockwise. m/s, m/s, rad/s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundVelocity {
    /// Speed along ground +x, m/s.
    pub vx: f32,
    /// Speed along ground +y, m/s.
    pub vy: f32,
    /// Yaw rate (counter-clockwise), rad/s.
    pub omega: f32,
}

impl BodyVelocity {
    /// Standing still.
    pub const ZERO: Self = Self {
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
    };

    /// Build from components.
    pub const fn new(vx: f32, vy: f32, omega: f32) -> Self {
        Self { vx, vy, omega }
    }
    /// All three components are finite.
    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.omega.is_finite()
    }
    /// Linear speed `√(vx² + vy²)`, m/s.
    pub fn linear_speed(&self) -> f32 {
        libm::hypotf(self.vx, self.vy)
    }
    /// The same motion seen in the ground frame of a robot with heading `yaw` (rad).
    pub fn to_ground(self, yaw: f32) -> GroundVelocity {
        let (vx, vy) = rotate(yaw, self.vx, self.vy);
        GroundVelocity {
            vx,
            vy,
            omega: self.omega,
        }
    }
    /// As an nalgebra column vector `(vx, vy, ω)`.
    pub fn to_vector(self) -> Vector3<f32> {
        Vector3::new(self.vx, self.vy, self.omega)
    }
    /// From an nalgebra column vector `(vx, vy, ω)`.
    pub fn from_vector(v: Vector3<f32>) -> Self {
        Self {
            vx: v.x,
            vy: v.y,
            omega: v.z,
        }
    }
}

impl GroundVelocity {
    /// Standing still.
    pub const ZERO: Self = Self {
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
    };

    /// Build from components.
    pub const fn new(vx: f32, vy: f32, omega: f32) -> Self {
        Self { vx, vy, omega }
    }
    /// All three components are finite.
    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.omega.is_finite()
    }
    /// Linear speed `√(vx² + vy²)`, m/s.
    pub fn linear_speed(&self) -> f32 {
        libm::hypotf(self.vx, self.vy)
    }
    /// The same motion in the body frame of a robot with heading `yaw` (rad).
    pub fn to_body(self, yaw: f32) -> BodyVelocity {
        let (vx, vy) = rotate(-yaw, self.vx, self.vy);
        BodyVelocity {
            vx,
            vy,
            omega: self.omega,
        }
    }
}

/// Wheel angular speeds, rad/s, in wheel order; positive = counter-clockwise tangent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelSpeeds(pub [f32; NUM_WHEELS]);

/// Motor velocities, rev/s, in wheel order: the `Set_Input_Vel` / encoder-estimate unit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorVelocities(pub [f32; NUM_WHEELS]);

impl MotorVelocities {
    /// All zero.
    pub const ZERO: Self = Self([0.0; NUM_WHEELS]);
    /// All three are finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }
    /// Largest |value|.
    pub fn max_abs(&self) -> f32 {
        self.0.iter().fold(0.0f32, |m, v| m.max(libm::fabsf(*v)))
    }
}

/// The kinematic matrices of one robot, built once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematics {
    geometry: RobotGeometry,
    /// body (vx, vy, ω) → wheel rad/s.
    body_to_wheel: Matrix3<f32>,
    /// wheel rad/s → body (vx, vy, ω): the exact inverse of `body_to_wheel`.
    wheel_to_body: Matrix3<f32>,
    /// motor rev/s per wheel rad/s: `signᵢ·G/(2π)`.
    motor_per_wheel: [f32; NUM_WHEELS],
}

impl Kinematics {
    /// Validate `geometry` and build its matrices.
    pub fn new(geometry: &RobotGeometry) -> Result<Self, GeometryError> {
        geometry.validate()?;
        let r = geometry.wheel_radius_m;
        let l = geometry.wheel_distance_m;
        let row = |i: usize| {
            let th = geometry.wheels[i].angle_rad;
            [-libm::sinf(th) / r, libm::cosf(th) / r, l / r]
        };
        let (a, b, c) = (row(0), row(1), row(2));
        let body_to_wheel = Matrix3::new(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]);
        // validate() bounded the determinant away from zero, so the inverse exists; the
        // fallback keeps this panic-free should rounding ever disagree.
        let normalised_det = geometry.normalised_det();
        let wheel_to_body = body_to_wheel
            .try_inverse()
            .ok_or(GeometryError::Degenerate { normalised_det })?;
        let g = geometry.gear_ratio;
        let motor_per_wheel =
            core::array::from_fn(|i| f32::from(geometry.wheels[i].sign) * g / TAU);
        Ok(Self {
            geometry: *geometry,
            body_to_wheel,
            wheel_to_body,
            motor_per_wheel,
        })
    }

    /// The geometry these matrices were built from.
    pub fn geometry(&self) -> &RobotGeometry {
        &self.geometry
    }
    /// CAN node ids in wheel order.
    pub fn node_ids(&self) -> [u8; NUM_WHEELS] {
        self.geometry.node_ids()
    }
    /// The inverse-kinematics matrix (body → wheel rad/s).
    pub fn body_to_wheel_matrix(&self) -> &Matrix3<f32> {
        &self.body_to_wheel
    }
    /// The forward-kinematics matrix (wheel rad/s → body).
    pub fn wheel_to_body_matrix(&self) -> &Matrix3<f32> {
        &self.wheel_to_body
    }

    /// Inverse kinematics: wheel angular speeds that produce body velocity `v`.
    pub fn wheel_speeds(&self, v: BodyVelocity) -> WheelSpeeds {
        let w = self.body_to_wheel * v.to_vector();
        WheelSpeeds([w.x, w.y, w.z])
    }
    /// Forward kinematics: the body velocity that wheel speeds `w` produce.
    pub fn body_velocity(&self, w: WheelSpeeds) -> BodyVelocity {
        BodyVelocity::from_vector(self.wheel_to_body * Vector3::from(w.0))
    }
    /// Wheel rad/s → motor rev/s (`sign·G·ω/2π`).
    /// A zero comes out as +0.0 (never −0.0), so a standing wheel's CAN frame is all zeros.
    pub fn wheel_to_motor(&self, w: WheelSpeeds) -> MotorVelocities {
        MotorVelocities(core::array::from_fn(|i| {
            w.0[i] * self.motor_per_wheel[i] + 0.0
        }))
    }
    /// Motor rev/s → wheel rad/s (inverse of [`Self::wheel_to_motor`]).
    pub fn motor_to_wheel(&self, m: MotorVelocities) -> WheelSpeeds {
        WheelSpeeds(core::array::from_fn(|i| m.0[i] / self.motor_per_wheel[i]))
    }
    /// Body velocity → the three `Set_Input_Vel` values (rev/s, wheel order).
    pub fn motor_velocities(&self, v: BodyVelocity) -> MotorVelocities {
        self.wheel_to_motor(self.wheel_speeds(v))
    }
    /// Encoder velocity estimates (rev/s, wheel order) → body velocity.
    pub fn body_from_motor(&self, m: MotorVelocities) -> BodyVelocity {
        self.body_velocity(self.motor_to_wheel(m))
    }
    /// Motor-side rim speeds, m/s: `2π·r·(motor rev/s)/G` (= `signᵢ·r·ωᵢ`). For the
    /// robotics-rl-srl preset these are exactly that code's `left/front/right` wheel speeds.
    pub fn motor_rim_speeds(&self, m: MotorVelocities) -> [f32; NUM_WHEELS] {
        let k = TAU * self.geometry.wheel_radius_m / self.geometry.gear_ratio;
        core::array::from_fn(|i| m.0[i] * k)
    }
    /// Inverse of [`Self::motor_rim_speeds`]: rim speeds in m/s → motor rev/s.
    pub fn motor_from_rim_speeds(&self, rim_mps: [f32; NUM_WHEELS]) -> MotorVelocities {
        let k = self.geometry.gear_ratio / (TAU * self.geometry.wheel_radius_m);
        MotorVelocities(core::array::from_fn(|i| rim_mps[i] * k))
    }
}

/// robotics-rl-srl's own forward kinematics (`wheelSpeed2pos`), verbatim in formula:
/// wheel linear speeds (m/s) `left, front, right` → body velocity, with `l` = `OMNIROBOT_L`.
/// Kept as the reference the [`RobotGeometry::rl_srl_omnirobot`] preset is tested against.
pub fn rl_srl_forward_kinematics(left: f32, front: f32, right: f32, l: f32) -> BodyVelocity {
    let sqrt3 = libm::sqrtf(3.0);
    BodyVelocity {
        vx: left / sqrt3 - right / sqrt3,
        vy: -front / 1.5 + left / 3.0 + right / 3.0,
        omega: -front / (3.0 * l) - left / (3.0 * l) - right / (3.0 * l),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::OMNIROBOT_L;

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn preset_reproduces_rl_srl_formula() {
        let kin = Kinematics::new(&RobotGeometry::rl_srl_omnirobot()).unwrap();
        let cases: [[f32; 3]; 7] = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.2165, 0.0, -0.2165],
            [0.1, 0.2, 0.3],
            [-0.35, 0.12, 0.05],
            [0.5, -0.5, 0.25],
        ];
        for [l, f, r] in cases {
            let m = kin.motor_from_rim_speeds([l, f, r]);
            let got = kin.body_from_motor(m);
            let want = rl_srl_forward_kinematics(l, f, r, OMNIROBOT_L);
            assert!(close(got.vx, want.vx, 1e-6), "vx {got:?} vs {want:?}");
            assert!(close(got.vy, want.vy, 1e-6), "vy {got:?} vs {want:?}");
            assert!(
                close(got.omega, want.omega, 1e-5),
                "omega {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn preset_matrix_matches_rl_srl_coefficients() {
        // The FK matrix mapping rim speeds [l, f, r] to (vx, vy, ω): rows of the rl-srl formula.
        let kin = Kinematics::new(&RobotGeometry::rl_srl_omnirobot()).unwrap();
        let s3 = libm::sqrtf(3.0);
        let want = [
            [1.0 / s3, 0.0, -1.0 / s3],
            [1.0 / 3.0, -1.0 / 1.5, 1.0 / 3.0],
            [-1.0 / (3.0 * OMNIROBOT_L); 3],
        ];
        for j in 0..3 {
            let mut rim = [0.0; 3];
            rim[j] = 1.0;
            let v = kin.body_from_motor(kin.motor_from_rim_speeds(rim));
            assert!(close(v.vx, want[0][j], 1e-6));
            assert!(close(v.vy, want[1][j], 1e-6));
            assert!(close(v.omega, want[2][j], 1e-5));
        }
    }

    #[test]
    fn design_md_inverse_formula() {
        // ωᵢ = (−sin θᵢ·vx + cos θᵢ·vy + L·ω)/r for an arbitrary (valid) geometry.
        let mut g = RobotGeometry::rl_srl_omnirobot();
        g.wheels[0].angle_rad = 0.3;
        g.wheels[1].angle_rad = 2.0;
        g.wheels[2].angle_rad = 4.4;
        g.wheel_radius_m = 0.05;
        g.wheel_distance_m = 0.2;
        let kin = Kinematics::new(&g).unwrap();
        let v = BodyVelocity::new(0.3, -0.2, 0.7);
        let w = kin.wheel_speeds(v);
        for i in 0..3 {
            let th = g.wheels[i].angle_rad;
            let want = (-libm::sinf(th) * v.vx + libm::cosf(th) * v.vy + 0.2 * v.omega) / 0.05;
            assert!(close(w.0[i], want, 1e-5), "wheel {i}: {} vs {want}", w.0[i]);
        }
        let back = kin.body_velocity(w);
        assert!(close(back.vx, v.vx, 1e-5) && close(back.vy, v.vy, 1e-5));
        assert!(close(back.omega, v.omega, 1e-5));
    }

    #[test]
    fn motor_scaling_uses_sign_gear_and_two_pi() {
        let mut g = RobotGeometry::rl_srl_omnirobot();
        g.gear_ratio = 9.0;
        g.wheels[1].sign = 1;
        let kin = Kinematics::new(&g).unwrap();
        let m = kin.wheel_to_motor(WheelSpeeds([TAU, TAU, -TAU]));
        assert!(close(m.0[0], -9.0, 1e-5));
        assert!(close(m.0[1], 9.0, 1e-5));
        assert!(close(m.0[2], 9.0, 1e-5));
        let w = kin.motor_to_wheel(m);
        assert!(close(w.0[2], -TAU, 1e-5));
    }

    #[test]
    fn action_zero_at_quarter_metre_per_second() {
        // The worked example of docs/conventions.md: body vx = 0.25 m/s with the preset.
        let kin = Kinematics::new(&RobotGeometry::rl_srl_omnirobot()).unwrap();
        let m = kin.motor_velocities(BodyVelocity::new(0.25, 0.0, 0.0));
        let expect = 0.25 * libm::sqrtf(3.0) / 2.0 / (TAU * 0.03);
        assert!(close(m.0[0], expect, 1e-5), "{m:?}");
        assert!(close(m.0[1], 0.0, 1e-6), "{m:?}");
        assert!(close(m.0[2], -expect, 1e-5), "{m:?}");
        assert!(close(expect, 1.148_602, 1e-5));
    }

    #[test]
    fn yaw_rotation_matches_rl_srl() {
        // robotics-rl-srl: gx = lx·cos − ly·sin, gy = ly·cos + lx·sin.
        let yaw = 0.7f32;
        let b = BodyVelocity::new(0.2, -0.1, 0.3);
        let g = b.to_ground(yaw);
        let (s, c) = (libm::sinf(yaw), libm::cosf(yaw));
        assert!(close(g.vx, 0.2 * c + 0.1 * s, 1e-6));
        assert!(close(g.vy, -0.1 * c + 0.2 * s, 1e-6));
        let back = g.to_body(yaw);
        assert!(close(back.vx, b.vx, 1e-6) && close(back.vy, b.vy, 1e-6));
        assert_eq!(back.omega, b.omega);
    }
}
