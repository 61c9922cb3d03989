//! The ceiling camera of the OmniRobot arena (`cam_calib_info.yaml` + the mounting in
//! `real_robots/constants.py`): 2.9 m above the origin, rotated 180° about y, pinhole
//! intrinsics K at 640×480 and plumb-bob distortion D.
use crate::arena::Point2;

/// Pinhole camera with plumb-bob distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// Camera height above the floor (m).
    pub height: f64,
    /// Sensor width (px).
    pub width: u32,
    /// Sensor height (px).
    pub rows: u32,
}

impl Default for Camera {
    fn default() -> Self {
        Camera::OMNIROBOT
    }
}

impl Camera {
    /// The calibration shipped with robotics-rl-srl.
    pub const OMNIROBOT: Camera = Camera {
        fx: 513.251745,
        fy: 514.199291,
        cx: 325.813473,
        cy: 251.889606,
        dist: [0.080411, -0.130679, 0.004315, 0.000615, 0.0],
        height: 2.9,
        width: 640,
        rows: 480,
    };

    /// Projects a floor point into the (undistorted) 640×480 image, `PosTransformer.
    /// phyPosGround2PixelPos`: camera frame = R_y(180°)ᵀ·(p − (0, 0, 2.9)) = (−x, y, 2.9),
    /// then u = fx·X/Z + cx, v = fy·Y/Z + cy. Returns (u, v) = (column, row).
    pub fn project(&self, p: Point2) -> (f64, f64) {
        let (xc, yc, zc) = (-p.x, p.y, self.height);
        (self.fx * xc / zc + self.cx, self.fy * yc / zc + self.cy)
    }

    /// Inverse of [`Camera::project`] for floor points.
    pub fn unproject(&self, u: f64, v: f64) -> Point2 {
        Point2::new(
            -(u - self.cx) * self.height / self.fx,
            (v - self.cy) * self.height / self.fy,
        )
    }

    /// Where an undistorted pixel (u, v) comes from in the distorted sensor image: the
    /// map `cv2.undistort` samples through (new camera matrix = K).
    pub fn distort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }
}
