//! The firmware's main loop: the std edge around [`ControlLoop`]. It waits for CAN
//! traffic until the next tick is due, keeps the newest camera frame in a buffer
//! allocated at start-up, runs one control tick, and sends the tick's frames. Clocked
//! either by the monotonic clock (`control_period_us`) or, in lockstep, by the
//! simulator's `Fw_Time_Sync` frames (one tick per sync, at the virtual time it carries).
//!
//! On the monotonic clock a camera frame is decided on the moment it arrives
//! ([`ControlLoop::on_camera`]): the loop waits on the CAN socket and the camera at once
//! ([`crate::readiness`], one `ppoll` bounded by the next tick) and the decision's
//! `Set_Input_Vel` frames go out in that wake-up, instead of waiting up to one control
//! period for the next tick; the tick keeps supervision, heartbeats and telemetry. A
//! source without a descriptor is polled between CAN waits of at most [`MAX_WAIT`].
//! In lockstep, decisions stay on the tick the simulator's sync drives, so replays stay
//! bit for bit what they were.
//!
//! Lockstep is guarded ([`LockstepGuard`]): a sync that jumps too far ahead or repeats
//! the same time too often latches Fault(Clock); and when no sync arrives for
//! `sync_timeout` of wall-clock time, the loop latches Fault(SyncLost) and keeps ticking
//! on the wall clock from the last virtual time (every control period), so the stop
//! burst and its repeats go out although nothing ticks it any more.
//!
//! Nothing here panics on bus trouble: receive errors, error frames (bus-off) and write
//! errors (`ENOBUFS`) are counted and reported to the supervisor as a comms fault, which
//! stops the wheels and latches. Nothing here allocates after [`Runner::new`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use omnidrive_runtime::control::{
    CameraFrame, ControlLoop, OutFrames, Policy, TickInput, TickReport,
};
use omnidrive_wheel_control::bus_fault::BusOp;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage};
use omnidrive_wheel_control::protocol::{CanFrame, ids};
use omnidrive_wheel_control::supervisor::{ClockFault, Inbound, State};
use omnidrive_wheel_control::time::{self, Clock, Instant};

use crate::clock::{LockstepClock, LockstepGuard, MonotonicClock, SyncRefused};
use crate::config::ClockMode;
use crate::frame_source::{FrameMeta, FrameSource};
use crate::transport::{RxEvent, Transport};

/// Longest single wait on the bus, so a stop request is seen promptly.
pub const MAX_WAIT: Duration = Duration::from_millis(5);
/// Most CAN events taken in one wake-up before the loop looks at the clock and the
/// camera again.
pub const MAX_EVENTS_PER_WAKE: usize = 64;

/// Bucket width of [`LatencyHistogram`], µs.
pub const LATENCY_BUCKET_US: u64 = 50;
/// Buckets of [`LatencyHistogram`] (the last one collects everything above 100 ms).
pub const LATENCY_BUCKETS: usize = 2001;

/// Frame → CAN latency (camera frame taken from its source → the tick's frames written
/// to the bus), in fixed 50 µs buckets: no allocation, percentiles to 50 µs.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: [u32; LATENCY_BUCKETS],
    total: u64,
    max_us: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            counts: [0; LATENCY_BUCKETS],
            total: 0,
            max_us: 0,
        }
    }
}

impl LatencyHistogram {
    /// Adds one sample.
    pub fn record(&mut self, us: u64) {
        let b = ((us / LATENCY_BUCKET_US) as usize).min(LATENCY_BUCKETS - 1);
        self.counts[b] = self.counts[b].saturating_add(1);
        self.total += 1;
        self.max_us = self.max_us.max(us);
    }
    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.total
    }
    /// Largest sample, µs.
    pub fn max_us(&self) -> u64 {
        self.max_us
    }
    /// Upper edge (µs) of the bucket holding the `q`-quantile (0..=1), `None` if empty.
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        if self.total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            seen += *c as u64;
            if seen >= rank {
                if i == LATENCY_BUCKETS - 1 {
                    return Some(self.max_us);
                }
                return Some(((i as u64 + 1) * LATENCY_BUCKET_US).min(self.max_us.max(1)));
            }
        }
        Some(self.max_us)
    }
}

