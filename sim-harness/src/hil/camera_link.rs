//! How rendered camera frames reach the firmware: the in-process frame slot of the
//! firmware's [`SharedFrameSource`](omnidrive_firmware::frame_source::shared), or the Unix
//! stream socket the firmware binary listens on (versioned
//! [`FrameHeader`](omnidrive_firmware::frame_header::FrameHeader) + RGB8 payload).
//!
//! A link numbers its frames itself: the firmware drops any frame whose sequence does
//! not increase (a restarted or reordering producer), so the counter belongs to the link
//! and lives as long as the connection — not to one episode.

use std::io::Write;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use omnidrive_firmware::frame_header::FrameHeader;
use omnidrive_firmware::frame_source::FrameMeta;
use omnidrive_firmware::frame_source::shared::FramePublisher;

use super::failure::{HilError, HilResult};

/// A sink for camera frames.
pub trait CameraLink {
    /// Delivers one RGB8 frame (`width * height * 3` bytes) before the next sync frame
    /// and returns the sequence number it carried (1, 2, 3, … over the link's life).
    fn send(&mut self, width: u16, height: u16, timestamp_us: u64, rgb: &[u8]) -> HilResult<u64>;
}

/// The in-process camera: the firmware's shared frame slot plus the frame counter.
#[derive(Debug)]
pub struct InProcessCamera {
    publisher: FramePublisher,
    sequence: u64,
}

impl InProcessCamera {
    /// Wraps the publishing half of the firmware's shared frame source.
    pub fn new(publisher: FramePublisher) -> Self {
        Self { publisher, sequence: 0 }
    }
}

impl CameraLink for InProcessCamera {
    fn send(&mut self, width: u16, height: u16, timestamp_us: u64, rgb: &[u8]) -> HilResult<u64> {
        self.sequence += 1;
        let meta = FrameMeta { width, height, sequence: self.sequence, timestamp_us };
        self.publisher.publish(meta, rgb)?;
        Ok(self.sequence)
    }
}

/// The client side of the firmware's frame socket (the firmware listens).
#[derive(Debug)]
pub struct SocketCamera {
    path: PathBuf,
    stream: UnixStream,
    sequence: u64,
}

impl SocketCamera {
    /// Connects to `path`, retrying for up to `wait` while the firmware starts.
    pub fn connect(path: &Path, wait: Duration) -> HilResult<Self> {
        let t0 = Instant::now();
        loop {
            match UnixStream::connect(path) {
                Ok(stream) => return Ok(Self { path: path.to_path_buf(), stream, sequence: 0 }),
                Err(e) if t0.elapsed() >= wait => {
                    return Err(HilError::Camera(format!(
                        "cannot connect to the firmware's frame socket {}: {e} (is frames.source = \"socket\"?)",
                        path.display()
                    )));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl CameraLink for SocketCamera {
    fn send(&mut self, width: u16, height: u16, timestamp_us: u64, rgb: &[u8]) -> HilResult<u64> {
        self.sequence += 1;
        let h = FrameHeader::rgb8(width, height, self.sequence, timestamp_us);
        let io = |e: std::io::Error| HilError::Camera(format!("{}: {e}", self.path.display()));
        self.stream.write_all(&h.encode()).map_err(io)?;
        self.stream.write_all(rgb).map_err(io)?;
        Ok(self.sequence)
    }
}
