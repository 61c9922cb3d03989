//! Console, files and exit status: semihosting on the microcontroller, std on the host.
use core::fmt;

/// Why a host file could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileError {
    /// The file does not exist or cannot be opened.
    NotFound,
    /// The name is longer than the 63 bytes the semihosting call is given.
    NameTooLong,
    /// The file holds more bytes than the buffer.
    TooLarge {
        /// Bytes in the file.
        len: usize,
        /// Bytes the buffer holds.
        capacity: usize,
    },
    /// The host reported a read error.
    Read,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FileError::NotFound => f.write_str("no such file (run from the folder that holds it)"),
            FileError::NameTooLong => f.write_str("file name longer than 63 bytes"),
            FileError::TooLarge { len, capacity } => write!(f, "{len} bytes, more than the {capacity}-byte buffer"),
            FileError::Read => f.write_str("the host reported a read error"),
        }
    }
}

#[cfg(target_os = "none")]
mod imp {
    use super::FileError;
    use core::fmt::{self, Write};
    use cortex_m_semihosting::{debug, hio, nr, syscall};

    pub fn print(args: fmt::Arguments) {
        if let Ok(mut out) = hio::hstdout() {
            let _ = out.write_fmt(args);
        }
    }

    pub fn read_file(name: &str, buf: &mut [u8]) -> Result<usize, FileError> {
        let mut path = [0u8; 64];
        if name.len() >= path.len() {
            return Err(FileError::NameTooLong);
        }
        path[..name.len()].copy_from_slice(name.as_bytes());
        // SAFETY: semihosting calls with a NUL-terminated name and a buffer we own; the
        // host (QEMU) only reads `path` and writes at most `len` bytes into `buf`.
        unsafe {
            let fd = syscall!(OPEN, path.as_ptr(), nr::open::R_BINARY, name.len());
            if fd == usize::MAX {
                return Err(FileError::NotFound);
            }
            let len = syscall!(FLEN, fd);
            let result = if len == usize::MAX {
                Err(FileError::Read)
            } else if len > buf.len() {
                Err(FileError::TooLarge { len, capacity: buf.len() })
            } else {
                // READ returns the number of bytes it did *not* read.
                match syscall!(READ, fd, buf.as_mut_ptr(), len) {
                    0 => Ok(len),
                    _ => Err(FileError::Read),
                }
            };
            syscall!(CLOSE, fd);
            result
        }
    }

    pub fn stack_used() -> Option<usize> {
        unsafe extern "C" {
            // cortex-m-rt's link.x: the stack grows down from _stack_start to _stack_end.
            static _stack_start: u32;
            static _stack_end: u32;
        }
        let top = core::ptr::addr_of!(_stack_start) as usize;
        let bottom = core::ptr::addr_of!(_stack_end) as usize;
        let mut p = bottom;
        // SAFETY: every word between the two symbols is RAM that cortex-m-rt painted
        // (`paint-stack`) before main; reading it has no side effect.
        while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == cortex_m_rt::STACK_PAINT_VALUE {
            p += 4;
        }
        Some(top - p)
    }

    pub fn exit(success: bool) -> ! {
        debug::exit(if success { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
        #[allow(clippy::empty_loop)]
        loop {}
    }
}

#[cfg(not(target_os = "none"))]
mod imp {
    use super::FileError;
    use std::io::Write;

    pub fn print(args: core::fmt::Arguments) {
        let _ = std::io::stdout().write_fmt(args);
    }

    pub fn read_file(name: &str, buf: &mut [u8]) -> Result<usize, FileError> {
        let bytes = std::fs::read(name).map_err(|_| FileError::NotFound)?;
        if bytes.len() > buf.len() {
            return Err(FileError::TooLarge { len: bytes.len(), capacity: buf.len() });
        }
        buf[..bytes.len()].copy_from_slice(&bytes);
        Ok(bytes.len())
    }

    pub fn stack_used() -> Option<usize> {
        None
    }

    pub fn exit(success: bool) -> ! {
        std::process::exit(if success { 0 } else { 1 })
    }
}

/// Bytes as candump writes them: two upper-case hex digits each, no separator.
pub struct Hex<'a>(pub &'a [u8]);

impl fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02X}"))
    }
}

/// Writes to the console (host stdout, or the semihosting console).
pub fn print(args: fmt::Arguments) {
    imp::print(args)
}

/// Reads the host file `name` (relative to the emulator's or the program's working
/// folder) into `buf`; returns its length.
pub fn read_file(name: &str, buf: &mut [u8]) -> Result<usize, FileError> {
    imp::read_file(name, buf)
}

/// The stack's high-water mark so far in bytes (the microcontroller: the part of the
/// stack whose start-up paint is gone), `None` on the host.
pub fn stack_used() -> Option<usize> {
    imp::stack_used()
}

/// Ends the program with a success or failure status (QEMU exits with it).
pub fn exit(success: bool) -> ! {
    imp::exit(success)
}