/// Counters of the std edge (the loop and the supervisor keep their own).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Control ticks run.
    pub ticks: u64,
    /// Frames received.
    pub rx_frames: u64,
    /// Receive errors (interface down, ...).
    pub rx_errors: u64,
    /// Error frames received.
    pub bus_errors: u64,
    /// Frames that could not be sent.
    pub tx_errors: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Frame-source errors (bad headers, sequence, I/O).
    pub frame_errors: u64,
    /// Camera frames received.
    pub camera_frames: u64,
    /// Monotonic ticks that started more than one period late.
    pub overruns: u64,
    /// Lockstep sync frames whose tick counter skipped (lost syncs).
    pub sync_gaps: u64,
    /// Lockstep sync frames refused because time went backwards.
    pub time_backwards: u64,
    /// Lockstep sync frames refused as a jump or a stall (each latched a fault).
    pub sync_faults: u64,
    /// Camera frames decided on arrival, between ticks (monotonic clock).
    pub decided_on_arrival: u64,
    /// Times the loop could not wait on its descriptors (`ppoll` failed) and fell back
    /// to a timed CAN receive for that wait.
    pub wait_errors: u64,
    /// Times the lockstep sync source went silent for longer than the sync timeout.
    pub sync_losses: u64,
    /// Ticks run on the wall clock while the lockstep sync source was lost.
    pub sync_lost_ticks: u64,
}

/// See the module docs.
#[derive(Debug)]
pub struct Runner<T, F, P: Policy, C: Clock = MonotonicClock> {
    /// The control loop (public so callers can inspect state and counters).
    pub control: ControlLoop<P>,
    transport: T,
    frames: F,
    mode: ClockMode,
    period: time::Duration,
    /// The wall clock: the loop's time on the monotonic clock; in lockstep only the
    /// sync-timeout watch and the latency figures.
    clock: C,
    lock: LockstepClock,
    guard: LockstepGuard,
    logged_state: State,
    last_sync_at: Option<Instant>,
    sync_lost: bool,
    next_tick: Instant,
    cam: Vec<u8>,
    cam_meta: Option<FrameMeta>,
    cam_fresh: bool,
    last_sync_tick: Option<u16>,
    stats: RunStats,
    last_report: Option<TickReport>,
    cam_taken_at: Option<Instant>,
    latency: LatencyHistogram,
    inference: LatencyHistogram,
    decide_on_arrival: bool,
}

impl<T: Transport, F: FrameSource, P: Policy> Runner<T, F, P> {
    /// A runner on the monotonic clock, which starts now; `max_width × max_height` sizes
    /// the camera buffer.
    pub fn new(
        control: ControlLoop<P>,
        transport: T,
        frames: F,
        mode: ClockMode,
        period_us: u64,
        max_width: u16,
        max_height: u16,
    ) -> Self {
        let size = (max_width, max_height);
        Runner::with_clock(control, transport, frames, mode, period_us, size, MonotonicClock::new())
    }
}

impl<T: Transport, F: FrameSource, P: Policy, C: Clock> Runner<T, F, P, C> {
    /// A runner on `clock` as its wall clock (tests: a [`omnidrive_wheel_control::time::ManualClock`]);
    /// `max_size` (width, height) sizes the camera buffer.
    pub fn with_clock(
        control: ControlLoop<P>,
        transport: T,
        frames: F,
        mode: ClockMode,
        period_us: u64,
        max_size: (u16, u16),
        clock: C,
    ) -> Self {
        let (max_width, max_height) = max_size;
        Self {
            control,
            transport,
            frames,
            mode,
            period: time::Duration::from_micros(period_us.max(1)),
            clock,
            lock: LockstepClock::default(),
            guard: LockstepGuard::default(),
            logged_state: State::Disarmed,
            last_sync_at: None,
            sync_lost: false,
            next_tick: Instant::ZERO,
            cam: vec![0; max_width as usize * max_height as usize * 3],
            cam_meta: None,
            cam_fresh: false,
            last_sync_tick: None,
            stats: RunStats::default(),
            last_report: None,
            cam_taken_at: None,
            latency: LatencyHistogram::default(),
            inference: LatencyHistogram::default(),
            decide_on_arrival: true,
        }
    }

    /// Whether camera frames are decided on arrival on the monotonic clock (default) or
    /// wait for the next tick, as before (`clock.decide_on_arrival` in the config).
    /// Lockstep always decides on the tick.
    pub fn with_decide_on_arrival(mut self, on: bool) -> Self {
        self.decide_on_arrival = on;
        self
    }

