//! Where camera frames come from. The control loop only sees [`FrameSource::poll`],
//! which hands out the newest complete frame (if any) as a borrowed RGB8 view of a
//! buffer the source allocated at start-up, so frames cost no heap traffic per tick.
//!
//! * [`socket::SocketFrameSource`] — a local Unix socket fed by the simulator (HIL);
//! * [`replay::ReplayFrameSource`] — a recorded directory (frames as files + an index);
//! * [`shared::SharedFrameSource`] — an in-process slot written by a simulator running in
//!   the same process (the demo and the tests);
//! * `v4l2::V4l2FrameSource` — a V4L2 camera (`/dev/videoN`, YUYV/MJPEG/RGB24 → RGB8),
//!   built with the crate feature `v4l2` (the `v4l` crate's bindings need libclang at
//!   build time); its conversions ([`v4l2::convert`]) are always built.

pub mod replay;
pub mod shared;
pub mod socket;
pub mod v4l2;

use std::os::fd::RawFd;

use thiserror::Error;

use crate::frame_header::HeaderError;

/// Metadata of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Width, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
    /// Producer's frame counter.
    pub sequence: u64,
    /// Capture time, µs.
    pub timestamp_us: u64,
}

/// A complete RGB8 frame borrowed from the source's buffer.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Metadata.
    pub meta: FrameMeta,
    /// `width * height * 3` bytes, row-major RGB.
    pub rgb: &'a [u8],
}

/// What went wrong in a frame source. Transient problems (a peer that disconnected, a
/// malformed message that was skipped) are reported so they can be counted and logged;
/// the loop keeps running either way.
#[derive(Debug, Error)]
pub enum FrameSourceError {
    /// A frame message had a bad header; the connection was dropped to resynchronise.
    #[error("bad frame header from the producer: {0}")]
    Header(#[from] HeaderError),
    /// A frame is larger than the buffer sized from the config at start-up.
    #[error(
        "frame {width}x{height} does not fit the {max_width}x{max_height} buffer set by [frames] max_width/max_height in the config"
    )]
    TooLarge {
        /// Width.
        width: u16,
        /// Height.
        height: u16,
        /// Configured maximum width.
        max_width: u16,
        /// Configured maximum height.
        max_height: u16,
    },
    /// A frame's sequence number did not increase.
    #[error(
        "frame sequence went from {previous} to {got}: the producer restarted or reordered frames"
    )]
    SequenceNotIncreasing {
        /// Last accepted sequence.
        previous: u64,
        /// Sequence received.
        got: u64,
    },
    /// An I/O error (socket, file).
    #[error("frame source I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The V4L2 camera failed (at start-up: cannot arm; at run time: counted per poll).
    #[error(transparent)]
    Camera(#[from] v4l2::V4l2Error),
    /// A replay recording is malformed.
    #[error("replay recording {path}: {what}")]
    Recording {
        /// File concerned.
        path: String,
        /// What is wrong.
        what: String,
    },
}

/// A producer of camera frames.
pub trait FrameSource {
    /// Returns the newest complete frame that became available since the last call, or
    /// `None`. `now_us` is the loop's clock (virtual in lockstep), which replay uses to
    /// release frames on their recorded timestamps. Must not block for long: sources
    /// read what is there and return.
    fn poll(&mut self, now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError>;
    /// A descriptor that `poll(2)` reports readable when [`FrameSource::poll`] may have
    /// a new frame (or an error) to hand out, so the main loop wakes the moment a frame
    /// arrives ([`crate::readiness`]); it may change between calls (a socket source
    /// listens until a producer connects). `None`: the loop polls the source between
    /// CAN waits of at most [`crate::runner::MAX_WAIT`].
    fn ready_fd(&self) -> Option<RawFd> {
        None
    }
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn poll(&mut self, now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        (**self).poll(now_us)
    }
    fn ready_fd(&self) -> Option<RawFd> {
        (**self).ready_fd()
    }
}

/// A source that never produces a frame (teleop-only robots, bus-only tests).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoFrames;

impl FrameSource for NoFrames {
    fn poll(&mut self, _now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        Ok(None)
    }
}

/// Checks a header against the start-up buffer bounds and the last sequence seen.
pub(crate) fn admit(
    meta: &FrameMeta,
    max_width: u16,
    max_height: u16,
    last_sequence: Option<u64>,
) -> Result<(), FrameSourceError> {
    if meta.width > max_width || meta.height > max_height {
        return Err(FrameSourceError::TooLarge {
            width: meta.width,
            height: meta.height,
            max_width,
            max_height,
        });
    }
    if let Some(prev) = last_sequence
        && meta.sequence <= prev
    {
        return Err(FrameSourceError::SequenceNotIncreasing {
            previous: prev,
            got: meta.sequence,
        });
    }
    Ok(())
}
