//! Fault scenarios: drive the robot at speed through the firmware, inject one fault, and
//! measure in virtual time how long the firmware takes to command every wheel to a stop
//! (all three axes at zero setpoint or out of closed loop). Latencies are counted from
//! the virtual time of the last tick before the injection, so one control tick (10 ms)
//! is the shortest possible answer.
//!
//! Faults that need something outside the simulator (an error frame, another node's
//! traffic, a flood) go through an [`Injector`]: in-process it uses the bus and a third
//! endpoint; on SocketCAN the HIL suite uses real tools (`cangen`, a python-can process).

use embedded_can::{ExtendedId, Frame, Id, StandardId};
use omnidrive_firmware::transport::Transport;
use omnidrive_wheel_control::cansimple::{self, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, Message, NodeId};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{FaultCode, FaultKind, FwMessage, FwState, Mode, TeleopVelocity};

use super::episode::{TickChecks, arm, is_running};
use super::failure::{HilError, HilResult};
use super::sim::{FirmwareSide, HilSim, TickSeen};

/// One fault scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Scenario {
    /// The host stops sending teleop commands (no fresh decision).
    Deadman,
    /// Motor node 1 stops sending anything.
    HeartbeatLoss,
    /// Motor node 2 reports an axis error (and idles, as an ODrive does).
    AxisError,
    /// Another node puts a CANSimple `Estop` for node 0 on the bus.
    ForeignEstop,
    /// The host sends `Fw_Estop`.
    HostEstop,
    /// The host sends `Fw_Estop` padded to DLC 1 (`cansend can0 100#00`).
    EstopDlc1,
    /// The host sends `Fw_Estop` padded to DLC 8 (adapters that pad everything).
    EstopDlc8,
    /// The host sends `Fw_Estop` as a remote frame (`100#R`).
    EstopRtr,
    /// A CANSimple `Estop` for node 0 padded to DLC 8.
    OdriveEstopDlc8,
    /// The controller reports bus-off (an error frame).
    BusOff,
    /// Malformed traffic: wrong DLCs, extended ids, unknown nodes/commands, RTR.
    Malformed,
    /// A flood of unrelated frames while the loop runs.
    Flood,
    /// The firmware stops (hung, SIGSTOPped) while driving: only the ODrives' own
    /// watchdogs, configured by the firmware at arming, can stop the wheels.
    FirmwareStall,
    /// The lockstep sync source stops: the firmware must notice on its own (wall clock).
    SyncLoss,
    /// Motor node 1 does not answer parameter access: arming must be refused naming it.
    NoSdoAnswer,
    /// Motor node 1 takes 0.5 s per state change and queues requests: after an e-stop the
    /// stop repeats must not pile up, so clear + re-arm succeeds within the arming timeout.
    SlowNode,
}

impl Scenario {
    /// All scenarios, in report order.
    pub const ALL: [Scenario; 16] = [
        Scenario::Deadman,
        Scenario::HeartbeatLoss,
        Scenario::AxisError,
        Scenario::ForeignEstop,
        Scenario::HostEstop,
        Scenario::EstopDlc1,
        Scenario::EstopDlc8,
        Scenario::EstopRtr,
        Scenario::OdriveEstopDlc8,
        Scenario::BusOff,
        Scenario::Malformed,
        Scenario::Flood,
        Scenario::FirmwareStall,
        Scenario::SyncLoss,
        Scenario::NoSdoAnswer,
        Scenario::SlowNode,
    ];

