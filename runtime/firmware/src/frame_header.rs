//! The camera-frame wire header used on the simulator's local socket and in replay
//! recordings: every frame is `header (40 bytes) ++ payload (payload_len bytes)`, so a
//! reader can resynchronise on message boundaries and refuse anything it does not
//! understand before it touches the pixels.
//!
//! # Layout (version 1, little-endian)
//!
//! | bytes | field | meaning |
//! |---|---|---|
//! | `0..4` | magic | [`MAGIC`] = `b"ODFM"` |
//! | `4..6` | version | `u16`, [`VERSION`]; any other value is refused |
//! | `6..8` | header_len | `u16`, = [`HEADER_LEN`] (lets a later version grow the header) |
//! | `8..12` | payload_len | `u32`, bytes that follow = width × height × bytes per pixel |
//! | `12..14` | width | `u16`, pixels, `1..=`[`MAX_SIDE`] |
//! | `14..16` | height | `u16`, pixels, `1..=`[`MAX_SIDE`] |
//! | `16` | pixel_format | `u8`, [`PixelFormat`] (1 = RGB8, row-major, no padding) |
//! | `17..24` | reserved | zero |
//! | `24..32` | sequence | `u64`, frame counter of the producer (strictly increasing) |
//! | `32..40` | timestamp_us | `u64`, capture time in µs (virtual time in lockstep HIL) |
//!
//! The decoder is a pure function of a byte slice ([`decode`]) that never panics and
//! never allocates, which is what the fuzz target and the property tests drive.
//!
//! ```
//! use omnidrive_firmware::frame_header::{FrameHeader, PixelFormat, decode, HEADER_LEN};
//! let h = FrameHeader::rgb8(64, 48, 7, 1_000);
//! let bytes = h.encode();
//! assert_eq!(bytes.len(), HEADER_LEN);
//! assert_eq!(decode(&bytes), Ok(h));
//! assert_eq!(h.payload_len(), 64 * 48 * 3);
//! ```

use thiserror::Error;

/// First four bytes of every frame message.
pub const MAGIC: [u8; 4] = *b"ODFM";
/// The only header version this firmware reads.
pub const VERSION: u16 = 1;
/// Bytes of a version-1 header.
pub const HEADER_LEN: usize = 40;
/// Largest width or height accepted (keeps `payload_len` far from overflow and bounds
/// the receive buffer a malicious peer could ask for).
pub const MAX_SIDE: u16 = 4096;

/// Pixel layout of the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// 3 bytes per pixel, R, G, B, rows top to bottom, no row padding.
    Rgb8,
}

impl PixelFormat {
    /// Wire code.
    pub const fn code(self) -> u8 {
        match self {
            PixelFormat::Rgb8 => 1,
        }
    }
    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 => 3,
        }
    }
    /// Parses a wire code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(PixelFormat::Rgb8),
            _ => None,
        }
    }
}

/// One decoded frame header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameHeader {
    /// Image width in pixels.
    pub width: u16,
    /// Image height in pixels.
    pub height: u16,
    /// Pixel layout.
    pub pixel_format: PixelFormat,
    /// Producer's frame counter.
    pub sequence: u64,
    /// Capture time, µs.
    pub timestamp_us: u64,
}