    /// Replaces the lockstep guard (default: [`LockstepGuard::default`]).
    pub fn with_lockstep_guard(mut self, guard: LockstepGuard) -> Self {
        self.guard = guard;
        self
    }

    /// The lockstep guard in use.
    pub fn lockstep_guard(&self) -> &LockstepGuard {
        &self.guard
    }

    /// Changes the lockstep guard between steps.
    pub fn set_lockstep_guard(&mut self, guard: LockstepGuard) {
        self.guard = guard;
    }

    /// Counters.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }
    /// Frame → CAN latency on the wall clock (meaningful in monotonic mode): from taking
    /// a camera frame from its source to having written the frames of the tick (or, on
    /// arrival, of the decision) that consumed it.
    pub fn latency(&self) -> &LatencyHistogram {
        &self.latency
    }
    /// Inference time of every decision as the policy measured it (µs; zero when the
    /// policy does not time itself, as in lockstep).
    pub fn inference(&self) -> &LatencyHistogram {
        &self.inference
    }
    /// The last tick's report.
    pub fn last_report(&self) -> Option<&TickReport> {
        self.last_report.as_ref()
    }
    /// The transport (e.g. to flush a log).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// The loop's current time: the wall clock's, or in lockstep the last sync's.
    pub fn now(&self) -> Instant {
        match self.mode {
            ClockMode::Monotonic => self.clock.now(),
            ClockMode::Lockstep => Instant::from_micros(self.lock.now_us()),
        }
    }

    fn poll_camera(&mut self, now: Instant) {
        match self.frames.poll(now.total_micros()) {
            Ok(Some(v)) => {
                let n = v.rgb.len();
                if n <= self.cam.len() {
                    self.cam[..n].copy_from_slice(v.rgb);
                    self.cam_meta = Some(v.meta);
                    self.cam_fresh = true;
                    self.cam_taken_at = Some(self.clock.now());
                    self.stats.camera_frames += 1;
                    // 1, 10, 100, … frames: an operator (and the V4L2 test) sees the
                    // camera deliver without a log line per frame
                    let c = self.stats.camera_frames;
                    if c == 1 || (c % 10 == 0 && 10u64.pow(c.ilog10()) == c) {
                        tracing::info!(frames = c, "camera frames received");
                    }
                } else {
                    self.stats.frame_errors += 1;
                }
            }
            Ok(None) => {}
            Err(e) => {
                self.stats.frame_errors += 1;
                if self.stats.frame_errors.is_power_of_two() {
                    tracing::warn!(error = %e, count = self.stats.frame_errors, "frame source");
                }
            }
        }
    }

    fn handle_rx(&mut self, ev: RxEvent, now: Instant) {
        match ev {
            RxEvent::Frame(f) => {
                self.stats.rx_frames += 1;
                match self.control.on_frame(now, &f) {
                    Inbound::Version { wheel, version } => {
                        tracing::info!(wheel, %version, "ODrive answered Get_Version");
                    }
                    Inbound::Handled {
                        cmd: FwMessage::Arm,
                        result: Ok(()),
                    } if !self.control.config().supervisor.require_odrive_watchdog => {
                        tracing::warn!(
                            "arming WITHOUT the ODrive watchdog (supervisor.require_odrive_watchdog \
                             = false): if this firmware stalls the wheels keep their last setpoint"
                        );
                    }
                    _ => {}
                }
            }
            RxEvent::BusError(e) => {
                self.stats.bus_errors += 1;
                if let Some(kind) = e.kind() {
                    self.control.on_bus_fault(now, kind);
                    tracing::error!(?e, "CAN bus error: comms fault latched");
                }
            }
        }
    }

    fn send_all(&mut self, now: Instant, out: &OutFrames) {
        // The first failure's kind; the supervisor hears of a failed tick once.
        let mut failed = None;
        for f in out.iter() {
            match self.transport.send(f) {
                Ok(()) => self.stats.tx_frames += 1,
                Err(e) => {
                    self.stats.tx_errors += 1;
                    if failed.is_none() {
                        tracing::error!(error = %e, "CAN write failed: comms fault latched");
                        failed = Some(e.kind(BusOp::Write));
                    }
                }
            }
        }
        if let Some(kind) = failed {
            self.control.on_bus_fault(now, kind);
        }
    }

    fn tick(&mut self, now: Instant) -> TickReport {
        let report = self.tick_inner(now);
        // Compared with the state logged last, not the one before this tick: e-stops and
        // host commands latch while frames are taken, between ticks.
        log_transition(self.logged_state, report.state, self.control.supervisor());
        self.logged_state = report.state;
        report
    }

