//! Frames from the simulator over a local Unix stream socket.
//!
//! The firmware *listens* on the configured path (a stale socket file is replaced) and
//! accepts one producer at a time, so the simulator and the firmware can be started in
//! any order and the simulator may reconnect. Each message is a
//! [`frame_header`](crate::frame_header) header followed by its payload. Reads are
//! non-blocking and resumable: a frame split across many reads is assembled in a buffer
//! allocated once at start-up, and the newest complete frame is handed out.
//!
//! On a bad header the connection is dropped (a byte stream cannot be resynchronised
//! safely) and the error is returned for counting; the next producer to connect starts
//! clean.

use std::io::{ErrorKind, Read};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::{FrameMeta, FrameSource, FrameSourceError, FrameView, admit};
use crate::frame_header::{self, HEADER_LEN};

/// Most complete frames consumed in one [`poll`](FrameSource::poll): bounds the time a
/// flooding producer can steal from the control tick.
const MAX_FRAMES_PER_POLL: usize = 4;

/// See the module docs.
#[derive(Debug)]
pub struct SocketFrameSource {
    path: PathBuf,
    listener: UnixListener,
    stream: Option<UnixStream>,
    header: [u8; HEADER_LEN],
    header_filled: usize,
    current: Option<FrameMeta>,
    filling: Vec<u8>,
    filled: usize,
    ready: Vec<u8>,
    ready_meta: Option<FrameMeta>,
    fresh: bool,
    last_sequence: Option<u64>,
    max_width: u16,
    max_height: u16,
    frames_received: u64,
}

impl SocketFrameSource {
    /// Binds `path` (replacing a stale socket file) and sizes the buffers for frames up
    /// to `max_width × max_height` RGB8.
    pub fn bind(path: &Path, max_width: u16, max_height: u16) -> Result<Self, FrameSourceError> {
        match std::fs::remove_file(path) {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(e) => return Err(e.into()),
        }
        let listener = UnixListener::bind(path)?;
        listener.set_nonblocking(true)?;
        let cap = max_width as usize * max_height as usize * 3;
        Ok(Self {
            path: path.to_path_buf(),
            listener,
            stream: None,
            header: [0; HEADER_LEN],
            header_filled: 0,
            current: None,
            filling: vec![0; cap],
            filled: 0,
            ready: vec![0; cap],
            ready_meta: None,
            fresh: false,
            last_sequence: None,
            max_width,
            max_height,
            frames_received: 0,
        })
    }

    /// The socket path the simulator should connect to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Complete frames received so far.
    pub fn frames_received(&self) -> u64 {
        self.frames_received
    }

    /// Whether a producer is connected.
    pub fn connected(&self) -> bool {
        self.stream.is_some()
    }

