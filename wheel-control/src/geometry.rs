//! Robot geometry as plain data.
//!
//! The geometry is read by the firmware from a TOML file (hence `serde`) and validated once at
//! start-up; everything downstream ([`crate::kinematics::Kinematics`]) is built from a
//! [`RobotGeometry`] that passed [`RobotGeometry::validate`], so the hot path never re-checks it.
//!
//! Conventions (see `docs/conventions.md`): wheel `i` sits at angle `θᵢ` (radians,
//! counter-clockwise from the body +x axis = the robot's front) at distance `L` from the centre;
//! its positive rolling direction is the counter-clockwise tangent `t = (−sin θᵢ, cos θᵢ)`.
//! The motor may be mounted so that its positive turn drives the wheel the other way: that is
//! the mounting `sign` (±1). `gear_ratio` is motor turns per wheel turn.

use core::f32::consts::PI;
use core::fmt;

use serde::{Deserialize, Serialize};

/// Number of wheels of the omni robot (the kinematics are 3×3 fixed-size matrices).
pub const NUM_WHEELS: usize = 3;

/// `OMNIROBOT_L` of robotics-rl-srl (`real_robots/constants.py`): wheel distance from the centre, m.
pub const OMNIROBOT_L: f32 = 0.12;

/// Default wheel radius, m (a typical 60 mm omni wheel; robotics-rl-srl does not publish one).
pub const DEFAULT_WHEEL_RADIUS_M: f32 = 0.03;

/// Default gear ratio (motor turns per wheel turn): direct drive.
pub const DEFAULT_GEAR_RATIO: f32 = 1.0;

/// Highest motor-controller node id a wheel may use. DESIGN.md reserves nodes 0..=7 for motor
/// controllers; the firmware's own messages live in an id range above them.
pub const MAX_WHEEL_NODE_ID: u8 = 7;

/// Smallest accepted |det| of the normalised inverse-kinematics matrix (rows
/// `(−sin θᵢ, cos θᵢ, 1)`). Equally spaced wheels give `3·sin 120° ≈ 2.598`; below this bound
/// the wheels are so close to collinear/coincident that the forward kinematics amplify encoder
/// noise by more than ~25× and the geometry is rejected as degenerate.
pub const MIN_NORMALISED_DET: f32 = 0.1;

/// One wheel: where it is, which way its motor turns, which CAN node drives it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WheelConfig {
    /// Mounting angle `θ` in radians, counter-clockwise from the body +x (front) axis.
    pub angle_rad: f32,
    /// Mounting sign, `1` or `-1`: motor rev/s = `sign · G · ω_wheel / 2π`.
    pub sign: i8,
    /// ODrive CANSimple node id of the motor controller driving this wheel (0..=7).
    pub node_id: u8,
}

fn default_l() -> f32 {
    OMNIROBOT_L
}
fn default_radius() -> f32 {
    DEFAULT_WHEEL_RADIUS_M
}
fn default_gear() -> f32 {
    DEFAULT_GEAR_RATIO
}

/// The whole robot: three wheels and the shared dimensions.
///
/// In TOML (`wheel_distance_m`, `wheel_radius_m` and `gear_ratio` may be omitted):
/// ```toml
/// wheel_distance_m = 0.12
/// wheel_radius_m = 0.03
/// gear_ratio = 1.0
/// wheels = [
///   { angle_rad = 2.0943951, sign = -1, node_id = 0 },
///   { angle_rad = 0.0,       sign = -1, node_id = 1 },
///   { angle_rad = 4.1887902, sign = -1, node_id = 2 },
/// ]
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotGeometry {
    /// The three wheels, in the order used by every `[f32; 3]` of this crate.
    pub wheels: [WheelConfig; NUM_WHEELS],
    /// `L`: distance from the robot centre to each wheel's contact point, m.
    #[serde(default = "default_l")]
    pub wheel_distance_m: f32,
    /// `r`: wheel radius, m.
    #[serde(default = "default_radius")]
    pub wheel_radius_m: f32,
    /// `G`: motor turns per wheel turn.
    #[serde(default = "default_gear")]
    pub gear_ratio: f32,
}

/// Which geometry field was wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GeometryField {
    /// `wheel_distance_m` (L).
    WheelDistance,
    /// `wheel_radius_m` (r).
    WheelRadius,
    /// `gear_ratio` (G).
    GearRatio,
    /// `wheels[i].angle_rad`.
    WheelAngle(usize),
}

impl fmt::Display for GeometryField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::WheelDistance => f.write_str("wheel_distance_m"),
            Self::WheelRadius => f.write_str("wheel_radius_m"),
            Self::GearRatio => f.write_str("gear_ratio"),
            Self::WheelAngle(i) => write!(f, "wheels[{i}].angle_rad"),
        }
    }
}

