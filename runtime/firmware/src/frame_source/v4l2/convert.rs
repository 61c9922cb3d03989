//! Camera pixel formats → packed RGB8, written into a buffer the caller allocated at
//! start-up. Pure functions (no device, no allocation except inside the JPEG decoder, see
//! [`MjpegDecoder`]), so every conversion is unit-tested on the host.

use thiserror::Error;
use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Why a captured buffer could not be converted. Carries numbers only, so reporting it
/// costs nothing on the hot path.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ConvertError {
    /// The driver filled fewer bytes than `stride × height` needs.
    #[error(
        "camera buffer holds {got} bytes, a {width}x{height} frame with {stride}-byte rows needs {need}"
    )]
    ShortBuffer {
        /// Bytes the driver filled.
        got: usize,
        /// Bytes needed.
        need: usize,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Bytes per source row.
        stride: u32,
    },
    /// The destination is not `width × height × 3` bytes.
    #[error("RGB buffer holds {got} bytes, {need} needed")]
    OutputSize {
        /// Destination length.
        got: usize,
        /// `width × height × 3`.
        need: usize,
    },
    /// YUYV packs two pixels per 4 bytes: the width must be even.
    #[error("YUYV needs an even width, got {width}")]
    OddWidth {
        /// Width, pixels.
        width: u32,
    },
    /// A row stride shorter than the row itself.
    #[error("row stride {stride} bytes is shorter than a {width}-pixel row ({row} bytes)")]
    Stride {
        /// Bytes per source row.
        stride: u32,
        /// Width, pixels.
        width: u32,
        /// Bytes a row needs.
        row: usize,
    },
    /// The JPEG's own size differs from the negotiated one.
    #[error("MJPEG frame is {got_width}x{got_height}, the camera was set to {width}x{height}")]
    JpegSize {
        /// JPEG width.
        got_width: u32,
        /// JPEG height.
        got_height: u32,
        /// Negotiated width.
        width: u32,
        /// Negotiated height.
        height: u32,
    },
    /// The JPEG decoder refused the frame (truncated or corrupt MJPEG).
    #[error("MJPEG frame does not decode: {0}")]
    Jpeg(String),
}

#[inline]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// One BT.601 limited-range ("studio swing", Y in 16..=235, chroma in 16..=240: what
/// webcams and V4L2 drivers deliver in YUYV by default) YCbCr sample → RGB, in integer
/// arithmetic with the coefficients scaled by 256 (1.164, 1.596, 0.392, 0.813, 2.017).
/// Integer math because it is exact, deterministic across targets, and runs once per
/// pixel on the robot's CPU in the control loop.
#[inline]
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = 298 * (y as i32 - 16);
    let d = u as i32 - 128;
    let e = v as i32 - 128;
    [
        clamp_u8((c + 409 * e + 128) >> 8),
        clamp_u8((c - 100 * d - 208 * e + 128) >> 8),
        clamp_u8((c + 516 * d + 128) >> 8),
    ]
}

fn check_dst(dst: &[u8], width: u32, height: u32) -> Result<(), ConvertError> {
    let need = width as usize * height as usize * 3;
    if dst.len() != need {
        return Err(ConvertError::OutputSize {
            got: dst.len(),
            need,
        });
    }
    Ok(())
}

fn check_src(
    src: &[u8],
    width: u32,
    height: u32,
    stride: u32,
    bytes_per_pixel: usize,
) -> Result<usize, ConvertError> {
    let row = width as usize * bytes_per_pixel;
    if (stride as usize) < row {
        return Err(ConvertError::Stride { stride, width, row });
    }
    // The last row need not be padded to the stride.
    let need = if height == 0 {
        0
    } else {
        stride as usize * (height as usize - 1) + row
    };
    if src.len() < need {
        return Err(ConvertError::ShortBuffer {
            got: src.len(),
            need,
            width,
            height,
            stride,
        });
    }
    Ok(row)
}

