//! The bundled student on camera frames: `frame0.rgb`, `frame1.rgb`, … (raw RGB8,
//! square), each preprocessed and run in a caller-owned arena, logits printed with every
//! digit (`{:?}` of an `f32` round-trips) so the host can compare them.
use core::fmt::{self, Write};

use omnidrive_runtime::{Image, Isa, LoadError, Model, RunError};

use crate::outln;
use crate::platform::{self, FileError};

/// The largest frame side read (128×128 RGB8 = 48 KiB of RAM).
pub const MAX_SIDE: usize = 128;
/// Bytes of the frame buffer the caller provides.
pub const FRAME_CAPACITY: usize = MAX_SIDE * MAX_SIDE * 3;
/// At most this many frames are read.
pub const MAX_FRAMES: usize = 16;

/// What stopped the run.
#[derive(Debug)]
pub enum Error {
    /// The linked blob is not a valid model.
    Load(LoadError),
    /// The static arena is smaller than the model needs: raise `ARENA_LEN`.
    ArenaTooSmall {
        /// f32s the model needs.
        need: usize,
        /// f32s the arena has.
        have: usize,
    },
    /// A frame file could not be read.
    File(heapless::String<16>, FileError),
    /// A frame file's length is not 3·side² for a side up to [`MAX_SIDE`].
    NotSquare(heapless::String<16>, usize),
    /// Not one frame file was found.
    NoFrames,
    /// The model refused the frame.
    Run(RunError),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Load(e) => write!(f, "the linked model blob does not load: {e}"),
            Error::ArenaTooSmall { need, have } => {
                write!(f, "the arena holds {have} f32 but the model needs {need}; raise ARENA_LEN")
            }
            Error::File(name, e) => write!(f, "{name}: {e}"),
            Error::NotSquare(name, len) => {
                write!(f, "{name}: {len} bytes is not a square RGB8 frame of side ≤ {MAX_SIDE} (3·side² bytes)")
            }
            Error::NoFrames => f.write_str("no frame0.rgb in the working folder (raw RGB8, square)"),
            Error::Run(e) => write!(f, "inference failed: {e}"),
        }
    }
}

/// Runs `blob` on every frame file; returns how many were run.
pub fn run(blob: &[u8], arena: &mut [f32], frame: &mut [u8]) -> Result<usize, Error> {
    let model = Model::load(blob).map_err(Error::Load)?;
    let need = model.required_arena_len();
    if arena.len() < need {
        return Err(Error::ArenaTooSmall { need, have: arena.len() });
    }
    let h = model.header();
    outln!(
        "model {}: input {}x{}, {} weights, arena {} of {} f32, kernels {:?}",
        h.name,
        h.input_spec.width,
        h.input_spec.height,
        model.weights().len(),
        need,
        arena.len(),
        Isa::detect()
    );
    let mut done = 0;
    for i in 0..MAX_FRAMES {
        let mut name = heapless::String::<16>::new();
        let _ = write!(name, "frame{i}.rgb");
        let len = match platform::read_file(&name, frame) {
            Ok(len) => len,
            Err(FileError::NotFound) if i > 0 => break,
            Err(FileError::NotFound) => return Err(Error::NoFrames),
            Err(e) => return Err(Error::File(name, e)),
        };
        let side = (1..=MAX_SIDE).find(|s| 3 * s * s == len).ok_or(Error::NotSquare(name.clone(), len))?;
        let out = model.infer(&Image::rgb8(&frame[..len], side, side), arena).map_err(Error::Run)?;
        let action = model.actions().get(out.action).copied().unwrap_or("?");
        outln!("{name} {side}x{side}: logits {:?} action {} ({action})", out.logits(), out.action);
        done += 1;
    }
    Ok(done)
}
