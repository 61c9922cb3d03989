//! How rendered camera frames reach the firmware: the in-process frame slot of the
//! firmware's [`SharedFrameSource`](omnidrive_firmware::frame_source::shared), or the Unix
//! stream socket the firmware binary listens on (versioned
//! [`FrameHeader`](omnidrive_firmware::frame_header::FrameHeader) + RGB8 payload).

use std::io::Write;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use omnidrive_firmware::frame_header::FrameHeader;
use omnidrive_firmware::frame_source::FrameMeta;
use omnidrive_firmware::frame_source::shared::FramePublisher;

use super::error::{HilError, HilResult};

/// A sink for camera frames.
pub trait CameraLink {
    /// Delivers one RGB8 frame (`width * height * 3` bytes) before the next sync frame.
    fn send(&mut self, width: u16, height: u16, sequence: u64, timestamp_us: u64, rgb: &[u8]) -> HilResult<()>;
}

impl CameraLink for FramePublisher {
    fn send(&mut self, width: u16, height: u16, sequence: u64, timestamp_us: u64, rgb: &[u8]) -> HilResult<()> {
        let meta = FrameMeta { width, height, sequence, timestamp_us };
        Ok(self.publish(meta, rgb)?)
    }
}

/// The client side of the firmware's frame socket (the firmware listens).
#[derive(Debug)]
pub struct SocketCamera {
    path: PathBuf,
    stream: UnixStream,
}

impl SocketCamera {
    /// Connects to `path`, retrying for up to `wait` while the firmware starts.
    pub fn connect(path: &Path, wait: Duration) -> HilResult<Self> {
        let t0 = Instant::now();
        loop {
            match UnixStream::connect(path) {
                Ok(stream) => return Ok(Self { path: path.to_path_buf(), stream }),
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
    fn send(&mut self, width: u16, height: u16, sequence: u64, timestamp_us: u64, rgb: &[u8]) -> HilResult<()> {
        let h = FrameHeader::rgb8(width, height, sequence, timestamp_us);
        let io = |e: std::io::Error| HilError::Camera(format!("{}: {e}", self.path.display()));
        self.stream.write_all(&h.encode()).map_err(io)?;
        self.stream.write_all(rgb).map_err(io)?;
        Ok(())
    }
}