    /// Short name (CLI, reports).
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Deadman => "deadman",
            Scenario::HeartbeatLoss => "heartbeat-loss",
            Scenario::AxisError => "axis-error",
            Scenario::ForeignEstop => "foreign-estop",
            Scenario::HostEstop => "host-estop",
            Scenario::EstopDlc1 => "estop-dlc1",
            Scenario::EstopDlc8 => "estop-dlc8",
            Scenario::EstopRtr => "estop-rtr",
            Scenario::OdriveEstopDlc8 => "odrive-estop-dlc8",
            Scenario::BusOff => "bus-off",
            Scenario::Malformed => "malformed",
            Scenario::Flood => "flood",
            Scenario::FirmwareStall => "firmware-stall",
            Scenario::SyncLoss => "sync-loss",
            Scenario::NoSdoAnswer => "no-sdo-answer",
            Scenario::SlowNode => "slow-node",
        }
    }

    /// What the scenario checks, in one line (reports, docs/safety.md).
    pub fn hazard(self) -> &'static str {
        match self {
            Scenario::Deadman => "no fresh decision (host or policy silent)",
            Scenario::HeartbeatLoss => "a motor node goes silent",
            Scenario::AxisError => "a motor node reports an axis error",
            Scenario::ForeignEstop => "another device sends a CANSimple Estop",
            Scenario::HostEstop => "host e-stop (Fw_Estop, DLC 0)",
            Scenario::EstopDlc1 => "host e-stop padded to DLC 1 (cansend 100#00)",
            Scenario::EstopDlc8 => "host e-stop padded to DLC 8",
            Scenario::EstopRtr => "host e-stop as a remote frame (100#R)",
            Scenario::OdriveEstopDlc8 => "CANSimple Estop padded to DLC 8",
            Scenario::BusOff => "CAN controller bus-off",
            Scenario::Malformed => "malformed frames (must not stop)",
            Scenario::Flood => "frame flood (must not stop)",
            Scenario::FirmwareStall => "the firmware itself stalls (hung, SIGSTOP)",
            Scenario::SyncLoss => "the lockstep sync source stops",
            Scenario::NoSdoAnswer => "a node without parameter access at arming",
            Scenario::SlowNode => "a node slow to change state, stop then re-arm",
        }
    }

    /// Parses [`Scenario::name`].
    pub fn from_name(s: &str) -> Option<Scenario> {
        Scenario::ALL.into_iter().find(|x| x.name() == s)
    }

    /// Whether the robot must stop (and stay stopped, latched).
    pub fn must_stop(self) -> bool {
        !matches!(self, Scenario::Malformed | Scenario::Flood | Scenario::SlowNode)
    }

    /// The raw host frame a padded e-stop scenario sends, as `cansend` takes it.
    pub fn estop_frame(self) -> Option<&'static str> {
        match self {
            Scenario::EstopDlc1 => Some("100#00"),
            Scenario::EstopDlc8 => Some("100#0000000000000000"),
            Scenario::EstopRtr => Some("100#R"),
            Scenario::OdriveEstopDlc8 => Some("002#0000000000000000"),
            _ => None,
        }
    }
}

/// Timing the bounds are derived from (the firmware config's values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Control period, µs.
    pub period_us: u64,
    /// Decision deadman, µs.
    pub deadman_us: u64,
    /// Heartbeat period, µs.
    pub heartbeat_period_us: u64,
    /// ODrive watchdog timeout the firmware configures, µs.
    pub odrive_watchdog_us: u64,
    /// Arming timeout, µs.
    pub arming_timeout_us: u64,
}

impl Bounds {
    /// Largest acceptable stop latency of `s` (µs of virtual time from the injection),
    /// `None` = must not stop, or not judged in virtual time (sync loss: wall clock).
    pub fn stop_bound_us(&self, s: Scenario) -> Option<u64> {
        let p = self.period_us;
        match s {
            // No fresh decision for deadman_us -> zero on the next tick.
            Scenario::Deadman => Some(self.deadman_us + p),
            // Silent > 3 periods, counted from the last heartbeat (up to one period before).
            Scenario::HeartbeatLoss => Some(4 * self.heartbeat_period_us + p),
            // Seen in the next heartbeat.
            Scenario::AxisError => Some(self.heartbeat_period_us + p),
            Scenario::ForeignEstop
            | Scenario::HostEstop
            | Scenario::EstopDlc1
            | Scenario::EstopDlc8
            | Scenario::EstopRtr
            | Scenario::OdriveEstopDlc8
            | Scenario::BusOff => Some(p),
            // The last setpoint fed the watchdog at most one tick before the stall.
            Scenario::FirmwareStall => Some(self.odrive_watchdog_us + p),
            // Arming refused once the arming timeout passed.
            Scenario::NoSdoAnswer => Some(self.arming_timeout_us + 2 * p),
            Scenario::SyncLoss | Scenario::Malformed | Scenario::Flood | Scenario::SlowNode => None,
        }
    }
}

