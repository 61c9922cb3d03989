//! The two ways the firmware sits on the HIL bus:
//!
//! * [`InProcessFirmware`] — the firmware's own [`Runner`] (the same `ControlLoop`,
//!   supervisor and model policy as the binary) on an [`InProcessBus`], ticked right after
//!   each sync frame: one thread, deterministic, fast (`omnidrive demo`, the Rust HIL
//!   tests);
//! * [`ExternalFirmware`] — the unchanged `omnidrive-firmware` binary as a child process
//!   on SocketCAN (`vcan0`), lockstep on the simulator's sync frames; SIGTERM to stop.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use omnidrive_firmware::clock::LockstepGuard;
use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_source::shared::{SharedFrameSource, shared_frames};
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::{BusEndpoint, InProcessBus};
use omnidrive_runtime::control::{ControlLoop, Policy, TickReport};
use omnidrive_wheel_control::protocol::firmware::ModelInfo;

use super::camera_link::InProcessCamera;
use super::failure::{HilError, HilResult};
use super::sim::FirmwareSide;

/// See the module docs.
#[derive(Debug)]
pub struct InProcessFirmware<P: Policy> {
    /// The firmware's main loop.
    pub runner: Runner<BusEndpoint, SharedFrameSource, P>,
    /// The bus (fault injection: error frames).
    pub bus: InProcessBus,
    stop: AtomicBool,
    stalled: bool,
    missed_syncs: u32,
}

/// The pieces of an in-process HIL rig.
#[derive(Debug)]
pub struct InProcessRig<P: Policy> {
    /// The firmware.
    pub firmware: InProcessFirmware<P>,
    /// The simulator's endpoint.
    pub sim_bus: BusEndpoint,
    /// A third endpoint for foreign traffic (another node, a host tool).
    pub foreign_bus: BusEndpoint,
    /// Where the simulator publishes camera frames.
    pub camera: InProcessCamera,
}

/// Builds the firmware loop of `cfg` around `policy` on a fresh in-process bus, lockstep.
pub fn in_process<P: Policy>(cfg: &Config, policy: P, info: Option<ModelInfo>) -> HilResult<InProcessRig<P>> {
    let control = ControlLoop::new(policy, cfg.control_config(info))
        .map_err(|e| HilError::Setup(format!("control loop refused the config: {e}")))?;
    let bus = InProcessBus::new(1024);
    let fw = bus.endpoint();
    let sim_bus = bus.endpoint();
    let foreign_bus = bus.endpoint();
    let (camera, source) = shared_frames(cfg.frames.width, cfg.frames.height);
    let runner = Runner::new(
        control,
        fw,
        source,
        ClockMode::Lockstep,
        u64::from(cfg.clock.control_period_ms) * 1000,
        cfg.frames.width,
        cfg.frames.height,
    )
    .with_lockstep_guard(LockstepGuard::from_config(&cfg.clock));
    Ok(InProcessRig {
        firmware: InProcessFirmware { runner, bus, stop: AtomicBool::new(false), stalled: false, missed_syncs: 0 },
        sim_bus,
        foreign_bus,
        camera: InProcessCamera::new(camera),
    })
}

impl<P: Policy> FirmwareSide for InProcessFirmware<P> {
    fn after_sync(&mut self) -> HilResult<Option<TickReport>> {
        if self.stalled {
            // A stalled loop takes nothing off the bus: the syncs queue up.
            self.missed_syncs += 1;
            return Ok(None);
        }
        // After a stall, work off every sync that queued meanwhile (as a process does
        // after SIGCONT), then this tick's.
        let mut last = None;
        for _ in 0..=std::mem::take(&mut self.missed_syncs) {
            last = self.runner.step(&self.stop).or(last);
        }
        Ok(last)
    }
    fn response_wait(&self) -> Duration {
        Duration::ZERO
    }
    fn stall(&mut self) -> HilResult<bool> {
        self.stalled = true;
        Ok(true)
    }
    fn resume(&mut self) -> HilResult<()> {
        self.stalled = false;
        Ok(())
    }
    fn sync_timeout(&self) -> Option<Duration> {
        self.runner.lockstep_guard().sync_timeout_us.map(Duration::from_micros)
    }
}

/// See the module docs.
#[derive(Debug)]
pub struct ExternalFirmware {
    path: PathBuf,
    child: Option<Child>,
    wait: Duration,
    stalled: bool,
    sync_timeout: Option<Duration>,
}

