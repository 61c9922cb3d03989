//! [`CanFrame`]: a small, `Copy`, allocation-free classic CAN frame that implements
//! [`embedded_can::Frame`], plus the candump text form (`ID#DATA`, `ID#R`,
//! `(secs) iface ID#DATA` for `candump -L`).
//!
//! The codecs are generic over any `Frame`; this type exists because tests, the
//! firmware, the simulator and no_std users all need one concrete frame that does
//! not depend on a driver crate.

use core::fmt;

use embedded_can::{ExtendedId, Frame, Id, StandardId};

/// A classic CAN 2.0 frame: id, DLC (0..=8), RTR flag and an 8-byte buffer.
///
/// Invariant: `dlc <= 8`; for data frames bytes past `dlc` are zero (so `==`
/// compares frames the way the bus sees them).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: Id,
    dlc: u8,
    rtr: bool,
    data: [u8; 8],
}

impl CanFrame {
    /// The raw id (11 or 29 bits, see [`Frame::is_extended`]).
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(s) => s.as_raw() as u32,
            Id::Extended(e) => e.as_raw(),
        }
    }

    /// Parses the candump "compact" form `ID#HEX` / `ID#R` / `ID#Rn`: 3 hex digits
    /// = standard id, 8 = extended id; up to 8 data bytes, optionally separated by
    /// `.`. Also accepts a full `candump -L` line `(time) iface ID#HEX` (the
    /// timestamp and interface are ignored; see [`parse_candump_log_line`]).
    pub fn parse_candump(text: &str) -> Result<Self, CandumpError> {
        let text = text.trim();
        let frame_part = match text.rsplit_once(' ') {
            Some((_, f)) => f,
            None => text,
        };
        let (id_s, data_s) = frame_part
            .split_once('#')
            .ok_or(CandumpError::MissingHash)?;
        if id_s.is_empty() || !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(CandumpError::BadId);
        }
        let raw = u32::from_str_radix(id_s, 16).map_err(|_| CandumpError::BadId)?;
        let id: Id = match id_s.len() {
            3 => StandardId::new(raw as u16)
                .filter(|_| raw <= 0x7FF)
                .ok_or(CandumpError::BadId)?
                .into(),
            8 => ExtendedId::new(raw).ok_or(CandumpError::BadId)?.into(),
            _ => return Err(CandumpError::BadId),
        };
        if let Some(rest) = data_s.strip_prefix('R') {
            let dlc = match rest {
                "" => 0,
                d if d.len() == 1 => d.parse::<usize>().map_err(|_| CandumpError::BadData)?,
                _ => return Err(CandumpError::BadData),
            };
            return Self::new_remote(id, dlc).ok_or(CandumpError::TooLong);
        }
        let mut buf = [0u8; 8];
        let mut n = 0usize;
        let mut hi: Option<u8> = None;
        for c in data_s.bytes() {
            if c == b'.' && hi.is_none() {
                continue;
            }
            let v = match c {
                b'0'..=b'9' => c - b'0',
                b'a'..=b'f' => c - b'a' + 10,
                b'A'..=b'F' => c - b'A' + 10,
                _ => return Err(CandumpError::BadData),
            };
            match hi.take() {
                None => hi = Some(v),
                Some(h) => {
                    if n == 8 {
                        return Err(CandumpError::TooLong);
                    }
                    buf[n] = (h << 4) | v;
                    n += 1;
                }
            }
        }
        if hi.is_some() {
            return Err(CandumpError::BadData);
        }
        Self::new(id, &buf[..n]).ok_or(CandumpError::TooLong)
    }
}

/// Splits a `candump -L` line `(1700000000.123456) vcan0 02D#...` into its
/// timestamp in µs, interface name and frame.
pub fn parse_candump_log_line(line: &str) -> Result<(u64, &str, CanFrame), CandumpError> {
    let line = line.trim();
    let rest = line.strip_prefix('(').ok_or(CandumpError::BadTimestamp)?;
    let (ts, rest) = rest.split_once(')').ok_or(CandumpError::BadTimestamp)?;
    let (secs, frac) = ts.split_once('.').ok_or(CandumpError::BadTimestamp)?;
    if frac.len() != 6 {
        return Err(CandumpError::BadTimestamp);
    }
    let secs: u64 = secs.parse().map_err(|_| CandumpError::BadTimestamp)?;
    let frac: u64 = frac.parse().map_err(|_| CandumpError::BadTimestamp)?;
    let t_us = secs
        .checked_mul(1_000_000)
        .and_then(|s| s.checked_add(frac))
        .ok_or(CandumpError::BadTimestamp)?;
    let (iface, frame) = rest
        .trim_start()
        .split_once(' ')
        .ok_or(CandumpError::MissingHash)?;
    // python-can's candump writer (and `candump -x`) appends the direction, ` T` (sent) or
    // ` R` (received), after the frame; can-utils reads such lines too, so do we.
    let mut tokens = frame.split_ascii_whitespace();
    let frame = tokens.next().ok_or(CandumpError::MissingHash)?;
    match (tokens.next(), tokens.next()) {
        (None, _) | (Some("T" | "R"), None) => {}
        _ => return Err(CandumpError::TrailingText),
    }
    Ok((t_us, iface, CanFrame::parse_candump(frame)?))
}

/// Writes one `candump -L` line (without newline): `(secs.micros) iface ID#DATA`.
pub fn write_candump_log_line(
    out: &mut dyn fmt::Write,
    t_us: u64,
    iface: &str,
    frame: &CanFrame,
) -> fmt::Result {
    write!(
        out,
        "({}.{:06}) {} {}",
        t_us / 1_000_000,
        t_us % 1_000_000,
        iface,
        frame
    )
}

