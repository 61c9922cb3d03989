//! NumPy fixed-width unicode arrays (`<U{n}`) for `images_path`, written through
//! ndarray-npy's [`WriteNpyExt`] so they go into the same `.npz` as the numeric arrays.
use std::io::Write;

use ndarray_npy::{WriteNpyError, WriteNpyExt};

/// A 1-D array of strings, stored like `np.array(list_of_str)`: dtype `<U{max chars}`,
/// UTF-32LE, zero padded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnicodeArray(pub Vec<String>);

impl UnicodeArray {
    fn width(&self) -> usize {
        self.0
            .iter()
            .map(|s| s.chars().count())
            .max()
            .unwrap_or(0)
            .max(1)
    }
}

impl WriteNpyExt for UnicodeArray {
    fn write_npy<W: Write>(&self, mut w: W) -> Result<(), WriteNpyError> {
        let width = self.width();
        let mut header = format!(
            "{{'descr': '<U{width}', 'fortran_order': False, 'shape': ({},), }}",
            self.0.len()
        );
        // magic(6) + version(2) + len(2) + header + '\n' must be a multiple of 64
        let total = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - total % 64) % 64));
        header.push('\n');
        w.write_all(b"\x93NUMPY\x01\x00")?;
        w.write_all(&(header.len() as u16).to_le_bytes())?;
        w.write_all(header.as_bytes())?;
        let mut buf = Vec::with_capacity(width * 4);
        for s in &self.0 {
            buf.clear();
            let mut n = 0;
            for c in s.chars() {
                buf.extend_from_slice(&(c as u32).to_le_bytes());
                n += 1;
            }
            buf.resize(buf.len() + (width - n) * 4, 0);
            w.write_all(&buf)?;
        }
        Ok(())
    }
}
