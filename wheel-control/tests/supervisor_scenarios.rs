//! Supervisor scenarios in virtual time against the project's virtual ODrives
//! (`omnidrive-virtual-odrive`: factory defaults, watchdog off until configured), with
//! faults injected around them. Every assertion is on frames and virtual times.

use embedded_can::{ExtendedId, Frame, StandardId};
use omnidrive_virtual_odrive::{Drive, NodeFaults, OdriveParams, VirtualAxes};
use omnidrive_wheel_control::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState, ControlMode,
    InputMode, Message, NodeId, SdoOpcode, Version,
};
use omnidrive_wheel_control::odrive_endpoints::{EndpointIds, EndpointTable, ODRIVE_S1_0_6_11, TableSource, Triple};
use omnidrive_wheel_control::protocol::firmware::{self, FaultKind, FwMessage, FwState};
use omnidrive_wheel_control::protocol::{CanFrame, Rejection};
use omnidrive_wheel_control::time::Instant;
use omnidrive_wheel_control::bus_fault::BusFaultKind;
use omnidrive_wheel_control::supervisor::{
    Awaiting, ClockFault, CommandError, ConfigError, EStopSource, Fault, FrameBuf, Inbound,
    MAX_FRAMES_PER_TICK, SetpointError, SetupDone, SetupProblem, State, Supervisor,
    SupervisorConfig, TickBuf, TickError,
};

const TICK_US: u64 = 10_000; // 100 Hz control tick

/// The scenarios keep virtual time as µs (the virtual ODrives' unit); the supervisor takes
/// an [`Instant`].
fn at(us: u64) -> Instant {
    Instant::from_micros(us)
}
const HB_US: u64 = 100_000; // ODrive heartbeat period
const NODES: [u8; 3] = [3, 4, 5];

fn cfg() -> SupervisorConfig {
    SupervisorConfig {
        nodes: NODES,
        heartbeat_period_us: HB_US,
        arming_timeout_us: 1_000_000,
        deadman_timeout_us: 50_000,
        input_mode: InputMode::VEL_RAMP,
        max_wheel_rev_s: 20.0,
        ..SupervisorConfig::default()
    }
}

/// Supervisor + three virtual ODrives + a log of every frame the supervisor sent.
struct Rig {
    sup: Supervisor,
    axes: VirtualAxes,
    now: u64,
    sent: Vec<(u64, CanFrame)>,
}

impl Rig {
    fn new() -> Self {
        Self::with(cfg(), |p| p)
    }

    /// Ideal drives (velocity = setpoint) with a raised velocity limit, as after the
    /// operator's USB bring-up; `tweak` changes the node params further.
    fn with(c: SupervisorConfig, tweak: impl Fn(OdriveParams) -> OdriveParams) -> Self {
        let mut axes = VirtualAxes::on_nodes(NODES, |p| tweak(OdriveParams { drive: Drive::IDEAL, ..p })).unwrap();
        for i in 0..3 {
            axes.axis_mut(i).vel_limit = 20.0;
        }
        Self { sup: Supervisor::new(c).unwrap(), axes, now: 0, sent: Vec::new() }
    }

    /// One tick at `now + TICK_US`: the nodes advance (heartbeats, encoders), the
    /// supervisor ticks, its frames reach the nodes and their answers come back.
    fn step(&mut self) {
        self.now += TICK_US;
        self.step_nodes_only();
        let mut buf: TickBuf<CanFrame> = FrameBuf::new();
        self.sup.tick(at(self.now), &mut buf).unwrap();
        let mut answers = Vec::new();
        for f in buf.iter() {
            self.sent.push((self.now, *f));
            self.axes.receive(self.now, f, &mut |a| answers.push(a));
        }
        for a in answers {
            self.sup.on_frame(at(self.now), &a);
        }
    }

    /// The nodes advance to `now` and the supervisor hears them, but does not tick
    /// (a stalled firmware).
    fn step_nodes_only(&mut self) {
        let mut from_nodes = Vec::new();
        self.axes.advance(self.now, &mut |f| from_nodes.push(f));
        for f in from_nodes {
            self.sup.on_frame(at(self.now), &f);
        }
    }

    fn run_for(&mut self, us: u64) {
        let end = self.now + us;
        while self.now < end {
            self.step();
        }
    }

    fn arm_and_run(&mut self) {
        self.sup.arm(at(self.now)).unwrap();
        let t0 = self.now;
        while self.sup.state() != State::Running {
            self.step();
            assert!(self.now - t0 < 500_000, "did not reach Running: {:?}", self.sup.state());
        }
    }

    /// Frames sent at or after `t`, decoded.
    fn decoded_since(&self, t: u64) -> Vec<(u64, u8, Message)> {
        self.sent
            .iter()
            .filter(|(ts, _)| *ts >= t)
            .map(|(ts, f)| {
                let (n, m) = cansimple::decode(f).unwrap();
                (*ts, n.get(), m)
            })
            .collect()
    }

