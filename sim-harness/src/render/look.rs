//! What the arena looks like: the floor image and the four marker images, either drawn
//! in code (the default, so the project needs no external images) or loaded from
//! robotics-rl-srl's files (`--assets DIR`) to match the original simulator.
use std::path::{Path, PathBuf};

use super::raster::ImageF;
use crate::error::{SimError, SimResult};

/// The markers the renderer can draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MarkerKind {
    /// The robot's tag (48×56, margin 3).
    Robot,
    /// TR target: red square (55×55, margin 4).
    RedSquare,
    /// TC centre: blue square (55×55, margin 4).
    BlueSquare,
    /// TE chaser: yellow T (50×50, margin 4).
    YellowT,
}

impl MarkerKind {
    /// All kinds, in storage order.
    pub const ALL: [MarkerKind; 4] = [
        MarkerKind::Robot,
        MarkerKind::RedSquare,
        MarkerKind::BlueSquare,
        MarkerKind::YellowT,
    ];
    /// File name in robotics-rl-srl's `real_robots/omnirobot_utils/`.
    pub fn file_name(self) -> &'static str {
        match self {
            MarkerKind::Robot => "robot_margin3_pixel_only_tag.png",
            MarkerKind::RedSquare => "red_square.png",
            MarkerKind::BlueSquare => "blue_square.png",
            MarkerKind::YellowT => "yellow_T.jpg",
        }
    }
    /// Blending margin (px) as configured in the original simulator.
    pub fn margin(self) -> usize {
        match self {
            MarkerKind::Robot => 3,
            _ => 4,
        }
    }
    fn index(self) -> usize {
        self as usize
    }
}

/// A marker: its colour image and its blending weight (1 inside, a ramp to 0.3·i/m
/// across the margin, exactly the loops of `MarkerRender.setMarkerImage`).
#[derive(Debug, Clone)]
pub struct MarkerImage {
    /// RGB, 0..255.
    pub rgb: ImageF,
    /// One channel, 0..1.
    pub weight: ImageF,
}

impl MarkerImage {
    /// Builds the weight map from the margin.
    pub fn new(rgb: ImageF, margin: usize) -> MarkerImage {
        let (w, h) = (rgb.w, rgb.h);
        let mut weight = ImageF::new(w, h, 1);
        weight.data.iter_mut().for_each(|v| *v = 1.0);
        let m = margin.min(w / 2).min(h / 2);
        let ramp = |i: usize| i as f32 / m as f32 * 0.3;
        for i in 0..m {
            for x in 0..w {
                weight.data[i * w + x] = ramp(i);
            }
            for y in 0..h {
                weight.data[y * w + i] = ramp(i);
            }
            for x in 0..w {
                weight.data[(h - 1 - i) * w + x] = ramp(i);
            }
            for y in 0..h {
                weight.data[y * w + (w - 1 - i)] = ramp(i);
            }
        }
        MarkerImage { rgb, weight }
    }
}

/// Floor + markers.
#[derive(Debug, Clone)]
pub struct Look {
    /// "procedural" or the asset folder.
    pub name: String,
    /// Square floor photo/texture (any size; resized to 480×480 like the original).
    pub floor: ImageF,
    markers: Vec<MarkerImage>,
}

impl Look {
    /// The marker image of a kind.
    pub fn marker(&self, kind: MarkerKind) -> &MarkerImage {
        &self.markers[kind.index()]
    }

    /// The built-in look: a 640×640 grey-blue tiled floor with fine grain and the four
    /// markers drawn in code at the original sizes and colours.
    pub fn procedural() -> Look {
        let n = 640;
        let mut floor = ImageF::new(n, n, 3);
        for y in 0..n {
            for x in 0..n {
                let tile = (x / 160, y / 160);
                let tint = hash01(tile.0 as u32 * 7 + 3, tile.1 as u32 * 13 + 5) * 14.0 - 7.0;
                let grain = hash01(x as u32, y as u32) * 18.0 - 9.0;
                let blotch = value_noise(x as f32 / 37.0, y as f32 / 37.0) * 16.0 - 8.0;
                let seam = x % 160 < 3 || y % 160 < 3;
                let base = if seam {
                    [92.0, 94.0, 100.0]
                } else {
                    [148.0, 150.0, 158.0]
                };
                let i = (y * n + x) * 3;
                let d = tint + grain + blotch;
                floor.data[i] = (base[0] + d).clamp(0.0, 255.0);
                floor.data[i + 1] = (base[1] + d).clamp(0.0, 255.0);
                floor.data[i + 2] = (base[2] + d * 1.1).clamp(0.0, 255.0);
            }
        }
        let markers = MarkerKind::ALL
            .iter()
            .map(|&k| MarkerImage::new(draw_marker(k), k.margin()))
            .collect();
        Look {
            name: "procedural".into(),
            floor,
            markers,
        }
    }