/// Why a header was refused. Every variant names the offending value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum HeaderError {
    /// Fewer than [`HEADER_LEN`] bytes.
    #[error("frame header truncated: {got} of {HEADER_LEN} bytes")]
    Truncated {
        /// Bytes available.
        got: usize,
    },
    /// Not a frame message at all (wrong peer, or the stream lost sync).
    #[error(
        "bad frame magic {found:02x?} (expected \"ODFM\"): the peer is not an omnidrive frame producer or the stream lost sync"
    )]
    BadMagic {
        /// The four bytes found.
        found: [u8; 4],
    },
    /// A header version this firmware does not read.
    #[error(
        "frame header version {found} not supported (this firmware reads version {VERSION}): update the simulator or the firmware so they match"
    )]
    UnsupportedVersion {
        /// Version found.
        found: u16,
    },
    /// `header_len` disagrees with the version.
    #[error("frame header_len {found} is not {HEADER_LEN}")]
    BadHeaderLen {
        /// Value found.
        found: u16,
    },
    /// Unknown pixel format code.
    #[error("unknown pixel format code {found} (only 1 = RGB8 is supported)")]
    UnknownPixelFormat {
        /// Code found.
        found: u8,
    },
    /// Width or height zero or above [`MAX_SIDE`].
    #[error("frame size {width}x{height} out of range 1..={MAX_SIDE}")]
    BadSize {
        /// Width found.
        width: u16,
        /// Height found.
        height: u16,
    },
    /// `payload_len` does not equal width × height × bytes per pixel.
    #[error("frame payload_len {found} does not match {width}x{height} RGB8 ({expected} bytes)")]
    PayloadMismatch {
        /// Value found.
        found: u32,
        /// Value implied by the size.
        expected: u32,
        /// Width.
        width: u16,
        /// Height.
        height: u16,
    },
    /// Reserved bytes not zero (a newer producer, or garbage).
    #[error("frame header reserved bytes are not zero")]
    ReservedNotZero,
}

impl FrameHeader {
    /// An RGB8 header.
    pub const fn rgb8(width: u16, height: u16, sequence: u64, timestamp_us: u64) -> Self {
        Self {
            width,
            height,
            pixel_format: PixelFormat::Rgb8,
            sequence,
            timestamp_us,
        }
    }

    /// Bytes of payload that follow this header.
    pub const fn payload_len(&self) -> usize {
        self.width as usize * self.height as usize * self.pixel_format.bytes_per_pixel()
    }