    fn setpoints(&self) -> [f32; 3] {
        core::array::from_fn(|i| self.axes.axis(i).setpoint)
    }
}

fn is_zero_vel(m: &Message) -> bool {
    matches!(m, Message::SetInputVel { vel, torque_ff } if *vel == 0.0 && *torque_ff == 0.0)
}

#[test]
fn nothing_is_sent_before_arm() {
    let mut rig = Rig::new();
    for k in 0..200 {
        // The control loop tries to command the wheels: refused, never sent.
        let r = rig.sup.set_wheel_setpoints(at(rig.now), [1.0, -1.0, 0.5]);
        assert_eq!(r, Err(SetpointError::NotRunning(State::Disarmed)), "tick {k}");
        rig.step();
    }
    assert_eq!(rig.now, 2_000_000);
    assert!(rig.sent.is_empty(), "frames sent before arm: {:?}", rig.sent);
    assert!((0..3).all(|i| rig.axes.axis(i).state == AxisState::IDLE && rig.axes.axis(i).vel == 0.0));
}

#[test]
fn arming_configures_and_verifies_the_odrive_watchdog_first() {
    let mut rig = Rig::new();
    rig.run_for(50_000);
    assert!((0..3).all(|i| rig.axes.axis(i).watchdog_us().is_none()), "factory ODrives: watchdog off");
    rig.sup.arm(at(rig.now)).unwrap();
    let t_arm = rig.now;
    let ids = ODRIVE_S1_0_6_11.ids;
    rig.step();
    // Tick 1: Get_Version to every node; the answers come back in the same tick.
    let first = rig.decoded_since(t_arm + 1);
    assert_eq!(first.iter().map(|x| x.2).collect::<Vec<_>>(), vec![Message::GetVersionRequest; 3]);
    assert!(matches!(rig.sup.node_health(0).unwrap().version, Some(Version { fw_revision: 11, .. })));
    rig.step();
    // Tick 2: watchdog_timeout = 0.2 s and enable_watchdog = true to every node.
    let writes: Vec<_> = rig.decoded_since(t_arm + 2 * TICK_US).into_iter().map(|x| (x.1, x.2)).collect();
    let mut want = Vec::new();
    for n in NODES {
        want.push((n, Message::RxSdo { opcode: SdoOpcode::Write, endpoint: ids.watchdog_timeout, value: 0.2f32.to_bits() }));
        want.push((n, Message::RxSdo { opcode: SdoOpcode::Write, endpoint: ids.enable_watchdog, value: 1 }));
    }
    assert_eq!(writes, want);
    // Reads 50 ms later (the 0.6.11 write confirmations are not taken for answers).
    while rig.sup.state() == State::Arming && rig.sup.watchdog_setup(2).unwrap().done().is_none() {
        rig.step();
    }
    let reads: Vec<_> = rig
        .decoded_since(t_arm + 3 * TICK_US)
        .into_iter()
        .filter(|x| matches!(x.2, Message::RxSdo { opcode: SdoOpcode::Read, .. }))
        .collect();
    assert_eq!(reads.len(), 6);
    assert_eq!(reads[0].0 - (t_arm + 2 * TICK_US), 50_000);
    for w in 0..3 {
        assert_eq!(rig.sup.watchdog_setup(w).unwrap().done(), Some(SetupDone::Verified(ODRIVE_S1_0_6_11)));
        assert_eq!(rig.axes.axis(w).watchdog_us(), Some(200_000));
    }
    // Then the closed-loop sequence, feed first, to every node.
    let t_seq = rig.now;
    rig.step();
    let seq = rig.decoded_since(t_seq + 1);
    assert_eq!(seq.len(), 15);
    for (i, &node) in NODES.iter().enumerate() {
        let per_node: Vec<_> = seq.iter().filter(|(_, n, _)| *n == node).map(|x| x.2).collect();
        assert_eq!(
            per_node,
            vec![
                Message::RxSdo { opcode: SdoOpcode::Write, endpoint: ids.watchdog_feed, value: 0 },
                Message::ClearErrors { identify: false },
                Message::SetControllerMode { control_mode: ControlMode::VELOCITY, input_mode: InputMode::VEL_RAMP },
                Message::SetInputVel { vel: 0.0, torque_ff: 0.0 },
                Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL),
            ],
            "wheel {i}"
        );
    }
    // Running once every axis has sent a closed-loop heartbeat (≤ 1 heartbeat period).
    while rig.sup.state() == State::Arming {
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Running);
    assert!(rig.sup.watchdog_verified());
    assert!(rig.now - t_seq <= HB_US + TICK_US, "closed loop took {} µs", rig.now - t_seq);
    // Setpoints go out every tick, to every node, with the given values.
    let t_run = rig.now;
    for _ in 0..20 {
        rig.sup.set_wheel_setpoints(at(rig.now), [1.5, -2.0, 0.25]).unwrap();
        rig.step();
    }
    let frames = rig.decoded_since(t_run + 1);
    assert_eq!(frames.len(), 60);
    for (i, &node) in NODES.iter().enumerate() {
        let want = [1.5f32, -2.0, 0.25][i];
        let n = frames
            .iter()
            .filter(|(_, nd, m)| *nd == node && *m == Message::SetInputVel { vel: want, torque_ff: 0.0 })
            .count();
        assert_eq!(n, 20, "wheel {i}");
        assert_eq!(rig.axes.axis(i).setpoint, want);
        assert_eq!(rig.axes.axis(i).control_mode, ControlMode::VELOCITY);
        assert_eq!(rig.axes.axis(i).error, 0, "fed every tick: no watchdog expiry");
    }
}

