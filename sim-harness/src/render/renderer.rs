//! The camera renderer: the original's composition (floor photo resized to 480×480 in
//! columns 80..560 of a 640×480 canvas and undistorted, markers rotated by yaw and
//! alpha-blended with per-pixel noise, crop 480×480, LAB luminosity noise, INTER_AREA
//! resize), computed directly at the output resolution so that one frame costs tens of
//! microseconds at 64×64:
//!
//! * the undistorted, cropped floor is area-resized to the output size **once** (and
//!   kept in RGB and in LAB);
//! * each marker is area-prefiltered once to its size at the output scale, then per
//!   frame it is rotated, scaled (size noise) and bilinearly sampled only over its own
//!   bounding box, blended with the background with the margin weights, plus noise of
//!   σ = 2·√(output px / canvas px) (the original's σ = 2 per canvas pixel averaged by
//!   the final area resize);
//! * the LAB luminosity gains are applied per output pixel (table-driven gamma).
//!
//! Resizing before the (non-linear) LAB step instead of after it changes pixel values
//! by about one level; positions and colours match the original.
use super::camera::Camera;
use super::lab::LabTables;
use super::look::{Look, MarkerKind};
use super::raster::{ImageF, area_resize, linear_resize};
use crate::arena::Point2;
use crate::error::{SimError, SimResult};
use crate::rng::SimRng;

/// Columns of the 640×480 canvas where the 480×480 crop starts.
pub const CROP_X0: f64 = 80.0;
/// Side of the square crop (px of the canvas).
pub const CROP_SIDE: usize = 480;

/// Renderer settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderConfig {
    /// Output width (px), 8..=1024.
    pub width: u32,
    /// Output height (px), 8..=1024.
    pub height: u32,
    /// Per-pixel marker noise std-dev at canvas resolution (`NOISE_VAR_*_PIXEL` = 2).
    pub marker_noise_std: f32,
    /// LAB gain noise std-dev (`NOISE_VAR_ENVIRONMENT` = 0.03).
    pub lab_noise_std: f32,
}

impl RenderConfig {
    /// The original's noise at a given output size.
    pub fn new(width: u32, height: u32) -> RenderConfig {
        RenderConfig {
            width,
            height,
            marker_noise_std: 2.0,
            lab_noise_std: 0.03,
        }
    }
    /// Checks ranges.
    pub fn validate(&self) -> SimResult<()> {
        for (name, v) in [("render width", self.width), ("render height", self.height)] {
            if !(8..=1024).contains(&v) {
                return Err(SimError::range(
                    name,
                    v,
                    "8..=1024 px (the student uses 64 or 224)",
                ));
            }
        }
        if !(self.marker_noise_std.is_finite() && (0.0..=50.0).contains(&self.marker_noise_std)) {
            return Err(SimError::range(
                "marker_noise_std",
                self.marker_noise_std,
                "0..=50 gray levels",
            ));
        }
        if !(self.lab_noise_std.is_finite() && (0.0..=0.5).contains(&self.lab_noise_std)) {
            return Err(SimError::range(
                "lab_noise_std",
                self.lab_noise_std,
                "0..=0.5",
            ));
        }
        Ok(())
    }
}

/// What is on the floor in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// Robot position (reported, i.e. noisy) (m).
    pub robot: Point2,
    /// Robot yaw (rad).
    pub robot_yaw: f64,
    /// Task object position (m).
    pub object: Point2,
    /// Task object yaw (rad).
    pub object_yaw: f64,
    /// Which marker the object is.
    pub object_kind: MarkerKind,
    /// Size factor of the object marker (N(1, 0.05) per episode in the original).
    pub object_scale: f64,
}

/// The outline of a [`Distractor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistractorShape {
    /// An ellipse (a sheet, a stain, a round shadow).
    Ellipse,
    /// A rectangle (tape, a cable, a box lid).
    Rectangle,
}

/// How a [`Distractor`] changes the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Paint {
    /// Covers the floor with an RGB colour (0..255).
    Colour([f32; 3]),
    /// Darkens the floor by this factor (0..1): a shadow.
    Shadow(f32),
}

