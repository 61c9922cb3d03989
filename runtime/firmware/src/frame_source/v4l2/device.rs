//! The device side of the V4L2 source: open, negotiate, mmap, stream (see the parent
//! module's docs). Built with the crate feature `v4l2`.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use v4l::buffer::{Flags as BufFlags, Type};
use v4l::capability::Flags as CapFlags;
use v4l::device::Handle;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use super::convert::{self, MjpegDecoder};
use super::format::{self, CameraFormat, Granted, Negotiated, PixelFormatChoice};
use super::{DEFAULT_DEVICE, V4l2Error};
use crate::frame_source::{FrameMeta, FrameSource, FrameSourceError, FrameView, admit};

/// Most done buffers dequeued in one poll (the rest of the queue depth): older ones are
/// dropped unconverted, so a stalled loop catches up on the newest frame at once.
const MAX_DRAIN: usize = 8;

/// How to open the camera.
#[derive(Debug, Clone)]
pub struct V4l2Options {
    /// Device node.
    pub device: PathBuf,
    /// Width the camera must deliver, pixels.
    pub width: u16,
    /// Height, pixels.
    pub height: u16,
    /// Which pixel format(s) to accept.
    pub pixel_format: PixelFormatChoice,
    /// Streaming buffers to allocate (the driver may grant more or fewer).
    pub buffers: u32,
    /// How long start-up waits for the first frame.
    pub first_frame_timeout: Duration,
}

impl V4l2Options {
    /// Defaults for `width × height`: `/dev/video0`, auto format, 4 buffers, 5 s.
    pub fn new(width: u16, height: u16) -> Self {
        Self {
            device: PathBuf::from(DEFAULT_DEVICE),
            width,
            height,
            pixel_format: PixelFormatChoice::Auto,
            buffers: 4,
            first_frame_timeout: Duration::from_secs(5),
        }
    }
}

/// See the module docs.
pub struct V4l2FrameSource {
    // Field order is drop order: stop streaming and unmap before closing the device.
    stream: Stream<'static>,
    handle: Arc<Handle>,
    _device: Device,
    device_name: String,
    driver: String,
    card: String,
    sink: Sink,
    last_sequence: Option<u64>,
    unplugged: bool,
    dropped: u64,
}

/// The converted-frame side, apart from the stream so a buffer borrowed from the stream
/// can be converted into it.
struct Sink {
    negotiated: Negotiated,
    mjpeg: MjpegDecoder,
    rgb: Vec<u8>,
    meta: Option<FrameMeta>,
    fresh: bool,
    last_raw_sequence: Option<u32>,
    sequence_epoch: u64,
    captured: u64,
}

impl std::fmt::Debug for V4l2FrameSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2FrameSource")
            .field("device", &self.device_name)
            .field("driver", &self.driver)
            .field("negotiated", &self.sink.negotiated)
            .field("captured", &self.sink.captured)
            .finish_non_exhaustive()
    }
}

fn is_enodev(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(libc::ENODEV)
}