#[test]
fn a_stalled_firmware_is_stopped_by_the_odrive_watchdogs_it_configured() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    for _ in 0..10 {
        rig.sup.set_wheel_setpoints(at(rig.now), [2.0; 3]).unwrap();
        rig.step();
    }
    assert_eq!(rig.axes.velocities(), [2.0; 3]);
    // The firmware stops ticking (hung, SIGSTOPped): nothing reaches the nodes any more.
    let last_fed = rig.now;
    let mut stopped_at = None;
    let mut expired_on_bus = None;
    for _ in 0..100 {
        rig.now += TICK_US;
        let mut from_nodes = Vec::new();
        rig.axes.advance(rig.now, &mut |f| from_nodes.push(f));
        if stopped_at.is_none() && (0..3).all(|i| !rig.axes.axis(i).closed_loop()) {
            stopped_at = Some(rig.now);
        }
        for f in from_nodes {
            if let Ok((_, Message::Heartbeat(hb))) = cansimple::decode(&f)
                && hb.axis_error & AXIS_ERROR_WATCHDOG_TIMER_EXPIRED != 0
            {
                expired_on_bus.get_or_insert(rig.now);
            }
        }
    }
    let stop = stopped_at.expect("the watchdogs idled every axis") - last_fed;
    assert!(stop > 200_000 && stop <= 200_000 + TICK_US, "axes idle {stop} µs after the last setpoint");
    let seen = expired_on_bus.expect("WATCHDOG_TIMER_EXPIRED in a heartbeat") - last_fed;
    assert!(seen <= 200_000 + TICK_US + HB_US, "on the bus {seen} µs after the last setpoint");
    assert_eq!(rig.axes.velocities(), [0.0; 3]);
}

#[test]
fn unknown_firmware_no_answer_and_bad_readback_refuse_arming_naming_the_node() {
    // Wheel 1 runs a firmware without an endpoint table: refused at once.
    let old = Version { fw_revision: 9, ..omnidrive_virtual_odrive::odrive::DEFAULT_VERSION };
    let mut rig = Rig::with(cfg(), |p| if p.node.get() == 4 { OdriveParams { version: old, ..p } } else { p });
    rig.sup.arm(at(0)).unwrap();
    rig.run_for(3 * TICK_US);
    assert_eq!(rig.sup.state(), State::Fault(Fault::OdriveSetup { node: 4, problem: SetupProblem::UnknownFirmware(old) }));
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::OdriveUnknownFirmware);
    assert_eq!(rig.sup.state().fault_code().node, 4);
    let msg = format!("{}", Fault::OdriveSetup { node: 4, problem: SetupProblem::UnknownFirmware(old) });
    assert!(msg.contains("node 4") && msg.contains("0.6.9") && msg.contains("odrive_endpoints"), "{msg}");
    assert!(rig.decoded_since(0).iter().all(|(_, _, m)| !matches!(m, Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL))));

    // Wheel 2 does not answer parameter access: refused at the arming timeout.
    let mut rig = Rig::new();
    *rig.axes.faults_mut(2) = NodeFaults { no_parameter_access: true, ..NodeFaults::default() };
    rig.sup.arm(at(0)).unwrap();
    rig.run_for(cfg().arming_timeout_us + 2 * TICK_US);
    assert_eq!(rig.sup.state(), State::Fault(Fault::OdriveSetup { node: 5, problem: SetupProblem::NoAnswer(Awaiting::Version) }));
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::OdriveNoAnswer);
    // Get_Version was repeated while waiting, every 100 ms.
    let asks = rig.decoded_since(0).iter().filter(|(_, n, m)| *n == 5 && *m == Message::GetVersionRequest).count();
    assert_eq!(asks, 10, "at 10, 110, .. 910 ms of the 1 s timeout");

    // Wheel 0's table has the two ids swapped (a wrong flat_endpoints.json): readback differs.
    let ids = ODRIVE_S1_0_6_11.ids;
    let swapped = EndpointTable {
        ids: EndpointIds { watchdog_timeout: ids.enable_watchdog, enable_watchdog: ids.watchdog_timeout, ..ids },
        ..ODRIVE_S1_0_6_11
    };
    let mut rig = Rig::with(cfg(), |p| if p.node.get() == 3 { OdriveParams { endpoints: Some(swapped), ..p } } else { p });
    rig.sup.arm(at(0)).unwrap();
    rig.run_for(200_000);
    assert!(
        matches!(rig.sup.state(), State::Fault(Fault::OdriveSetup { node: 3, problem: SetupProblem::Readback { wrote, .. } }) if wrote == 0.2f32.to_bits()),
        "{:?}",
        rig.sup.state()
    );
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::WatchdogReadback);
}

