//! Wheel odometry: encoder estimates → ground-frame pose.
//!
//! Over one tick the body velocity is taken as constant, so the robot moves along an exact
//! circular arc (a straight line when it does not turn). The arc is integrated in closed form,
//! not with Euler steps, so a constant-ω run matches the analytic circle however coarse the
//! ticks. Time is injected: the caller passes `dt` (velocity input) or absolute encoder
//! positions (position input, no time needed).
//!
//! Two inputs are supported because ODrive's `Get_Encoder_Estimates` carries both:
//! * [`Odometry::update_from_positions`] (preferred): differences of the motor positions in
//!   rev. Drift-free with respect to timing jitter.
//! * [`Odometry::update_from_velocities`]: velocity in rev/s times `dt`.
//!
//! Non-finite inputs are rejected with [`OdometryError`] and leave the pose untouched.

use core::f32::consts::{PI, TAU};
use core::fmt;

use serde::{Deserialize, Serialize};

use crate::geometry::NUM_WHEELS;
use crate::kinematics::{BodyVelocity, Kinematics, MotorVelocities, rotate};

/// Below this |Δyaw| (rad) per update the arc is integrated with its series expansion, which
/// is exact to f32 precision there and avoids dividing by a tiny ω.
pub const STRAIGHT_LINE_DYAW: f32 = 1e-4;

/// A planar pose in the ground frame: position in m, yaw in rad (counter-clockwise from
/// ground +x; 0 = facing "north" as robotics-rl-srl calls it), wrapped to (−π, π].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// Ground x, m.
    pub x: f32,
    /// Ground y, m.
    pub y: f32,
    /// Heading, rad, (−π, π].
    pub yaw: f32,
}

impl Pose2 {
    /// Build a pose (yaw is wrapped).
    pub fn new(x: f32, y: f32, yaw: f32) -> Self {
        Self {
            x,
            y,
            yaw: wrap_angle(yaw),
        }
    }
    /// All components finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }
    /// Distance between the positions of two poses, m.
    pub fn distance_to(&self, other: &Pose2) -> f32 {
        libm::hypotf(other.x - self.x, other.y - self.y)
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_angle(a: f32) -> f32 {
    if !a.is_finite() {
        return a;
    }
    let mut w = libm::fmodf(a, TAU);
    if w > PI {
        w -= TAU;
    } else if w <= -PI {
        w += TAU;
    }
    w
}

/// Move `pose` by a body-frame displacement `(dx, dy, dyaw)` (= body velocity × dt) along the
/// exact arc of constant body velocity.
///
/// Ground displacement = `R(yaw₀) · [[sin a/a, −(1−cos a)/a], [(1−cos a)/a, sin a/a]] · (dx, dy)`
/// with `a = dyaw`; the series `sin a/a ≈ 1 − a²/6`, `(1−cos a)/a ≈ a/2 − a³/24` is used for
/// |a| < [`STRAIGHT_LINE_DYAW`].
pub fn integrate_arc(pose: Pose2, dx: f32, dy: f32, dyaw: f32) -> Pose2 {
    let (s_over_a, c_over_a) = if libm::fabsf(dyaw) < STRAIGHT_LINE_DYAW {
        let a2 = dyaw * dyaw;
        (1.0 - a2 / 6.0, dyaw * (0.5 - a2 / 24.0))
    } else {
        (libm::sinf(dyaw) / dyaw, (1.0 - libm::cosf(dyaw)) / dyaw)
    };
    // Displacement in the start body frame.
    let bx = s_over_a * dx - c_over_a * dy;
    let by = c_over_a * dx + s_over_a * dy;
    let (gx, gy) = rotate(pose.yaw, bx, by);
    Pose2 {
        x: pose.x + gx,
        y: pose.y + gy,
        yaw: wrap_angle(pose.yaw + dyaw),
    }
}

/// Integrate a constant body velocity `v` for `dt` seconds from `pose` (exact arc).
pub fn integrate_body_velocity(pose: Pose2, v: BodyVelocity, dt: f32) -> Pose2 {
    integrate_arc(pose, v.vx * dt, v.vy * dt, v.omega * dt)
}

/// Why an odometry update was refused (the pose is left as it was).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OdometryError {
    /// An encoder value (wheel index given) is NaN or infinite.
    NonFiniteEncoder(usize),
    /// `dt` is NaN, infinite or negative.
    BadDt(f32),
    /// The pose passed to `reset` is not finite.
    NonFinitePose,
}

impl fmt::Display for OdometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteEncoder(i) => write!(
                f,
                "encoder estimate of wheel {i} is NaN or infinite; update skipped, check the \
                 motor controller's encoder"
            ),
            Self::BadDt(dt) => write!(f, "odometry dt = {dt} s must be finite and >= 0"),
            Self::NonFinitePose => f.write_str("odometry reset pose must be finite"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for OdometryError {}

/// Pose integrator fed by encoder estimates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Odometry {
    pose: Pose2,
    /// Motor positions (rev) at the last position update; `None` until the first one.
    last_positions_rev: Option<[f32; NUM_WHEELS]>,
    /// Body velocity of the last update (for telemetry / the motion controller).
    last_velocity: BodyVelocity,
}

impl Odometry {
    /// Start at `pose`.
    pub fn new(pose: Pose2) -> Self {
        Self {
            pose,
            last_positions_rev: None,
            last_velocity: BodyVelocity::ZERO,
        }
    }
    /// The current ground-frame pose estimate.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }
    /// Body velocity seen at the last update (m/s, rad/s).
    pub fn velocity(&self) -> BodyVelocity {
        self.last_velocity
    }
    /// Jump to `pose` (e.g. episode reset); the next position update only sets the reference.
    pub fn reset(&mut self, pose: Pose2) -> Result<(), OdometryError> {
        if !pose.is_finite() {
            return Err(OdometryError::NonFinitePose);
        }
        *self = Self::new(Pose2::new(pose.x, pose.y, pose.yaw));
        Ok(())
    }