/// Something on the floor that is not a marker: tape, a cable, a sheet of paper, a
/// shadow. Drawn into the floor under the markers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distractor {
    /// Outline.
    pub shape: DistractorShape,
    /// Centre on the floor (m).
    pub centre: Point2,
    /// Half extent along its own axis (m).
    pub half_length: f64,
    /// Half extent across (m).
    pub half_width: f64,
    /// Orientation of its axis (rad).
    pub angle: f64,
    /// What it does to the floor.
    pub paint: Paint,
    /// 0..1 (1: fully covers the floor where it lies).
    pub opacity: f32,
}

impl Distractor {
    /// Checks that it is finite and of a sensible size.
    pub fn validate(&self) -> SimResult<()> {
        let ok = self.centre.x.is_finite()
            && self.centre.y.is_finite()
            && self.angle.is_finite()
            && (0.001..=2.0).contains(&self.half_length)
            && (0.001..=2.0).contains(&self.half_width)
            && (0.0..=1.0).contains(&self.opacity)
            && match self.paint {
                Paint::Colour(c) => c.iter().all(|v| (0.0..=255.0).contains(v)),
                Paint::Shadow(f) => (0.0..=1.0).contains(&f),
            };
        if ok {
            Ok(())
        } else {
            Err(SimError::range(
                "distractor",
                format!("{self:?}"),
                "a finite centre and angle, half sizes 0.001..=2 m, opacity 0..=1, colour 0..=255, shadow 0..=1",
            ))
        }
    }
}

/// An RGB8 camera image as the simulator renders it ("frame" is kept for CAN frames).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row-major RGB bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Image {
        Image {
            width,
            height,
            data: vec![0; width as usize * height as usize * 3],
        }
    }
    /// As an `image` buffer (copies).
    pub fn to_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width, self.height, self.data.clone())
            .expect("frame buffer has w*h*3 bytes")
    }
}

#[derive(Debug, Clone)]
struct Prefiltered {
    rgb: ImageF,
    weight: ImageF,
    /// Size of the marker image at canvas scale (px).
    w: f64,
    h: f64,
    /// Prefiltered px per canvas px.
    rx: f64,
    ry: f64,
}

/// Renders frames of one look at one output size.
#[derive(Debug, Clone)]
pub struct Renderer {
    cfg: RenderConfig,
    camera: Camera,
    sx: f64,
    sy: f64,
    bg_rgb: Vec<f32>,
    /// The floor without distractors (RGB and LAB), to restore between episodes.
    base_rgb: Vec<f32>,
    base_lab: [Vec<f32>; 3],
    markers: Vec<Prefiltered>,
    lab: LabTables,
    scratch_rgb: Vec<f32>,
    scratch_l: Vec<f32>,
    scratch_a: Vec<f32>,
    scratch_b: Vec<f32>,
    bg_l: Vec<f32>,
    bg_a: Vec<f32>,
    bg_b: Vec<f32>,
    lin: Vec<u32>,
    stamp: Vec<u32>,
    touched: Vec<usize>,
    frame_no: u32,
}