#[test]
fn config_tables_let_an_unknown_odrive_arm() {
    let pro = Version { hw_major: 4, hw_minor: 4, hw_variant: 58, fw_revision: 10, ..omnidrive_virtual_odrive::odrive::DEFAULT_VERSION };
    let table = EndpointTable {
        firmware: Triple(0, 6, 10),
        hardware: Triple(4, 4, 58),
        ids: EndpointIds { watchdog_timeout: 300, enable_watchdog: 301, watchdog_feed: 302 },
        source: TableSource::Config,
    };
    let mut c = cfg();
    c.odrive_endpoints[0] = Some(table);
    let mut rig = Rig::with(c, |p| OdriveParams { version: pro, endpoints: Some(table), ..p });
    rig.arm_and_run();
    assert!(rig.sup.watchdog_verified());
    assert_eq!(rig.axes.axis(1).watchdog_us(), Some(200_000));
}

#[test]
fn without_required_watchdog_nothing_is_configured() {
    let mut c = cfg();
    c.require_odrive_watchdog = false;
    let mut rig = Rig::with(c, |p| p);
    rig.arm_and_run();
    assert!(!rig.sup.watchdog_verified());
    assert!(rig.decoded_since(0).iter().all(|(_, _, m)| !matches!(m, Message::RxSdo { .. } | Message::GetVersionRequest)));
    assert!((0..3).all(|i| rig.axes.axis(i).watchdog_us().is_none()));
}

#[test]
fn deadman_zeroes_within_one_tick() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    let mut t_last = 0;
    for _ in 0..10 {
        rig.sup.set_wheel_setpoints(at(rig.now), [2.0, 2.0, 2.0]).unwrap();
        t_last = rig.now;
        rig.step();
    }
    assert_eq!(rig.setpoints(), [2.0; 3]);
    // The decision stream stops; deadman is 50 ms.
    rig.run_for(200_000);
    let first_zero = rig.decoded_since(t_last + 1).into_iter().find(|(_, _, m)| is_zero_vel(m)).map(|(t, _, _)| t).unwrap();
    let deadline = t_last + cfg().deadman_timeout_us;
    assert!(first_zero > deadline, "zeroed early at {first_zero}");
    assert!(first_zero <= deadline + TICK_US, "zeroed at {first_zero}, deadline {deadline}");
    // All three wheels got zero in that same tick and every tick after it.
    let zeros_at_first: Vec<u8> = rig
        .decoded_since(first_zero)
        .into_iter()
        .filter(|(t, _, m)| *t == first_zero && is_zero_vel(m))
        .map(|x| x.1)
        .collect();
    assert_eq!(zeros_at_first, NODES.to_vec());
    assert!(rig.decoded_since(first_zero).iter().all(|(_, _, m)| is_zero_vel(m)));
    assert_eq!(rig.setpoints(), [0.0; 3]);
    assert_eq!(rig.sup.state(), State::Running);
    assert!(rig.sup.deadman_active());
    assert_eq!(rig.sup.event_counters().setpoint_deadman_trips, 1);
    // A fresh setpoint resumes motion on the next tick.
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0, 1.0, 1.0]).unwrap();
    rig.step();
    assert_eq!(rig.setpoints(), [1.0; 3]);
}