    /// Integrate encoder velocity estimates (motor rev/s, wheel order) over `dt` seconds.
    pub fn update_from_velocities(
        &mut self,
        kin: &Kinematics,
        motor_rev_s: MotorVelocities,
        dt: f32,
    ) -> Result<Pose2, OdometryError> {
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(OdometryError::BadDt(dt));
        }
        check_finite(&motor_rev_s.0)?;
        let v = kin.body_from_motor(motor_rev_s);
        self.pose = integrate_body_velocity(self.pose, v, dt);
        self.last_velocity = v;
        Ok(self.pose)
    }

    /// Integrate absolute encoder positions (motor rev, wheel order). The first call after
    /// [`Odometry::new`] / [`Odometry::reset`] only records the reference. `dt` (s) is used only
    /// to report [`Odometry::velocity`]; pass 0 if unknown.
    pub fn update_from_positions(
        &mut self,
        kin: &Kinematics,
        motor_pos_rev: [f32; NUM_WHEELS],
        dt: f32,
    ) -> Result<Pose2, OdometryError> {
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(OdometryError::BadDt(dt));
        }
        check_finite(&motor_pos_rev)?;
        if let Some(last) = self.last_positions_rev {
            let delta = MotorVelocities(core::array::from_fn(|i| motor_pos_rev[i] - last[i]));
            // The FK is linear, so FK(Δrev) is the body displacement (dx, dy, dyaw).
            let d = kin.body_from_motor(delta);
            self.pose = integrate_arc(self.pose, d.vx, d.vy, d.omega);
            self.last_velocity = if dt > 0.0 {
                BodyVelocity::new(d.vx / dt, d.vy / dt, d.omega / dt)
            } else {
                BodyVelocity::ZERO
            };
        }
        self.last_positions_rev = Some(motor_pos_rev);
        Ok(self.pose)
    }
}