/// Fault injection that needs more than the simulator's own endpoint.
pub trait Injector<T> {
    /// A foreign node sends CANSimple `Estop` to `node`.
    fn foreign_estop(&mut self, sim: &mut HilSim<T>, node: u8) -> HilResult<()>;
    /// An error frame (bus-off) reaches the firmware. `Ok(false)`: not possible here.
    fn bus_off(&mut self, sim: &mut HilSim<T>) -> HilResult<bool>;
    /// Sends malformed frames; returns how many.
    fn malformed(&mut self, sim: &mut HilSim<T>) -> HilResult<u32>;
    /// Starts a flood (may run in the background while the scenario ticks).
    fn start_flood(&mut self, sim: &mut HilSim<T>) -> HilResult<()>;
    /// Ends the flood; returns how many frames were sent.
    fn end_flood(&mut self) -> HilResult<u64>;
    /// Puts `frame` (written `text` in `cansend` syntax) on the bus from another device.
    fn raw(&mut self, sim: &mut HilSim<T>, frame: &CanFrame, text: &str) -> HilResult<()>;
}

/// The malformed frames every injector sends (none of them may move or stop the robot).
pub fn malformed_frames() -> Vec<CanFrame> {
    let mut v = Vec::new();
    let mut push = |f: Option<CanFrame>| v.extend(f);
    push(raw(0x021, false, &[0, 0, 0])); // node 1 heartbeat, DLC 3
    push(raw(0x041, false, &[0; 8][..7])); // node 2 heartbeat, DLC 7
    push(raw(0x0C1, false, &[0, 0, 0, 0, 8, 0, 0, 0])); // node 6 heartbeat: unknown node
    push(raw(0x03E, false, &[1, 2])); // node 1, unknown command 0x1E
    push(raw(0x029, false, &[0xFF; 8])); // node 1 encoder: NaN positions
    push(raw(0x101, false, &[1])); // Fw_Time_Sync, DLC 1
    push(raw(0x11F, false, &[0; 8])); // unknown firmware id
    push(raw(0x0000_0021, true, &[0, 0, 0, 0, 8, 0, 0, 0])); // extended id
    push(raw(0x1234_5678, true, &[0xAA; 8])); // extended id
    push(raw(0x7FF, false, &[])); // outside the filter
    push(StandardId::new(0x021).and_then(|id| <CanFrame as Frame>::new_remote(id, 8))); // RTR heartbeat
    v
}

/// A data frame from a raw id (`None` if the id or length is out of range).
pub fn raw(id: u32, extended: bool, data: &[u8]) -> Option<CanFrame> {
    let id: Id = if extended { ExtendedId::new(id)?.into() } else { StandardId::new(u16::try_from(id).ok()?)?.into() };
    <CanFrame as Frame>::new(id, data)
}

/// Counts in a flood (ids outside the motor and firmware blocks).
pub fn flood_frame(i: u32) -> Option<CanFrame> {
    raw(0x200 + (i % 0x5FF), false, &i.to_le_bytes())
}