#[test]
fn one_silent_node_stops_all_three_within_three_heartbeat_periods() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.run_for(300_000);
    // Node 4 (wheel 1) goes silent: its last heartbeat is the last one sent so far.
    rig.axes.faults_mut(1).silent = true;
    let t_last_hb = rig.axes.last_heartbeat_us(1).unwrap();
    let t_silent = rig.now;
    for _ in 0..100 {
        // The control loop keeps commanding; refused once the fault latched.
        let _ = rig.sup.set_wheel_setpoints(at(rig.now), [3.0, 3.0, 3.0]);
        rig.step();
    }
    let after = rig.decoded_since(t_silent + 1);
    let first_zero = after.iter().find(|(_, _, m)| is_zero_vel(m)).map(|x| x.0).unwrap();
    let limit = t_last_hb + 3 * HB_US;
    assert!(first_zero > limit, "stopped at {first_zero} before 3 periods ({limit})");
    // Measured from the first heartbeat that did not arrive, that is within 3 periods.
    let first_missed = t_last_hb + HB_US;
    assert!(first_zero - first_missed <= 3 * HB_US, "{} µs after the first miss", first_zero - first_missed);
    assert!(first_zero <= limit + TICK_US, "stopped at {first_zero}, limit {limit}");
    // That tick: zero to all three, then IDLE to all three.
    let burst: Vec<(u8, Message)> = after.iter().filter(|x| x.0 == first_zero).map(|x| (x.1, x.2)).collect();
    let mut want: Vec<(u8, Message)> = NODES.iter().map(|&n| (n, Message::SetInputVel { vel: 0.0, torque_ff: 0.0 })).collect();
    want.extend(NODES.iter().map(|&n| (n, Message::SetAxisState(AxisState::IDLE))));
    assert_eq!(burst, want);
    assert!(matches!(rig.sup.state(), State::Fault(Fault::HeartbeatLost { node: 4, silent_us }) if silent_us > 3 * HB_US));
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::HeartbeatLost);
    assert_eq!(rig.sup.state().fault_code().node, 4);
    // No non-zero setpoint after the fault, although the loop kept sending 3.0.
    assert!(after.iter().filter(|x| x.0 >= first_zero).all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0)));
    assert_eq!(rig.axes.velocities(), [0.0; 3]);
    assert_eq!(rig.axes.axis(0).state, AxisState::IDLE);
    assert_eq!(rig.axes.axis(2).state, AxisState::IDLE);
    // The silent node never confirms IDLE: it is asked again, alone, at doubling
    // intervals (200, 400, 800 ms, then every 1 s); the others are not asked again.
    let repeats: Vec<(u64, u8)> = after
        .iter()
        .filter(|x| x.0 > first_zero && x.2 == Message::SetAxisState(AxisState::IDLE))
        .map(|x| (x.0 - first_zero, x.1))
        .collect();
    assert!(repeats.iter().all(|(_, n)| *n == 4), "{repeats:?}");
    let gaps: Vec<u64> = repeats.iter().map(|x| x.0).collect();
    assert_eq!(&gaps[..2], &[200_000, 600_000], "{gaps:?}");
}

#[test]
fn estop_stays_latched_until_cleared_and_rearmed() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0, 1.0, 1.0]).unwrap();
    rig.step();
    let host_estop: CanFrame = firmware::encode(&FwMessage::Estop).unwrap();
    let r = rig.sup.on_frame(at(rig.now), &host_estop);
    assert_eq!(r, Inbound::Handled { cmd: FwMessage::Estop, result: Ok(()) });
    let t_e = rig.now;
    rig.step();
    // Estop, zero, IDLE to every node in the next tick.
    let burst: Vec<Message> = rig.decoded_since(t_e + 1).into_iter().map(|x| x.2).collect();
    assert_eq!(burst.len(), 9);
    assert!(burst[..3].iter().all(|m| *m == Message::Estop));
    assert!(burst[3..6].iter().all(is_zero_vel));
    assert!(burst[6..].iter().all(|m| *m == Message::SetAxisState(AxisState::IDLE)));
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Host));
    // Arm is refused, setpoints are refused, for a long time.
    for _ in 0..300 {
        assert_eq!(rig.sup.arm(at(rig.now)), Err(CommandError::Latched(State::EStop(EStopSource::Host))));
        assert!(rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).is_err());
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Host));
    let after = rig.decoded_since(t_e + 1);
    assert!(after.iter().all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0)));
    // Every node reported IDLE: no repeats after the burst.
    assert_eq!(after.len(), 9);
    assert!((0..3).all(|i| rig.axes.axis(i).vel == 0.0 && rig.axes.axis(i).state == AxisState::IDLE));
    // Clear (host frame) → Disarmed, still nothing moves; then re-arm works
    // (its Clear_Errors clears the axes' ESTOP_REQUESTED and watchdog errors).
    let clear: CanFrame = firmware::encode(&FwMessage::ClearFault).unwrap();
    assert_eq!(rig.sup.on_frame(at(rig.now), &clear), Inbound::Handled { cmd: FwMessage::ClearFault, result: Ok(()) });
    assert_eq!(rig.sup.state(), State::Disarmed);
    assert!((0..3).all(|i| rig.axes.axis(i).error & AXIS_ERROR_ESTOP_REQUESTED != 0));
    let t_c = rig.now;
    rig.run_for(500_000);
    assert!(rig.decoded_since(t_c + 1).is_empty(), "clear alone must not command anything");
    let arm: CanFrame = firmware::encode(&FwMessage::Arm).unwrap();
    assert_eq!(rig.sup.on_frame(at(rig.now), &arm), Inbound::Handled { cmd: FwMessage::Arm, result: Ok(()) });
    while rig.sup.state() == State::Arming {
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Running);
    assert!((0..3).all(|i| rig.axes.axis(i).error == 0 && rig.axes.axis(i).closed_loop()));
}

