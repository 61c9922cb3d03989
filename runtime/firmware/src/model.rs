//! Model blobs on disk: verification before arming, A/B slots, and the policy adapter
//! that runs a verified model in the control loop.
//!
//! **Slots.** The active blob is `model.odm`; the previous good one is kept as
//! `model.odm.prev`. At start-up [`load_with_fallback`] verifies the active blob and,
//! if it is bad (unreadable, CRC, version, header, or its input cannot be made from the
//! configured camera), falls back to `.prev`, so a bad blob never replaces a good one.
//! [`install`] verifies a candidate *before* touching the slots, then rotates the active
//! blob to `.prev` and moves the candidate in with an atomic rename.
//!
//! **Verification** ([`verify`]) = [`Model::load`] (magic, version, CRC-32 of the blob and
//! of the weights, every offset and shape) + one inference on a black frame of the
//! camera's size in a freshly sized arena: this proves the preprocessing accepts the
//! camera frames and that the outputs are finite before the robot may arm.

use std::io::Write;
use std::path::{Path, PathBuf};

use omnidrive_runtime::control::{CameraFrame, Decision, Policy, model_decision};
use omnidrive_runtime::format::parse_preamble;
use omnidrive_runtime::{Image, LoadError, Model, RunError};
use omnidrive_wheel_control::protocol::firmware::ModelInfo;
use omnidrive_wheel_control::time::Clock;
use thiserror::Error;

/// Why a blob cannot be used.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("model {path}: cannot read: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The blob is malformed (magic, version, CRC, header, ...).
    #[error("model {path}: {error}")]
    Load {
        /// File.
        path: PathBuf,
        /// The loader's reason.
        error: LoadError,
    },
    /// The model cannot run on frames of the configured camera size.
    #[error("model {path}: does not run on {width}x{height} camera frames: {error}")]
    DoesNotFit {
        /// File.
        path: PathBuf,
        /// Camera width.
        width: u16,
        /// Camera height.
        height: u16,
        /// The engine's reason.
        error: RunError,
    },
    /// Neither slot holds a usable blob.
    #[error("no usable model: {primary}; fallback: {previous}")]
    NoUsableModel {
        /// Why the active slot failed.
        primary: Box<ModelError>,
        /// Why the previous slot failed.
        previous: Box<ModelError>,
    },
    /// Writing the slots failed.
    #[error("installing model into {path}: {source}")]
    Install {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// Which slot a blob came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// `model.odm`.
    Active,
    /// `model.odm.prev` (the active one was bad).
    Previous,
}

/// A verified blob's bytes and what the firmware reports about it.
#[derive(Debug)]
pub struct VerifiedBlob {
    /// The blob (owned; [`Model::load`] borrows it).
    pub bytes: Vec<u8>,
    /// Where it was read from.
    pub path: PathBuf,
    /// Which slot.
    pub slot: Slot,
    /// `Fw_Model_Info` contents.
    pub info: ModelInfo,
    /// Arena the model needs, `f32` elements.
    pub arena_len: usize,
}

/// Verifies `bytes` for a `width × height` camera (see the module docs).
pub fn verify(
    bytes: &[u8],
    path: &Path,
    width: u16,
    height: u16,
) -> Result<(ModelInfo, usize), ModelError> {
    let model = Model::load(bytes).map_err(|error| ModelError::Load {
        path: path.into(),
        error,
    })?;
    let crc = parse_preamble(bytes)
        .map_err(|error| ModelError::Load {
            path: path.into(),
            error,
        })?
        .crc32;
    let arena_len = model.required_arena_len();
    let mut arena = vec![0.0f32; arena_len];
    let black = vec![0u8; width as usize * height as usize * 3];
    model
        .infer(
            &Image::rgb8(&black, width as usize, height as usize),
            &mut arena,
        )
        .map_err(|error| ModelError::DoesNotFit {
            path: path.into(),
            width,
            height,
            error,
        })?;
    let spec = model.header().input_spec;
    let info = ModelInfo {
        blob_crc32: crc,
        input_width: spec.width.min(u16::MAX as u32) as u16,
        input_height: spec.height.min(u16::MAX as u32) as u16,
    };
    Ok((info, arena_len))
}