/// Packed YUYV 4:2:2 (`Y0 U Y1 V` per two pixels, rows `stride` bytes apart) → RGB8.
pub fn yuyv_to_rgb(
    src: &[u8],
    width: u32,
    height: u32,
    stride: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    if !width.is_multiple_of(2) {
        return Err(ConvertError::OddWidth { width });
    }
    let row = check_src(src, width, height, stride, 2)?;
    check_dst(dst, width, height)?;
    let out_row = width as usize * 3;
    for (r, out) in dst.chunks_exact_mut(out_row).enumerate() {
        let start = r * stride as usize;
        let line = &src[start..start + row];
        for (quad, px) in line.chunks_exact(4).zip(out.chunks_exact_mut(6)) {
            let (y0, u, y1, v) = (quad[0], quad[1], quad[2], quad[3]);
            px[..3].copy_from_slice(&yuv_to_rgb(y0, u, v));
            px[3..].copy_from_slice(&yuv_to_rgb(y1, u, v));
        }
    }
    Ok(())
}

/// Packed RGB24 (rows `stride` bytes apart) → tightly packed RGB8 (a row copy).
pub fn rgb24_to_rgb(
    src: &[u8],
    width: u32,
    height: u32,
    stride: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    let row = check_src(src, width, height, stride, 3)?;
    check_dst(dst, width, height)?;
    for (r, out) in dst.chunks_exact_mut(row).enumerate() {
        let start = r * stride as usize;
        out.copy_from_slice(&src[start..start + row]);
    }
    Ok(())
}

/// MJPEG (one baseline or progressive JPEG per buffer; the Huffman tables UVC cameras
/// leave out are filled in by the decoder) → RGB8, with `zune-jpeg`.
///
/// The pixels are decoded straight into the caller's buffer, but the decoder itself
/// allocates per frame (its headers, Huffman tables and per-component MCU-row buffers:
/// `zune-jpeg` has no API to reuse them across images). The test
/// `tests/mjpeg_alloc.rs` measures it: 4 allocations, 32 KiB per 640×480 frame with
/// zune-jpeg 0.5.15, the same every frame (nothing grows with the stream); YUYV and
/// RGB24 allocate nothing. Prefer YUYV where the camera offers it at the configured size.
#[derive(Debug, Clone)]
pub struct MjpegDecoder {
    options: DecoderOptions,
}