impl Renderer {
    /// Precomputes the background and markers of `look` for `cfg`'s output size.
    pub fn new(look: &Look, cfg: RenderConfig) -> SimResult<Renderer> {
        cfg.validate()?;
        let camera = Camera::OMNIROBOT;
        let (w, h) = (cfg.width as usize, cfg.height as usize);
        let crop = undistorted_crop(look, &camera);
        let bg = area_resize(&crop, w, h);
        let lab = LabTables::new();
        let bg_lab: Vec<[f32; 3]> = bg
            .data
            .chunks_exact(3)
            .map(|p| lab.rgbf_to_lab8([p[0], p[1], p[2]]))
            .collect();
        let sx = w as f64 / CROP_SIDE as f64;
        let sy = h as f64 / CROP_SIDE as f64;
        let markers = MarkerKind::ALL
            .iter()
            .map(|&k| {
                let m = look.marker(k);
                let (mw, mh) = (m.rgb.w, m.rgb.h);
                if sx >= 1.0 && sy >= 1.0 {
                    Prefiltered {
                        rgb: m.rgb.clone(),
                        weight: m.weight.clone(),
                        w: mw as f64,
                        h: mh as f64,
                        rx: 1.0,
                        ry: 1.0,
                    }
                } else {
                    let pw = ((mw as f64 * sx).round() as usize).max(2);
                    let ph = ((mh as f64 * sy).round() as usize).max(2);
                    Prefiltered {
                        rgb: area_resize(&m.rgb, pw, ph),
                        weight: area_resize(&m.weight, pw, ph),
                        w: mw as f64,
                        h: mh as f64,
                        rx: pw as f64 / mw as f64,
                        ry: ph as f64 / mh as f64,
                    }
                }
            })
            .collect();
        let n = w * h;
        let planes = [
            bg_lab.iter().map(|p| p[0]).collect::<Vec<f32>>(),
            bg_lab.iter().map(|p| p[1]).collect(),
            bg_lab.iter().map(|p| p[2]).collect(),
        ];
        Ok(Renderer {
            cfg,
            camera,
            sx,
            sy,
            base_rgb: bg.data.clone(),
            bg_rgb: bg.data,
            bg_l: planes[0].clone(),
            bg_a: planes[1].clone(),
            bg_b: planes[2].clone(),
            base_lab: planes,
            markers,
            lab,
            scratch_rgb: vec![0.0; n * 3],
            scratch_l: vec![0.0; n],
            scratch_a: vec![0.0; n],
            scratch_b: vec![0.0; n],
            lin: vec![0; n * 3],
            stamp: vec![0; n],
            touched: Vec::with_capacity(4096),
            frame_no: 0,
        })
    }

    /// Output configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// Sets the σ of the LAB luminosity noise for the following frames (robotics-rl-srl's
    /// `renderEnvLuminosityNoise`; domain randomisation draws it per episode).
    pub fn set_lab_noise_std(&mut self, std: f32) -> SimResult<()> {
        let cfg = RenderConfig { lab_noise_std: std, ..self.cfg };
        cfg.validate()?;
        self.cfg = cfg;
        Ok(())
    }

    /// Puts `items` on the floor for the following frames (under the markers), replacing
    /// the previous ones; an empty slice restores the bare floor.
    pub fn set_distractors(&mut self, items: &[Distractor]) -> SimResult<()> {
        for d in items {
            d.validate()?;
        }
        self.bg_rgb.copy_from_slice(&self.base_rgb);
        if items.is_empty() {
            self.bg_l.copy_from_slice(&self.base_lab[0]);
            self.bg_a.copy_from_slice(&self.base_lab[1]);
            self.bg_b.copy_from_slice(&self.base_lab[2]);
            return Ok(());
        }
        let (w, h) = (self.cfg.width as usize, self.cfg.height as usize);
        let mut changed = vec![false; w * h];
        for d in items {
            self.paint(d, &mut changed);
        }
        for i in 0..w * h {
            let lab = if changed[i] {
                let p = &self.bg_rgb[i * 3..i * 3 + 3];
                self.lab.rgbf_to_lab8([p[0], p[1], p[2]])
            } else {
                [self.base_lab[0][i], self.base_lab[1][i], self.base_lab[2][i]]
            };
            self.bg_l[i] = lab[0];
            self.bg_a[i] = lab[1];
            self.bg_b[i] = lab[2];
        }
        Ok(())
    }

