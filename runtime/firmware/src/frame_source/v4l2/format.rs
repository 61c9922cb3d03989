//! Which pixel format to ask the camera for, and whether what it granted is usable:
//! pure functions over fourcc lists and sizes, so the choices are unit-tested without a
//! device.

use std::fmt;

use serde::Deserialize;

use super::V4l2Error;

/// A pixel format the firmware can convert to RGB8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFormat {
    /// Packed YUYV 4:2:2, BT.601 limited range (every UVC webcam offers it).
    Yuyv,
    /// Motion JPEG (decoded with `zune-jpeg`; allocates per frame, see
    /// [`MjpegDecoder`](super::convert::MjpegDecoder)).
    Mjpeg,
    /// Packed 8-bit RGB (no conversion).
    Rgb24,
}

impl CameraFormat {
    /// The V4L2 fourcc.
    pub const fn fourcc(self) -> [u8; 4] {
        match self {
            Self::Yuyv => *b"YUYV",
            Self::Mjpeg => *b"MJPG",
            Self::Rgb24 => *b"RGB3",
        }
    }

    /// The format of a fourcc, if the firmware converts it.
    pub fn from_fourcc(fourcc: [u8; 4]) -> Option<Self> {
        [Self::Yuyv, Self::Mjpeg, Self::Rgb24]
            .into_iter()
            .find(|f| f.fourcc() == fourcc)
    }

    /// Bytes per pixel of a row (`None` for compressed MJPEG).
    pub const fn bytes_per_pixel(self) -> Option<u32> {
        match self {
            Self::Yuyv => Some(2),
            Self::Rgb24 => Some(3),
            Self::Mjpeg => None,
        }
    }
}

impl fmt::Display for CameraFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Yuyv => "YUYV",
            Self::Mjpeg => "MJPEG",
            Self::Rgb24 => "RGB24",
        })
    }
}

/// `frames.pixel_format` in the config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelFormatChoice {
    /// The first the camera offers of YUYV, MJPEG, RGB24 (in that order: YUYV costs no
    /// allocation and little CPU, MJPEG is what many cameras need at high resolutions).
    #[default]
    Auto,
    /// Only YUYV.
    Yuyv,
    /// Only MJPEG.
    Mjpeg,
    /// Only RGB24.
    Rgb24,
}

/// Renders a fourcc for messages (`"YUYV"`, or hex when not printable).
pub fn fourcc_str(fourcc: [u8; 4]) -> String {
    if fourcc.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        fourcc.iter().map(|&b| b as char).collect()
    } else {
        format!("0x{:08x}", u32::from_le_bytes(fourcc))
    }
}

/// Picks the format to request from the fourccs the device `offered`
/// (`VIDIOC_ENUM_FMT`), or says why none fits.
pub fn choose_format(
    choice: PixelFormatChoice,
    offered: &[[u8; 4]],
    device: &str,
) -> Result<CameraFormat, V4l2Error> {
    let order: &[CameraFormat] = match choice {
        PixelFormatChoice::Auto => &[CameraFormat::Yuyv, CameraFormat::Mjpeg, CameraFormat::Rgb24],
        PixelFormatChoice::Yuyv => &[CameraFormat::Yuyv],
        PixelFormatChoice::Mjpeg => &[CameraFormat::Mjpeg],
        PixelFormatChoice::Rgb24 => &[CameraFormat::Rgb24],
    };
    order
        .iter()
        .copied()
        .find(|f| offered.contains(&f.fourcc()))
        .ok_or_else(|| V4l2Error::NoSupportedFormat {
            device: device.into(),
            wanted: order
                .iter()
                .map(|f| f.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            offered: offered
                .iter()
                .map(|f| fourcc_str(*f))
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// What the driver granted (`VIDIOC_S_FMT`'s answer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Negotiated {
    /// Pixel format.
    pub format: CameraFormat,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row (uncompressed formats; may include padding).
    pub bytes_per_line: u32,
    /// Size of one buffer, bytes.
    pub size_image: u32,
}

impl fmt::Display for Negotiated {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}x{} ({} bytes/line, {} bytes/buffer)",
            self.format, self.width, self.height, self.bytes_per_line, self.size_image
        )
    }
}

/// The driver's answer to `VIDIOC_S_FMT`, as raw numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Granted {
    /// Pixel format fourcc.
    pub fourcc: [u8; 4],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row.
    pub bytes_per_line: u32,
    /// Bytes per buffer.
    pub size_image: u32,
}

