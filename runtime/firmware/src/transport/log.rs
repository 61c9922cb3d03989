//! A [`Transport`] wrapper that appends every frame sent and received to a `candump -L`
//! log (`(secs.micros) iface ID#DATA`), readable by can-utils, python-can and cantools.
//! Lines go through a buffer allocated at start-up; the clock is the firmware's.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::time::Duration;

use omnidrive_wheel_control::protocol::CanFrame;

use super::{RxEvent, Transport, TransportError};

/// See the module docs.
#[derive(Debug)]
pub struct LoggingTransport<T> {
    inner: T,
    out: BufWriter<File>,
    iface: String,
    start: std::time::Instant,
    last_flush: std::time::Instant,
}

/// The log is flushed at least this often, so a live `tail -f` sees the traffic.
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

impl<T: Transport> LoggingTransport<T> {
    /// Logs `inner`'s traffic to `file`, naming the interface `iface` in each line.
    pub fn new(inner: T, file: File, iface: &str) -> Self {
        Self {
            inner,
            out: BufWriter::with_capacity(64 * 1024, file),
            iface: iface.into(),
            start: std::time::Instant::now(),
            last_flush: std::time::Instant::now(),
        }
    }

    fn log(&mut self, f: &CanFrame) {
        let t = self.start.elapsed();
        // A failing log must not stop the robot; the frame itself is unaffected.
        let _ = writeln!(
            self.out,
            "({}.{:06}) {} {}",
            t.as_secs(),
            t.subsec_micros(),
            self.iface,
            f
        );
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            let _ = self.out.flush();
            self.last_flush = std::time::Instant::now();
        }
    }

    /// Flushes the log.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

impl<T: Transport> Transport for LoggingTransport<T> {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, TransportError> {
        let r = self.inner.recv(timeout)?;
        if let Some(RxEvent::Frame(f)) = &r {
            self.log(f);
        }
        Ok(r)
    }
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.inner.send(frame)?;
        self.log(frame);
        Ok(())
    }

    fn ready_fd(&self) -> Option<std::os::fd::RawFd> {
        self.inner.ready_fd()
    }
}

impl<T> Drop for LoggingTransport<T> {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}