    fn tick_inner(&mut self, now: Instant) -> TickReport {
        let camera = match (self.cam_fresh, self.cam_meta) {
            (true, Some(m)) => Some(camera_view(&self.cam, m)),
            _ => None,
        };
        let had_camera = camera.is_some();
        self.cam_fresh = false;
        let mut out = OutFrames::new();
        let input = TickInput {
            frames: &[],
            camera,
        };
        // Lockstep ticks on its virtual time, a stopped clock: the policy's time is 0 µs
        // and a replay repeats bit for bit.
        let report = match self.mode {
            ClockMode::Monotonic => self.control.tick(&self.clock, input, &mut out),
            ClockMode::Lockstep => self.control.tick(&now, input, &mut out),
        };
        self.send_all(now, &out);
        if had_camera && let Some(t) = self.cam_taken_at.take() {
            self.latency.record((self.clock.now() - t).total_micros());
        }
        if let Some(d) = report.decision {
            self.inference.record(u64::from(d.inference_us));
        }
        self.stats.ticks += 1;
        self.last_report = Some(report);
        report
    }

    fn recv_once(&mut self, wait: Duration, now: Instant) -> Option<RxEvent> {
        match self.transport.recv(wait) {
            Ok(ev) => ev,
            Err(e) => {
                self.rx_failed(&e, now, wait);
                None
            }
        }
    }

    fn rx_failed(&mut self, e: &crate::transport::TransportError, now: Instant, pause: Duration) {
        self.stats.rx_errors += 1;
        if self.stats.rx_errors.is_power_of_two() {
            tracing::error!(error = %e, count = self.stats.rx_errors, "CAN receive failed");
        }
        self.control.on_bus_fault(now, e.kind(BusOp::Read));
        // Do not spin on a dead interface.
        std::thread::sleep(pause);
    }

    /// Monotonic: waits up to `wait` for CAN traffic or a camera frame, whichever comes
    /// first, and takes every CAN event that is queued. Without descriptors for both,
    /// a timed CAN receive (the camera is polled after it).
    fn wait_monotonic(&mut self, wait: Duration) {
        let fds = match (self.transport.ready_fd(), self.decide_on_arrival) {
            (Some(can), true) => self.frames.ready_fd().map(|cam| [can, cam]),
            _ => None,
        };
        let Some(fds) = fds else {
            self.recv_and_handle(wait);
            return;
        };
        match crate::readiness::wait_readable(fds, wait) {
            Ok([can, _camera]) => {
                if can {
                    self.drain_bus(wait);
                }
            }
            Err(e) => {
                self.stats.wait_errors += 1;
                if self.stats.wait_errors.is_power_of_two() {
                    tracing::warn!(error = %e, count = self.stats.wait_errors, "ppoll failed: timed CAN receive instead");
                }
                self.recv_and_handle(wait);
            }
        }
    }

    /// A timed CAN receive; the event is handled at the time it arrived.
    fn recv_and_handle(&mut self, wait: Duration) {
        let now = self.clock.now();
        if let Some(ev) = self.recv_once(wait, now) {
            let arrived = self.clock.now();
            self.handle_rx(ev, arrived);
        }
    }

    /// Takes the queued CAN events without blocking (a bounded number, so a flooded bus
    /// cannot starve the tick).
    fn drain_bus(&mut self, error_pause: Duration) {
        // One wake-up, one time: the events were all queued when it began.
        let now = self.clock.now();
        for _ in 0..MAX_EVENTS_PER_WAKE {
            match self.transport.recv(Duration::ZERO) {
                Ok(Some(ev)) => self.handle_rx(ev, now),
                Ok(None) => return,
                Err(e) => {
                    self.rx_failed(&e, now, error_pause);
                    return;
                }
            }
        }
    }

    /// Monotonic: decides on the frame just taken, writes what the decision changed
    /// (the three `Set_Input_Vel`, `Fw_Action_Probs`) and records its latency.
    fn decide_now(&mut self, now: Instant) {
        let Some(m) = self.cam_meta else { return };
        self.cam_fresh = false;
        let mut out = OutFrames::new();
        let r = self.control.on_camera(&self.clock, camera_view(&self.cam, m), &mut out);
        self.send_all(now, &out);
        if let Some(t) = self.cam_taken_at.take() {
            self.latency.record((self.clock.now() - t).total_micros());
        }
        if let Some(d) = r.decision {
            self.stats.decided_on_arrival += 1;
            self.inference.record(u64::from(d.inference_us));
        }
        let state = self.control.supervisor().state();
        log_transition(self.logged_state, state, self.control.supervisor());
        self.logged_state = state;
    }