#[test]
fn every_padded_or_remote_estop_latches() {
    for text in ["100#", "100#00", "100#0000000000000000", "100#R", "100#R8", "062#00", "062#0000000000000000", "062#R"] {
        let mut rig = Rig::new();
        rig.arm_and_run();
        rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
        rig.step();
        let f = CanFrame::parse_candump(text).unwrap();
        rig.sup.on_frame(at(rig.now), &f);
        let want = if text.starts_with("100") { EStopSource::Host } else { EStopSource::Bus { node: 3 } };
        assert_eq!(rig.sup.state(), State::EStop(want), "{text}");
        rig.step();
        assert_eq!(rig.setpoints(), [0.0; 3], "{text}");
        assert!((0..3).all(|i| rig.axes.axis(i).state == AxisState::IDLE), "{text}");
    }
}

#[test]
fn bus_estop_from_anyone_and_axis_estop_bit_latch() {
    // CANSimple Estop for node 6, which is not one of ours: still an e-stop.
    let mut rig = Rig::new();
    rig.arm_and_run();
    let e: CanFrame = cansimple::encode(NodeId::new(6).unwrap(), &Message::Estop).unwrap();
    assert_eq!(rig.sup.on_frame(at(rig.now), &e), Inbound::BusEstop { node: 6 });
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Bus { node: 6 }));
    // Even when disarmed.
    let mut rig = Rig::new();
    rig.sup.on_frame(at(0), &e);
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Bus { node: 6 }));
    // ESTOP_REQUESTED axis error in a heartbeat while running.
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.axes.axis_mut(2).inject_error(AXIS_ERROR_ESTOP_REQUESTED);
    rig.run_for(HB_US + TICK_US);
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Axis { node: 5 }));
    assert_eq!(rig.sup.state().wire_state(), FwState::EStop);
    assert!((0..3).all(|i| rig.axes.axis(i).setpoint == 0.0 && rig.axes.axis(i).state == AxisState::IDLE));
}

#[test]
fn axis_error_stops_all_and_latches() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    for _ in 0..5 {
        rig.sup.set_wheel_setpoints(at(rig.now), [2.0, 2.0, 2.0]).unwrap();
        rig.step();
    }
    // A motor fault on wheel 0: error bit + IDLE.
    rig.axes.axis_mut(0).inject_error(0x40);
    let t = rig.now;
    let hb_at = rig.axes.last_heartbeat_us(0).unwrap() + HB_US;
    for _ in 0..30 {
        let _ = rig.sup.set_wheel_setpoints(at(rig.now), [2.0, 2.0, 2.0]);
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Fault(Fault::AxisError { node: 3, error: 0x40 }));
    let first_zero = rig.decoded_since(t + 1).into_iter().find(|x| is_zero_vel(&x.2)).unwrap().0;
    assert!(first_zero >= hb_at && first_zero <= hb_at + TICK_US, "stop at {first_zero}, heartbeat at {hb_at}");
    assert!((0..3).all(|i| rig.axes.axis(i).setpoint == 0.0 && rig.axes.axis(i).state == AxisState::IDLE));
    assert_eq!(rig.sup.arm(at(rig.now)), Err(CommandError::Latched(rig.sup.state())));
}

#[test]
fn arming_timeout_latches_fault() {
    let mut c = cfg();
    c.require_odrive_watchdog = false;
    let mut rig = Rig::with(c, |p| p);
    // Wheel 2 never answers.
    rig.axes.faults_mut(2).silent = true;
    rig.sup.arm(at(rig.now)).unwrap();
    let t0 = rig.now;
    rig.run_for(1_200_000);
    assert_eq!(rig.sup.state(), State::Fault(Fault::ArmingTimeout { not_ready: 0b100 }));
    let first_idle = rig
        .decoded_since(t0 + 2 * TICK_US)
        .into_iter()
        .find(|x| x.2 == Message::SetAxisState(AxisState::IDLE))
        .unwrap()
        .0;
    let first_tick = t0 + TICK_US;
    assert!(first_idle > first_tick + 1_000_000 - TICK_US && first_idle <= first_tick + 1_000_000 + TICK_US, "{first_idle}");
    // While arming, only zero velocity was ever commanded.
    assert!(rig.decoded_since(t0).iter().all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0)));
}

#[test]
fn a_slow_node_stops_at_once_and_the_next_arm_succeeds() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
    rig.step();
    // Node 4 now takes 0.5 s per Set_Axis_State other than IDLE and queues requests.
    *rig.axes.faults_mut(1) = NodeFaults { state_change_us: 500_000, ..NodeFaults::default() };
    let t = rig.now;
    rig.sup.on_bus_fault(at(rig.now), BusFaultKind::BusOff);
    rig.step();
    // IDLE is never slow on an ODrive: the burst alone stops it, in the next tick.
    assert!(!rig.axes.axis(1).closed_loop(), "the slow node reached IDLE");
    rig.run_for(700_000);
    let idle_requests = rig.decoded_since(t).iter().filter(|(_, n, m)| *n == 4 && *m == Message::SetAxisState(AxisState::IDLE)).count();
    assert_eq!(idle_requests, 1, "the burst only: the heartbeat showed IDLE before any repeat was due");
    assert!(rig.axes.nodes[1].max_queued <= 1, "queued {}", rig.axes.nodes[1].max_queued);
    // Clear and arm at once: the slow CLOSED_LOOP request finishes well inside the
    // arming timeout.
    rig.sup.clear(at(rig.now)).unwrap();
    rig.sup.arm(at(rig.now)).unwrap();
    let t0 = rig.now;
    while rig.sup.state() == State::Arming {
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Running, "{:?}", rig.sup.state());
    let armed_ms = (rig.now - t0) / 1000;
    assert!((500..cfg().arming_timeout_us / 1000).contains(&armed_ms), "armed after {armed_ms} ms");
}