/// Why a candump text could not be parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CandumpError {
    /// No `#` between id and data.
    MissingHash,
    /// The id is not 3 (standard) or 8 (extended) hex digits in range.
    BadId,
    /// The data is not pairs of hex digits (or `R`/`Rn` for remote frames).
    BadData,
    /// More than 8 data bytes, or a remote DLC above 8.
    TooLong,
    /// A `candump -L` line without a `(seconds.micros)` timestamp.
    BadTimestamp,
    /// Text after the frame other than a direction flag ` T` / ` R`.
    TrailingText,
}

impl fmt::Display for CandumpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            CandumpError::MissingHash => "expected `ID#DATA` (candump format), found no `#`",
            CandumpError::BadId => {
                "the id must be 3 hex digits (<= 7FF) or 8 hex digits (<= 1FFFFFFF)"
            }
            CandumpError::BadData => {
                "the data must be pairs of hex digits, or `R`/`R<dlc>` for a remote frame"
            }
            CandumpError::TooLong => "classic CAN frames carry at most 8 data bytes",
            CandumpError::BadTimestamp => {
                "a candump -L line starts with `(seconds.micros)`, 6 digits after the point"
            }
            CandumpError::TrailingText => {
                "after `ID#DATA` a candump -L line may only carry the direction flag `T` or `R`"
            }
        })
    }
}

impl core::error::Error for CandumpError {}

impl Frame for CanFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            dlc: data.len() as u8,
            rtr: false,
            data: buf,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Self {
            id: id.into(),
            dlc: dlc as u8,
            rtr: true,
            data: [0; 8],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.rtr
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        self.dlc as usize
    }

    fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..self.dlc as usize]
        }
    }
}

/// candump compact form: `02D#000020C00000803E`, `049#R8` for remote frames.
impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.id {
            Id::Standard(s) => write!(f, "{:03X}#", s.as_raw())?,
            Id::Extended(e) => write!(f, "{:08X}#", e.as_raw())?,
        }
        if self.rtr {
            if self.dlc == 0 {
                f.write_str("R")
            } else {
                write!(f, "R{}", self.dlc)
            }
        } else {
            for b in self.data() {
                write!(f, "{b:02X}")?;
            }
            Ok(())
        }
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Buf {
        b: [u8; 96],
        n: usize,
    }
    impl fmt::Write for Buf {
        fn write_str(&mut self, s: &str) -> fmt::Result {
            let end = self.n + s.len();
            if end > self.b.len() {
                return Err(fmt::Error);
            }
            self.b[self.n..end].copy_from_slice(s.as_bytes());
            self.n = end;
            Ok(())
        }
    }

    #[test]
    fn log_line_accepts_python_can_direction_flag() {
        let plain = parse_candump_log_line("(12.000345) vcan0 02D#000020C00000803E").unwrap();
        for flag in [" T", " R", "  R  "] {
            let line = alloc_free_concat("(12.000345) vcan0 02D#000020C00000803E", flag);
            let got = parse_candump_log_line(line.as_str()).unwrap();
            assert_eq!(got.0, 12_000_345);
            assert_eq!(got.1, "vcan0");
            assert_eq!(got.2, plain.2);
        }
        assert_eq!(
            parse_candump_log_line("(12.000345) vcan0 02D#00 X").unwrap_err(),
            CandumpError::TrailingText
        );
        assert_eq!(
            parse_candump_log_line("(12.000345) vcan0 02D#00 T R").unwrap_err(),
            CandumpError::TrailingText
        );
    }

    /// Joins two strings in a fixed buffer (the crate has no `alloc`).
    fn alloc_free_concat(a: &str, b: &str) -> Buf {
        let mut buf = Buf { b: [0; 96], n: 0 };
        fmt::Write::write_str(&mut buf, a).unwrap();
        fmt::Write::write_str(&mut buf, b).unwrap();
        buf
    }

    impl Buf {
        fn as_str(&self) -> &str {
            core::str::from_utf8(&self.b[..self.n]).unwrap()
        }
    }

    #[test]
    fn candump_round_trip() {
        for s in [
            "041#0000000008000000",
            "049#R8",
            "062#",
            "12345678#DEAD",
            "7FF#R",
        ] {
            let f = CanFrame::parse_candump(s).unwrap();
            let mut b = Buf { b: [0; 96], n: 0 };
            fmt::write(&mut b, format_args!("{f}")).unwrap();
            assert_eq!(core::str::from_utf8(&b.b[..b.n]).unwrap(), s);
        }
        assert_eq!(CanFrame::parse_candump("800#00"), Err(CandumpError::BadId));
        assert_eq!(
            CanFrame::parse_candump("02D#000"),
            Err(CandumpError::BadData)
        );
        assert_eq!(
            CanFrame::parse_candump("02D#000000000000000000"),
            Err(CandumpError::TooLong)
        );
        assert_eq!(
            CanFrame::parse_candump("02D"),
            Err(CandumpError::MissingHash)
        );
    }

    #[test]
    fn log_line_round_trip() {
        let f = CanFrame::parse_candump("02D#000020C00000803E").unwrap();
        let mut b = Buf { b: [0; 96], n: 0 };
        write_candump_log_line(&mut b, 12_000_345, "vcan0", &f).unwrap();
        let line = core::str::from_utf8(&b.b[..b.n]).unwrap();
        assert_eq!(line, "(12.000345) vcan0 02D#000020C00000803E");
        assert_eq!(
            parse_candump_log_line(line).unwrap(),
            (12_000_345, "vcan0", f)
        );
    }
}
