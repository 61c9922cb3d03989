//! The simulator side of one lockstep HIL bus: virtual axes + the physical robot, and the
//! virtual clock. Each [`HilSim::tick`]:
//!
//! 1. advances virtual time by one control period; the axes integrate and send their
//!    heartbeats / encoder estimates; the plant integrates the encoder motion;
//! 2. puts `Fw_Time_Sync` (time, tick counter) on the bus — the firmware's clock;
//! 3. lets the firmware run its tick ([`FirmwareSide::after_sync`]: in-process it runs
//!    right here, an external process runs on its own);
//! 4. collects the firmware's frames (in-process: all already queued; external: until
//!    the three `Set_Input_Vel` of the tick arrived, or a real-time timeout) and applies
//!    them to the axes.
//!
//! Generic over the firmware's [`Transport`], so the same simulator runs on the
//! in-process bus and on SocketCAN.

use std::time::{Duration, Instant};

use omnidrive_firmware::transport::{BusError, RxEvent, Transport};
use omnidrive_runtime::control::TickReport;
use omnidrive_wheel_control::cansimple::Message;
use omnidrive_wheel_control::geometry::NUM_WHEELS;
use omnidrive_wheel_control::kinematics::Kinematics;
use omnidrive_wheel_control::odometry::Pose2;
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, Counters, FwMessage, Status, TimeSync};

use omnidrive_virtual_odrive::{Drive, OdriveParams, VirtualAxes};
use super::failure::{HilError, HilResult};
use super::plant::Plant;

/// The firmware end of the lockstep bus.
pub trait FirmwareSide {
    /// Called right after the sync frame of a tick went out. In-process firmware runs its
    /// tick here and returns its report; an external process returns `None`.
    fn after_sync(&mut self) -> HilResult<Option<TickReport>>;
    /// How long to wait (real time) for the tick's setpoints; zero = everything is
    /// already queued when `after_sync` returns.
    fn response_wait(&self) -> Duration;
    /// Stops the firmware where it stands (a hung process: SIGSTOP, or an in-process loop
    /// that is no longer stepped) until [`FirmwareSide::resume`]. `Ok(false)`: not possible.
    fn stall(&mut self) -> HilResult<bool> {
        Ok(false)
    }
    /// Lets a stalled firmware continue.
    fn resume(&mut self) -> HilResult<()> {
        Ok(())
    }
    /// The wall-clock sync timeout the firmware runs with (`None`: none, or unknown).
    fn sync_timeout(&self) -> Option<Duration> {
        None
    }
    /// The firmware answers every sync with `Fw_Tick` after that tick's frames (a lockstep
    /// firmware in another process): the tick then waits for the answer (up to
    /// `response_wait`) instead of guessing when the firmware is done.
    fn acks(&self) -> bool {
        false
    }
}

/// Timing of the simulated bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HilConfig {
    /// Control period (one sync per period), µs.
    pub period_us: u64,
    /// How the motors follow their setpoints.
    pub drive: Drive,
    /// Heartbeat period of the axes, µs (their `heartbeat_msg_rate_ms`; the firmware's
    /// `heartbeat_period_ms` must match it).
    pub heartbeat_period_us: u64,
    /// Encoder estimate period, µs (`encoder_msg_rate_ms`).
    pub encoder_period_us: u64,
}

impl Default for HilConfig {
    /// 10 ms ticks; the ODrives' defaults: 100 ms heartbeats, 10 ms encoder estimates.
    fn default() -> Self {
        Self {
            period_us: 10_000,
            drive: Drive::default(),
            heartbeat_period_us: 100_000,
            encoder_period_us: 10_000,
        }
    }
}

/// Counters of the simulator's side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Ticks run.
    pub ticks: u64,
    /// Frames received from the bus.
    pub rx_frames: u64,
    /// Error frames received.
    pub bus_errors: u64,
    /// Ticks whose three setpoints did not all arrive within the wait (external only).
    pub short_ticks: u64,
    /// Lockstep ticks whose `Fw_Tick` did not arrive within the wait (the firmware lags).
    pub missed_acks: u64,
}