#[test]
fn clock_fault_latches_and_stops() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
    rig.step();
    let f = ClockFault::SyncLost { silent_us: 500_000 };
    rig.sup.on_clock_fault(at(rig.now), f);
    assert_eq!(rig.sup.state(), State::Fault(Fault::Clock(f)));
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::SyncLost);
    rig.step();
    assert_eq!(rig.setpoints(), [0.0; 3]);
    assert!(format!("{}", Fault::Clock(f)).contains("500 ms"));
}

#[test]
fn garbage_frames_are_ignored_and_counted_by_reason() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    let sid = |r: u16| StandardId::new(r).unwrap();
    let garbage: [(CanFrame, Rejection); 9] = [
        (CanFrame::new(ExtendedId::new(0x0000_0061).unwrap(), &[0; 8]).unwrap(), Rejection::ExtendedId),
        (CanFrame::new(sid(0x061), &[0; 5]).unwrap(), Rejection::WrongDlc), // node 3 heartbeat, DLC 5
        (CanFrame::new(sid(0x021), &[0, 0, 0, 0, 8, 0, 0, 0]).unwrap(), Rejection::UnknownNode), // node 1 not ours
        (CanFrame::new(sid(0x300), &[1]).unwrap(), Rejection::UnknownNode), // outside the id map
        (CanFrame::new(sid(0x07F), &[0; 8]).unwrap(), Rejection::UnknownCommand),
        (CanFrame::new(sid(0x069), &[0, 0, 0xC0, 0x7F, 0, 0, 0, 0]).unwrap(), Rejection::NonFinite),
        (CanFrame::new_remote(sid(0x06D), 8).unwrap(), Rejection::UnexpectedRemote),
        (CanFrame::new(sid(0x105), &[9]).unwrap(), Rejection::BadValue), // mode 9
        (CanFrame::new(sid(0x064), &[7, 0, 0, 0, 0, 0, 0, 0]).unwrap(), Rejection::BadValue), // SDO opcode 7
    ];
    for (f, why) in &garbage {
        assert_eq!(rig.sup.on_frame(at(rig.now), f), Inbound::Ignored(*why), "{f}");
    }
    let c = *rig.sup.rx_counters();
    assert_eq!(
        (c.extended_id, c.wrong_dlc, c.unknown_node, c.unknown_command, c.non_finite, c.unexpected_remote, c.bad_value),
        (1, 1, 2, 1, 1, 1, 2)
    );
    assert_eq!(c.total(), 9);
    assert_eq!(rig.sup.counters_message(0, 7).rx_ignored, 9);
    assert_eq!(rig.sup.counters_message(0, 7).deadman_trips, 7);
    // None of it disturbed the running supervisor.
    rig.sup.set_wheel_setpoints(at(rig.now), [0.5; 3]).unwrap();
    rig.step();
    assert_eq!(rig.sup.state(), State::Running);
    assert_eq!(rig.setpoints(), [0.5; 3]);
}

#[test]
fn non_finite_and_too_fast_setpoints_are_rejected_and_zeroed() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
    rig.step();
    assert_eq!(rig.sup.set_wheel_setpoints(at(rig.now), [1.0, f32::NAN, 1.0]), Err(SetpointError::NonFinite { wheel: 1 }));
    rig.step();
    assert_eq!(rig.setpoints(), [0.0; 3], "a rejected setpoint must stop the wheels");
    assert_eq!(
        rig.sup.set_wheel_setpoints(at(rig.now), [0.0, 0.0, 25.0]),
        Err(SetpointError::TooFast { wheel: 2, rev_s: 25.0 })
    );
    rig.sup.set_wheel_setpoints(at(rig.now), [f32::INFINITY; 3]).unwrap_err();
    assert_eq!(rig.sup.event_counters().rejected_setpoints, 3);
    rig.step();
    assert_eq!(rig.setpoints(), [0.0; 3]);
}

/// Every bus fault kind latches Fault(Comms) with that kind; on the wire they are all
/// the one fault code (Comms, node 0), and the text names the kind.
#[test]
fn every_bus_fault_kind_latches_the_comms_fault_code() {
    for (kind, text) in [
        (BusFaultKind::BusOff, "CAN comms fault: BusOff"),
        (BusFaultKind::WriteFailed, "CAN comms fault: WriteFailed"),
        (BusFaultKind::ReadFailed, "CAN comms fault: ReadFailed"),
    ] {
        let mut rig = Rig::new();
        rig.arm_and_run();
        rig.sup.on_bus_fault(at(rig.now), kind);
        let state = rig.sup.state();
        assert_eq!(state, State::Fault(Fault::Comms(kind)));
        assert_eq!(state.wire_state(), FwState::Fault);
        assert_eq!(state.fault_code().kind, FaultKind::Comms);
        assert_eq!(state.fault_code().node, 0);
        assert_eq!(Fault::Comms(kind).to_string(), text);
    }
}