    /// Paints one distractor into `bg_rgb` with 4×4 supersampled coverage.
    fn paint(&mut self, d: &Distractor, changed: &mut [bool]) {
        let (w, h) = (self.cfg.width as usize, self.cfg.height as usize);
        let (cx, cy) = self.project(d.centre);
        // metres → output px (pinhole at the floor: fx / height camera px per metre)
        let ppm = (self.camera.fx / self.camera.height) * self.sx.max(self.sy);
        let r = d.half_length.max(d.half_width) * ppm + 1.0;
        let x0 = (cx - r).floor().max(0.0) as usize;
        let y0 = (cy - r).floor().max(0.0) as usize;
        let x1 = ((cx + r).ceil().min(w as f64)).max(0.0) as usize;
        let y1 = ((cy + r).ceil().min(h as f64)).max(0.0) as usize;
        let (sn, cs) = d.angle.sin_cos();
        const N: usize = 4;
        for py in y0..y1 {
            for px in x0..x1 {
                let mut hits = 0;
                for sy in 0..N {
                    for sx in 0..N {
                        let ox = px as f64 + (sx as f64 + 0.5) / N as f64;
                        let oy = py as f64 + (sy as f64 + 0.5) / N as f64;
                        let p = self.camera.unproject(ox / self.sx + CROP_X0, oy / self.sy);
                        let (dx, dy) = (p.x - d.centre.x, p.y - d.centre.y);
                        let (lx, ly) = (cs * dx + sn * dy, -sn * dx + cs * dy);
                        let (a, b) = (lx / d.half_length, ly / d.half_width);
                        let inside = match d.shape {
                            DistractorShape::Ellipse => a * a + b * b <= 1.0,
                            DistractorShape::Rectangle => a.abs() <= 1.0 && b.abs() <= 1.0,
                        };
                        hits += usize::from(inside);
                    }
                }
                if hits == 0 {
                    continue;
                }
                let cover = hits as f32 / (N * N) as f32 * d.opacity;
                let i = py * w + px;
                let bg = &mut self.bg_rgb[i * 3..i * 3 + 3];
                for c in 0..3 {
                    let painted = match d.paint {
                        Paint::Colour(col) => col[c],
                        Paint::Shadow(f) => bg[c] * f,
                    };
                    bg[c] = painted * cover + bg[c] * (1.0 - cover);
                }
                changed[i] = true;
            }
        }
    }

    /// Where a floor point lands in the output frame (continuous pixel coordinates,
    /// x = column, y = row; pixel centres at +0.5).
    pub fn project(&self, p: Point2) -> (f64, f64) {
        let (u, v) = self.camera.project(p);
        ((u - CROP_X0) * self.sx, v * self.sy)
    }

    /// A new black frame of the output size.
    pub fn new_frame(&self) -> Image {
        Image::new(self.cfg.width, self.cfg.height)
    }