impl V4l2FrameSource {
    /// Opens and starts the camera; returns once the first frame has been converted.
    pub fn open(opts: &V4l2Options) -> Result<Self, V4l2Error> {
        let name = opts.device.display().to_string();
        let ioctl = |what: &'static str| {
            let name = name.clone();
            move |source| V4l2Error::Ioctl {
                device: name,
                what,
                source,
            }
        };
        let dev = Device::with_path(&opts.device).map_err(|source| V4l2Error::NoDevice {
            path: opts.device.clone(),
            source,
        })?;
        let caps = dev.query_caps().map_err(ioctl("VIDIOC_QUERYCAP"))?;
        let not_capture = |detail: String| V4l2Error::NotCapture {
            device: name.clone(),
            card: caps.card.clone(),
            driver: caps.driver.clone(),
            detail,
        };
        if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE) {
            return Err(not_capture(format!(
                " (capabilities: {})",
                caps.capabilities
            )));
        }
        if !caps.capabilities.contains(CapFlags::STREAMING) {
            return Err(not_capture(" (no streaming I/O)".into()));
        }
        // A node of a multi-node device (an output, metadata) refuses capture ENUM_FMT.
        let offered: Vec<[u8; 4]> = dev
            .enum_formats()
            .map_err(|e| not_capture(format!(" (VIDIOC_ENUM_FMT: {e})")))?
            .iter()
            .map(|d| d.fourcc.repr)
            .collect();
        let fmt = format::choose_format(opts.pixel_format, &offered, &name)?;
        let (w, h) = (opts.width as u32, opts.height as u32);
        let got = dev
            .set_format(&Format::new(w, h, FourCC::new(&fmt.fourcc())))
            .map_err(ioctl("VIDIOC_S_FMT"))?;
        let negotiated = format::check_granted(
            fmt,
            w,
            h,
            Granted {
                fourcc: got.fourcc.repr,
                width: got.width,
                height: got.height,
                bytes_per_line: got.stride,
                size_image: got.size,
            },
            &name,
        )?;
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, opts.buffers.max(2))
            .map_err(ioctl("mmap streaming buffers (VIDIOC_REQBUFS)"))?;
        let handle = stream.handle();
        let mut this = Self {
            stream: {
                stream.set_timeout(opts.first_frame_timeout);
                stream
            },
            handle,
            _device: dev,
            device_name: name.clone(),
            driver: caps.driver.clone(),
            card: caps.card.clone(),
            sink: Sink {
                negotiated,
                mjpeg: MjpegDecoder::new(),
                rgb: vec![0; w as usize * h as usize * 3],
                meta: None,
                fresh: false,
                last_raw_sequence: None,
                sequence_epoch: 0,
                captured: 0,
            },
            last_sequence: None,
            unplugged: false,
            dropped: 0,
        };
        // The first `next` queues every buffer, starts streaming and waits (bounded) for
        // a frame: start-up proves the camera streams in the negotiated format.
        match CaptureStream::next(&mut this.stream) {
            Ok((buf, m)) => {
                let (flags, used, seq, ts) = (m.flags, m.bytesused, m.sequence, m.timestamp);
                this.sink.take(buf, flags, used, seq, ts.sec, ts.usec)?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                return Err(V4l2Error::NoFirstFrame {
                    device: name,
                    timeout_ms: opts.first_frame_timeout.as_millis() as u64,
                });
            }
            Err(e) => return Err(ioctl("start streaming (VIDIOC_STREAMON/DQBUF)")(e)),
        }
        // From now on the stream's own poll must never wait: `pump` only calls `next`
        // after a zero-timeout poll said a buffer is done.
        this.stream.set_timeout(Duration::ZERO);
        Ok(this)
    }

    /// The format and size the driver granted.
    pub fn negotiated(&self) -> Negotiated {
        self.sink.negotiated
    }

    /// Driver and card name (`vivid`, `uvcvideo`; the camera's product name).
    pub fn driver_card(&self) -> (&str, &str) {
        (&self.driver, &self.card)
    }

    /// Frames dequeued and converted.
    pub fn frames_captured(&self) -> u64 {
        self.sink.captured
    }

    /// Frames dequeued but skipped because a newer one was already done.
    pub fn frames_dropped(&self) -> u64 {
        self.dropped
    }

    /// Whether a done buffer is waiting (zero-timeout `poll(2)`); `POLLHUP` or `POLLERR`
    /// without data means the device is gone.
    fn ready(&mut self) -> Result<bool, V4l2Error> {
        let mut pfd = libc::pollfd {
            fd: self.handle.fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, zero timeout.
        let n = unsafe { libc::poll(&mut pfd, 1, 0) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(V4l2Error::Stream(e));
        }
        if pfd.revents & libc::POLLIN != 0 {
            return Ok(true);
        }
        if pfd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
            self.unplugged = true;
            return Err(V4l2Error::Unplugged);
        }
        Ok(false)
    }

    /// Dequeues every done buffer (up to [`MAX_DRAIN`]) and converts the newest.
    fn pump(&mut self) -> Result<(), FrameSourceError> {
        for drained in 1..=MAX_DRAIN {
            if !self.ready()? {
                return Ok(());
            }
            let (buf, m) = match CaptureStream::next(&mut self.stream) {
                Ok(x) => x,
                Err(e) if is_enodev(&e) => {
                    self.unplugged = true;
                    return Err(V4l2Error::Unplugged.into());
                }
                Err(e) => return Err(V4l2Error::Stream(e).into()),
            };
            let (flags, used, seq, ts) = (m.flags, m.bytesused, m.sequence, m.timestamp);
            if drained < MAX_DRAIN {
                // Peek: if another buffer is already done, this one is stale.
                let mut pfd = libc::pollfd {
                    fd: self.handle.fd(),
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one valid pollfd, zero timeout.
                let more =
                    unsafe { libc::poll(&mut pfd, 1, 0) } > 0 && pfd.revents & libc::POLLIN != 0;
                if more {
                    self.dropped += 1;
                    continue;
                }
            }
            // `buf` borrows the mmap'd stream: convert it before the buffer is re-queued.
            return Ok(self.sink.take(buf, flags, used, seq, ts.sec, ts.usec)?);
        }
        Ok(())
    }
}