impl ExternalFirmware {
    /// Starts `binary --config config --can iface --clock lockstep [--can-log log]`;
    /// `wait` is how long each tick waits for its setpoints.
    pub fn spawn(binary: &Path, config: &Path, iface: &str, can_log: Option<&Path>, wait: Duration) -> HilResult<Self> {
        let mut cmd = Command::new(binary);
        cmd.arg("--config").arg(config).args(["--can", iface, "--clock", "lockstep"]);
        if let Some(l) = can_log {
            cmd.arg("--can-log").arg(l);
        }
        cmd.stdin(Stdio::null());
        let child = cmd.spawn().map_err(|e| HilError::Process {
            path: binary.into(),
            what: format!("cannot start: {e} (build it: cargo build -p omnidrive-firmware)"),
        })?;
        Ok(Self { path: binary.into(), child: Some(child), wait, stalled: false, sync_timeout: None })
    }

    /// Records the sync timeout of the config the child runs with (for the sync-loss
    /// scenario).
    pub fn with_sync_timeout(mut self, t: Option<Duration>) -> Self {
        self.sync_timeout = t;
        self
    }

    fn signal(&self, sig: libc::c_int, what: &str) -> HilResult<u32> {
        let Some(c) = self.child.as_ref() else {
            return Err(HilError::Process { path: self.path.clone(), what: format!("{what}: not running") });
        };
        // SAFETY: kill(2) on our own child's pid; no memory is touched.
        if unsafe { libc::kill(c.id() as libc::pid_t, sig) } != 0 {
            return Err(HilError::Process { path: self.path.clone(), what: format!("{what} failed") });
        }
        Ok(c.id())
    }

    /// The child's pid.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Sends SIGTERM and waits up to `timeout` for the exit status.
    pub fn terminate(&mut self, timeout: Duration) -> HilResult<ExitStatus> {
        if self.stalled {
            // A stopped process only acts on SIGTERM once it runs again.
            self.resume()?;
        }
        let Some(mut child) = self.child.take() else {
            return Err(HilError::Process { path: self.path.clone(), what: "already stopped".into() });
        };
        // SAFETY: kill(2) on our own child's pid; no memory is touched.
        let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        if rc != 0 {
            return Err(HilError::Process { path: self.path.clone(), what: "SIGTERM failed".into() });
        }
        let t0 = Instant::now();
        loop {
            match child.try_wait() {
                Ok(Some(s)) => return Ok(s),
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(10)),
                Ok(None) => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(HilError::Process {
                        path: self.path.clone(),
                        what: format!("did not exit within {timeout:?} of SIGTERM (killed)"),
                    });
                }
                Err(e) => return Err(HilError::Process { path: self.path.clone(), what: e.to_string() }),
            }
        }
    }
}

/// Whether `/proc/<pid>/stat` says the process is stopped (`T`).
fn is_stopped(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(") ").map(|(_, rest)| rest.starts_with('T')))
        .unwrap_or(false)
}

impl FirmwareSide for ExternalFirmware {
    fn stall(&mut self) -> HilResult<bool> {
        let pid = self.signal(libc::SIGSTOP, "SIGSTOP")?;
        // The kernel stops it asynchronously: wait until it really is stopped, so no
        // setpoint it was about to send counts as "after the stall".
        let t0 = Instant::now();
        while !is_stopped(pid) {
            if t0.elapsed() > Duration::from_secs(30) {
                return Err(HilError::Process { path: self.path.clone(), what: "did not stop after SIGSTOP".into() });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.stalled = true;
        Ok(true)
    }
    fn resume(&mut self) -> HilResult<()> {
        self.signal(libc::SIGCONT, "SIGCONT")?;
        self.stalled = false;
        Ok(())
    }
    fn sync_timeout(&self) -> Option<Duration> {
        self.sync_timeout
    }
    fn after_sync(&mut self) -> HilResult<Option<TickReport>> {
        if let Some(c) = self.child.as_mut()
            && let Ok(Some(s)) = c.try_wait()
        {
            self.child = None;
            return Err(HilError::Process { path: self.path.clone(), what: format!("exited early: {s}") });
        }
        Ok(None)
    }
    fn response_wait(&self) -> Duration {
        if self.stalled { Duration::ZERO } else { self.wait }
    }
    fn acks(&self) -> bool {
        !self.stalled
    }
}

impl Drop for ExternalFirmware {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
