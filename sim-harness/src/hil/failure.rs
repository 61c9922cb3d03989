//! Why a HIL run failed.

use std::path::PathBuf;

use omnidrive_firmware::frame_source::FrameSourceError;
use omnidrive_firmware::transport::TransportError;
use thiserror::Error;

/// See the module docs.
#[derive(Debug, Error)]
pub enum HilError {
    /// The CAN bus failed.
    #[error("HIL bus: {0}")]
    Bus(#[from] TransportError),
    /// The camera link to the firmware failed.
    #[error("HIL camera link: {0}")]
    Camera(String),
    /// The firmware did not answer a tick in time (external process).
    #[error("firmware sent no setpoints for tick {tick} within {waited_ms} ms: is it running in lockstep on the same interface?")]
    NoResponse {
        /// Sync tick counter.
        tick: u16,
        /// Real time waited, ms.
        waited_ms: u64,
    },
    /// The robot could not be armed.
    #[error("firmware did not reach Running within {ticks} ticks (state {state}): check node ids and heartbeat settings")]
    ArmFailed {
        /// Ticks tried.
        ticks: u32,
        /// Last state seen.
        state: String,
    },
    /// The robot did not reach the episode's start pose.
    #[error("reset drive did not reach ({x:.3}, {y:.3}) within {ticks} ticks (robot at ({rx:.3}, {ry:.3}); firmware: {firmware})")]
    ResetFailed {
        /// Target x.
        x: f64,
        /// Target y.
        y: f64,
        /// Robot x.
        rx: f64,
        /// Robot y.
        ry: f64,
        /// Ticks tried.
        ticks: u32,
        /// The firmware's last status and counters as seen on the bus.
        firmware: String,
    },
    /// The firmware process could not be started or stopped.
    #[error("firmware process {path}: {what}")]
    Process {
        /// Binary.
        path: PathBuf,
        /// What went wrong.
        what: String,
    },
    /// The firmware configuration or model was refused.
    #[error("firmware setup: {0}")]
    Setup(String),
    /// The simulator refused something.
    #[error(transparent)]
    Sim(#[from] crate::error::SimError),
}

impl From<FrameSourceError> for HilError {
    fn from(e: FrameSourceError) -> Self {
        HilError::Camera(e.to_string())
    }
}

/// Result alias.
pub type HilResult<T> = Result<T, HilError>;
