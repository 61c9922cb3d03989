//! The simulated robot in **real time**: the three virtual ODrive axes and the physical
//! robot ticking at the control period against the wall clock, for a firmware that runs
//! on its own monotonic clock (the `omnidrive-firmware` binary with `--clock monotonic`,
//! or the firmware's `Runner` on another thread) and for host tools that talk to it
//! (the Python bridge, `omnidrive teleop`, `omnidrive monitor`).
//!
//! Each period [`serve`] runs one [`HilSim::tick`] (axes integrate, heartbeats and
//! encoder estimates go out, the plant moves; the `Fw_Time_Sync` it also sends is
//! ignored by a monotonic firmware) with a [`FreeRunning`] firmware side, then listens to
//! the bus until the next period is due, so setpoints are applied as they arrive. A
//! [`CameraFeed`] renders the task scene at the robot's true pose every `every_ticks`
//! ticks and hands it to the firmware's frame source.
//!
//! Time is injected through [`Pacer`]: [`WallPacer`] sleeps on the monotonic clock,
//! tests use a pacer that never waits. Lateness (a tick that started more than one
//! period after it was due) is counted, never hidden: the virtual clock advances by one
//! period per tick, so a simulator that cannot keep up falls behind real time visibly.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use omnidrive_firmware::transport::Transport;
use omnidrive_runtime::control::TickReport;
use omnidrive_wheel_control::protocol::CanFrame;

use super::camera_link::CameraLink;
use super::failure::HilResult;
use super::sim::{FirmwareSide, HilSim};
use crate::env::Env;
use crate::env_scene::scene_of;
use crate::render::{Image, Renderer};
use crate::rng::SimRng;
use crate::world::Pose;

/// Longest single wait on the bus between ticks, so a stop request is seen promptly.
pub const LISTEN_SLICE: Duration = Duration::from_millis(5);

/// The firmware side of a free-running firmware: it ticks on its own clock, so nothing
/// runs after the sync frame and nothing is waited for (frames are taken between ticks).
#[derive(Debug, Clone, Copy, Default)]
pub struct FreeRunning;

impl FirmwareSide for FreeRunning {
    fn after_sync(&mut self) -> HilResult<Option<TickReport>> {
        Ok(None)
    }
    fn response_wait(&self) -> Duration {
        Duration::ZERO
    }
}

/// Where the serving loop gets its time from.
pub trait Pacer {
    /// Time since the start of serving, µs.
    fn now_us(&mut self) -> u64;
    /// How long until `deadline_us` (zero if it has passed).
    fn remaining(&mut self, deadline_us: u64) -> Duration {
        Duration::from_micros(deadline_us.saturating_sub(self.now_us()))
    }
}

/// The monotonic wall clock.
#[derive(Debug, Clone, Copy)]
pub struct WallPacer {
    start: Instant,
}

impl WallPacer {
    /// Starts counting now.
    pub fn start() -> Self {
        Self { start: Instant::now() }
    }
}

impl Pacer for WallPacer {
    fn now_us(&mut self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
}

/// Camera frames of a task scene at the robot's true pose.
pub struct CameraFeed<'a> {
    /// Where frames go (the firmware's frame socket or shared slot).
    pub link: &'a mut dyn CameraLink,
    /// Renders the scene.
    pub renderer: &'a mut Renderer,
    /// Image buffer.
    pub frame: &'a mut Image,
    /// The task whose scene is drawn (target / chaser stay where the episode put them).
    pub env: Env,
    /// Render noise.
    pub rng: SimRng,
    /// A frame every this many ticks (5 at 10 ms = 20 Hz).
    pub every_ticks: u32,
}

/// The firmware side of a lockstep firmware in another process: it ticks on each sync
/// frame, and each tick waits (up to `wait` of real time) for its setpoints, so the
/// simulated robot never runs ahead of the firmware however slow the machine is.
#[derive(Debug, Clone, Copy)]
pub struct LockstepPeer {
    /// Longest real-time wait for a tick's setpoints.
    pub wait: Duration,
}

impl FirmwareSide for LockstepPeer {
    fn after_sync(&mut self) -> HilResult<Option<TickReport>> {
        Ok(None)
    }
    fn response_wait(&self) -> Duration {
        self.wait
    }
    fn acks(&self) -> bool {
        true
    }
}

/// Limits of one serving run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServeOptions {
    /// Stop after this many ticks (None: until the stop flag).
    pub max_ticks: Option<u64>,
    /// Paced lockstep: the firmware runs `--clock lockstep` on this simulator's
    /// `Fw_Time_Sync`; each tick waits up to this long for the firmware's setpoints, and
    /// ticks are paced to at most real time (so wall-clock hosts, e.g. a Python script's
    /// keep-alive, see virtual time run no faster than their own). `None`: free-running
    /// firmware on its monotonic clock.
    pub lockstep_wait: Option<Duration>,
    /// Paced lockstep only: virtual time runs at most this fraction of real time (0 or
    /// 1: real time). Below 1 for clients slower than the bus, e.g. Python scripts in an
    /// emulated VM that would otherwise lose frames.
    pub speed: f64,
}

