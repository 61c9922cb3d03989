//! `omnidrive replay`: feed a lockstep recording back into the firmware and check that
//! it puts the same frames on the bus, bit for bit.
//!
//! The recording is a `candump -L` log of the whole bus (plus, optionally, the camera
//! frames as a replay directory). Each frame is sorted by its DBC transmitter
//! ([`origin`]): frames the firmware sends (CANSimple commands, `Fw_Status`..) are the
//! *expected output*; everything else (heartbeats, encoder estimates, host commands,
//! `Fw_Time_Sync`, foreign traffic) is *input*. The inputs are put, in log order, on an
//! in-process bus in front of the real firmware [`Runner`] in lockstep: all inputs up to
//! and including a sync frame, then one tick; the firmware's frames are collected. The
//! firmware's clock comes only from the sync frames, never from the log's timestamps, so
//! the run is deterministic. Produced and expected sequences are compared frame by frame
//! and the first difference is reported (tick time, id, expected vs got).
//!
//! Limitation: a CANSimple `Estop` from a foreign node looks like the firmware's own
//! e-stop burst (same id, same transmitter in the DBC) and is counted as expected output.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Args;
use embedded_can::Frame as _;
use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_source::replay::{ReplayFrameSource, ReplayTiming};
use omnidrive_firmware::frame_source::{FrameSource, NoFrames};
use omnidrive_firmware::model::{self, ModelPolicy};
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::InProcessBus;
use omnidrive_firmware::transport::{RxEvent, Transport};
use omnidrive_runtime::control::ControlLoop;
use omnidrive_wheel_control::cansimple::cmd;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage};
use omnidrive_wheel_control::protocol::{CanFrame, ids};

use crate::bus::{self, LogEntry};

/// The built-in configuration used when `--config` is not given (the example config of
/// the repository: the robotics-rl-srl OmniRobot in lockstep).
pub const DEFAULT_CONFIG: &str = include_str!("../../config/firmware.hil.toml");

/// Arguments of `omnidrive replay`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  omnidrive record --can vcan0 -o run.log --frames rec/      # during a lockstep HIL run
  omnidrive replay --log run.log --frames rec/ --model model.odm --config firmware.toml
  omnidrive replay --log run.log --model model.odm          # no camera (teleop run)

Exit status 0 when the firmware reproduces every frame it sent bit for bit, 1 with the
first mismatch (tick time, id, expected vs got) otherwise.")]
pub struct ReplayArgs {
    /// `candump -L` log of a lockstep run (must contain the Fw_Time_Sync frames).
    #[arg(long)]
    pub log: PathBuf,
    /// Camera frames recorded with the run (replay directory with index.tsv).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// The model blob the firmware ran.
    #[arg(long)]
    pub model: PathBuf,
    /// Firmware config of the run (geometry, limits, timeouts); default: the built-in
    /// example config. Its `policy.model` and `frames.source` are ignored.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Who transmits a frame according to the DBC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The firmware (expected output of a replay).
    Firmware,
    /// Anyone else: motor nodes, host, simulator, foreign devices (replay input).
    Other,
}

/// Sorts a frame by its DBC transmitter (see the module docs).
pub fn origin(f: &CanFrame) -> Origin {
    if f.is_extended() {
        return Origin::Other;
    }
    let id = f.raw_id() as u16;
    if id < ids::FIRMWARE_FIRST {
        match (id & 0x1F) as u8 {
            cmd::ESTOP
            | cmd::SET_AXIS_STATE
            | cmd::SET_CONTROLLER_MODE
            | cmd::SET_INPUT_VEL
            | cmd::SET_LIMITS
            | cmd::CLEAR_ERRORS
            | cmd::RX_SDO => Origin::Firmware,
            cmd::GET_ERROR | cmd::GET_ENCODER_ESTIMATES | cmd::GET_VERSION
                if f.is_remote_frame() =>
            {
                Origin::Firmware
            }
            _ => Origin::Other,
        }
    } else if (ids::STATUS..=ids::FIRMWARE_LAST).contains(&id) {
        Origin::Firmware
    } else {
        Origin::Other
    }
}