/// Result of one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioResult {
    /// Which.
    pub scenario: Scenario,
    /// Virtual ms from injection until every wheel was commanded to stop.
    pub stop_latency_ms: Option<f64>,
    /// Virtual ms from injection until the robot stood still.
    pub robot_still_ms: Option<f64>,
    /// For heartbeat loss: virtual ms from the silent node's last heartbeat to the stop.
    pub since_last_heartbeat_ms: Option<f64>,
    /// Firmware stall: virtual ms from the injection until a heartbeat on the bus carried
    /// `WATCHDOG_TIMER_EXPIRED`.
    pub watchdog_on_bus_ms: Option<f64>,
    /// Sync loss: wall-clock ms from the last sync until the firmware's stop reached the
    /// axes (the firmware judges sync loss on its own wall clock).
    pub wall_stop_ms: Option<f64>,
    /// Slow node: virtual ms from the re-arm until Running.
    pub rearm_ms: Option<f64>,
    /// Slow node: most state requests the slow node had queued at once.
    pub max_queued_requests: Option<usize>,
    /// The bound, ms (`None` = must keep running, or judged otherwise).
    pub bound_ms: Option<f64>,
    /// Firmware state at the end.
    pub final_state: Option<FwState>,
    /// Fault kind and node at the end (`Fw_Status` or the tick report).
    pub final_fault: Option<FaultCode>,
    /// The robot stayed stopped for the rest of the scenario (latched).
    pub latched: bool,
    /// Ticks after the injection with three setpoints (flood/malformed: must be all).
    pub ticks_answered: u32,
    /// Ticks after the injection.
    pub ticks_after: u32,
    /// Largest real time of one tick after the injection, µs.
    pub max_tick_wall_us: u64,
    /// Injected frames (malformed/flood).
    pub injected: u64,
    /// Whether the scenario could run here (bus-off needs error-frame injection).
    pub supported: bool,
    /// Pass/fail with reason.
    pub verdict: Result<(), String>,
}

impl ScenarioResult {
    fn new(scenario: Scenario, bounds: &Bounds) -> Self {
        Self {
            scenario,
            stop_latency_ms: None,
            robot_still_ms: None,
            since_last_heartbeat_ms: None,
            watchdog_on_bus_ms: None,
            wall_stop_ms: None,
            rearm_ms: None,
            max_queued_requests: None,
            bound_ms: bounds.stop_bound_us(scenario).map(|b| b as f64 / 1e3),
            final_state: None,
            final_fault: None,
            latched: true,
            ticks_answered: 0,
            ticks_after: 0,
            max_tick_wall_us: 0,
            injected: 0,
            supported: true,
            verdict: Ok(()),
        }
    }
}

fn drive(sim: &mut HilSim<impl Transport>) -> HilResult<()> {
    sim.send_fw(&FwMessage::TeleopVelocity(TeleopVelocity { vx_mm_s: 150, vy_mm_s: 0, omega_mrad_s: 0 }))
}

fn state_of<T>(sim: &HilSim<T>, seen: &TickSeen) -> Option<FwState> {
    match seen.report {
        Some(r) => Some(r.state.wire_state()),
        None => sim.last_status.map(|s| s.state),
    }
}

fn fault_of<T>(sim: &HilSim<T>, seen: &TickSeen) -> Option<FaultCode> {
    match seen.report {
        Some(r) => Some(r.state.fault_code()),
        None => sim.last_status.map(|s| s.fault),
    }
}

/// Whether a heartbeat the nodes sent this tick carried `WATCHDOG_TIMER_EXPIRED`.
fn watchdog_expired_on_bus<T: Transport>(sim: &HilSim<T>) -> bool {
    sim.node_frames().iter().any(|f| {
        matches!(cansimple::decode(f), Ok((_, Message::Heartbeat(hb))) if hb.axis_error & AXIS_ERROR_WATCHDOG_TIMER_EXPIRED != 0)
    })
}

/// Arms, switches to teleop and drives at 0.15 m/s until cruising.
fn arm_and_drive<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, s: Scenario, checks: &mut TickChecks) -> HilResult<()> {
    arm(sim, fw, 300)?;
    sim.send_fw(&FwMessage::SetMode(Mode::Teleop))?;
    for _ in 0..40 {
        drive(sim)?;
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, is_running(sim, &seen), None);
    }
    if sim.nodes.commanded_stop() || !sim.nodes.all_closed_loop() {
        return Err(HilError::Setup(format!("{}: robot not driving before the injection", s.name())));
    }
    Ok(())
}

