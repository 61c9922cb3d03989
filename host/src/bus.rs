//! Opening a CAN bus by name for the CLI, and reading/writing `candump -L` logs.
//!
//! The transport is the firmware's own ([`omnidrive_firmware::transport::Transport`]),
//! so the CLI and the robot share one SocketCAN implementation (filters, error frames,
//! `ENOBUFS` handling). `fake` opens an in-process bus that nobody else is on (dry runs
//! and tests); anything else is a SocketCAN interface (`vcan0`, `can0`).

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use omnidrive_firmware::app::open_transport;
use omnidrive_firmware::transport::{Transport, TransportError};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::frame::{
    CandumpError, parse_candump_log_line, write_candump_log_line,
};
use thiserror::Error;

/// Why the host could not use a CAN interface or a candump log (the transport's own
/// `omnidrive_firmware::transport::BusError` is a bus condition such as bus-off).
#[derive(Debug, Error)]
pub enum HostBusError {
    /// The CAN interface could not be opened.
    #[error("cannot open CAN interface {iface:?}")]
    Open {
        /// Interface name as given.
        iface: String,
        /// The transport's reason (AF_CAN missing, no such interface, ...).
        #[source]
        source: TransportError,
    },
    /// A log file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A line of a `candump -L` log is malformed.
    #[error("{path}:{line}: {reason} (line: {text:?})")]
    BadLine {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Parse error.
        reason: CandumpError,
        /// The offending text (truncated to 80 characters).
        text: String,
    },
}

/// Opens `iface` (`fake` = in-process bus; otherwise SocketCAN with the kernel id filter
/// off, so a monitor sees everything on the bus).
pub fn open(iface: &str) -> Result<Box<dyn Transport + Send>, HostBusError> {
    let kernel_filter = false;
    open_transport(iface, kernel_filter).map_err(|source| HostBusError::Open {
        iface: iface.to_string(),
        source,
    })
}

/// One frame of a `candump -L` log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogEntry {
    /// 1-based line number in the file.
    pub line: usize,
    /// Timestamp, µs.
    pub t_us: u64,
    /// The frame.
    pub frame: CanFrame,
}

/// Reads a whole `candump -L` log; blank lines and `#` comments are skipped, the first
/// malformed line is an error naming its line number.
pub fn read_log(path: &Path) -> Result<Vec<LogEntry>, HostBusError> {
    let io = |source| HostBusError::Io {
        path: path.to_path_buf(),
        source,
    };
    let f = File::open(path).map_err(io)?;
    let mut out = Vec::new();
    for (i, line) in BufReader::new(f).lines().enumerate() {
        let line = line.map_err(io)?;
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        match parse_candump_log_line(t) {
            Ok((t_us, _iface, frame)) => out.push(LogEntry {
                line: i + 1,
                t_us,
                frame,
            }),
            Err(reason) => {
                return Err(HostBusError::BadLine {
                    path: path.to_path_buf(),
                    line: i + 1,
                    reason,
                    text: t.chars().take(80).collect(),
                });
            }
        }
    }
    Ok(out)
}

/// Wall-clock time in µs since the Unix epoch (what `candump -L` writes).
pub fn epoch_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Appends `candump -L` lines to a file.
#[derive(Debug)]
pub struct LogWriter {
    out: BufWriter<File>,
    path: PathBuf,
    iface: String,
    line: String,
}

impl LogWriter {
    /// Creates (truncates) `path`; lines name the interface `iface`.
    pub fn create(path: &Path, iface: &str) -> Result<Self, HostBusError> {
        let f = File::create(path).map_err(|source| HostBusError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            out: BufWriter::new(f),
            path: path.to_path_buf(),
            iface: iface.to_string(),
            line: String::with_capacity(64),
        })
    }

    /// Writes one line.
    pub fn write(&mut self, t_us: u64, frame: &CanFrame) -> Result<(), HostBusError> {
        self.line.clear();
        // Writing into a String cannot fail.
        let _ = write_candump_log_line(&mut self.line, t_us, &self.iface, frame);
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|source| HostBusError::Io {
                path: self.path.clone(),
                source,
            })
    }

    /// Flushes buffered lines to the file.
    pub fn flush(&mut self) -> Result<(), HostBusError> {
        self.out.flush().map_err(|source| HostBusError::Io {
            path: self.path.clone(),
            source,
        })
    }
}
