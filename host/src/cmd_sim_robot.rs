//! `omnidrive sim robot`: the simulated robot on a CAN bus in real time — three virtual
//! ODrive nodes (CANSimple heartbeats, encoder estimates, watchdog, e-stop) and the
//! physical 3-wheel robot they drive, ticking at the firmware's control period on the
//! wall clock. Run the unchanged firmware beside it with `--clock monotonic`, then drive
//! it from the Python bridge, `omnidrive teleop` or a notebook exactly as the real robot.
//!
//! ```text
//! omnidrive sim robot --can vcan0 &
//! omnidrive-firmware --config config/firmware.hil.toml --can vcan0 --clock monotonic &
//! omnidrive teleop --can vcan0 --script "arm,mode teleop,0,0,2"
//! omnidrive sim robot --can vcan0 --frames-socket /tmp/omnidrive-frames.sock --task TR   # + camera
//! omnidrive sim robot --can vcan0 --lockstep &       # firmware: --clock lockstep (any machine speed)
//! ```
//!
//! With `--frames-socket` it also renders the task's camera view at the robot's true pose
//! (`--fps`, default 20) into the firmware's frame socket, so the firmware's model can
//! drive in auto mode. SIGTERM / SIGINT end it with a summary (ticks, late ticks, frames,
//! true pose); a late tick (one period behind the wall clock) is counted, not hidden.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use omnidrive_sim::hil::camera_link::SocketCamera;
use omnidrive_sim::hil::firmware::app::open_transport;
use omnidrive_sim::hil::firmware::shutdown;
use omnidrive_sim::hil::realtime::{CameraFeed, ServeOptions, WallPacer, serve};
use omnidrive_sim::hil::session::sim_for;
use omnidrive_sim::rng::SimRng;
use omnidrive_sim::{Env, EnvConfig, Image, Look, RenderConfig, Renderer, Task};

use crate::cmd_demo::load_config;