    /// Waits up to `timeout` for the next complete frame (used in lockstep, where the
    /// simulator announces a frame and the firmware must not tick before it arrived).
    pub fn wait_frame(&mut self, timeout: Duration) -> Result<bool, FrameSourceError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            self.pump()?;
            if self.fresh {
                return Ok(true);
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            match &self.stream {
                Some(s) => {
                    // Block in the kernel for the rest of the wait instead of spinning.
                    s.set_nonblocking(false)?;
                    s.set_read_timeout(Some((deadline - now).max(Duration::from_micros(100))))?;
                    let r = self.read_some(true);
                    if let Some(s) = &self.stream {
                        s.set_nonblocking(true)?;
                    }
                    r?;
                }
                None => std::thread::sleep((deadline - now).min(Duration::from_millis(1))),
            }
        }
    }

    fn drop_connection(&mut self) {
        self.stream = None;
        self.header_filled = 0;
        self.current = None;
        self.filled = 0;
        self.last_sequence = None;
    }

    /// Reads from the stream until it would block (or one read when `once`), assembling
    /// frames. Returns Ok even when the peer went away (the source just waits for the
    /// next one).
    fn read_some(&mut self, once: bool) -> Result<(), FrameSourceError> {
        let mut frames = 0;
        loop {
            let Some(stream) = self.stream.as_mut() else {
                return Ok(());
            };
            let res = match self.current {
                None => stream.read(&mut self.header[self.header_filled..]),
                Some(meta) => {
                    let need = meta.width as usize * meta.height as usize * 3;
                    stream.read(&mut self.filling[self.filled..need])
                }
            };
            match res {
                Ok(0) => {
                    self.drop_connection();
                    return Ok(());
                }
                Ok(n) => match self.current {
                    None => {
                        self.header_filled += n;
                        if self.header_filled == HEADER_LEN {
                            self.header_filled = 0;
                            let h = match frame_header::decode(&self.header) {
                                Ok(h) => h,
                                Err(e) => {
                                    self.drop_connection();
                                    return Err(e.into());
                                }
                            };
                            let meta = FrameMeta {
                                width: h.width,
                                height: h.height,
                                sequence: h.sequence,
                                timestamp_us: h.timestamp_us,
                            };
                            if let Err(e) = admit(&meta, self.max_width, self.max_height, None) {
                                self.drop_connection();
                                return Err(e);
                            }
                            self.current = Some(meta);
                            self.filled = 0;
                        }
                    }
                    Some(meta) => {
                        self.filled += n;
                        if self.filled == meta.width as usize * meta.height as usize * 3 {
                            self.current = None;
                            self.filled = 0;
                            if let Err(e) =
                                admit(&meta, self.max_width, self.max_height, self.last_sequence)
                            {
                                return Err(e);
                            }
                            self.last_sequence = Some(meta.sequence);
                            core::mem::swap(&mut self.filling, &mut self.ready);
                            self.ready_meta = Some(meta);
                            self.fresh = true;
                            self.frames_received += 1;
                            frames += 1;
                            if once || frames >= MAX_FRAMES_PER_POLL {
                                return Ok(());
                            }
                        }
                    }
                },
                Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => {
                    self.drop_connection();
                    return Err(e.into());
                }
            }
            if once {
                return Ok(());
            }
        }
    }

    fn pump(&mut self) -> Result<(), FrameSourceError> {
        if self.stream.is_none() {
            match self.listener.accept() {
                Ok((s, _)) => {
                    s.set_nonblocking(true)?;
                    self.stream = Some(s);
                    self.drop_partial();
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                Err(e) => return Err(e.into()),
            }
        }
        self.read_some(false)
    }

    fn drop_partial(&mut self) {
        self.header_filled = 0;
        self.current = None;
        self.filled = 0;
        self.last_sequence = None;
    }
}

impl FrameSource for SocketFrameSource {
    fn poll(&mut self, _now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        self.pump()?;
        if !self.fresh {
            return Ok(None);
        }
        self.fresh = false;
        match self.ready_meta {
            Some(meta) => {
                let n = meta.width as usize * meta.height as usize * 3;
                Ok(Some(FrameView {
                    meta,
                    rgb: &self.ready[..n],
                }))
            }
            None => Ok(None),
        }
    }

    /// The producer's connection, or the listener until one connects (its next
    /// `accept` is the news).
    fn ready_fd(&self) -> Option<std::os::fd::RawFd> {
        use std::os::fd::AsRawFd;
        Some(match &self.stream {
            Some(s) => s.as_raw_fd(),
            None => self.listener.as_raw_fd(),
        })
    }
}

impl Drop for SocketFrameSource {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_header::FrameHeader;
    use std::io::Write;