    /// Runs until the next tick (monotonic) or the next sync frame (lockstep) and ticks
    /// once. Returns `None` if `stop` was set before a tick happened.
    pub fn step(&mut self, stop: &AtomicBool) -> Option<TickReport> {
        match self.mode {
            ClockMode::Monotonic => self.step_monotonic(stop),
            ClockMode::Lockstep => self.step_lockstep(stop),
        }
    }

    fn step_monotonic(&mut self, stop: &AtomicBool) -> Option<TickReport> {
        let deadline = self.next_tick;
        // The clock is read once per iteration, and once more after a decision (an
        // inference later): the deadline is checked in the same iteration, so frames that
        // keep arriving can never hold the tick (supervision, heartbeats) back.
        let now = loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let mut now = self.clock.now();
            self.poll_camera(now);
            if self.cam_fresh && self.decide_on_arrival {
                self.decide_now(now);
                now = self.clock.now();
            }
            if now >= deadline {
                break now;
            }
            let wait = Duration::from_micros((deadline - now).total_micros()).min(MAX_WAIT);
            self.wait_monotonic(wait);
        };
        if self.stats.ticks == 0 {
            // The schedule starts at the first tick, not when the runner was built (start-up
            // between the two is not a missed deadline).
            self.next_tick = now + self.period;
        } else if now > deadline + self.period {
            self.stats.overruns += 1;
            self.control.note_overrun();
            self.next_tick = now + self.period;
        } else {
            self.next_tick = deadline + self.period;
        }
        Some(self.tick(now))
    }

    /// The lockstep loop's time: the last sync's, or, once the sync source is lost, the
    /// last sync's plus the wall-clock time since.
    fn lockstep_now(&self) -> Instant {
        let base = Instant::from_micros(self.lock.now_us());
        match (self.sync_lost, self.last_sync_at) {
            (true, Some(at)) => base + (self.clock.now() - at),
            _ => base,
        }
    }

    fn step_lockstep(&mut self, stop: &AtomicBool) -> Option<TickReport> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now = self.lockstep_now();
            let Some(ev) = self.recv_once(MAX_WAIT, now) else {
                self.poll_camera(now);
                // Only with the receive queue empty: after this process was stopped
                // (SIGSTOP, a long stall) the syncs that queued meanwhile come first.
                if let Some(r) = self.check_sync_timeout() {
                    return Some(r);
                }
                continue;
            };
            if let RxEvent::Frame(f) = ev
                && f.raw_id() == ids::TIME_SYNC as u32
                && let Ok(FwMessage::TimeSync(t)) = firmware::decode::<CanFrame>(&f)
            {
                match self.lock.sync(t.time_us, &self.guard) {
                    Ok(now_us) => {
                        let now = Instant::from_micros(now_us);
                        if let Some(prev) = self.last_sync_tick
                            && t.tick != prev.wrapping_add(1)
                        {
                            self.stats.sync_gaps += 1;
                        }
                        self.last_sync_tick = Some(t.tick);
                        self.last_sync_at = Some(self.clock.now());
                        if self.sync_lost {
                            self.sync_lost = false;
                            tracing::warn!("lockstep syncs resumed (the fault stays latched)");
                        }
                        self.handle_rx(ev, now);
                        self.poll_camera(now);
                        let r = self.tick(now);
                        self.ack_sync(now, t.tick);
                        return Some(r);
                    }
                    Err(SyncRefused::Backwards(e)) => {
                        self.stats.time_backwards += 1;
                        tracing::warn!(error = %e, "lockstep sync refused");
                        continue;
                    }
                    Err(e) => {
                        self.stats.sync_faults += 1;
                        let fault = match e {
                            SyncRefused::Jump { from_us, to_us } => {
                                ClockFault::SyncJump { from_us, to_us }
                            }
                            SyncRefused::Stalled { at_us, repeats } => {
                                ClockFault::SyncStalled { at_us, repeats }
                            }
                            SyncRefused::Backwards(_) => unreachable!("handled above"),
                        };
                        let now = Instant::from_micros(self.lock.now_us());
                        self.last_sync_at = Some(self.clock.now());
                        self.control.on_clock_fault(now, fault);
                        // Tick now (at the last accepted time): the stop burst goes out.
                        let r = self.tick(now);
                        self.ack_sync(now, t.tick);
                        return Some(r);
                    }
                }
            }
            self.handle_rx(ev, now);
            self.poll_camera(now);
        }
    }

    /// Lockstep: `Fw_Tick` after every frame of the tick a sync caused, so the simulator
    /// can wait for it rather than for a guessed time.
    fn ack_sync(&mut self, now: Instant, tick: u16) {
        if let Ok(f) = firmware::encode::<CanFrame>(&FwMessage::Tick(tick)) {
            match self.transport.send(&f) {
                Ok(()) => self.stats.tx_frames += 1,
                Err(e) => {
                    self.stats.tx_errors += 1;
                    tracing::error!(error = %e, "CAN write failed: comms fault latched");
                    self.control.on_bus_fault(now, e.kind(BusOp::Write));
                }
            }
        }
    }

    /// Latches Fault(SyncLost) once the sync source has been silent for the timeout, and
    /// from then on ticks every control period on the wall clock.
    fn check_sync_timeout(&mut self) -> Option<TickReport> {
        let timeout = self.guard.sync_timeout_us?;
        let at = self.last_sync_at?;
        let silent = (self.clock.now() - at).total_micros();
        if !self.sync_lost {
            if silent <= timeout {
                return None;
            }
            self.sync_lost = true;
            self.stats.sync_losses += 1;
            let now = self.lockstep_now();
            self.control.on_clock_fault(now, ClockFault::SyncLost { silent_us: silent });
            self.next_tick = now + self.period;
            self.stats.sync_lost_ticks += 1;
            return Some(self.tick(now));
        }
        let now = self.lockstep_now();
        if now < self.next_tick {
            return None;
        }
        self.next_tick = now + self.period;
        self.stats.sync_lost_ticks += 1;
        Some(self.tick(now))
    }

    /// Ticks until `stop` is set, then runs [`Runner::shutdown`].
    pub fn run(&mut self, stop: &AtomicBool) -> RunStats {
        while self.step(stop).is_some() {}
        self.shutdown();
        self.stats
    }

    /// Zero setpoints and `Set_Axis_State(IDLE)` to every wheel (SIGTERM path).
    pub fn shutdown(&mut self) {
        let now = self.now();
        let mut out = OutFrames::new();
        self.control.shutdown(now, &mut out);
        self.send_all(now, &out);
    }
}