/// The first difference between the recording and the replay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Index of the frame among the firmware's output frames (0-based).
    pub index: usize,
    /// Virtual time (µs) of the tick the expected frame belongs to.
    pub tick_us: u64,
    /// Log line of the expected frame, if the recording has one at this index.
    pub line: Option<usize>,
    /// What the recording has (None: the replay produced extra frames).
    pub expected: Option<CanFrame>,
    /// What the firmware produced (None: it produced fewer frames).
    pub got: Option<CanFrame>,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |x: &Option<CanFrame>| match x {
            Some(fr) => {
                let name = crate::cmd_monitor::describe(0, "", fr).1;
                format!("{fr} ({})", name.as_deref().unwrap_or("undecodable"))
            }
            None => "nothing".to_string(),
        };
        let id = self.expected.or(self.got).map(|x| x.raw_id()).unwrap_or(0);
        write!(
            f,
            "first mismatch at output frame #{} (tick t={:.6} s, id 0x{id:03X}{}): expected {}, got {}",
            self.index,
            self.tick_us as f64 * 1e-6,
            self.line
                .map(|l| format!(", log line {l}"))
                .unwrap_or_default(),
            show(&self.expected),
            show(&self.got)
        )
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayReport {
    /// Lockstep ticks run (sync frames accepted).
    pub ticks: u64,
    /// Input frames fed to the firmware.
    pub inputs: u64,
    /// Firmware frames in the recording.
    pub expected: usize,
    /// Frames the replayed firmware produced.
    pub produced: usize,
    /// Whether the trailing frames were matched against the shutdown path (SIGTERM).
    pub shutdown_replayed: bool,
    /// The first difference, `None` when bit-identical.
    pub mismatch: Option<Mismatch>,
}

/// Replays `entries` through the firmware built from `cfg` and `blob`, camera frames
/// from `frames` (see the module docs).
pub fn replay<F: FrameSource>(
    entries: &[LogEntry],
    cfg: &Config,
    blob: &[u8],
    blob_path: &Path,
    frames: F,
) -> anyhow::Result<ReplayReport> {
    let (w, h) = (cfg.frames.width, cfg.frames.height);
    let (info, _) = model::verify(blob, blob_path, w, h)?;
    let policy = ModelPolicy::new(blob).context("loading the model")?;
    let control = ControlLoop::new(policy, cfg.control_config(Some(info)))
        .map_err(|e| anyhow::anyhow!("control loop refused the config: {e:?}"))?;
    // Queue large enough for the largest burst of inputs between two syncs.
    let mut burst = 0usize;
    let mut max_burst = 0usize;
    for e in entries {
        if origin(&e.frame) == Origin::Other {
            burst += 1;
            max_burst = max_burst.max(burst);
            if is_sync(&e.frame).is_some() {
                burst = 0;
            }
        }
    }
    let bus = InProcessBus::new(max_burst.max(burst) + 64);
    let fw = bus.endpoint();
    let mut feeder = bus.endpoint();
    let period_us = cfg.clock.control_period_ms as u64 * 1000;
    let mut runner = Runner::new(control, fw, frames, ClockMode::Lockstep, period_us, w, h);
    let stop = AtomicBool::new(false);

    let pb = indicatif::ProgressBar::new(entries.len() as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template("replay {bar:40} {pos}/{len} frames {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut expected: Vec<(usize, u64, CanFrame)> = Vec::new();
    let mut produced: Vec<CanFrame> = Vec::new();
    let mut rx: Vec<RxEvent> = Vec::with_capacity(256);
    let (mut ticks, mut inputs) = (0u64, 0u64);
    let mut last_sync: Option<u64> = None;
    let mut tick_us = 0u64;
    for e in entries {
        pb.inc(1);
        match origin(&e.frame) {
            Origin::Firmware => expected.push((e.line, tick_us, e.frame)),
            Origin::Other => {
                if let Some(t) = is_sync(&e.frame) {
                    // The firmware ignores a sync whose time went backwards; do not ask
                    // the runner to wait for a tick that would never come.
                    if last_sync.is_some_and(|p| t < p) {
                        continue;
                    }
                    last_sync = Some(t);
                    tick_us = t;
                    feeder.send(&e.frame)?;
                    inputs += 1;
                    runner
                        .step(&stop)
                        .context("the firmware did not tick on a sync frame")?;
                    ticks += 1;
                    drain(&feeder, &mut rx, &mut produced);
                } else {
                    feeder.send(&e.frame)?;
                    inputs += 1;
                }
            }
        }
    }
    pb.finish_and_clear();
    let mut shutdown_replayed = false;
    if produced.len() < expected.len() {
        // The recording goes on after the last tick: the SIGTERM path (zero, IDLE).
        runner.shutdown();
        drain(&feeder, &mut rx, &mut produced);
        shutdown_replayed = true;
    }
    let n = expected.len().max(produced.len());
    let mismatch = (0..n).find_map(|i| {
        let exp = expected.get(i);
        let got = produced.get(i).copied();
        if exp.map(|x| x.2) == got {
            return None;
        }
        Some(Mismatch {
            index: i,
            tick_us: exp.map(|x| x.1).unwrap_or(tick_us),
            line: exp.map(|x| x.0),
            expected: exp.map(|x| x.2),
            got,
        })
    });
    Ok(ReplayReport {
        ticks,
        inputs,
        expected: expected.len(),
        produced: produced.len(),
        shutdown_replayed,
        mismatch,
    })
}

fn is_sync(f: &CanFrame) -> Option<u64> {
    if f.raw_id() != ids::TIME_SYNC as u32 || f.is_extended() {
        return None;
    }
    match firmware::decode::<CanFrame>(f) {
        Ok(FwMessage::TimeSync(t)) => Some(t.time_us),
        _ => None,
    }
}

fn drain(
    ep: &omnidrive_firmware::transport::inproc::BusEndpoint,
    rx: &mut Vec<RxEvent>,
    out: &mut Vec<CanFrame>,
) {
    rx.clear();
    ep.drain_into(rx);
    out.extend(rx.iter().filter_map(|ev| match ev {
        RxEvent::Frame(f) => Some(*f),
        RxEvent::BusError(_) => None,
    }));
}

/// Loads `--config` or the built-in example config.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::parse(
            DEFAULT_CONFIG,
            Path::new("<built-in firmware.hil.toml>"),
        )?,
    })
}

