//! A V4L2 capture device (`/dev/videoN`: a UVC webcam on the robot, `vivid` in the VM)
//! as a [`FrameSource`](super::FrameSource).
//!
//! Start-up negotiates the configured size and a pixel format (YUYV preferred, MJPEG and
//! RGB24 accepted, or the one `frames.pixel_format` forces), maps the driver's streaming
//! buffers, starts streaming and waits for the first frame; any surprise there (no
//! device, not a capture device, no usable format, a size the driver rounded) is a
//! typed [`V4l2Error`] before the robot can arm. At run time
//! [`poll`](super::FrameSource::poll) never blocks: it asks the kernel with a zero
//! timeout whether a buffer is done, dequeues the newest, converts it to RGB8 into a
//! buffer allocated at start and re-queues it. An unplugged camera turns into an error
//! per poll (counted by the loop), never a panic.
//!
//! The conversions ([`convert`]) and the format choice ([`format`]) are pure and always
//! built; the device itself ([`V4l2FrameSource`]) needs the crate feature `v4l2`
//! (the `v4l` crate's bindings are generated with bindgen, which needs libclang).

pub mod convert;
#[cfg(feature = "v4l2")]
mod device;
pub mod format;

use std::path::PathBuf;

use thiserror::Error;

pub use convert::ConvertError;
#[cfg(feature = "v4l2")]
pub use device::{V4l2FrameSource, V4l2Options};
pub use format::{CameraFormat, Negotiated, PixelFormatChoice};

/// Default `frames.device`.
pub const DEFAULT_DEVICE: &str = "/dev/video0";

/// Whether this build has the V4L2 source (crate feature `v4l2`).
pub const BUILT: bool = cfg!(feature = "v4l2");

const MARKER_BYTES: [u8; 35] = *b"omnidrive-firmware built with: v4l2";
/// Bytes that a firmware binary built with the V4L2 source carries (and one without it
/// does not), so a tool holding only the file — `omnidrive flash` — can tell whether a
/// config with `frames.source = "v4l2"` will run on it ([`crate::config::Features`]).
pub const MARKER: &[u8] = &MARKER_BYTES;
#[cfg(feature = "v4l2")]
#[used]
static BUILT_WITH_V4L2: [u8; 35] = MARKER_BYTES;

/// What went wrong with the camera.
#[derive(Debug, Error)]
pub enum V4l2Error {
    /// The device node cannot be opened.
    #[error(
        "camera {}: cannot open: {source} (is the camera plugged in and frames.device right? `ls /dev/video*`)",
        path.display()
    )]
    NoDevice {
        /// Device node.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The node is not a streaming video-capture device (a metadata node, an output).
    #[error(
        "camera {device}: {card} ({driver}) is not a streaming video capture device{detail}; UVC cameras have several /dev/video nodes, try the next one"
    )]
    NotCapture {
        /// Device node.
        device: String,
        /// Card name.
        card: String,
        /// Driver name.
        driver: String,
        /// What is missing.
        detail: String,
    },
    /// None of the formats the firmware converts is offered.
    #[error(
        "camera {device} offers {offered}; the firmware needs one of {wanted} (see frames.pixel_format)"
    )]
    NoSupportedFormat {
        /// Device node.
        device: String,
        /// Formats acceptable to the config.
        wanted: String,
        /// Formats the device enumerates.
        offered: String,
    },
    /// The driver answered the format request with another format.
    #[error("camera {device}: asked for {requested}, the driver set {granted}")]
    FormatRefused {
        /// Device node.
        device: String,
        /// Requested.
        requested: CameraFormat,
        /// Granted fourcc.
        granted: String,
    },
    /// The driver does not deliver the configured size.
    #[error(
        "camera {device} delivers {format} at {got_width}x{got_height}, not the configured {width}x{height}: set frames.width/height to a size the camera supports (`v4l2-ctl --list-formats-ext`; the model's preprocessing resizes camera frames to its input)"
    )]
    SizeMismatch {
        /// Device node.
        device: String,
        /// Pixel format.
        format: CameraFormat,
        /// Configured width.
        width: u32,
        /// Configured height.
        height: u32,
        /// Width the driver set.
        got_width: u32,
        /// Height the driver set.
        got_height: u32,
    },
    /// Impossible row/buffer sizes from the driver.
    #[error(
        "camera {device}: {format} {width}x{height} with {bytes_per_line} bytes/line in {size_image}-byte buffers is inconsistent"
    )]
    BadGeometry {
        /// Device node.
        device: String,
        /// Format.
        format: CameraFormat,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Row stride.
        bytes_per_line: u32,
        /// Buffer size.
        size_image: u32,
    },
    /// An ioctl failed at start-up.
    #[error("camera {device}: {what} failed: {source}")]
    Ioctl {
        /// Device node.
        device: String,
        /// The step (`VIDIOC_S_FMT`, mmap buffers, ...).
        what: &'static str,
        /// Cause.
        source: std::io::Error,
    },
    /// Streaming started but no frame came.
    #[error("camera {device}: no frame within {timeout_ms} ms of starting the stream")]
    NoFirstFrame {
        /// Device node.
        device: String,
        /// How long start-up waited.
        timeout_ms: u64,
    },
    /// The device went away at run time (`ENODEV`: USB unplugged), or the driver marked
    /// the stream failed (`POLLERR`/`POLLHUP` without a frame).
    #[error(
        "camera unplugged or its stream failed (ENODEV / POLLHUP): no more frames until the firmware is restarted"
    )]
    Unplugged,
    /// A dequeue/queue failed at run time.
    #[error("camera stream: {0}")]
    Stream(std::io::Error),
    /// The driver flagged the buffer as corrupt (`V4L2_BUF_FLAG_ERROR`).
    #[error("camera delivered a buffer flagged as corrupt (sequence {sequence})")]
    CorruptBuffer {
        /// Driver sequence.
        sequence: u32,
    },
    /// A captured buffer did not convert.
    #[error("camera frame: {0}")]
    Convert(#[from] ConvertError),
}