fn check_finite(v: &[f32; NUM_WHEELS]) -> Result<(), OdometryError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(OdometryError::NonFiniteEncoder(i)),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::RobotGeometry;

    fn kin() -> Kinematics {
        Kinematics::new(&RobotGeometry::rl_srl_omnirobot()).unwrap()
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-5);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(0.5 + 4.0 * TAU) - 0.5).abs() < 1e-5);
        assert!((wrap_angle(-0.5 - TAU) + 0.5).abs() < 1e-5);
    }

    #[test]
    fn constant_omega_arc_matches_closed_form() {
        // Body velocity (vx, 0, ω) from yaw 0 traces a circle of radius vx/ω centred (0, vx/ω).
        let (vx, omega) = (0.2f32, 0.8f32);
        let kin = kin();
        let m = kin.motor_velocities(BodyVelocity::new(vx, 0.0, omega));
        let mut odo = Odometry::new(Pose2::default());
        let dt = 0.05; // coarse 20 Hz ticks: the exact arc must not care
        let n = 60;
        for _ in 0..n {
            odo.update_from_velocities(&kin, m, dt).unwrap();
        }
        let t = dt * n as f32;
        let rad = vx / omega;
        let (x, y) = (
            rad * libm::sinf(omega * t),
            rad * (1.0 - libm::cosf(omega * t)),
        );
        let p = odo.pose();
        assert!(
            (p.x - x).abs() < 1e-4 && (p.y - y).abs() < 1e-4,
            "{p:?} vs ({x}, {y})"
        );
        assert!((p.yaw - wrap_angle(omega * t)).abs() < 1e-4);
    }

    #[test]
    fn positions_and_velocities_agree() {
        let kin = kin();
        let v = BodyVelocity::new(0.1, -0.15, 0.4);
        let m = kin.motor_velocities(v);
        let (mut a, mut b) = (
            Odometry::new(Pose2::default()),
            Odometry::new(Pose2::default()),
        );
        let dt = 0.01;
        let mut pos = [0.0f32; 3];
        b.update_from_positions(&kin, pos, 0.0).unwrap();
        for _ in 0..200 {
            a.update_from_velocities(&kin, m, dt).unwrap();
            for (p, v) in pos.iter_mut().zip(m.0) {
                *p += v * dt;
            }
            b.update_from_positions(&kin, pos, dt).unwrap();
        }
        let (pa, pb) = (a.pose(), b.pose());
        assert!(pa.distance_to(&pb) < 1e-4, "{pa:?} vs {pb:?}");
        assert!((b.velocity().omega - 0.4).abs() < 1e-2);
        // And the closed form (2 s at ω = 0.4 rad/s).
        let closed = integrate_body_velocity(Pose2::default(), v, 2.0);
        assert!(pa.distance_to(&closed) < 1e-4);
    }

    #[test]
    fn straight_line_and_rotated_start() {
        let kin = kin();
        let m = kin.motor_velocities(BodyVelocity::new(0.25, 0.0, 0.0));
        let mut odo = Odometry::new(Pose2::new(0.1, 0.2, PI / 2.0));
        for _ in 0..40 {
            odo.update_from_velocities(&kin, m, 0.01).unwrap();
        }
        // Facing +y: 0.1 m forward body = +0.1 m ground y.
        let p = odo.pose();
        assert!(
            (p.x - 0.1).abs() < 1e-5 && (p.y - 0.3).abs() < 1e-5,
            "{p:?}"
        );
    }

    #[test]
    fn rejects_non_finite_and_keeps_pose() {
        let kin = kin();
        let mut odo = Odometry::new(Pose2::new(0.3, 0.0, 0.0));
        let bad = MotorVelocities([0.0, f32::NAN, 0.0]);
        assert_eq!(
            odo.update_from_velocities(&kin, bad, 0.01),
            Err(OdometryError::NonFiniteEncoder(1))
        );
        assert_eq!(
            odo.update_from_velocities(&kin, MotorVelocities::ZERO, -1.0),
            Err(OdometryError::BadDt(-1.0))
        );
        assert_eq!(
            odo.update_from_positions(&kin, [f32::INFINITY, 0.0, 0.0], 0.01),
            Err(OdometryError::NonFiniteEncoder(0))
        );
        assert_eq!(odo.pose(), Pose2::new(0.3, 0.0, 0.0));
        assert_eq!(
            odo.reset(Pose2 {
                x: f32::NAN,
                y: 0.0,
                yaw: 0.0
            }),
            Err(OdometryError::NonFinitePose)
        );
    }
}
