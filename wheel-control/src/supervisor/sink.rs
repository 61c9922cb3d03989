//! Where the supervisor writes its outgoing frames: any [`FrameSink`], e.g. the
//! fixed-capacity [`FrameBuf`] the caller owns (no allocation).

/// The sink has no room for another frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SinkFull;

impl core::fmt::Display for SinkFull {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("frame sink is full; give tick() room for MAX_FRAMES_PER_TICK frames")
    }
}

impl core::error::Error for SinkFull {}

/// Receives outgoing frames in order.
pub trait FrameSink<F> {
    /// Appends one frame, or reports that there is no room.
    fn push(&mut self, frame: F) -> Result<(), SinkFull>;
}

/// A fixed-capacity frame buffer, filled by [`crate::supervisor::Supervisor::tick`].
#[derive(Debug, Clone)]
pub struct FrameBuf<F, const N: usize> {
    frames: [Option<F>; N],
    len: usize,
}

impl<F, const N: usize> Default for FrameBuf<F, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<F, const N: usize> FrameBuf<F, N> {
    /// An empty buffer.
    pub fn new() -> Self {
        Self {
            frames: core::array::from_fn(|_| None),
            len: 0,
        }
    }
    /// Number of frames held.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when no frame is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Drops all frames.
    pub fn clear(&mut self) {
        for f in &mut self.frames[..self.len] {
            *f = None;
        }
        self.len = 0;
    }
    /// The frames in the order they were pushed.
    pub fn iter(&self) -> impl Iterator<Item = &F> {
        self.frames[..self.len].iter().filter_map(Option::as_ref)
    }
}

impl<F, const N: usize> FrameSink<F> for FrameBuf<F, N> {
    fn push(&mut self, frame: F) -> Result<(), SinkFull> {
        if self.len == N {
            return Err(SinkFull);
        }
        self.frames[self.len] = Some(frame);
        self.len += 1;
        Ok(())
    }
}