/// What the firmware did in one tick, as seen on the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSeen {
    /// Virtual time of the tick, µs.
    pub now_us: u64,
    /// `Set_Input_Vel` per wheel this tick (rev/s), if one arrived.
    pub setpoints: [Option<f32>; NUM_WHEELS],
    /// `Set_Input_Vel` frames this tick (any node).
    pub vel_frames: u32,
    /// Frames from the firmware this tick.
    pub frames: u32,
    /// A CANSimple `Estop` went to a node this tick.
    pub estop_sent: bool,
    /// `Set_Axis_State(IDLE)` frames to our nodes this tick (a stop burst has three).
    pub idle_requests: u32,
    /// The in-process firmware's report.
    pub report: Option<TickReport>,
    /// Real time the tick took, µs (sim + firmware).
    pub wall_us: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct HilSim<T> {
    /// The simulator's bus endpoint.
    pub bus: T,
    /// The virtual ODrives (factory defaults: watchdog off until the firmware sets it)
    /// behind their injectable faults.
    pub nodes: VirtualAxes,
    /// The physical robot.
    pub plant: Plant,
    cfg: HilConfig,
    now_us: u64,
    tick: u16,
    last_pos: [f32; NUM_WHEELS],
    out: Vec<CanFrame>,
    stats: SimStats,
    /// Last `Fw_Status` seen.
    pub last_status: Option<Status>,
    /// Last `Fw_Counters` seen.
    pub last_counters: Option<Counters>,
    /// Frames seen in the last tick (firmware and foreign nodes).
    pub tick_frames: Vec<CanFrame>,
    expect_setpoints: bool,
    last_ack: Option<u16>,
    firmware_heard: bool,
}

/// Real-time wait for an external firmware's frames on a tick where no setpoints are due.
pub const IDLE_WAIT: Duration = Duration::from_millis(30);

impl<T: Transport> HilSim<T> {
    /// A simulator on `bus` for a robot with `kin`, standing at the origin.
    pub fn new(bus: T, kin: Kinematics, cfg: HilConfig) -> Self {
        let nodes = VirtualAxes::on_nodes(kin.node_ids(), |p| OdriveParams {
            drive: cfg.drive,
            heartbeat_period_us: cfg.heartbeat_period_us,
            encoder_period_us: cfg.encoder_period_us,
            ..p
        })
        .expect("a validated geometry has node ids 0..=7");
        Self {
            bus,
            nodes,
            plant: Plant::new(kin, Pose2::new(0.0, 0.0, 0.0)),
            cfg,
            now_us: 0,
            tick: 0,
            last_pos: [0.0; NUM_WHEELS],
            out: Vec::with_capacity(16),
            stats: SimStats::default(),
            last_status: None,
            last_counters: None,
            tick_frames: Vec::with_capacity(64),
            expect_setpoints: false,
            last_ack: None,
            firmware_heard: false,
        }
    }

    /// Virtual time, µs.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }
    /// Control period, µs.
    pub fn period_us(&self) -> u64 {
        self.cfg.period_us
    }
    /// Counters.
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// Frames the virtual nodes sent in the last tick (heartbeats, encoder estimates).
    pub fn node_frames(&self) -> &[CanFrame] {
        &self.out
    }

    /// Sends one firmware message (host side: arm, teleop, e-stop ...).
    pub fn send_fw(&mut self, msg: &FwMessage) -> HilResult<()> {
        let f = firmware::encode::<CanFrame>(msg)
            .map_err(|e| HilError::Setup(format!("cannot encode {msg:?}: {e:?}")))?;
        Ok(self.bus.send(&f)?)
    }

    /// Sends a raw frame (fault injection: foreign e-stop, malformed traffic).
    pub fn send_raw(&mut self, f: &CanFrame) -> HilResult<()> {
        Ok(self.bus.send(f)?)
    }

    /// One lockstep tick (see the module docs).
    pub fn tick(&mut self, fw: &mut dyn FirmwareSide) -> HilResult<TickSeen> {
        self.tick_with(fw)
    }