impl Sink {
    /// Converts one dequeued buffer into `rgb` and records its metadata.
    fn take(
        &mut self,
        buf: &[u8],
        flags: BufFlags,
        bytesused: u32,
        raw_seq: u32,
        sec: i64,
        usec: i64,
    ) -> Result<(), V4l2Error> {
        if flags.contains(BufFlags::ERROR) {
            return Err(V4l2Error::CorruptBuffer { sequence: raw_seq });
        }
        let n = self.negotiated;
        let data = &buf[..(bytesused as usize).min(buf.len())];
        match n.format {
            CameraFormat::Yuyv => {
                convert::yuyv_to_rgb(data, n.width, n.height, n.bytes_per_line, &mut self.rgb)
            }
            CameraFormat::Rgb24 => {
                convert::rgb24_to_rgb(data, n.width, n.height, n.bytes_per_line, &mut self.rgb)
            }
            CameraFormat::Mjpeg => self
                .mjpeg
                .decode_into(data, n.width, n.height, &mut self.rgb),
        }
        .map_err(V4l2Error::from)?;
        // The driver's 32-bit counter, widened so it keeps increasing across a wrap.
        if let Some(prev) = self.last_raw_sequence
            && raw_seq < prev
            && prev - raw_seq > u32::MAX / 2
        {
            self.sequence_epoch += 1 << 32;
        }
        self.last_raw_sequence = Some(raw_seq);
        let timestamp_us = (sec.max(0) as u64) * 1_000_000 + usec.clamp(0, 999_999) as u64;
        self.meta = Some(FrameMeta {
            width: n.width as u16,
            height: n.height as u16,
            sequence: self.sequence_epoch + raw_seq as u64,
            timestamp_us,
        });
        self.fresh = true;
        self.captured += 1;
        Ok(())
    }
}

impl FrameSource for V4l2FrameSource {
    fn poll(&mut self, _now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        if self.unplugged {
            return Err(V4l2Error::Unplugged.into());
        }
        self.pump()?;
        if !self.sink.fresh {
            return Ok(None);
        }
        self.sink.fresh = false;
        let Some(meta) = self.sink.meta else {
            return Ok(None);
        };
        admit(
            &meta,
            self.sink.negotiated.width as u16,
            self.sink.negotiated.height as u16,
            self.last_sequence,
        )?;
        self.last_sequence = Some(meta.sequence);
        Ok(Some(FrameView {
            meta,
            rgb: &self.sink.rgb,
        }))
    }

    /// The device, readable when a buffer is done. Not once it is unplugged: its
    /// `POLLERR` would wake the loop continuously, so an unplugged camera is polled
    /// between CAN waits instead (each poll is a counted error).
    fn ready_fd(&self) -> Option<std::os::fd::RawFd> {
        (!self.unplugged).then(|| self.handle.fd())
    }
}