    /// Renders `scene` into `out` (reusing its buffer); all noise comes from `rng`.
    pub fn render(&mut self, scene: &Scene, rng: &mut SimRng, out: &mut Image) {
        let (w, h) = (self.cfg.width as usize, self.cfg.height as usize);
        out.width = self.cfg.width;
        out.height = self.cfg.height;
        out.data.resize(w * h * 3, 0);
        self.frame_no = self.frame_no.wrapping_add(1);
        if self.frame_no == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.frame_no = 1;
        }
        self.touched.clear();
        self.scratch_rgb.copy_from_slice(&self.bg_rgb);
        self.scratch_l.copy_from_slice(&self.bg_l);
        self.scratch_a.copy_from_slice(&self.bg_a);
        self.scratch_b.copy_from_slice(&self.bg_b);
        // Target first, robot on top (the original pastes the robot last).
        self.composite(
            scene.object_kind,
            scene.object,
            scene.object_yaw,
            scene.object_scale,
            rng,
        );
        self.composite(MarkerKind::Robot, scene.robot, scene.robot_yaw, 1.0, rng);
        for &i in &self.touched {
            let p = &self.scratch_rgb[i * 3..i * 3 + 3];
            let q = [
                p[0].round().clamp(0.0, 255.0) as u8,
                p[1].round().clamp(0.0, 255.0) as u8,
                p[2].round().clamp(0.0, 255.0) as u8,
            ];
            let lab = self.lab.rgb_to_lab8(q);
            self.scratch_l[i] = lab[0];
            self.scratch_a[i] = lab[1];
            self.scratch_b[i] = lab[2];
        }
        let s = self.cfg.lab_noise_std;
        let gain = [
            1.0 + rng.normal_f32() * s,
            1.0 + rng.normal_f32() * s,
            1.0 + rng.normal_f32() * s,
        ];
        super::lab::planes_to_rgb(
            &self.lab,
            &self.scratch_l,
            &self.scratch_a,
            &self.scratch_b,
            gain,
            &mut self.lin,
            &mut out.data,
        );
    }

    fn composite(&mut self, kind: MarkerKind, pos: Point2, yaw: f64, scale: f64, rng: &mut SimRng) {
        let m = &self.markers[kind as usize];
        let (w, h) = (self.cfg.width as usize, self.cfg.height as usize);
        let (cx, cy) = self.project(pos);
        let scale = if scale.is_finite() && scale > 0.05 {
            scale
        } else {
            1.0
        };
        let radius = 0.5 * m.w.hypot(m.h) * scale * self.sx.max(self.sy) + 2.0;
        let x0 = ((cx - radius).floor().max(0.0)) as usize;
        let y0 = ((cy - radius).floor().max(0.0)) as usize;
        let x1 = ((cx + radius).ceil().min(w as f64)).max(0.0) as usize;
        let y1 = ((cy + radius).ceil().min(h as f64)).max(0.0) as usize;
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let (sn, cs) = yaw.sin_cos();
        let inv = 1.0 / scale;
        let noise_std = self.cfg.marker_noise_std * (m.rx * m.ry).sqrt().min(1.0) as f32;
        let mut col = [0f32; 3];
        let mut wt = [0f32; 1];
        for py in y0..y1 {
            for px in x0..x1 {
                let dx = (px as f64 + 0.5 - cx) / self.sx;
                let dy = (py as f64 + 0.5 - cy) / self.sy;
                let mx = inv * (cs * dx - sn * dy) + m.w * 0.5;
                let my = inv * (sn * dx + cs * dy) + m.h * 0.5;
                if mx < -1.0 || my < -1.0 || mx > m.w + 1.0 || my > m.h + 1.0 {
                    continue;
                }
                let (fx, fy) = ((mx * m.rx) as f32, (my * m.ry) as f32);
                m.weight.sample_zero(fx, fy, &mut wt);
                if wt[0] <= 0.0 {
                    continue;
                }
                m.rgb.sample_zero(fx, fy, &mut col);
                let i = py * w + px;
                let bg = &mut self.scratch_rgb[i * 3..i * 3 + 3];
                for c in 0..3 {
                    let n = rng.normal_f32() * noise_std;
                    bg[c] = (col[c] + n) * wt[0] + bg[c] * (1.0 - wt[0]);
                }
                if self.stamp[i] != self.frame_no {
                    self.stamp[i] = self.frame_no;
                    self.touched.push(i);
                }
            }
        }
    }
}

/// The 480×480 crop of the undistorted canvas: floor resized to 480×480 (bilinear, as
/// `cv2.resize`), pasted at columns 80..560 of a black 640×480 canvas, remapped through
/// the camera's distortion (`cv2.undistort`, constant black border), cropped.
fn undistorted_crop(look: &Look, cam: &Camera) -> ImageF {
    let floor = if look.floor.w == CROP_SIDE && look.floor.h == CROP_SIDE {
        look.floor.clone()
    } else {
        linear_resize(&look.floor, CROP_SIDE, CROP_SIDE)
    };
    let mut out = ImageF::new(CROP_SIDE, CROP_SIDE, 3);
    let x0 = CROP_X0 as isize;
    for y in 0..CROP_SIDE {
        for x in 0..CROP_SIDE {
            // integer pixel centres, as OpenCV's remap
            let (su, sv) = cam.distort_pixel((x as isize + x0) as f64, y as f64);
            let (fu, fv) = (su - CROP_X0, sv);
            let (u0, v0) = (fu.floor(), fv.floor());
            let (au, av) = ((fu - u0) as f32, (fv - v0) as f32);
            for c in 0..3 {
                let get = |uu: isize, vv: isize| -> f32 {
                    if uu < 0 || vv < 0 || uu >= CROP_SIDE as isize || vv >= CROP_SIDE as isize {
                        0.0
                    } else {
                        floor.data[(vv as usize * CROP_SIDE + uu as usize) * 3 + c]
                    }
                };
                let (ui, vi) = (u0 as isize, v0 as isize);
                let a = get(ui, vi) * (1.0 - au) + get(ui + 1, vi) * au;
                let b = get(ui, vi + 1) * (1.0 - au) + get(ui + 1, vi + 1) * au;
                out.data[(y * CROP_SIDE + x) * 3 + c] = a * (1.0 - av) + b * av;
            }
        }
    }
    out
}