    /// Loads `back_ground.jpg` and the four marker files from `dir` (read-only; the
    /// files are never copied). The floor must be square, markers 8..=256 px a side.
    pub fn from_dir(dir: &Path) -> SimResult<Look> {
        let meta = std::fs::metadata(dir).map_err(|e| SimError::Asset {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
        if !meta.is_dir() {
            return Err(SimError::Asset {
                path: dir.to_path_buf(),
                reason: "not a directory".into(),
            });
        }
        let floor_path = dir.join("back_ground.jpg");
        let floor = load_rgb(&floor_path)?;
        if floor.w != floor.h || floor.w < 64 {
            return Err(SimError::ImageSize {
                what: floor_path.display().to_string(),
                got_w: floor.w as u32,
                got_h: floor.h as u32,
                expected: "a square floor photo of at least 64×64 (the original is 640×640)".into(),
            });
        }
        let mut markers = Vec::new();
        for k in MarkerKind::ALL {
            let p = dir.join(k.file_name());
            let img = load_rgb(&p)?;
            if !(8..=256).contains(&img.w) || !(8..=256).contains(&img.h) {
                return Err(SimError::ImageSize {
                    what: p.display().to_string(),
                    got_w: img.w as u32,
                    got_h: img.h as u32,
                    expected:
                        "a marker between 8 and 256 px a side (the originals are about 50 px)"
                            .into(),
                });
            }
            markers.push(MarkerImage::new(img, k.margin()));
        }
        Ok(Look {
            name: dir.display().to_string(),
            floor,
            markers,
        })
    }
}

/// Loads an image as RGB (alpha dropped, like `cv2.IMREAD_COLOR`).
fn load_rgb(path: &PathBuf) -> SimResult<ImageF> {
    let img = image::open(path).map_err(|e| SimError::Asset {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let rgb = img.to_rgb8();
    Ok(ImageF::from_rgb8(
        rgb.width() as usize,
        rgb.height() as usize,
        rgb.as_raw(),
    ))
}

fn hash01(x: u32, y: u32) -> f32 {
    let mut h = x.wrapping_mul(0x8DA6_B343) ^ y.wrapping_mul(0xD816_3841) ^ 0x5bd1_e995;
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xFFFF) as f32 / 65535.0
}

fn value_noise(x: f32, y: f32) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let s = |t: f32| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(tx), s(ty));
    let (xi, yi) = (x0 as u32, y0 as u32);
    let a = hash01(xi, yi) * (1.0 - sx) + hash01(xi + 1, yi) * sx;
    let b = hash01(xi, yi + 1) * (1.0 - sx) + hash01(xi + 1, yi + 1) * sx;
    a * (1.0 - sy) + b * sy
}

/// Draws a marker at the original's pixel size.
fn draw_marker(kind: MarkerKind) -> ImageF {
    let (w, h) = match kind {
        MarkerKind::Robot => (48, 56),
        MarkerKind::RedSquare | MarkerKind::BlueSquare => (55, 55),
        MarkerKind::YellowT => (50, 50),
    };
    let mut img = ImageF::new(w, h, 3);
    let mut put = |x: usize, y: usize, c: [f32; 3]| {
        let i = (y * w + x) * 3;
        img.data[i..i + 3].copy_from_slice(&c);
    };
    for y in 0..h {
        for x in 0..w {
            let c = match kind {
                MarkerKind::RedSquare => [205.0, 32.0, 38.0],
                MarkerKind::BlueSquare => [36.0, 62.0, 200.0],
                MarkerKind::YellowT => {
                    let bar = (7..17).contains(&y) && (6..44).contains(&x);
                    let stem = (17..44).contains(&y) && (20..30).contains(&x);
                    if bar || stem {
                        [240.0, 205.0, 25.0]
                    } else {
                        [235.0, 235.0, 230.0]
                    }
                }
                MarkerKind::Robot => {
                    // white margin, black 6-px border, 4×5 grid of fixed bits: an
                    // ArUco-like tag that shows its orientation when rotated.
                    const BITS: [[u8; 4]; 5] = [
                        [1, 0, 1, 1],
                        [0, 1, 1, 0],
                        [1, 1, 0, 0],
                        [0, 0, 1, 0],
                        [1, 0, 0, 1],
                    ];
                    let (ix, iy) = (x as isize - 3, y as isize - 3);
                    let (iw, ih) = (w as isize - 6, h as isize - 6);
                    if ix < 0 || iy < 0 || ix >= iw || iy >= ih {
                        [230.0, 230.0, 230.0]
                    } else if ix < 6 || iy < 6 || ix >= iw - 6 || iy >= ih - 6 {
                        [18.0, 18.0, 18.0]
                    } else {
                        let cx = ((ix - 6) * 4 / (iw - 12)) as usize;
                        let cy = ((iy - 6) * 5 / (ih - 12)) as usize;
                        if BITS[cy.min(4)][cx.min(3)] == 1 {
                            [240.0, 240.0, 240.0]
                        } else {
                            [18.0, 18.0, 18.0]
                        }
                    }
                }
            };
            put(x, y, c);
        }
    }
    img
}