    fn sock_path(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("omnidrive-fw-{}-{}.sock", tag, std::process::id()))
    }

    fn frame_bytes(w: u16, h: u16, seq: u64, fill: u8) -> Vec<u8> {
        let mut v = FrameHeader::rgb8(w, h, seq, seq * 50_000).encode().to_vec();
        v.extend(std::iter::repeat_n(fill, w as usize * h as usize * 3));
        v
    }

    #[test]
    fn assembles_split_frames_and_keeps_the_newest() {
        let p = sock_path("split");
        let mut src = SocketFrameSource::bind(&p, 8, 8).unwrap();
        assert!(src.poll(0).unwrap().is_none());
        let mut client = UnixStream::connect(&p).unwrap();
        let f1 = frame_bytes(4, 2, 1, 10);
        // Header in two pieces, payload in three.
        client.write_all(&f1[..7]).unwrap();
        assert!(src.poll(0).unwrap().is_none());
        client.write_all(&f1[7..45]).unwrap();
        assert!(src.poll(0).unwrap().is_none());
        client.write_all(&f1[45..]).unwrap();
        let v = src.poll(0).unwrap().expect("frame 1");
        assert_eq!(
            (
                v.meta.width,
                v.meta.height,
                v.meta.sequence,
                v.meta.timestamp_us
            ),
            (4, 2, 1, 50_000)
        );
        assert_eq!(v.rgb.len(), 24);
        assert!(v.rgb.iter().all(|&b| b == 10));
        assert!(src.poll(0).unwrap().is_none(), "a frame is handed out once");
        client.write_all(&frame_bytes(4, 2, 2, 20)).unwrap();
        client.write_all(&frame_bytes(3, 3, 3, 30)).unwrap();
        assert!(src.wait_frame(Duration::from_secs(2)).unwrap());
        let v = src.poll(0).unwrap().expect("newest");
        assert_eq!(v.meta.sequence, 3);
        assert_eq!(v.rgb.len(), 27);
        assert!(v.rgb.iter().all(|&b| b == 30));
        assert_eq!(src.frames_received(), 3);
    }

    #[test]
    fn garbage_drops_the_connection_and_a_new_producer_works() {
        let p = sock_path("garbage");
        let mut src = SocketFrameSource::bind(&p, 8, 8).unwrap();
        let mut bad = UnixStream::connect(&p).unwrap();
        bad.write_all(&[0x55u8; 40]).unwrap();
        let mut err = None;
        for _ in 0..100 {
            match src.poll(0) {
                Err(e) => {
                    err = Some(e);
                    break;
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        assert!(matches!(err, Some(FrameSourceError::Header(_))), "{err:?}");
        assert!(!src.connected());
        // Too-large frame is refused as well.
        let mut big = UnixStream::connect(&p).unwrap();
        big.write_all(&frame_bytes(9, 1, 1, 0)).unwrap();
        let mut err = None;
        for _ in 0..100 {
            match src.poll(0) {
                Err(e) => {
                    err = Some(e);
                    break;
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        assert!(
            matches!(err, Some(FrameSourceError::TooLarge { width: 9, .. })),
            "{err:?}"
        );
        drop(bad);
        drop(big);
        let mut good = UnixStream::connect(&p).unwrap();
        good.write_all(&frame_bytes(2, 2, 5, 1)).unwrap();
        assert!(src.wait_frame(Duration::from_secs(2)).unwrap());
        assert_eq!(src.poll(0).unwrap().unwrap().meta.sequence, 5);
    }

    #[test]
    fn non_increasing_sequence_is_refused() {
        let p = sock_path("seq");
        let mut src = SocketFrameSource::bind(&p, 8, 8).unwrap();
        let mut c = UnixStream::connect(&p).unwrap();
        c.write_all(&frame_bytes(2, 2, 5, 1)).unwrap();
        assert!(src.wait_frame(Duration::from_secs(2)).unwrap());
        assert_eq!(src.poll(0).unwrap().unwrap().meta.sequence, 5);
        c.write_all(&frame_bytes(2, 2, 5, 1)).unwrap();
        let mut err = None;
        for _ in 0..200 {
            match src.poll(0) {
                Err(e) => {
                    err = Some(e);
                    break;
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        assert!(
            matches!(
                err,
                Some(FrameSourceError::SequenceNotIncreasing {
                    previous: 5,
                    got: 5
                })
            ),
            "{err:?}"
        );
    }
}
