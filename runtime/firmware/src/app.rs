//! Start-up: config → verified model → control loop → transport and frame source →
//! [`Runner`]. Every step fails with a typed, actionable error; after this the loop
//! allocates nothing.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use omnidrive_runtime::control::{ControlError, ControlLoop};
use thiserror::Error;

use crate::config::{ClockMode, Config, FrameSourceKind};
use crate::frame_source::replay::ReplayFrameSource;
use crate::frame_source::socket::SocketFrameSource;
use crate::frame_source::{FrameSource, FrameSourceError, NoFrames};
use crate::model::{self, ModelError, ModelPolicy};
use crate::clock::LockstepGuard;
use crate::runner::{RunStats, Runner};
use crate::transport::inproc::InProcessBus;
use crate::transport::log::LoggingTransport;
use crate::transport::socketcan::SocketCanTransport;
use crate::transport::{Transport, TransportError};

/// Interface name that selects the in-process bus.
pub const FAKE_INTERFACE: &str = "fake";

/// Why the firmware could not start.
#[derive(Debug, Error)]
pub enum StartError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// No usable model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The control loop refused the settings.
    #[error("control loop: {0}")]
    Control(ControlError),
    /// The CAN interface could not be opened.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The frame source could not be opened.
    #[error(transparent)]
    Frames(#[from] FrameSourceError),
    /// The CAN log could not be created.
    #[error("cannot create CAN log {path}: {source}")]
    Log {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// Command-line overrides of the config.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// Replaces `can.interface`.
    pub can: Option<String>,
    /// Replaces `clock.mode`.
    pub clock: Option<ClockMode>,
    /// Writes a `candump -L` log of all traffic.
    pub can_log: Option<PathBuf>,
}

/// Opens the configured CAN transport (`fake` = an in-process bus nobody else is on).
pub fn open_transport(
    iface: &str,
    kernel_filter: bool,
) -> Result<Box<dyn Transport + Send>, TransportError> {
    if iface == FAKE_INTERFACE {
        let bus = InProcessBus::new(1024);
        return Ok(Box::new(bus.endpoint()));
    }
    Ok(Box::new(SocketCanTransport::open(iface, kernel_filter)?))
}

/// Opens the configured frame source.
pub fn open_frames(cfg: &Config) -> Result<Box<dyn FrameSource>, FrameSourceError> {
    let f = &cfg.frames;
    let missing = |what: &str| FrameSourceError::Recording {
        path: "<config>".into(),
        what: what.into(),
    };
    Ok(match f.source {
        FrameSourceKind::Socket => {
            let p = f
                .socket_path
                .as_deref()
                .ok_or_else(|| missing("frames.socket_path missing"))?;
            Box::new(SocketFrameSource::bind(p, f.width, f.height)?)
        }
        FrameSourceKind::Replay => {
            let d = f
                .replay_dir
                .as_deref()
                .ok_or_else(|| missing("frames.replay_dir missing"))?;
            Box::new(ReplayFrameSource::open(
                d,
                f.replay_timing,
                f.width,
                f.height,
            )?)
        }
        FrameSourceKind::None | FrameSourceKind::InProcess => Box::new(NoFrames),
        #[cfg(feature = "v4l2")]
        FrameSourceKind::V4l2 => {
            let cam = open_camera(cfg)?;
            let (driver, card) = cam.driver_card();
            tracing::info!(
                device = %f.v4l2_device().display(), driver, card,
                format = %cam.negotiated(), "camera streaming"
            );
            Box::new(cam)
        }
        #[cfg(not(feature = "v4l2"))]
        FrameSourceKind::V4l2 => {
            return Err(missing(
                "frames.source = \"v4l2\" needs a firmware built with --features v4l2",
            ));
        }
    })
}

/// Opens the V4L2 camera of `cfg.frames` (negotiates, maps buffers, waits for the first
/// frame).
#[cfg(feature = "v4l2")]
pub fn open_camera(
    cfg: &Config,
) -> Result<crate::frame_source::v4l2::V4l2FrameSource, FrameSourceError> {
    use crate::frame_source::v4l2::{V4l2FrameSource, V4l2Options};
    let f = &cfg.frames;
    let opts = V4l2Options {
        device: f.v4l2_device(),
        pixel_format: f.pixel_format,
        ..V4l2Options::new(f.width, f.height)
    };
    Ok(V4l2FrameSource::open(&opts)?)
}

/// For `--check`: with `frames.source = "v4l2"`, opens the camera once and describes
/// what was negotiated (`"/dev/video0 (vivid, ...): YUYV 640x480 ..."`); `None` for
/// the other sources, which have nothing to probe before the simulator connects.
pub fn check_camera(cfg: &Config) -> Result<Option<String>, FrameSourceError> {
    if cfg.frames.source != FrameSourceKind::V4l2 {
        return Ok(None);
    }
    #[cfg(feature = "v4l2")]
    {
        let cam = open_camera(cfg)?;
        let (driver, card) = cam.driver_card();
        Ok(Some(format!(
            "{} ({driver}, {card}): {}",
            cfg.frames.v4l2_device().display(),
            cam.negotiated()
        )))
    }
    #[cfg(not(feature = "v4l2"))]
    Err(FrameSourceError::Recording {
        path: "<config>".into(),
        what: "frames.source = \"v4l2\" needs a firmware built with --features v4l2".into(),
    })
}

/// Runs the firmware described by `cfg` until `stop` is set (SIGTERM/SIGINT), then
/// zeroes the wheels and idles the axes.
pub fn run(mut cfg: Config, ov: &Overrides, stop: &AtomicBool) -> Result<RunStats, StartError> {
    if let Some(c) = &ov.can {
        cfg.can.interface = c.clone();
    }
    if let Some(m) = ov.clock {
        cfg.clock.mode = m;
    }
    cfg.check_clock_for_bus(std::path::Path::new("<config + command line>"))?;
    // Open the bus first: on a kernel without CAN that is the error to report.
    let transport = open_transport(&cfg.can.interface, cfg.can.kernel_filter)?;
    let transport: Box<dyn Transport + Send> = match &ov.can_log {
        Some(p) => {
            let f = std::fs::File::create(p).map_err(|source| StartError::Log {
                path: p.clone(),
                source,
            })?;
            Box::new(LoggingTransport::new(transport, f, &cfg.can.interface))
        }
        None => transport,
    };
    let blob = model::load_with_fallback(
        &cfg.policy.model,
        &cfg.model_prev_path(),
        cfg.frames.width,
        cfg.frames.height,
    )?;
    tracing::info!(
        path = %blob.path.display(), slot = ?blob.slot, crc32 = format_args!("{:08x}", blob.info.blob_crc32),
        arena_bytes = blob.arena_len * 4, "model verified"
    );
    let policy = ModelPolicy::new(&blob.bytes).map_err(|error| ModelError::Load {
        path: blob.path.clone(),
        error,
    })?;
    let control = ControlLoop::new(policy, cfg.control_config(Some(blob.info)))
        .map_err(StartError::Control)?;
    let frames = open_frames(&cfg)?;
    let mut runner = Runner::new(
        control,
        transport,
        frames,
        cfg.clock.mode,
        cfg.clock.control_period_ms as u64 * 1000,
        cfg.frames.width,
        cfg.frames.height,
    )
    .with_lockstep_guard(LockstepGuard::from_config(&cfg.clock))
    .with_decide_on_arrival(cfg.clock.decide_on_arrival);
    if !cfg.supervisor.require_odrive_watchdog {
        tracing::warn!(
            "supervisor.require_odrive_watchdog = false: the ODrives' watchdog is not configured; \
             nothing stops the wheels if this firmware stalls unless it was set over USB"
        );
    }
    // Last before the loop: the arena, the camera buffer and the queues exist, so
    // mlockall(MCL_CURRENT) locks them resident with the pre-faulted stack.
    crate::realtime::apply(&cfg.realtime);
    tracing::info!(iface = %cfg.can.interface, clock = ?cfg.clock.mode, "firmware running");
    let stats = runner.run(stop);
    let l = runner.latency();
    tracing::info!(
        ?stats,
        frame_to_can_p50_us = l.quantile_us(0.5),
        frame_to_can_p99_us = l.quantile_us(0.99),
        frame_to_can_max_us = l.max_us(),
        "firmware stopped: wheels zeroed, axes IDLE"
    );
    Ok(stats)
}
