//! Small raster helpers on planar-interleaved f32 images: area resize (OpenCV's
//! INTER_AREA, exact fractional box coverage) and bilinear sampling.

/// An interleaved f32 image with `ch` channels.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageF {
    /// Width (px).
    pub w: usize,
    /// Height (px).
    pub h: usize,
    /// Channels per pixel.
    pub ch: usize,
    /// Row-major interleaved samples.
    pub data: Vec<f32>,
}

impl ImageF {
    /// A zero image.
    pub fn new(w: usize, h: usize, ch: usize) -> Self {
        ImageF {
            w,
            h,
            ch,
            data: vec![0.0; w * h * ch],
        }
    }

    /// From an RGB8 buffer.
    pub fn from_rgb8(w: usize, h: usize, rgb: &[u8]) -> Self {
        ImageF {
            w,
            h,
            ch: 3,
            data: rgb.iter().map(|&v| v as f32).collect(),
        }
    }

    /// Sample at integer pixel, clamped to the border.
    #[inline]
    pub fn at(&self, x: isize, y: isize, c: usize) -> f32 {
        let x = x.clamp(0, self.w as isize - 1) as usize;
        let y = y.clamp(0, self.h as isize - 1) as usize;
        self.data[(y * self.w + x) * self.ch + c]
    }

    /// Bilinear sample with pixel centres at integer+0.5; outside the image → 0
    /// (like `cv2.warpAffine`'s constant border), so markers fade to nothing.
    #[inline]
    pub fn sample_zero(&self, x: f32, y: f32, out: &mut [f32]) {
        let fx = x - 0.5;
        let fy = y - 0.5;
        let x0 = fx.floor();
        let y0 = fy.floor();
        let ax = fx - x0;
        let ay = fy - y0;
        let (x0, y0) = (x0 as isize, y0 as isize);
        for o in out.iter_mut().take(self.ch) {
            *o = 0.0;
        }
        let wts = [
            (0, 0, (1.0 - ax) * (1.0 - ay)),
            (1, 0, ax * (1.0 - ay)),
            (0, 1, (1.0 - ax) * ay),
            (1, 1, ax * ay),
        ];
        for (dx, dy, wt) in wts {
            let xi = x0 + dx;
            let yi = y0 + dy;
            if xi < 0 || yi < 0 || xi >= self.w as isize || yi >= self.h as isize || wt == 0.0 {
                continue;
            }
            let base = (yi as usize * self.w + xi as usize) * self.ch;
            for c in 0..self.ch {
                out[c] += wt * self.data[base + c];
            }
        }
    }

    /// Bilinear sample, border clamped.
    pub fn sample_clamp(&self, x: f64, y: f64, c: usize) -> f32 {
        let fx = x - 0.5;
        let fy = y - 0.5;
        let x0 = fx.floor();
        let y0 = fy.floor();
        let ax = (fx - x0) as f32;
        let ay = (fy - y0) as f32;
        let (x0, y0) = (x0 as isize, y0 as isize);
        let a = self.at(x0, y0, c) * (1.0 - ax) + self.at(x0 + 1, y0, c) * ax;
        let b = self.at(x0, y0 + 1, c) * (1.0 - ax) + self.at(x0 + 1, y0 + 1, c) * ax;
        a * (1.0 - ay) + b * ay
    }
}

/// 1-D coverage weights of an area resize from `src` to `dst` samples: for each
/// destination sample, the (source index, weight) pairs, weights summing to 1.
fn area_weights(src: usize, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| {
            let lo = d as f64 * scale;
            let hi = (d as f64 + 1.0) * scale;
            let mut v = Vec::new();
            let mut s = lo.floor() as usize;
            while (s as f64) < hi && s < src {
                let a = lo.max(s as f64);
                let b = hi.min(s as f64 + 1.0);
                if b > a {
                    v.push((s, ((b - a) / scale) as f32));
                }
                s += 1;
            }
            if v.is_empty() {
                v.push((src.saturating_sub(1).min(lo as usize), 1.0));
            }
            v
        })
        .collect()
}

/// Area resize (box filter with exact fractional coverage, separable). For
/// downscaling this is what OpenCV's INTER_AREA computes; for upscaling it degrades
/// to nearest-ish sampling, which we never rely on.
pub fn area_resize(src: &ImageF, dw: usize, dh: usize) -> ImageF {
    let wx = area_weights(src.w, dw);
    let wy = area_weights(src.h, dh);
    let ch = src.ch;
    // horizontal pass
    let mut tmp = vec![0f32; dw * src.h * ch];
    for y in 0..src.h {
        for (x, ws) in wx.iter().enumerate() {
            for &(s, wt) in ws {
                for c in 0..ch {
                    tmp[(y * dw + x) * ch + c] += wt * src.data[(y * src.w + s) * ch + c];
                }
            }
        }
    }
    let mut out = ImageF::new(dw, dh, ch);
    for (y, ws) in wy.iter().enumerate() {
        for &(s, wt) in ws {
            for x in 0..dw {
                for c in 0..ch {
                    out.data[(y * dw + x) * ch + c] += wt * tmp[(s * dw + x) * ch + c];
                }
            }
        }
    }
    out
}

/// Bilinear resize (OpenCV's default INTER_LINEAR, half-pixel centres).
pub fn linear_resize(src: &ImageF, dw: usize, dh: usize) -> ImageF {
    let mut out = ImageF::new(dw, dh, src.ch);
    let sx = src.w as f64 / dw as f64;
    let sy = src.h as f64 / dh as f64;
    for y in 0..dh {
        for x in 0..dw {
            let u = (x as f64 + 0.5) * sx;
            let v = (y as f64 + 0.5) * sy;
            for c in 0..src.ch {
                out.data[(y * dw + x) * src.ch + c] = src.sample_clamp(u, v, c);
            }
        }
    }
    out
}