impl Default for MjpegDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl MjpegDecoder {
    /// A decoder producing RGB.
    pub fn new() -> Self {
        Self {
            options: DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB),
        }
    }

    /// Decodes `jpeg` into `dst`, which must be `width × height × 3` bytes; a JPEG of
    /// another size is an error (the camera changed its mind mid-stream).
    pub fn decode_into(
        &self,
        jpeg: &[u8],
        width: u32,
        height: u32,
        dst: &mut [u8],
    ) -> Result<(), ConvertError> {
        check_dst(dst, width, height)?;
        let mut dec = JpegDecoder::new_with_options(ZCursor::new(jpeg), self.options);
        dec.decode_headers()
            .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
        let (w, h) = dec.dimensions().unwrap_or((0, 0));
        if (w as u32, h as u32) != (width, height) {
            return Err(ConvertError::JpegSize {
                got_width: w as u32,
                got_height: h as u32,
                width,
                height,
            });
        }
        dec.decode_into(dst)
            .map_err(|e| ConvertError::Jpeg(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Full-range RGB → BT.601 limited-range YCbCr (the inverse, in floating point, to
    /// make test inputs independent of the integer code under test).
    fn rgb_to_yuv(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
        let (r, g, b) = (r as f64, g as f64, b as f64);
        let y = 16.0 + (65.481 * r + 128.553 * g + 24.966 * b) / 255.0;
        let u = 128.0 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255.0;
        let v = 128.0 + (112.0 * r - 93.786 * g - 18.214 * b) / 255.0;
        (y.round() as u8, u.round() as u8, v.round() as u8)
    }

    fn close(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
        a.iter()
            .zip(b)
            .all(|(x, y)| (*x as i32 - y as i32).abs() <= tol)
    }

    #[test]
    fn known_colours_within_two_levels() {
        // (Y, U, V) of the BT.601 limited-range primaries, and what they must give.
        let cases = [
            ((81, 90, 240), [255, 0, 0]),
            ((145, 54, 34), [0, 255, 0]),
            ((41, 240, 110), [0, 0, 255]),
            ((235, 128, 128), [255, 255, 255]),
            ((16, 128, 128), [0, 0, 0]),
            ((210, 16, 146), [255, 255, 0]),
        ];
        for ((y, u, v), want) in cases {
            let got = yuv_to_rgb(y, u, v);
            assert!(
                close(got, want, 2),
                "YUV {y},{u},{v} -> {got:?}, want {want:?}"
            );
        }
    }

    #[test]
    fn gray_ramp_is_gray_and_monotonic() {
        let mut prev = 0u8;
        for y in 16..=235u8 {
            let [r, g, b] = yuv_to_rgb(y, 128, 128);
            assert!(r == g && g == b, "Y={y} gives {r},{g},{b}");
            let want = ((y as f64 - 16.0) * 255.0 / 219.0).round() as i32;
            assert!((r as i32 - want).abs() <= 1, "Y={y}: {r} vs {want}");
            assert!(r >= prev);
            prev = r;
        }
        assert_eq!(yuv_to_rgb(0, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(255, 128, 128), [255, 255, 255]);
    }

    #[test]
    fn round_trip_of_random_colours_within_three_levels() {
        // Every 7th level of each channel: 37³ ≈ 50k colours through RGB→YUV→RGB.
        let mut worst = 0;
        for r in (0..=255u8).step_by(7) {
            for g in (0..=255u8).step_by(7) {
                for b in (0..=255u8).step_by(7) {
                    let (y, u, v) = rgb_to_yuv(r, g, b);
                    let got = yuv_to_rgb(y, u, v);
                    for (x, w) in got.iter().zip([r, g, b]) {
                        worst = worst.max((*x as i32 - w as i32).abs());
                    }
                }
            }
        }
        assert!(worst <= 3, "worst round-trip error {worst} levels");
    }

    #[test]
    fn yuyv_frame_with_padded_stride() {
        // 4x2 frame: row 0 red | green, row 1 blue | white, 4 bytes of padding per row.
        let (w, h, stride) = (4u32, 2u32, 12u32);
        let px = |c: (u8, u8, u8), c2: (u8, u8, u8)| [c.0, c.1, c2.0, c.2];
        let red = rgb_to_yuv(255, 0, 0);
        let green = rgb_to_yuv(0, 255, 0);
        let blue = rgb_to_yuv(0, 0, 255);
        let white = rgb_to_yuv(255, 255, 255);
        let mut src = Vec::new();
        src.extend_from_slice(&px(red, red));
        src.extend_from_slice(&px(green, green));
        src.extend_from_slice(&[0xEE; 4]);
        src.extend_from_slice(&px(blue, blue));
        src.extend_from_slice(&px(white, white));
        // last row without padding: allowed
        let mut dst = vec![0u8; 4 * 2 * 3];
        yuyv_to_rgb(&src, w, h, stride, &mut dst).unwrap();
        let want = [
            [255, 0, 0],
            [255, 0, 0],
            [0, 255, 0],
            [0, 255, 0],
            [0, 0, 255],
            [0, 0, 255],
            [255, 255, 255],
            [255, 255, 255],
        ];
        for (i, w) in want.iter().enumerate() {
            let got = [dst[3 * i], dst[3 * i + 1], dst[3 * i + 2]];
            assert!(close(got, *w, 2), "pixel {i}: {got:?} vs {w:?}");
        }
    }

    #[test]
    fn bad_geometry_is_a_typed_error() {
        let mut dst = vec![0u8; 4 * 2 * 3];
        assert_eq!(
            yuyv_to_rgb(&[0; 15], 4, 2, 8, &mut dst),
            Err(ConvertError::ShortBuffer {
                got: 15,
                need: 16,
                width: 4,
                height: 2,
                stride: 8
            })
        );
        assert_eq!(
            yuyv_to_rgb(&[0; 16], 4, 2, 6, &mut dst),
            Err(ConvertError::Stride {
                stride: 6,
                width: 4,
                row: 8
            })
        );
        assert_eq!(
            yuyv_to_rgb(&[0; 16], 3, 2, 8, &mut dst[..18]),
            Err(ConvertError::OddWidth { width: 3 })
        );
        assert_eq!(
            yuyv_to_rgb(&[0; 16], 4, 2, 8, &mut dst[..23]),
            Err(ConvertError::OutputSize { got: 23, need: 24 })
        );
        assert!(matches!(
            rgb24_to_rgb(&[0; 20], 4, 2, 12, &mut dst),
            Err(ConvertError::ShortBuffer { need: 24, .. })
        ));
    }

    #[test]
    fn rgb24_rows_are_copied_without_padding() {
        let src: Vec<u8> = (0..2 * 8).map(|i| i as u8).collect(); // 2 px/row + 2 pad
        let mut dst = vec![0u8; 2 * 2 * 3];
        rgb24_to_rgb(&src, 2, 2, 8, &mut dst).unwrap();
        assert_eq!(dst, [0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13]);
    }

    fn test_image(w: u32, h: u32) -> image::RgbImage {
        // Smooth gradients plus four flat colour blocks: JPEG keeps both within a few
        // levels at quality 95, so a wrong colour conversion or channel order fails.
        image::RgbImage::from_fn(w, h, |x, y| {
            let (bx, by) = (x * 2 / w, y * 2 / h);
            if (x % (w / 2)) < w / 4 && (y % (h / 2)) < h / 4 {
                image::Rgb(match (bx, by) {
                    (0, 0) => [220, 30, 30],
                    (1, 0) => [30, 200, 40],
                    (0, 1) => [40, 40, 210],
                    _ => [230, 230, 230],
                })
            } else {
                image::Rgb([
                    (x * 255 / w) as u8,
                    (y * 255 / h) as u8,
                    ((x + y) * 127 / (w + h)) as u8 + 64,
                ])
            }
        })
    }

    fn encode_jpeg(img: &image::RgbImage, quality: u8) -> Vec<u8> {
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
            .encode_image(img)
            .unwrap();
        out
    }

    #[test]
    fn mjpeg_decodes_close_to_the_source_image() {
        let (w, h) = (64u32, 48u32);
        let img = test_image(w, h);
        let jpeg = encode_jpeg(&img, 95);
        let mut dst = vec![0u8; (w * h * 3) as usize];
        MjpegDecoder::new()
            .decode_into(&jpeg, w, h, &mut dst)
            .unwrap();
        let src = img.as_raw();
        let mean_abs: f64 = src
            .iter()
            .zip(&dst)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / src.len() as f64;
        // Centre of each flat block: the colour itself within a few levels.
        for (x, y) in [(8, 6), (40, 6), (8, 30), (40, 30)] {
            let i = ((y * w + x) * 3) as usize;
            for c in 0..3 {
                let d = (src[i + c] as i32 - dst[i + c] as i32).abs();
                assert!(
                    d <= 6,
                    "block pixel ({x},{y}) channel {c}: {} vs {}",
                    dst[i + c],
                    src[i + c]
                );
            }
        }
        assert!(mean_abs < 3.0, "mean abs error {mean_abs:.2} levels");
    }

    #[test]
    fn mjpeg_of_the_wrong_size_or_corrupt_is_a_typed_error() {
        let img = test_image(32, 16);
        let jpeg = encode_jpeg(&img, 90);
        let mut dst = vec![0u8; 32 * 32 * 3];
        assert_eq!(
            MjpegDecoder::new().decode_into(&jpeg, 32, 32, &mut dst),
            Err(ConvertError::JpegSize {
                got_width: 32,
                got_height: 16,
                width: 32,
                height: 32
            })
        );
        let mut dst = vec![0u8; 32 * 16 * 3];
        assert!(matches!(
            MjpegDecoder::new().decode_into(&jpeg[..20], 32, 16, &mut dst),
            Err(ConvertError::Jpeg(_))
        ));
        assert!(matches!(
            MjpegDecoder::new().decode_into(&[0u8; 64], 32, 16, &mut dst),
            Err(ConvertError::Jpeg(_))
        ));
    }
}