/// What a serving run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServeStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that started more than one period after they were due.
    pub late_ticks: u64,
    /// Largest start delay of a tick, µs.
    pub max_late_us: u64,
    /// Frames taken from the bus (all of them, also beyond what `on_frame` saw).
    pub rx_frames: u64,
    /// Camera frames sent.
    pub camera_frames: u64,
}

/// Runs the simulated robot in real time until `stop` is set or the tick limit is
/// reached (see the module docs). `on_frame` sees every bus frame with the serving
/// clock's time (µs) when it was taken (of the frames a tick itself drains, the first 64:
/// [`HilSim::tick_frames`]); `on_tick` sees the simulator after each tick.
pub fn serve<T: Transport>(
    sim: &mut HilSim<T>,
    pacer: &mut dyn Pacer,
    mut camera: Option<&mut CameraFeed<'_>>,
    opts: ServeOptions,
    stop: &AtomicBool,
    mut on_frame: impl FnMut(u64, &CanFrame),
    mut on_tick: impl FnMut(&HilSim<T>, &ServeStats),
) -> HilResult<ServeStats> {
    let period = sim.period_us();
    // Wall-clock µs per tick: slower than the period when lockstep runs below real time.
    let wall_period = match opts.lockstep_wait {
        Some(_) if opts.speed > 0.0 && opts.speed < 1.0 => (period as f64 / opts.speed) as u64,
        _ => period,
    };
    let mut st = ServeStats::default();
    let mut free = FreeRunning;
    let mut peer = opts.lockstep_wait.map(|wait| LockstepPeer { wait });
    let fw: &mut dyn FirmwareSide = match peer.as_mut() {
        Some(p) => p,
        None => &mut free,
    };
    let mut due = pacer.now_us();
    let rx0 = sim.stats().rx_frames;
    while !stop.load(Ordering::Relaxed) && opts.max_ticks.is_none_or(|m| st.ticks < m) {
        let started = pacer.now_us();
        let late = started.saturating_sub(due);
        st.max_late_us = st.max_late_us.max(late);
        if late > wall_period {
            st.late_ticks += 1;
            due = started; // catch up once instead of bursting ticks
        }
        sim.tick(fw)?;
        st.ticks += 1;
        let now = pacer.now_us();
        for f in &sim.tick_frames {
            on_frame(now, f);
        }
        if let Some(cam) = camera.as_deref_mut()
            && cam.every_ticks > 0
            && st.ticks % u64::from(cam.every_ticks) == 1 % u64::from(cam.every_ticks)
        {
            send_frame(sim, cam)?;
            st.camera_frames += 1;
        }
        on_tick(sim, &st);
        due += wall_period;
        loop {
            let left = pacer.remaining(due);
            let wait = left.min(LISTEN_SLICE);
            sim.listen(wait, |f| on_frame(pacer.now_us(), f))?;
            if left.is_zero() || stop.load(Ordering::Relaxed) {
                break;
            }
        }
    }
    st.rx_frames = sim.stats().rx_frames - rx0;
    Ok(st)
}

fn send_frame<T: Transport>(sim: &HilSim<T>, cam: &mut CameraFeed<'_>) -> HilResult<()> {
    let pose = sim.plant.pose();
    cam.env
        .world_mut()
        .set_commanded(Pose { pos: sim.plant.position(), yaw: f64::from(pose.yaw) });
    let scene = scene_of(&cam.env, 1.0);
    cam.renderer.render(&scene, &mut cam.rng, cam.frame);
    cam.link.send(cam.frame.width as u16, cam.frame.height as u16, sim.now_us(), &cam.frame.data)?;
    Ok(())
}