#[test]
fn comms_error_latches_fault_and_small_sink_retries_stop() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.on_bus_fault(at(rig.now), BusFaultKind::BusOff);
    assert_eq!(rig.sup.state(), State::Fault(Fault::Comms(BusFaultKind::BusOff)));
    // A sink with room for only 2 frames: the burst does not fit, is reported,
    // and retried on the next tick with a proper buffer.
    let mut small: FrameBuf<CanFrame, 2> = FrameBuf::new();
    assert_eq!(rig.sup.tick(at(rig.now + TICK_US), &mut small), Err(TickError::SinkFull { dropped: 4 }));
    let mut buf: FrameBuf<CanFrame, MAX_FRAMES_PER_TICK> = FrameBuf::new();
    assert_eq!(rig.sup.tick(at(rig.now + 2 * TICK_US), &mut buf), Ok(6));
    assert_eq!(rig.sup.event_counters().tx_dropped, 4);
}

#[test]
fn disarm_stops_once_then_silence() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
    rig.step();
    rig.sup.disarm(at(rig.now));
    let t = rig.now;
    rig.run_for(500_000);
    let after = rig.decoded_since(t + 1);
    assert_eq!(after.len(), 6);
    assert!(after.iter().all(|x| x.0 == t + TICK_US));
    assert!((0..3).all(|i| rig.axes.axis(i).setpoint == 0.0 && rig.axes.axis(i).state == AxisState::IDLE));
    assert_eq!(rig.sup.state(), State::Disarmed);
}

#[test]
fn config_validation() {
    let ok = cfg();
    assert!(ok.validate().is_ok());
    let bad = |f: fn(&mut SupervisorConfig)| {
        let mut c = cfg();
        f(&mut c);
        Supervisor::new(c).unwrap_err()
    };
    assert_eq!(bad(|c| c.nodes = [0, 8, 1]), ConfigError::NodeOutOfRange { wheel: 1, node: 8 });
    assert_eq!(bad(|c| c.nodes = [2, 1, 2]), ConfigError::DuplicateNode { node: 2 });
    assert_eq!(bad(|c| c.heartbeat_period_us = 0), ConfigError::ZeroHeartbeatPeriod);
    assert_eq!(bad(|c| c.deadman_timeout_us = 0), ConfigError::ZeroDeadman);
    assert_eq!(
        bad(|c| c.arming_timeout_us = 150_000),
        ConfigError::ArmingTimeoutTooShort { arming_timeout_us: 150_000, min_us: 200_000 }
    );
    assert_eq!(bad(|c| c.input_mode = InputMode(5)), ConfigError::UnsupportedInputMode { mode: 5 });
    assert_eq!(bad(|c| c.max_wheel_rev_s = f32::NAN), ConfigError::BadMaxWheelSpeed);
    assert_eq!(bad(|c| c.odrive_watchdog_us = 5_000), ConfigError::BadOdriveWatchdog { us: 5_000 });
    assert_eq!(bad(|c| c.stop_retry_max_us = 100_000), ConfigError::StopRetryTooShort { us: 100_000, min_us: 200_000 });
    assert!(SupervisorConfig::default().validate().is_ok());
}

#[test]
fn time_going_backwards_is_clamped_not_trusted() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(at(rig.now), [1.0; 3]).unwrap();
    let t = rig.now;
    let mut buf: TickBuf<CanFrame> = FrameBuf::new();
    rig.sup.tick(at(t + 100_000), &mut buf).unwrap(); // deadman: zeros
    buf.clear();
    // A clock that jumps back must not make the old setpoint fresh again.
    rig.sup.tick(at(t + 10_000), &mut buf).unwrap();
    assert!(buf.iter().all(|f| is_zero_vel(&cansimple::decode(f).unwrap().1)));
    assert_eq!(rig.sup.event_counters().time_backwards, 1);
}

#[test]
fn heartbeats_of_a_watchdog_configured_idle_node_do_not_block_arming() {
    // After a disarm the firmware sends nothing, so the configured watchdogs expire on
    // the idle axes (0.5-style: the check runs in every state); re-arming feeds, clears
    // and closes the loop.
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.disarm(at(rig.now));
    rig.run_for(1_000_000);
    assert!((0..3).all(|i| rig.axes.axis(i).error & AXIS_ERROR_WATCHDOG_TIMER_EXPIRED != 0));
    rig.arm_and_run();
    assert!((0..3).all(|i| rig.axes.axis(i).error == 0));
}