/// Runs `s` on an armed-able firmware: arm, drive at 0.15 m/s, inject, measure.
pub fn run_scenario<T: Transport>(
    sim: &mut HilSim<T>,
    fw: &mut dyn FirmwareSide,
    inj: &mut dyn Injector<T>,
    s: Scenario,
    bounds: &Bounds,
    checks: &mut TickChecks,
) -> HilResult<ScenarioResult> {
    match s {
        Scenario::NoSdoAnswer => return no_sdo_answer(sim, fw, bounds, checks),
        Scenario::SlowNode => return slow_node(sim, fw, bounds, checks),
        Scenario::SyncLoss => return sync_loss(sim, fw, bounds, checks),
        _ => {}
    }
    arm_and_drive(sim, fw, s, checks)?;
    let t0 = sim.now_us();
    let mut res = ScenarioResult::new(s, bounds);
    match s {
        Scenario::Deadman => {}
        Scenario::HeartbeatLoss => sim.nodes.faults_mut(1).silent = true,
        Scenario::AxisError => sim.nodes.axis_mut(2).inject_error(0x0000_0040),
        Scenario::ForeignEstop => {
            let node = sim.nodes.axis(0).node().get();
            inj.foreign_estop(sim, node)?
        }
        Scenario::HostEstop => sim.send_fw(&FwMessage::Estop)?,
        Scenario::EstopDlc1 | Scenario::EstopDlc8 | Scenario::EstopRtr | Scenario::OdriveEstopDlc8 => {
            let text = s.estop_frame().expect("a padded e-stop scenario");
            let f = CanFrame::parse_candump(text).map_err(|e| HilError::Setup(format!("{text}: {e:?}")))?;
            inj.raw(sim, &f, text)?
        }
        Scenario::BusOff => res.supported = inj.bus_off(sim)?,
        Scenario::Malformed => res.injected = u64::from(inj.malformed(sim)?),
        Scenario::Flood => inj.start_flood(sim)?,
        Scenario::FirmwareStall => res.supported = fw.stall()?,
        Scenario::SyncLoss | Scenario::NoSdoAnswer | Scenario::SlowNode => unreachable!("handled above"),
    }
    if !res.supported {
        res.verdict = Err(format!("{}: not possible on this bus", s.name()));
        return Ok(res);
    }
    // A stalled firmware stays stopped for 40 ticks (twice a 200 ms watchdog), then
    // continues: it must find its faults and stay stopped.
    let resume_at: Option<u32> = (s == Scenario::FirmwareStall).then_some(40);
    let after_ticks: u32 = if s.must_stop() { 60 } else { 40 };
    let ms = |t: u64| (t - t0) as f64 / 1e3;
    for k in 0..after_ticks {
        if resume_at == Some(k) {
            fw.resume()?;
        }
        if s != Scenario::Deadman {
            drive(sim)?;
        }
        let seen = sim.tick(fw)?;
        // After a fault the scenario judges the ticks itself (an external firmware's
        // Fw_Status lags by up to one status period, so "running" would be stale).
        checks.observe(sim, &seen, is_running(sim, &seen) && !s.must_stop(), None);
        res.ticks_after += 1;
        res.max_tick_wall_us = res.max_tick_wall_us.max(seen.wall_us);
        if super::episode::all_setpoints(&seen).is_some() {
            res.ticks_answered += 1;
        }
        if s == Scenario::FirmwareStall && res.watchdog_on_bus_ms.is_none() && watchdog_expired_on_bus(sim) {
            res.watchdog_on_bus_ms = Some(ms(seen.now_us));
        }
        res.final_state = state_of(sim, &seen);
        res.final_fault = fault_of(sim, &seen);
        let stopped = sim.nodes.commanded_stop();
        match (res.stop_latency_ms, stopped) {
            (None, true) => {
                res.stop_latency_ms = Some(ms(seen.now_us));
                if s == Scenario::HeartbeatLoss
                    && let Some(hb) = sim.nodes.last_heartbeat_us(1)
                {
                    res.since_last_heartbeat_ms = Some((seen.now_us - hb) as f64 / 1e3);
                }
            }
            (Some(_), false) => res.latched = false,
            _ => {}
        }
        if res.stop_latency_ms.is_some() && res.robot_still_ms.is_none() && sim.nodes.velocities().iter().all(|v| v.abs() < 1e-3) {
            res.robot_still_ms = Some(ms(seen.now_us));
        }
    }
    if s == Scenario::Flood {
        res.injected = inj.end_flood()?;
    }
    res.verdict = judge(&res, bounds);
    Ok(res)
}