/// Why a [`RobotGeometry`] was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GeometryError {
    /// A number is NaN or infinite.
    NonFinite(GeometryField),
    /// A length or ratio that must be strictly positive is not.
    NotPositive(GeometryField, f32),
    /// A mounting sign other than `1` / `-1`.
    BadSign {
        /// Wheel index.
        wheel: usize,
        /// The offending value.
        sign: i8,
    },
    /// A node id outside `0..=MAX_WHEEL_NODE_ID`.
    NodeIdOutOfRange {
        /// Wheel index.
        wheel: usize,
        /// The offending id.
        node_id: u8,
    },
    /// Two wheels share one node id.
    DuplicateNodeId {
        /// The shared id.
        node_id: u8,
    },
    /// The wheel angles make the kinematics (nearly) singular.
    Degenerate {
        /// |det| of the normalised IK matrix, compared with [`MIN_NORMALISED_DET`].
        normalised_det: f32,
    },
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite(field) => {
                write!(
                    f,
                    "geometry field {field} is NaN or infinite; give a finite number"
                )
            }
            Self::NotPositive(field, v) => {
                write!(
                    f,
                    "geometry field {field} = {v} must be > 0 (metres or turns ratio)"
                )
            }
            Self::BadSign { wheel, sign } => write!(
                f,
                "wheels[{wheel}].sign = {sign}: the mounting sign must be 1 or -1 \
                 (-1 when the motor's positive turn drives the wheel clockwise)"
            ),
            Self::NodeIdOutOfRange { wheel, node_id } => write!(
                f,
                "wheels[{wheel}].node_id = {node_id}: motor nodes must be 0..={MAX_WHEEL_NODE_ID}"
            ),
            Self::DuplicateNodeId { node_id } => {
                write!(
                    f,
                    "node id {node_id} is used by two wheels; give each wheel its own node"
                )
            }
            Self::Degenerate { normalised_det } => write!(
                f,
                "wheel angles are (nearly) degenerate: |det| of the normalised kinematics is \
                 {normalised_det:.4} < {MIN_NORMALISED_DET}; spread the wheels around the robot \
                 (equal spacing gives 2.598)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for GeometryError {}

impl RobotGeometry {
    /// The robotics-rl-srl OmniRobot: wheels `[left, front, right]` on nodes `[0, 1, 2]`.
    ///
    /// Derivation (docs/conventions.md): robotics-rl-srl's forward kinematics
    /// `vx = (v_l − v_r)/√3`, `vy = −v_f/1.5 + (v_l + v_r)/3`, `ω = −(v_f + v_l + v_r)/(3L)`
    /// equal the exact inverse of equally spaced wheels with every wheel speed negated, i.e.
    /// `θ_front = 0`, `θ_left = 120°`, `θ_right = 240°` and mounting sign −1 on every wheel, where
    /// robotics-rl-srl's wheel speed `vᵢ` is the motor-side rim speed `2π·r·(motor rev/s)/G`.
    /// Wheel radius [`DEFAULT_WHEEL_RADIUS_M`], gear ratio [`DEFAULT_GEAR_RATIO`],
    /// `L` = [`OMNIROBOT_L`].
    pub fn rl_srl_omnirobot() -> Self {
        Self {
            wheels: [
                WheelConfig {
                    angle_rad: 2.0 * PI / 3.0,
                    sign: -1,
                    node_id: 0,
                },
                WheelConfig {
                    angle_rad: 0.0,
                    sign: -1,
                    node_id: 1,
                },
                WheelConfig {
                    angle_rad: 4.0 * PI / 3.0,
                    sign: -1,
                    node_id: 2,
                },
            ],
            wheel_distance_m: OMNIROBOT_L,
            wheel_radius_m: DEFAULT_WHEEL_RADIUS_M,
            gear_ratio: DEFAULT_GEAR_RATIO,
        }
    }

    /// |det| of the normalised IK matrix with rows `(−sin θᵢ, cos θᵢ, 1)`:
    /// `|sin(θ₂−θ₁) + sin(θ₃−θ₂) + sin(θ₁−θ₃)|`. Independent of L, r, G and the signs.
    pub fn normalised_det(&self) -> f32 {
        let [a, b, c] = [
            self.wheels[0].angle_rad,
            self.wheels[1].angle_rad,
            self.wheels[2].angle_rad,
        ];
        libm::fabsf(libm::sinf(b - a) + libm::sinf(c - b) + libm::sinf(a - c))
    }

    /// Check every field; returns the first problem found.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let positive = [
            (GeometryField::WheelDistance, self.wheel_distance_m),
            (GeometryField::WheelRadius, self.wheel_radius_m),
            (GeometryField::GearRatio, self.gear_ratio),
        ];
        for (field, v) in positive {
            if !v.is_finite() {
                return Err(GeometryError::NonFinite(field));
            }
            if v <= 0.0 {
                return Err(GeometryError::NotPositive(field, v));
            }
        }
        for (i, w) in self.wheels.iter().enumerate() {
            if !w.angle_rad.is_finite() {
                return Err(GeometryError::NonFinite(GeometryField::WheelAngle(i)));
            }
            if w.sign != 1 && w.sign != -1 {
                return Err(GeometryError::BadSign {
                    wheel: i,
                    sign: w.sign,
                });
            }
            if w.node_id > MAX_WHEEL_NODE_ID {
                return Err(GeometryError::NodeIdOutOfRange {
                    wheel: i,
                    node_id: w.node_id,
                });
            }
            for other in &self.wheels[..i] {
                if other.node_id == w.node_id {
                    return Err(GeometryError::DuplicateNodeId { node_id: w.node_id });
                }
            }
        }
        let det = self.normalised_det();
        if det.is_nan() || det < MIN_NORMALISED_DET {
            return Err(GeometryError::Degenerate {
                normalised_det: det,
            });
        }
        Ok(())
    }

    /// The CAN node ids in wheel order.
    pub fn node_ids(&self) -> [u8; NUM_WHEELS] {
        [
            self.wheels[0].node_id,
            self.wheels[1].node_id,
            self.wheels[2].node_id,
        ]
    }
}