fn read_verified(
    path: &Path,
    slot: Slot,
    width: u16,
    height: u16,
) -> Result<VerifiedBlob, ModelError> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Read {
        path: path.into(),
        source,
    })?;
    let (info, arena_len) = verify(&bytes, path, width, height)?;
    Ok(VerifiedBlob {
        bytes,
        path: path.into(),
        slot,
        info,
        arena_len,
    })
}

/// Loads the active slot, or the previous one if the active blob is bad.
pub fn load_with_fallback(
    active: &Path,
    previous: &Path,
    width: u16,
    height: u16,
) -> Result<VerifiedBlob, ModelError> {
    match read_verified(active, Slot::Active, width, height) {
        Ok(b) => Ok(b),
        Err(primary) => {
            tracing::warn!(%primary, "active model unusable, trying the previous slot {}", previous.display());
            read_verified(previous, Slot::Previous, width, height).map_err(|prev| {
                ModelError::NoUsableModel {
                    primary: Box::new(primary),
                    previous: Box::new(prev),
                }
            })
        }
    }
}

/// Installs `candidate` as the active blob: verified first (a bad one changes nothing),
/// then the current active blob becomes `previous` and the candidate is renamed into
/// place atomically.
pub fn install(
    candidate: &[u8],
    active: &Path,
    previous: &Path,
    width: u16,
    height: u16,
) -> Result<ModelInfo, ModelError> {
    let (info, _) = verify(candidate, Path::new("<candidate>"), width, height)?;
    let inst = |source| ModelError::Install {
        path: active.into(),
        source,
    };
    let mut tmp = active.as_os_str().to_owned();
    tmp.push(".new");
    let tmp = PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp).map_err(inst)?;
        f.write_all(candidate).map_err(inst)?;
        f.sync_all().map_err(inst)?;
    }
    if active.exists() {
        // Keep the old active only if it is itself good: a bad active blob must not
        // overwrite a good previous one.
        if read_verified(active, Slot::Active, width, height).is_ok() {
            std::fs::rename(active, previous).map_err(inst)?;
        }
    }
    std::fs::rename(&tmp, active).map_err(inst)?;
    Ok(info)
}

/// A verified model run by the runtime's engine, owning its arena and timing each
/// decision: the [`Policy`] of the robot (the runtime's no_std
/// [`omnidrive_runtime::control::ArenaPolicy`] borrows its arena instead).
#[derive(Debug)]
pub struct ModelPolicy<'m> {
    model: Model<'m>,
    arena: Vec<f32>,
}

impl<'m> ModelPolicy<'m> {
    /// Loads `blob` (already [`verify`]-ed) and allocates its arena once.
    pub fn new(blob: &'m [u8]) -> Result<Self, LoadError> {
        let model = Model::load(blob)?;
        let arena = vec![0.0; model.required_arena_len()];
        Ok(Self { model, arena })
    }
    /// The model.
    pub fn model(&self) -> &Model<'m> {
        &self.model
    }
    /// Arena size, bytes.
    pub fn arena_bytes(&self) -> usize {
        self.arena.len() * 4
    }
}

impl Policy for ModelPolicy<'_> {
    type Error = RunError;
    /// Timed on `clock`: the monotonic clock on the robot; in lockstep the tick's virtual
    /// time, a stopped clock, so `inference_us` is 0 and runs replay bit for bit.
    fn decide(&mut self, clock: &dyn Clock, frame: &CameraFrame<'_>) -> Result<Decision, RunError> {
        model_decision(&self.model, &mut self.arena, clock, frame)
    }
}
