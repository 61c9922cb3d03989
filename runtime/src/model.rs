//! A loaded model: the validated header plus the borrowed weights.

use crate::format::{self, Header, LoadError};

/// A validated model blob, borrowed from the caller's bytes (nothing is copied).
#[derive(Debug, Clone)]
pub struct Model<'a> {
    header: Header<'a>,
    weights: &'a [f32],
}

impl<'a> Model<'a> {
    /// Validates magic, version, CRC, the header and the bounds of every offset and shape.
    /// Never panics on malformed input; the blob must be 4-byte aligned in memory.
    pub fn load(blob: &'a [u8]) -> Result<Self, LoadError> {
        let (header, weights) = format::load::load(blob)?;
        Ok(Model { header, weights })
    }

    /// The decoded header (input spec, graph, actions, arena size, MACs).
    pub fn header(&self) -> &Header<'a> {
        &self.header
    }

    /// The weight section as `f32`.
    pub fn weights(&self) -> &'a [f32] {
        self.weights
    }

    /// Arena size `run` needs, in `f32` elements.
    pub fn required_arena_len(&self) -> usize {
        self.header.arena_len as usize
    }

    /// Arena size `run` needs, in bytes.
    pub fn required_arena_bytes(&self) -> usize {
        self.required_arena_len() * core::mem::size_of::<f32>()
    }

    /// Action names, one per logit.
    pub fn actions(&self) -> &[&'a str] {
        &self.header.actions
    }
}