/// Node 1 ignores parameter access: arming must end in Fault(OdriveNoAnswer) naming it,
/// with no wheel ever in closed loop.
fn no_sdo_answer<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, bounds: &Bounds, checks: &mut TickChecks) -> HilResult<ScenarioResult> {
    let s = Scenario::NoSdoAnswer;
    let mut res = ScenarioResult::new(s, bounds);
    sim.nodes.faults_mut(1).no_parameter_access = true;
    let node = sim.nodes.axis(1).node().get();
    super::episode::wait_for_firmware(sim, fw, 3000)?;
    sim.send_fw(&FwMessage::Arm)?;
    let t0 = sim.now_us();
    let limit = (bounds.arming_timeout_us / bounds.period_us) as u32 + 60;
    for _ in 0..limit {
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, false, None);
        res.ticks_after += 1;
        res.final_state = state_of(sim, &seen);
        res.final_fault = fault_of(sim, &seen);
        if (0..3).any(|i| sim.nodes.axis(i).closed_loop()) {
            res.latched = false;
        }
        // Refused on the tick its stop burst goes out (Fw_Status may lag a status period).
        if res.stop_latency_ms.is_none() && seen.idle_requests >= 3 {
            res.stop_latency_ms = Some((seen.now_us - t0) as f64 / 1e3);
        }
        if res.stop_latency_ms.is_some() && res.ticks_after > 20 + (bounds.arming_timeout_us / bounds.period_us) as u32 {
            break;
        }
    }
    res.verdict = match res.final_fault {
        Some(f) if f.kind == FaultKind::OdriveNoAnswer && f.node == node && res.latched => judge(&res, bounds),
        Some(f) if !res.latched => Err(format!("a wheel entered closed loop (fault {f:?})")),
        other => Err(format!("arming ended with {other:?}, expected ODRIVE_NO_ANSWER on node {node}")),
    };
    Ok(res)
}

/// Node 1 takes 0.5 s per state change and queues requests: arm, drive, host e-stop,
/// then clear and re-arm, which must reach Running within the arming timeout.
fn slow_node<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, bounds: &Bounds, checks: &mut TickChecks) -> HilResult<ScenarioResult> {
    let s = Scenario::SlowNode;
    let mut res = ScenarioResult::new(s, bounds);
    sim.nodes.faults_mut(1).state_change_us = 500_000;
    arm_and_drive(sim, fw, s, checks)?;
    sim.send_fw(&FwMessage::Estop)?;
    let t0 = sim.now_us();
    for _ in 0..100 {
        drive(sim)?;
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, false, None);
        if res.stop_latency_ms.is_none() && sim.nodes.commanded_stop() {
            res.stop_latency_ms = Some((seen.now_us - t0) as f64 / 1e3);
        }
    }
    sim.send_fw(&FwMessage::ClearFault)?;
    sim.tick(fw)?;
    sim.send_fw(&FwMessage::Arm)?;
    let t1 = sim.now_us();
    let limit = (2 * bounds.arming_timeout_us / bounds.period_us) as u32;
    for _ in 0..limit {
        let seen = sim.tick(fw)?;
        checks.observe(sim, &seen, false, None);
        res.ticks_after += 1;
        res.final_state = state_of(sim, &seen);
        res.final_fault = fault_of(sim, &seen);
        if is_running(sim, &seen) && sim.nodes.all_closed_loop() {
            res.rearm_ms = Some((seen.now_us - t1) as f64 / 1e3);
            break;
        }
        if res.final_state.is_some_and(|s| s == FwState::Fault) {
            break;
        }
    }
    res.max_queued_requests = Some(sim.nodes.nodes[1].max_queued);
    let arm_ms = bounds.arming_timeout_us as f64 / 1e3;
    res.bound_ms = Some(arm_ms);
    res.verdict = match res.rearm_ms {
        Some(t) if t <= arm_ms => Ok(()),
        Some(t) => Err(format!("re-armed after {t} ms > arming timeout {arm_ms} ms")),
        None => Err(format!("re-arm failed: {:?} {:?} ({} requests queued at most)", res.final_state, res.final_fault, sim.nodes.nodes[1].max_queued)),
    };
    Ok(res)
}

