//! `omnidrive record`: write every frame on a CAN bus to a `candump -L` log (readable by
//! can-utils, python-can, cantools and `omnidrive monitor/replay`), and optionally the
//! camera frames a simulator sends, as a replay directory (`index.tsv` + `.odf` files)
//! that `omnidrive replay --frames` and the firmware's `replay` frame source read.
//!
//! For camera frames the recorder takes the firmware's place on the frame socket
//! (`--frames-socket`, the path the simulator connects to).

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use omnidrive_firmware::frame_header::{FrameHeader, PixelFormat};
use omnidrive_firmware::frame_source::FrameSource;
use omnidrive_firmware::frame_source::replay::RecordingWriter;
use omnidrive_firmware::frame_source::socket::SocketFrameSource;
use omnidrive_firmware::transport::RxEvent;

use crate::bus;

/// Arguments of `omnidrive record`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  omnidrive record --can vcan0 -o run.log                        # until Ctrl-C
  omnidrive record --can vcan0 -o run.log --duration-s 60
  omnidrive record --can vcan0 -o run.log --frames rec/ --frames-socket /tmp/omnidrive-frames.sock
  omnidrive replay --log run.log --frames rec/ --model model.odm")]
pub struct RecordArgs {
    /// CAN interface (vcan0, can0; `fake` = in-process bus).
    #[arg(long)]
    pub can: String,
    /// Output `candump -L` log.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Also record camera frames into this directory.
    #[arg(long, requires = "frames_socket")]
    pub frames: Option<PathBuf>,
    /// Unix socket the simulator sends camera frames to (the recorder listens on it).
    #[arg(long)]
    pub frames_socket: Option<PathBuf>,
    /// Largest camera frame accepted, `WIDTHxHEIGHT`.
    #[arg(long, default_value = "640x480")]
    pub max_frame: String,
    /// Stop after this many CAN frames.
    #[arg(long)]
    pub count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration_s: Option<f64>,
}

fn parse_size(s: &str) -> anyhow::Result<(u16, u16)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("--max-frame {s:?}: expected WIDTHxHEIGHT, e.g. 640x480"))?;
    Ok((
        w.parse()
            .with_context(|| format!("--max-frame width {w:?}"))?,
        h.parse()
            .with_context(|| format!("--max-frame height {h:?}"))?,
    ))
}

/// Runs `omnidrive record`.
pub fn record(a: &RecordArgs) -> anyhow::Result<()> {
    let mut t = bus::open(&a.can)?;
    let mut log = bus::LogWriter::create(&a.output, &a.can)?;
    let mut cam = match (&a.frames, &a.frames_socket) {
        (Some(dir), Some(sock)) => {
            let (w, h) = parse_size(&a.max_frame)?;
            let src = SocketFrameSource::bind(sock, w, h)?;
            let wr = RecordingWriter::create(dir)
                .with_context(|| format!("creating frame recording {}", dir.display()))?;
            Some((src, wr))
        }
        _ => None,
    };
    let stop = omnidrive_firmware::shutdown::register().context("installing SIGINT handler")?;
    let start = Instant::now();
    let mut last_flush = Instant::now();
    let (mut frames, mut bus_errors, mut camera) = (0u64, 0u64, 0u64);
    eprintln!(
        "recording {} to {} (Ctrl-C to stop)",
        a.can,
        a.output.display()
    );
    while !stop.load(Ordering::Relaxed)
        && !a.count.is_some_and(|n| frames >= n)
        && !a
            .duration_s
            .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
    {
        let wait = if cam.is_some() { 2 } else { 50 };
        match t.recv(Duration::from_millis(wait)) {
            Ok(Some(RxEvent::Frame(f))) => {
                frames += 1;
                log.write(bus::epoch_us(), &f)?;
            }
            Ok(Some(RxEvent::BusError(e))) => {
                bus_errors += 1;
                tracing::warn!(?e, "error frame on the bus");
            }
            Ok(None) => {}
            Err(e) => anyhow::bail!("receiving on {}: {e}", a.can),
        }
        if let Some((src, wr)) = cam.as_mut() {
            match src.poll(0) {
                Ok(Some(v)) => {
                    let h = FrameHeader {
                        width: v.meta.width,
                        height: v.meta.height,
                        pixel_format: PixelFormat::Rgb8,
                        sequence: v.meta.sequence,
                        timestamp_us: v.meta.timestamp_us,
                    };
                    wr.write(&h, v.rgb).context("writing a camera frame")?;
                    camera += 1;
                }
                Ok(None) => {}
                Err(e) => tracing::warn!(error = %e, "frame socket"),
            }
        }
        if last_flush.elapsed() >= Duration::from_millis(200) {
            log.flush()?;
            last_flush = Instant::now();
        }
    }
    log.flush()?;
    eprintln!("{frames} CAN frames, {camera} camera frames, {bus_errors} error frames recorded");
    Ok(())
}