/// Resident set size of this process, KiB (Linux `/proc/self/status`), for drift checks.
pub fn rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hil::sim::HilConfig;
    use omnidrive_firmware::transport::inproc::InProcessBus;
    use omnidrive_firmware::transport::{RxEvent, Transport};
    use omnidrive_wheel_control::cansimple::{self, AxisState, Message};
    use omnidrive_wheel_control::geometry::RobotGeometry;
    use omnidrive_wheel_control::kinematics::Kinematics;

    /// A pacer whose clock jumps to each deadline (no waiting), optionally late.
    struct Jumping {
        now: u64,
        extra_every: Option<(u64, u64)>,
        calls: u64,
    }
    impl Pacer for Jumping {
        fn now_us(&mut self) -> u64 {
            self.calls += 1;
            if let Some((n, extra)) = self.extra_every
                && self.calls % n == 0
            {
                self.now += extra;
            }
            self.now
        }
        fn remaining(&mut self, deadline_us: u64) -> Duration {
            self.now = self.now.max(deadline_us);
            Duration::ZERO
        }
    }

    fn sim(bus: &InProcessBus) -> HilSim<omnidrive_firmware::transport::inproc::BusEndpoint> {
        let kin = Kinematics::new(&RobotGeometry::default()).unwrap();
        HilSim::new(bus.endpoint(), kin, HilConfig::default())
    }

    #[test]
    fn heartbeats_go_out_every_period_of_serving_time() {
        let bus = InProcessBus::new(4096);
        let mut host = bus.endpoint();
        let mut s = sim(&bus);
        let mut p = Jumping { now: 0, extra_every: None, calls: 0 };
        let stop = AtomicBool::new(false);
        let st = serve(&mut s, &mut p, None, ServeOptions { max_ticks: Some(100), ..ServeOptions::default() }, &stop, |_, _| {}, |_, _| {}).unwrap();
        assert_eq!(st.ticks, 100);
        assert_eq!(st.late_ticks, 0);
        assert_eq!(s.now_us(), 1_000_000);
        let mut heartbeats = 0;
        while let Ok(Some(RxEvent::Frame(f))) = host.recv(Duration::ZERO) {
            if let Ok((_, Message::Heartbeat { .. })) = cansimple::decode(&f) {
                heartbeats += 1;
            }
        }
        // 1 s of 100 ms heartbeats from three axes.
        assert_eq!(heartbeats, 30);
    }

    #[test]
    fn setpoints_sent_between_ticks_reach_the_axes_and_move_the_robot() {
        let bus = InProcessBus::new(4096);
        let mut host = bus.endpoint();
        let mut s = sim(&bus);
        let ids = s.plant.kinematics().node_ids();
        let send = |h: &mut omnidrive_firmware::transport::inproc::BusEndpoint, node: u8, m: Message| {
            let f: CanFrame = cansimple::encode(cansimple::NodeId::new(node).unwrap(), &m).unwrap();
            h.send(&f).unwrap();
        };
        for &n in &ids {
            send(
                &mut host,
                n,
                Message::SetControllerMode {
                    control_mode: cansimple::ControlMode::VELOCITY,
                    input_mode: cansimple::InputMode::PASSTHROUGH,
                },
            );
            send(&mut host, n, Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL));
        }
        let mut p = Jumping { now: 0, extra_every: None, calls: 0 };
        let stop = AtomicBool::new(false);
        let mut seen = 0;
        serve(&mut s, &mut p, None, ServeOptions { max_ticks: Some(2), ..ServeOptions::default() }, &stop, |_, _| seen += 1, |_, _| {}).unwrap();
        assert!(s.nodes.all_closed_loop());
        assert_eq!(seen, 6, "the mode and Set_Axis_State frames were taken and reported");
        for (i, &n) in ids.iter().enumerate() {
            send(&mut host, n, Message::SetInputVel { vel: [1.0, 0.0, -1.0][i], torque_ff: 0.0 });
        }
        serve(&mut s, &mut p, None, ServeOptions { max_ticks: Some(20), ..ServeOptions::default() }, &stop, |_, _| {}, |_, _| {}).unwrap();
        let v = s.nodes.velocities();
        assert!((v[0] - 1.0).abs() < 1e-3 && v[1].abs() < 1e-3 && (v[2] + 1.0).abs() < 1e-3, "{v:?}");
        assert!(s.plant.position().dist(crate::arena::Point2 { x: 0.0, y: 0.0 }) > 0.01, "the robot moved");
        // Nobody feeds the axes any more, and a factory ODrive's watchdog is off: they keep
        // driving (what the firmware's watchdog setup at arming is for).
        serve(&mut s, &mut p, None, ServeOptions { max_ticks: Some(30), ..ServeOptions::default() }, &stop, |_, _| {}, |_, _| {}).unwrap();
        assert!((0..3).all(|i| s.nodes.axis(i).closed_loop() && s.nodes.axis(i).error == 0));
        assert!((s.nodes.velocities()[0] - 1.0).abs() < 1e-3, "still driving");
    }

    #[test]
    fn late_ticks_are_counted_not_hidden() {
        let bus = InProcessBus::new(4096);
        let mut s = sim(&bus);
        // Every 10th clock read jumps 25 ms: some ticks start more than one period late.
        let mut p = Jumping { now: 0, extra_every: Some((10, 25_000)), calls: 0 };
        let stop = AtomicBool::new(false);
        let st = serve(&mut s, &mut p, None, ServeOptions { max_ticks: Some(50), ..ServeOptions::default() }, &stop, |_, _| {}, |_, _| {}).unwrap();
        assert_eq!(st.ticks, 50);
        assert!(st.late_ticks > 0, "{st:?}");
        assert!(st.max_late_us >= 25_000, "{st:?}");
    }

    #[test]
    fn stop_flag_ends_serving_before_the_first_tick() {
        let bus = InProcessBus::new(16);
        let mut s = sim(&bus);
        let mut p = Jumping { now: 0, extra_every: None, calls: 0 };
        let stop = AtomicBool::new(true);
        let st = serve(&mut s, &mut p, None, ServeOptions::default(), &stop, |_, _| {}, |_, _| {}).unwrap();
        assert_eq!(st.ticks, 0);
    }

    #[test]
    fn rss_is_readable_on_linux() {
        let kib = rss_kib().expect("VmRSS");
        assert!(kib > 100, "{kib} KiB");
    }
}