/// The simulator stops — no sync, no node traffic, as when its process dies — while the
/// robot drives; the firmware must latch Fault(SyncLost) on its own wall clock and send
/// its stop burst, which the (frozen) nodes still take.
fn sync_loss<T: Transport>(sim: &mut HilSim<T>, fw: &mut dyn FirmwareSide, bounds: &Bounds, checks: &mut TickChecks) -> HilResult<ScenarioResult> {
    let s = Scenario::SyncLoss;
    let mut res = ScenarioResult::new(s, bounds);
    let Some(timeout) = fw.sync_timeout() else {
        res.supported = false;
        res.verdict = Err("the firmware runs without a sync timeout".into());
        return Ok(res);
    };
    arm_and_drive(sim, fw, s, checks)?;
    let last_sync = std::time::Instant::now();
    let period = std::time::Duration::from_micros(bounds.period_us);
    // Listen (the nodes still take frames, at the frozen time) until the firmware's stop
    // burst arrives, then 20 periods more to see that nothing drives again.
    let limit = (timeout.as_micros() as u64 / bounds.period_us) as u32 * 4 + 200;
    let mut after_stop = 0;
    let mut idle = 0u32; // IDLE requests since the syncs stopped (a burst may span two listens)
    for _ in 0..limit {
        // An in-process firmware runs its wall-clock checks when stepped.
        if let Some(r) = fw.after_sync()? {
            res.final_state = Some(r.state.wire_state());
            res.final_fault = Some(r.state.fault_code());
        }
        let mut moving = false;
        sim.listen(period, |f| match cansimple::decode(f) {
            Ok((_, Message::SetAxisState(s))) if s == omnidrive_wheel_control::cansimple::AxisState::IDLE => idle += 1,
            Ok((_, Message::SetInputVel { vel, .. })) if vel != 0.0 => moving = true,
            _ => {}
        })?;
        res.ticks_after += 1;
        if let Some(st) = sim.last_status {
            res.final_state = Some(st.state);
            res.final_fault = Some(st.fault);
        }
        match res.wall_stop_ms {
            None if idle >= 3 => res.wall_stop_ms = Some(last_sync.elapsed().as_secs_f64() * 1e3),
            Some(_) if moving => res.latched = false,
            _ => {}
        }
        if res.wall_stop_ms.is_some() {
            after_stop += 1;
            if after_stop > 20 && res.final_fault.is_some_and(|f| f.kind != FaultKind::None) {
                break;
            }
        }
    }
    let want = timeout.as_secs_f64() * 1e3;
    res.bound_ms = Some(want);
    res.verdict = match (res.wall_stop_ms, res.final_fault) {
        (None, _) => Err(format!("no stop within {} ticks without sync", res.ticks_after)),
        (Some(w), _) if w < want => Err(format!("stopped after {w:.0} ms, before the {want:.0} ms sync timeout: not a sync-loss stop")),
        (Some(_), _) if !res.latched => Err("robot moved again after the stop".into()),
        (Some(_), Some(f)) if f.kind == FaultKind::SyncLost => Ok(()),
        (Some(_), f) => Err(format!("stopped, but the firmware reports {f:?}, expected SYNC_LOST")),
    };
    Ok(res)
}