    fn tick_with(&mut self, fw: &mut dyn FirmwareSide) -> HilResult<TickSeen> {
        let wall = Instant::now();
        self.now_us += self.cfg.period_us;
        self.tick = self.tick.wrapping_add(1);
        let now = self.now_us;
        let out = &mut self.out;
        out.clear();
        self.nodes.advance(now, &mut |f| out.push(f));
        let pos = self.nodes.positions();
        let delta = core::array::from_fn(|i| pos[i] - self.last_pos[i]);
        self.last_pos = pos;
        self.plant.advance_by_motor_rev(delta);
        for f in self.out.iter() {
            self.bus.send(f)?;
        }
        self.send_fw(&FwMessage::TimeSync(TimeSync { time_us: now, tick: self.tick }))?;
        let report = fw.after_sync()?;
        // A firmware that acknowledges ticks is waited for until it answered this one
        // (once it has been heard at all: before it listens, syncs are lost).
        let ack_wanted = fw.acks() && self.firmware_heard;
        // Otherwise wait the full time only where setpoints are due (the last tick had
        // them); an idle or faulted firmware sends none, and its frames may then trail.
        let wait = if ack_wanted || self.expect_setpoints {
            fw.response_wait()
        } else {
            fw.response_wait().min(IDLE_WAIT)
        };
        let mut seen = TickSeen {
            now_us: now,
            setpoints: [None; NUM_WHEELS],
            vel_frames: 0,
            frames: 0,
            estop_sent: false,
            idle_requests: 0,
            report,
            wall_us: 0,
        };
        self.tick_frames.clear();
        let deadline = Instant::now() + wait;
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            let complete = if ack_wanted {
                self.last_ack == Some(self.tick)
            } else {
                seen.setpoints.iter().all(Option::is_some)
            };
            if !wait.is_zero() && complete {
                // Drain whatever else the tick sent without waiting.
                if let Some(ev) = self.bus.recv(Duration::ZERO)? {
                    self.absorb(ev, &mut seen);
                    continue;
                }
                break;
            }
            let ev = self.bus.recv(if wait.is_zero() { Duration::ZERO } else { remaining })?;
            match ev {
                Some(ev) => self.absorb(ev, &mut seen),
                None => {
                    if !wait.is_zero() && !complete {
                        if ack_wanted {
                            self.stats.missed_acks += 1;
                        } else {
                            self.stats.short_ticks += 1;
                        }
                    }
                    break;
                }
            }
        }
        self.expect_setpoints = seen.setpoints.iter().all(Option::is_some);
        self.stats.ticks += 1;
        seen.wall_us = wall.elapsed().as_micros() as u64;
        Ok(seen)
    }

    /// Between ticks (real-time serving): waits up to `wait` for traffic, then takes
    /// everything queued, applying it to the axes as a tick would; `on_frame` sees every
    /// data frame as it is taken. Returns the frames taken.
    pub fn listen(&mut self, wait: Duration, mut on_frame: impl FnMut(&CanFrame)) -> HilResult<u32> {
        let mut seen = TickSeen {
            now_us: self.now_us,
            setpoints: [None; NUM_WHEELS],
            vel_frames: 0,
            frames: 0,
            estop_sent: false,
            idle_requests: 0,
            report: None,
            wall_us: 0,
        };
        let mut n = 0;
        let mut next_wait = wait;
        while let Some(ev) = self.bus.recv(next_wait)? {
            if let RxEvent::Frame(f) = &ev {
                on_frame(f);
            }
            self.absorb(ev, &mut seen);
            n += 1;
            next_wait = Duration::ZERO;
        }
        Ok(n)
    }

    fn absorb(&mut self, ev: RxEvent, seen: &mut TickSeen) {
        let f = match ev {
            RxEvent::Frame(f) => f,
            RxEvent::BusError(BusError::Restarted) | RxEvent::BusError(_) => {
                self.stats.bus_errors += 1;
                return;
            }
        };
        self.stats.rx_frames += 1;
        if self.tick_frames.len() < self.tick_frames.capacity() {
            self.tick_frames.push(f);
        }
        let bus = &mut self.bus;
        // The nodes' answers (Get_Version, TxSdo) go straight back on the bus.
        if let Some((wheel, msg)) = self.nodes.receive(self.now_us, &f, &mut |a| {
            let _ = bus.send(&a);
        }) {
            seen.frames += 1;
            match msg {
                Message::SetInputVel { vel, .. } => {
                    seen.vel_frames += 1;
                    seen.setpoints[wheel] = Some(vel);
                }
                Message::Estop => seen.estop_sent = true,
                Message::SetAxisState(s) if s == omnidrive_wheel_control::cansimple::AxisState::IDLE => {
                    seen.idle_requests += 1
                }
                _ => {}
            }
            return;
        }
        match firmware::decode::<CanFrame>(&f) {
            Ok(FwMessage::Status(s)) => {
                seen.frames += 1;
                self.last_status = Some(s);
                self.firmware_heard = true;
            }
            Ok(FwMessage::Counters(c)) => {
                seen.frames += 1;
                self.last_counters = Some(c);
                self.firmware_heard = true;
            }
            Ok(FwMessage::Tick(t)) => {
                self.last_ack = Some(t);
                self.firmware_heard = true;
            }
            Ok(_) => seen.frames += 1,
            Err(_) => {}
        }
    }
}