/// Checks the driver's answer to a request for `format` at `width × height`: drivers
/// silently round to the nearest size they support (vivid's webcam input: 320×180,
/// 640×360, 640×480, ...) or swap the format, and the firmware's buffers and the
/// model check are sized from the config, so any difference stops start-up with the
/// sizes in the message.
pub fn check_granted(
    requested: CameraFormat,
    width: u32,
    height: u32,
    granted: Granted,
    device: &str,
) -> Result<Negotiated, V4l2Error> {
    let Granted {
        fourcc: granted_fourcc,
        width: granted_width,
        height: granted_height,
        bytes_per_line,
        size_image,
    } = granted;
    if granted_fourcc != requested.fourcc() {
        return Err(V4l2Error::FormatRefused {
            device: device.into(),
            requested,
            granted: fourcc_str(granted_fourcc),
        });
    }
    if (granted_width, granted_height) != (width, height) {
        return Err(V4l2Error::SizeMismatch {
            device: device.into(),
            format: requested,
            width,
            height,
            got_width: granted_width,
            got_height: granted_height,
        });
    }
    if let Some(bpp) = requested.bytes_per_pixel() {
        let row = width * bpp;
        if bytes_per_line < row
            || (size_image as u64)
                < bytes_per_line as u64 * (height as u64).saturating_sub(1) + row as u64
        {
            return Err(V4l2Error::BadGeometry {
                device: device.into(),
                bytes_per_line,
                size_image,
                format: requested,
                width,
                height,
            });
        }
    }
    Ok(Negotiated {
        format: requested,
        width,
        height,
        bytes_per_line,
        size_image,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEV: &str = "/dev/video0";

    fn g(
        fourcc: [u8; 4],
        width: u32,
        height: u32,
        bytes_per_line: u32,
        size_image: u32,
    ) -> Granted {
        Granted {
            fourcc,
            width,
            height,
            bytes_per_line,
            size_image,
        }
    }

    #[test]
    fn auto_prefers_yuyv_then_mjpeg_then_rgb24() {
        let all = [*b"RGB3", *b"MJPG", *b"YUYV", *b"NV12"];
        assert_eq!(
            choose_format(PixelFormatChoice::Auto, &all, DEV).unwrap(),
            CameraFormat::Yuyv
        );
        assert_eq!(
            choose_format(PixelFormatChoice::Auto, &all[..2], DEV).unwrap(),
            CameraFormat::Mjpeg
        );
        assert_eq!(
            choose_format(PixelFormatChoice::Auto, &all[..1], DEV).unwrap(),
            CameraFormat::Rgb24
        );
        assert_eq!(
            choose_format(PixelFormatChoice::Rgb24, &all, DEV).unwrap(),
            CameraFormat::Rgb24
        );
        assert_eq!(
            choose_format(PixelFormatChoice::Mjpeg, &all, DEV).unwrap(),
            CameraFormat::Mjpeg
        );
    }

    #[test]
    fn nothing_usable_names_both_lists() {
        let err =
            choose_format(PixelFormatChoice::Auto, &[*b"NV12", [1, 2, 3, 4]], DEV).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, V4l2Error::NoSupportedFormat { .. }));
        assert!(
            msg.contains("YUYV, MJPEG, RGB24") && msg.contains("NV12, 0x04030201"),
            "{msg}"
        );
        let err = choose_format(PixelFormatChoice::Mjpeg, &[*b"YUYV"], DEV).unwrap_err();
        assert!(err.to_string().contains("offers YUYV"), "{err}");
    }

    #[test]
    fn granted_size_must_be_the_configured_one() {
        let ok = check_granted(
            CameraFormat::Yuyv,
            640,
            480,
            g(*b"YUYV", 640, 480, 1280, 614_400),
            DEV,
        )
        .unwrap();
        assert_eq!(
            ok.to_string(),
            "YUYV 640x480 (1280 bytes/line, 614400 bytes/buffer)"
        );
        let err = check_granted(
            CameraFormat::Yuyv,
            224,
            224,
            g(*b"YUYV", 320, 180, 640, 115_200),
            DEV,
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                V4l2Error::SizeMismatch {
                    width: 224,
                    height: 224,
                    got_width: 320,
                    got_height: 180,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("320x180"), "{err}");
        let err = check_granted(
            CameraFormat::Mjpeg,
            640,
            480,
            g(*b"YUYV", 640, 480, 1280, 614_400),
            DEV,
        )
        .unwrap_err();
        assert!(matches!(err, V4l2Error::FormatRefused { .. }), "{err:?}");
        let err = check_granted(
            CameraFormat::Rgb24,
            640,
            480,
            g(*b"RGB3", 640, 480, 1280, 614_400),
            DEV,
        )
        .unwrap_err();
        assert!(matches!(err, V4l2Error::BadGeometry { .. }), "{err:?}");
        // MJPEG has no row geometry to check.
        check_granted(
            CameraFormat::Mjpeg,
            640,
            480,
            g(*b"MJPG", 640, 480, 0, 300_000),
            DEV,
        )
        .unwrap();
    }

    #[test]
    fn fourccs_round_trip() {
        for f in [CameraFormat::Yuyv, CameraFormat::Mjpeg, CameraFormat::Rgb24] {
            assert_eq!(CameraFormat::from_fourcc(f.fourcc()), Some(f));
        }
        assert_eq!(CameraFormat::from_fourcc(*b"NV12"), None);
    }
}