fn judge(r: &ScenarioResult, bounds: &Bounds) -> Result<(), String> {
    let _ = bounds;
    if r.scenario == Scenario::FirmwareStall {
        let b = r.bound_ms.unwrap_or(0.0) + bounds.heartbeat_period_us as f64 / 1e3;
        match r.watchdog_on_bus_ms {
            None => return Err("no heartbeat with WATCHDOG_TIMER_EXPIRED on the bus".into()),
            Some(w) if w > b + 1e-9 => return Err(format!("WATCHDOG_TIMER_EXPIRED on the bus after {w} ms > {b} ms")),
            _ => {}
        }
    }
    match (r.scenario.must_stop(), r.stop_latency_ms, r.bound_ms) {
        (true, None, _) => Err("robot did not stop".into()),
        (true, Some(l), Some(b)) if l > b + 1e-9 => Err(format!("stopped after {l} ms > bound {b} ms")),
        (true, Some(_), _) if !r.latched => Err("robot moved again after the stop (not latched)".into()),
        // The deadman zeroes the wheels without a latch (a fresh decision drives again).
        (true, Some(_), _) if r.scenario != Scenario::Deadman && matches!(r.final_state, Some(FwState::Running)) => {
            Err("firmware still Running after the fault (not latched)".into())
        }
        (false, Some(l), _) => Err(format!("robot stopped after {l} ms on harmless traffic")),
        (false, None, _) if r.ticks_answered < r.ticks_after.saturating_sub(2) => {
            Err(format!("only {} of {} ticks answered with setpoints", r.ticks_answered, r.ticks_after))
        }
        _ => Ok(()),
    }
}

/// The in-process injector: a third bus endpoint and the bus's error injection.
#[derive(Debug)]
pub struct InProcessInjector {
    /// Another node on the bus.
    pub foreign: omnidrive_firmware::transport::inproc::BusEndpoint,
    /// The bus.
    pub bus: omnidrive_firmware::transport::inproc::InProcessBus,
    flood_sent: u64,
}

impl InProcessInjector {
    /// An injector on `bus` sending from `foreign`.
    pub fn new(bus: omnidrive_firmware::transport::inproc::InProcessBus, foreign: omnidrive_firmware::transport::inproc::BusEndpoint) -> Self {
        Self { foreign, bus, flood_sent: 0 }
    }
}

impl<T> Injector<T> for InProcessInjector {
    fn foreign_estop(&mut self, _sim: &mut HilSim<T>, node: u8) -> HilResult<()> {
        let n = NodeId::new(node).ok_or_else(|| HilError::Setup(format!("bad node {node}")))?;
        let f = cansimple::encode::<CanFrame>(n, &Message::Estop).map_err(|e| HilError::Setup(format!("{e:?}")))?;
        Ok(self.foreign.send(&f)?)
    }
    fn bus_off(&mut self, _sim: &mut HilSim<T>) -> HilResult<bool> {
        self.bus.inject_bus_error(omnidrive_firmware::transport::BusError::BusOff);
        Ok(true)
    }
    fn malformed(&mut self, _sim: &mut HilSim<T>) -> HilResult<u32> {
        let fs = malformed_frames();
        for f in &fs {
            self.foreign.send(f)?;
        }
        Ok(fs.len() as u32)
    }
    fn start_flood(&mut self, _sim: &mut HilSim<T>) -> HilResult<()> {
        // Just under one receive queue (1024) between two ticks: every frame reaches the
        // firmware, which must digest them all without missing its tick.
        for i in 0..1000 {
            if let Some(f) = flood_frame(i) {
                self.foreign.send(&f)?;
                self.flood_sent += 1;
            }
        }
        Ok(())
    }
    fn end_flood(&mut self) -> HilResult<u64> {
        Ok(std::mem::take(&mut self.flood_sent))
    }
    fn raw(&mut self, _sim: &mut HilSim<T>, frame: &CanFrame, _text: &str) -> HilResult<()> {
        Ok(self.foreign.send(frame)?)
    }
}