    /// The 40 header bytes.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&(HEADER_LEN as u16).to_le_bytes());
        b[8..12].copy_from_slice(&(self.payload_len() as u32).to_le_bytes());
        b[12..14].copy_from_slice(&self.width.to_le_bytes());
        b[14..16].copy_from_slice(&self.height.to_le_bytes());
        b[16] = self.pixel_format.code();
        b[24..32].copy_from_slice(&self.sequence.to_le_bytes());
        b[32..40].copy_from_slice(&self.timestamp_us.to_le_bytes());
        b
    }
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Decodes and validates the first [`HEADER_LEN`] bytes of `bytes` (extra bytes are
/// ignored: they are the payload). Never panics, never allocates.
pub fn decode(bytes: &[u8]) -> Result<FrameHeader, HeaderError> {
    if bytes.len() < HEADER_LEN {
        return Err(HeaderError::Truncated { got: bytes.len() });
    }
    let b = &bytes[..HEADER_LEN];
    let magic = [b[0], b[1], b[2], b[3]];
    if magic != MAGIC {
        return Err(HeaderError::BadMagic { found: magic });
    }
    let version = u16_at(b, 4);
    if version != VERSION {
        return Err(HeaderError::UnsupportedVersion { found: version });
    }
    let header_len = u16_at(b, 6);
    if header_len as usize != HEADER_LEN {
        return Err(HeaderError::BadHeaderLen { found: header_len });
    }
    let payload_len = u32_at(b, 8);
    let width = u16_at(b, 12);
    let height = u16_at(b, 14);
    let pixel_format =
        PixelFormat::from_code(b[16]).ok_or(HeaderError::UnknownPixelFormat { found: b[16] })?;
    if b[17..24].iter().any(|&x| x != 0) {
        return Err(HeaderError::ReservedNotZero);
    }
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(HeaderError::BadSize { width, height });
    }
    let header = FrameHeader {
        width,
        height,
        pixel_format,
        sequence: u64_at(b, 24),
        timestamp_us: u64_at(b, 32),
    };
    let expected = header.payload_len() as u32;
    if payload_len != expected {
        return Err(HeaderError::PayloadMismatch {
            found: payload_len,
            expected,
            width,
            height,
        });
    }
    Ok(header)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn layout_is_as_documented() {
        let b = FrameHeader::rgb8(0x0102, 0x0304, 0x1122_3344_5566_7788, 0x99).encode();
        assert_eq!(&b[0..4], b"ODFM");
        assert_eq!(&b[4..8], &[1, 0, 40, 0]);
        assert_eq!(u32_at(&b, 8), 0x0102 * 0x0304 * 3);
        assert_eq!(&b[12..17], &[0x02, 0x01, 0x04, 0x03, 1]);
        assert_eq!(
            &b[24..32],
            &[0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11]
        );
        assert_eq!(b[32], 0x99);
    }

    #[test]
    fn each_field_is_checked() {
        let good = FrameHeader::rgb8(4, 2, 1, 2).encode();
        assert_eq!(decode(&good[..39]), Err(HeaderError::Truncated { got: 39 }));
        let mut b = good;
        b[0] = b'X';
        assert!(matches!(decode(&b), Err(HeaderError::BadMagic { .. })));
        let mut b = good;
        b[4] = 2;
        assert_eq!(
            decode(&b),
            Err(HeaderError::UnsupportedVersion { found: 2 })
        );
        let mut b = good;
        b[6] = 41;
        assert_eq!(decode(&b), Err(HeaderError::BadHeaderLen { found: 41 }));
        let mut b = good;
        b[16] = 9;
        assert_eq!(
            decode(&b),
            Err(HeaderError::UnknownPixelFormat { found: 9 })
        );
        let mut b = good;
        b[20] = 1;
        assert_eq!(decode(&b), Err(HeaderError::ReservedNotZero));
        let mut b = good;
        b[12] = 0;
        b[13] = 0;
        assert_eq!(
            decode(&b),
            Err(HeaderError::BadSize {
                width: 0,
                height: 2
            })
        );
        let mut b = good;
        b[12..14].copy_from_slice(&(MAX_SIDE + 1).to_le_bytes());
        assert!(matches!(decode(&b), Err(HeaderError::BadSize { .. })));
        let mut b = good;
        b[8] = 25;
        assert_eq!(
            decode(&b),
            Err(HeaderError::PayloadMismatch {
                found: 25,
                expected: 24,
                width: 4,
                height: 2
            })
        );
        assert!(decode(&good).is_ok());
    }

    proptest! {
        #[test]
        fn round_trip(w in 1u16..=MAX_SIDE, h in 1u16..=MAX_SIDE, seq: u64, ts: u64, tail in proptest::collection::vec(any::<u8>(), 0..8)) {
            let hdr = FrameHeader::rgb8(w, h, seq, ts);
            let mut bytes = hdr.encode().to_vec();
            bytes.extend_from_slice(&tail);
            prop_assert_eq!(decode(&bytes), Ok(hdr));
        }

        #[test]
        fn garbage_never_panics_and_is_refused(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            // Random bytes essentially never carry the magic; if they do, the decoder
            // must still either accept a consistent header or return an error.
            match decode(&bytes) {
                Ok(h) => prop_assert_eq!(decode(&h.encode()), Ok(h)),
                Err(_) => {}
            }
            if bytes.len() < 4 || bytes[..4] != MAGIC {
                prop_assert!(decode(&bytes).is_err());
            }
        }

        #[test]
        fn single_byte_corruption_of_checked_fields_is_refused(idx in 0usize..24, flip in 1u8..=255) {
            // Bytes 0..24 are all validated (magic, version, lengths, size, format,
            // reserved); flipping any bit pattern there must not go unnoticed unless the
            // result is again a self-consistent header (e.g. width changes together with
            // payload_len: impossible with one byte, so refused).
            let good = FrameHeader::rgb8(64, 48, 5, 6).encode();
            let mut b = good;
            b[idx] ^= flip;
            prop_assert!(decode(&b).is_err(), "corrupted byte {} accepted", idx);
        }
    }
}