/// The frame in the runner's camera buffer as the control loop takes it.
fn camera_view(cam: &[u8], m: FrameMeta) -> CameraFrame<'_> {
    CameraFrame {
        rgb: &cam[..m.width as usize * m.height as usize * 3],
        width: m.width as u32,
        height: m.height as u32,
        sequence: m.sequence,
        timestamp_us: m.timestamp_us,
    }
}

/// Logs the supervisor's state changes once, with the fault's full explanation.
fn log_transition(before: State, after: State, sup: &omnidrive_wheel_control::supervisor::Supervisor) {
    if before == after {
        return;
    }
    match after {
        State::Fault(f) => tracing::error!(fault = %f, "FAULT latched: wheels stopped, axes to IDLE"),
        State::EStop(src) => tracing::error!(source = ?src, "E-STOP latched: wheels stopped, axes to IDLE"),
        State::Running => {
            if sup.watchdog_verified() {
                tracing::info!(
                    watchdog_ms = sup.config().odrive_watchdog_us / 1000,
                    "running; ODrive watchdog configured and read back on every node"
                );
            } else {
                tracing::warn!("running; ODrive watchdog NOT verified (require_odrive_watchdog = false)");
            }
        }
        s => tracing::info!(state = ?s, "supervisor state"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles() {
        let mut h = LatencyHistogram::default();
        assert_eq!(h.quantile_us(0.5), None);
        for us in 1..=100u64 {
            h.record(us * 10); // 10 µs .. 1000 µs
        }
        assert_eq!(h.count(), 100);
        assert_eq!(h.max_us(), 1000);
        assert_eq!(h.quantile_us(0.5), Some(550)); // 500 µs lies in [500, 550)
        assert_eq!(h.quantile_us(0.99), Some(1000));
        h.record(10_000_000);
        assert_eq!(h.quantile_us(1.0), Some(10_000_000));
    }
}