impl Default for RobotGeometry {
    /// The robotics-rl-srl preset ([`RobotGeometry::rl_srl_omnirobot`]).
    fn default() -> Self {
        Self::rl_srl_omnirobot()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preset_is_valid_and_equally_spaced() {
        let g = RobotGeometry::rl_srl_omnirobot();
        assert_eq!(g.validate(), Ok(()));
        assert!((g.normalised_det() - 3.0 * libm::sinf(2.0 * PI / 3.0)).abs() < 1e-5);
        assert_eq!(g.node_ids(), [0, 1, 2]);
        assert_eq!(g.wheel_distance_m, 0.12);
    }

    #[test]
    fn rejects_bad_fields_with_typed_errors() {
        let ok = RobotGeometry::rl_srl_omnirobot();

        let mut g = ok;
        g.wheel_radius_m = 0.0;
        assert_eq!(
            g.validate(),
            Err(GeometryError::NotPositive(GeometryField::WheelRadius, 0.0))
        );

        let mut g = ok;
        g.wheel_distance_m = f32::NAN;
        assert_eq!(
            g.validate(),
            Err(GeometryError::NonFinite(GeometryField::WheelDistance))
        );

        let mut g = ok;
        g.gear_ratio = -2.0;
        assert_eq!(
            g.validate(),
            Err(GeometryError::NotPositive(GeometryField::GearRatio, -2.0))
        );

        let mut g = ok;
        g.wheels[1].angle_rad = f32::INFINITY;
        assert_eq!(
            g.validate(),
            Err(GeometryError::NonFinite(GeometryField::WheelAngle(1)))
        );

        let mut g = ok;
        g.wheels[2].sign = 0;
        assert_eq!(
            g.validate(),
            Err(GeometryError::BadSign { wheel: 2, sign: 0 })
        );

        let mut g = ok;
        g.wheels[0].node_id = 8;
        assert_eq!(
            g.validate(),
            Err(GeometryError::NodeIdOutOfRange {
                wheel: 0,
                node_id: 8
            })
        );

        let mut g = ok;
        g.wheels[2].node_id = 0;
        assert_eq!(
            g.validate(),
            Err(GeometryError::DuplicateNodeId { node_id: 0 })
        );
    }

    #[test]
    fn rejects_degenerate_wheel_angles() {
        let mut g = RobotGeometry::rl_srl_omnirobot();
        // Two wheels at the same place: det = sin(0) + sin(θ) + sin(−θ) = 0.
        g.wheels[0].angle_rad = 1.0;
        g.wheels[1].angle_rad = 1.0;
        g.wheels[2].angle_rad = 2.5;
        match g.validate() {
            Err(GeometryError::Degenerate { normalised_det }) => assert!(normalised_det < 1e-5),
            other => panic!("expected Degenerate, got {other:?}"),
        }
        // Opposite wheels plus one: still invertible.
        g.wheels[0].angle_rad = 0.0;
        g.wheels[1].angle_rad = PI;
        g.wheels[2].angle_rad = PI / 2.0;
        assert_eq!(g.validate(), Ok(()));
    }
}