/// Runs `omnidrive replay`.
pub fn run(a: &ReplayArgs) -> anyhow::Result<()> {
    let cfg = load_config(a.config.as_deref())?;
    let entries = bus::read_log(&a.log)?;
    if !entries.iter().any(|e| is_sync(&e.frame).is_some()) {
        anyhow::bail!(
            "{}: no Fw_Time_Sync (0x101) frames: replay needs a lockstep recording \
             (firmware with clock.mode = \"lockstep\", e.g. under `omnidrive hil`)",
            a.log.display()
        );
    }
    let blob = std::fs::read(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let (w, h) = (cfg.frames.width, cfg.frames.height);
    let report = match &a.frames {
        Some(d) => {
            let src = ReplayFrameSource::open(d, ReplayTiming::Absolute, w, h)?;
            replay(&entries, &cfg, &blob, &a.model, src)?
        }
        None => replay(&entries, &cfg, &blob, &a.model, NoFrames)?,
    };
    tracing::info!(?report, "replay finished");
    println!(
        "replayed {} ticks, {} input frames; firmware frames: {} recorded, {} produced{}",
        report.ticks,
        report.inputs,
        report.expected,
        report.produced,
        if report.shutdown_replayed {
            " (incl. shutdown)"
        } else {
            ""
        }
    );
    match &report.mismatch {
        None => {
            println!(
                "bit-identical: all {} firmware frames match",
                report.expected
            );
            Ok(())
        }
        Some(m) => anyhow::bail!("{m}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_follows_the_dbc_transmitters() {
        let o = |s: &str| origin(&CanFrame::parse_candump(s).unwrap());
        assert_eq!(o("02D#000020C00000803E"), Origin::Firmware); // Set_Input_Vel
        assert_eq!(o("041#0000000008000000"), Origin::Other); // heartbeat
        assert_eq!(o("029#R8"), Origin::Firmware); // encoder request
        assert_eq!(o("029#0000000000000000"), Origin::Other); // encoder estimate
        assert_eq!(o("101#0000000000000000"), Origin::Other); // time sync
        assert_eq!(o("102#"), Origin::Other); // Fw_Arm
        assert_eq!(o("110#0000000000000000"), Origin::Firmware); // Fw_Status
        assert_eq!(o("12345678#00"), Origin::Other);
        assert_eq!(o("020#R8"), Origin::Firmware); // Get_Version request
        assert_eq!(o("020#0204040000060B00"), Origin::Other); // its answer
        assert_eq!(o("024#01E9000000004C3E"), Origin::Firmware); // RxSdo write
        assert_eq!(o("025#00E9000000004C3E"), Origin::Other); // TxSdo answer
    }
}