/// `omnidrive sim robot` arguments.
#[derive(Args, Debug, Clone)]
pub struct RobotArgs {
    /// CAN interface the virtual ODrive nodes sit on (vcan0, can0).
    #[arg(long)]
    pub can: String,
    /// Firmware configuration: robot geometry, node ids, control and heartbeat periods.
    #[arg(long, default_value = "config/firmware.hil.toml")]
    pub config: PathBuf,
    /// Stop after this many seconds (default: run until SIGTERM / SIGINT).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Also send camera frames to the firmware's frame socket (its `frames.socket_path`).
    #[arg(long)]
    pub frames_socket: Option<PathBuf>,
    /// Task whose scene the camera shows (target / chaser placed by `--seed`).
    #[arg(long, default_value = "TR")]
    pub task: Task,
    /// Seed of the scene.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera frames per second.
    #[arg(long, default_value_t = 20.0)]
    pub fps: f64,
    /// Camera frame size in pixels, square (default: the config's `frames.width`; a
    /// smaller frame renders faster, e.g. in an emulated VM).
    #[arg(long)]
    pub size: Option<u32>,
    /// Print the robot's true pose every this many seconds (0: never).
    #[arg(long, default_value_t = 0.0)]
    pub report_every: f64,
    /// Paced lockstep: send Fw_Time_Sync every tick and wait for the firmware
    /// (`omnidrive-firmware --clock lockstep`) before the next one, at most real time.
    /// Timing-independent HIL on a slow or emulated machine: heartbeats, deadman and
    /// watchdogs all run in virtual time.
    #[arg(long)]
    pub lockstep: bool,
    /// With `--lockstep`: longest real-time wait for the firmware's Fw_Tick per tick, ms.
    #[arg(long, default_value_t = 3000)]
    pub wait_ms: u64,
    /// With `--lockstep`: run virtual time at most this fraction of real time (e.g. 0.5
    /// when slow clients such as Python scripts in an emulated VM must see every frame).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

/// `omnidrive sim robot`.
pub fn robot(a: &RobotArgs) -> Result<()> {
    let cfg = load_config(&a.config)?;
    let bus = open_transport(&a.can, false).with_context(|| format!("opening CAN interface {}", a.can))?;
    let mut sim = sim_for(&cfg, bus)?;
    let period_us = sim.period_us();
    let stop = shutdown::register().context("installing the SIGTERM/SIGINT handler")?;
    let max_ticks = match a.seconds {
        Some(s) if !(s.is_finite() && s > 0.0) => bail!("--seconds {s}: give a positive number of seconds"),
        Some(s) => Some((s * 1e6 / period_us as f64).round() as u64),
        None => None,
    };
    if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 1.0) {
        bail!("--speed {}: a fraction of real time in (0, 1]", a.speed);
    }
    if a.speed < 1.0 && !a.lockstep {
        bail!("--speed needs --lockstep (a free-running firmware keeps real time)");
    }
    if !(a.fps.is_finite() && a.fps > 0.0) {
        bail!("--fps {}: give a positive frame rate", a.fps);
    }
    let every_ticks = ((1e6 / a.fps) / period_us as f64).round().max(1.0) as u32;
    let (w, h) = match a.size {
        Some(0) => bail!("--size 0: give a frame size in pixels"),
        Some(n) => (n, n),
        None => (u32::from(cfg.frames.width), u32::from(cfg.frames.height)),
    };
    let mut renderer = Renderer::new(&Look::procedural(), RenderConfig::new(w, h))?;
    let mut frame = Image { width: 0, height: 0, data: Vec::new() };
    let mut sock;
    let mut feed = match &a.frames_socket {
        Some(p) => {
            sock = SocketCamera::connect(p, Duration::from_secs(30))?;
            Some(CameraFeed {
                link: &mut sock,
                renderer: &mut renderer,
                frame: &mut frame,
                env: Env::new(EnvConfig::new(a.task), a.seed)?,
                rng: SimRng::from_seed(a.seed ^ 0xca3e),
                every_ticks,
            })
        }
        None => None,
    };
    println!(
        "sim robot: nodes {:?} on {} at {} ms ticks ({}), heartbeats every {} ms{}",
        sim.plant.kinematics().node_ids(),
        a.can,
        period_us / 1000,
        if a.lockstep { "paced lockstep: firmware --clock lockstep" } else { "real time: firmware --clock monotonic" },
        cfg.supervisor.heartbeat_period_ms,
        match &a.frames_socket {
            Some(p) => format!(", {} camera at {:.0} fps -> {}", a.task.name(), 1e6 / (every_ticks as f64 * period_us as f64), p.display()),
            None => String::new(),
        }
    );
    let report_ticks = if a.report_every > 0.0 { ((a.report_every * 1e6) / period_us as f64).round().max(1.0) as u64 } else { 0 };
    let mut pacer = WallPacer::start();
    let st = serve(
        &mut sim,
        &mut pacer,
        feed.as_mut(),
        ServeOptions { max_ticks, lockstep_wait: a.lockstep.then(|| Duration::from_millis(a.wait_ms)), speed: a.speed },
        &*stop,
        |_, _| {},
        |s, st| {
            if report_ticks > 0 && st.ticks % report_ticks == 0 {
                let p = s.plant.pose();
                println!("t {:>8.2} s  pose x {:+.4} y {:+.4} yaw {:+.4}  late ticks {}", s.now_us() as f64 * 1e-6, p.x, p.y, p.yaw, st.late_ticks);
            }
        },
    )?;
    let p = sim.plant.pose();
    println!(
        "sim robot: {} ticks ({:.1} s virtual), {} late (max {:.1} ms behind), {} frames taken, {} camera frames; true pose x {:+.4} y {:+.4} yaw {:+.4}",
        st.ticks,
        sim.now_us() as f64 * 1e-6,
        st.late_ticks,
        st.max_late_us as f64 / 1000.0,
        st.rx_frames,
        st.camera_frames,
        p.x,
        p.y,
        p.yaw
    );
    Ok(())
}
