//! Supervisor scenarios in virtual time, against three fake ODrive axes that answer
//! the CANSimple commands the way firmware 0.6 does (state changes, errors,
//! heartbeats every period). Every assertion is on frames and virtual times.

use embedded_can::{ExtendedId, Frame, StandardId};
use omnidrive_wheel_control::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState, ControlMode,
    Heartbeat, InputMode, Message, NodeId,
};
use omnidrive_wheel_control::protocol::firmware::{self, FaultKind, FwMessage, FwState};
use omnidrive_wheel_control::protocol::{CanFrame, Rejection};
use omnidrive_wheel_control::supervisor::{
    CommandError, ConfigError, EStopSource, Fault, FrameBuf, Inbound, MAX_FRAMES_PER_TICK,
    SetpointError, State, Supervisor, SupervisorConfig, TickBuf, TickError, TxError,
};

const TICK_US: u64 = 10_000; // 100 Hz control tick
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
    }
}

/// One fake ODrive axis.
#[derive(Clone, Copy)]
struct FakeAxis {
    node: NodeId,
    state: AxisState,
    error: u32,
    vel: f32,
    control_mode: ControlMode,
    silent: bool,
    next_hb: u64,
}

impl FakeAxis {
    fn apply(&mut self, msg: &Message) {
        match *msg {
            Message::ClearErrors { .. } => self.error = 0,
            Message::SetAxisState(s) => {
                if s == AxisState::CLOSED_LOOP_CONTROL && self.error != 0 {
                    return; // ODrive refuses closed loop with an active error
                }
                self.state = s;
            }
            Message::SetControllerMode { control_mode, .. } => self.control_mode = control_mode,
            Message::SetInputVel { vel, .. } => self.vel = vel,
            Message::Estop => {
                self.error |= AXIS_ERROR_ESTOP_REQUESTED;
                self.state = AxisState::IDLE;
            }
            _ => {}
        }
    }
}

/// Supervisor + three axes + a log of every frame the supervisor sent, with times.
struct Rig {
    sup: Supervisor,
    axes: [FakeAxis; 3],
    now: u64,
    sent: Vec<(u64, CanFrame)>,
}

impl Rig {
    fn new() -> Self {
        let axes = NODES.map(|n| FakeAxis {
            node: NodeId::new(n).unwrap(),
            state: AxisState::IDLE,
            error: 0,
            vel: 0.0,
            control_mode: ControlMode::POSITION,
            silent: false,
            next_hb: 0,
        });
        Self {
            sup: Supervisor::new(cfg()).unwrap(),
            axes,
            now: 0,
            sent: Vec::new(),
        }
    }

    /// Advances to `now + TICK_US`: heartbeats due in between, then one tick whose
    /// frames are delivered to the axes.
    fn step(&mut self) {
        self.now += TICK_US;
        for i in 0..3 {
            while self.axes[i].next_hb <= self.now {
                let t = self.axes[i].next_hb;
                self.axes[i].next_hb += HB_US;
                if self.axes[i].silent {
                    continue;
                }
                let a = self.axes[i];
                let hb = Message::Heartbeat(Heartbeat {
                    axis_error: a.error,
                    axis_state: a.state.0 as u8,
                    procedure_result: 0,
                    trajectory_done: false,
                });
                let f: CanFrame = cansimple::encode(a.node, &hb).unwrap();
                self.sup.on_frame(t, &f);
            }
        }
        let mut buf: TickBuf<CanFrame> = FrameBuf::new();
        self.sup.tick(self.now, &mut buf).unwrap();
        for f in buf.iter() {
            self.sent.push((self.now, *f));
            if let Ok((node, msg)) = cansimple::decode(f) {
                for a in self.axes.iter_mut().filter(|a| a.node == node) {
                    a.apply(&msg);
                }
            }
        }
    }

    fn run_for(&mut self, us: u64) {
        let end = self.now + us;
        while self.now < end {
            self.step();
        }
    }

    fn arm_and_run(&mut self) {
        self.sup.arm(self.now).unwrap();
        let t0 = self.now;
        while self.sup.state() != State::Running {
            self.step();
            assert!(
                self.now - t0 < 500_000,
                "did not reach Running: {:?}",
                self.sup.state()
            );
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
}

fn is_zero_vel(m: &Message) -> bool {
    matches!(m, Message::SetInputVel { vel, torque_ff } if *vel == 0.0 && *torque_ff == 0.0)
}

#[test]
fn nothing_is_sent_before_arm() {
    let mut rig = Rig::new();
    for k in 0..200 {
        // The control loop tries to command the wheels: refused, never sent.
        let r = rig.sup.set_wheel_setpoints(rig.now, [1.0, -1.0, 0.5]);
        assert_eq!(
            r,
            Err(SetpointError::NotRunning(State::Disarmed)),
            "tick {k}"
        );
        rig.step();
    }
    assert_eq!(rig.now, 2_000_000);
    assert!(
        rig.sent.is_empty(),
        "frames sent before arm: {:?}",
        rig.sent
    );
    assert!(
        rig.axes
            .iter()
            .all(|a| a.state == AxisState::IDLE && a.vel == 0.0)
    );
}

#[test]
fn arming_sequence_then_setpoints_every_tick() {
    let mut rig = Rig::new();
    rig.run_for(50_000);
    rig.sup.arm(rig.now).unwrap();
    let t_arm = rig.now;
    rig.step();
    let first = rig.decoded_since(t_arm);
    assert_eq!(first.len(), 12);
    for (i, &node) in NODES.iter().enumerate() {
        let per_node: Vec<_> = first
            .iter()
            .filter(|(_, n, _)| *n == node)
            .map(|x| x.2)
            .collect();
        assert_eq!(
            per_node,
            vec![
                Message::ClearErrors { identify: false },
                Message::SetControllerMode {
                    control_mode: ControlMode::VELOCITY,
                    input_mode: InputMode::VEL_RAMP
                },
                Message::SetInputVel {
                    vel: 0.0,
                    torque_ff: 0.0
                },
                Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL),
            ],
            "wheel {i}"
        );
    }
    assert_eq!(rig.sup.state(), State::Arming);
    // Running once every axis has sent a closed-loop heartbeat (≤ 1 heartbeat period).
    while rig.sup.state() == State::Arming {
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Running);
    assert!(
        rig.now - t_arm <= HB_US + TICK_US,
        "arming took {} µs",
        rig.now - t_arm
    );
    // Setpoints go out every tick, to every node, with the given values.
    let t_run = rig.now;
    for _ in 0..20 {
        rig.sup
            .set_wheel_setpoints(rig.now, [1.5, -2.0, 0.25])
            .unwrap();
        rig.step();
    }
    let frames = rig.decoded_since(t_run + 1);
    assert_eq!(frames.len(), 60);
    for (i, &node) in NODES.iter().enumerate() {
        let want = [1.5f32, -2.0, 0.25][i];
        let n = frames
            .iter()
            .filter(|(_, nd, m)| {
                *nd == node
                    && *m
                        == Message::SetInputVel {
                            vel: want,
                            torque_ff: 0.0,
                        }
            })
            .count();
        assert_eq!(n, 20, "wheel {i}");
        assert_eq!(rig.axes[i].vel, want);
        assert_eq!(rig.axes[i].control_mode, ControlMode::VELOCITY);
    }
}

#[test]
fn deadman_zeroes_within_one_tick() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    let mut t_last = 0;
    for _ in 0..10 {
        rig.sup
            .set_wheel_setpoints(rig.now, [2.0, 2.0, 2.0])
            .unwrap();
        t_last = rig.now;
        rig.step();
    }
    assert!(rig.axes.iter().all(|a| a.vel == 2.0));
    // The decision stream stops; deadman is 50 ms.
    rig.run_for(200_000);
    let first_zero = rig
        .decoded_since(t_last + 1)
        .into_iter()
        .find(|(_, _, m)| is_zero_vel(m))
        .map(|(t, _, _)| t)
        .unwrap();
    let deadline = t_last + cfg().deadman_timeout_us;
    assert!(first_zero > deadline, "zeroed early at {first_zero}");
    assert!(
        first_zero <= deadline + TICK_US,
        "zeroed at {first_zero}, deadline {deadline}"
    );
    // All three wheels got zero in that same tick and every tick after it.
    let zeros_at_first: Vec<u8> = rig
        .decoded_since(first_zero)
        .into_iter()
        .filter(|(t, _, m)| *t == first_zero && is_zero_vel(m))
        .map(|x| x.1)
        .collect();
    assert_eq!(zeros_at_first, NODES.to_vec());
    assert!(
        rig.decoded_since(first_zero)
            .iter()
            .all(|(_, _, m)| is_zero_vel(m))
    );
    assert!(rig.axes.iter().all(|a| a.vel == 0.0));
    assert_eq!(rig.sup.state(), State::Running);
    assert!(rig.sup.deadman_active());
    assert_eq!(rig.sup.event_counters().deadman_trips, 1);
    // A fresh setpoint resumes motion on the next tick.
    rig.sup
        .set_wheel_setpoints(rig.now, [1.0, 1.0, 1.0])
        .unwrap();
    rig.step();
    assert!(rig.axes.iter().all(|a| a.vel == 1.0));
}

#[test]
fn one_silent_node_stops_all_three_within_three_heartbeat_periods() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.run_for(300_000);
    // Node 4 (wheel 1) goes silent: its last heartbeat is the last one due so far.
    rig.axes[1].silent = true;
    let t_last_hb = rig.axes[1].next_hb - HB_US;
    let t_silent = rig.now;
    for _ in 0..100 {
        // The control loop keeps commanding; refused once the fault latched.
        let _ = rig.sup.set_wheel_setpoints(rig.now, [3.0, 3.0, 3.0]);
        rig.step();
    }
    let after = rig.decoded_since(t_silent + 1);
    let first_zero = after
        .iter()
        .find(|(_, _, m)| is_zero_vel(m))
        .map(|x| x.0)
        .unwrap();
    let limit = t_last_hb + 3 * HB_US;
    assert!(
        first_zero > limit,
        "stopped at {first_zero} before 3 periods ({limit})"
    );
    // Measured from the first heartbeat that did not arrive, that is within 3 periods.
    let first_missed = t_last_hb + HB_US;
    assert!(
        first_zero - first_missed <= 3 * HB_US,
        "{} µs after the first miss",
        first_zero - first_missed
    );
    assert!(
        first_zero <= limit + TICK_US,
        "stopped at {first_zero}, limit {limit}"
    );
    // That tick: zero to all three, then IDLE to all three.
    let burst: Vec<(u8, Message)> = after
        .iter()
        .filter(|x| x.0 == first_zero)
        .map(|x| (x.1, x.2))
        .collect();
    let mut want: Vec<(u8, Message)> = NODES
        .iter()
        .map(|&n| {
            (
                n,
                Message::SetInputVel {
                    vel: 0.0,
                    torque_ff: 0.0,
                },
            )
        })
        .collect();
    want.extend(
        NODES
            .iter()
            .map(|&n| (n, Message::SetAxisState(AxisState::IDLE))),
    );
    assert_eq!(burst, want);
    assert!(
        matches!(rig.sup.state(), State::Fault(Fault::HeartbeatLost { node: 4, silent_us }) if silent_us > 3 * HB_US)
    );
    assert_eq!(rig.sup.state().fault_code().kind, FaultKind::HeartbeatLost);
    assert_eq!(rig.sup.state().fault_code().node, 4);
    // No non-zero setpoint after the fault, although the loop kept sending 3.0.
    assert!(
        after
            .iter()
            .filter(|x| x.0 >= first_zero)
            .all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0))
    );
    assert!(rig.axes.iter().all(|a| a.vel == 0.0));
    assert_eq!(rig.axes[0].state, AxisState::IDLE);
    assert_eq!(rig.axes[2].state, AxisState::IDLE);
}

#[test]
fn estop_stays_latched_until_cleared_and_rearmed() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup
        .set_wheel_setpoints(rig.now, [1.0, 1.0, 1.0])
        .unwrap();
    rig.step();
    let host_estop: CanFrame = firmware::encode(&FwMessage::Estop).unwrap();
    let r = rig.sup.on_frame(rig.now, &host_estop);
    assert_eq!(
        r,
        Inbound::Handled {
            cmd: FwMessage::Estop,
            result: Ok(())
        }
    );
    let t_e = rig.now;
    rig.step();
    // Estop, zero, IDLE to every node in the next tick.
    let burst: Vec<Message> = rig
        .decoded_since(t_e + 1)
        .into_iter()
        .map(|x| x.2)
        .collect();
    assert_eq!(burst.len(), 9);
    assert!(burst[..3].iter().all(|m| *m == Message::Estop));
    assert!(burst[3..6].iter().all(is_zero_vel));
    assert!(
        burst[6..]
            .iter()
            .all(|m| *m == Message::SetAxisState(AxisState::IDLE))
    );
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Host));
    // Arm is refused, setpoints are refused, for a long time.
    for _ in 0..300 {
        assert_eq!(
            rig.sup.arm(rig.now),
            Err(CommandError::Latched(State::EStop(EStopSource::Host)))
        );
        assert!(rig.sup.set_wheel_setpoints(rig.now, [1.0; 3]).is_err());
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Host));
    assert!(
        rig.decoded_since(t_e + 1)
            .iter()
            .all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0))
    );
    assert!(
        rig.axes
            .iter()
            .all(|a| a.vel == 0.0 && a.state == AxisState::IDLE)
    );
    // Clear (host frame) → Disarmed, still nothing moves; then re-arm works
    // (its Clear_Errors clears the axes' ESTOP_REQUESTED error).
    let clear: CanFrame = firmware::encode(&FwMessage::ClearFault).unwrap();
    assert_eq!(
        rig.sup.on_frame(rig.now, &clear),
        Inbound::Handled {
            cmd: FwMessage::ClearFault,
            result: Ok(())
        }
    );
    assert_eq!(rig.sup.state(), State::Disarmed);
    assert!(
        rig.axes
            .iter()
            .all(|a| a.error & AXIS_ERROR_ESTOP_REQUESTED != 0)
    );
    let t_c = rig.now;
    rig.run_for(500_000);
    assert!(
        rig.decoded_since(t_c + 1).is_empty(),
        "clear alone must not command anything"
    );
    let arm: CanFrame = firmware::encode(&FwMessage::Arm).unwrap();
    assert_eq!(
        rig.sup.on_frame(rig.now, &arm),
        Inbound::Handled {
            cmd: FwMessage::Arm,
            result: Ok(())
        }
    );
    while rig.sup.state() == State::Arming {
        rig.step();
    }
    assert_eq!(rig.sup.state(), State::Running);
    assert!(
        rig.axes
            .iter()
            .all(|a| a.error == 0 && a.state == AxisState::CLOSED_LOOP_CONTROL)
    );
}

#[test]
fn bus_estop_from_anyone_and_axis_estop_bit_latch() {
    // CANSimple Estop for node 6, which is not one of ours: still an e-stop.
    let mut rig = Rig::new();
    rig.arm_and_run();
    let e: CanFrame = cansimple::encode(NodeId::new(6).unwrap(), &Message::Estop).unwrap();
    assert_eq!(rig.sup.on_frame(rig.now, &e), Inbound::BusEstop { node: 6 });
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Bus { node: 6 }));
    // Even when disarmed.
    let mut rig = Rig::new();
    rig.sup.on_frame(0, &e);
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Bus { node: 6 }));
    // ESTOP_REQUESTED axis error in a heartbeat while running.
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.axes[2].error = AXIS_ERROR_ESTOP_REQUESTED;
    rig.run_for(HB_US + TICK_US);
    assert_eq!(rig.sup.state(), State::EStop(EStopSource::Axis { node: 5 }));
    assert_eq!(rig.sup.state().wire_state(), FwState::EStop);
    assert!(
        rig.axes
            .iter()
            .all(|a| a.vel == 0.0 && a.state == AxisState::IDLE)
    );
}

#[test]
fn axis_error_stops_all_and_latches() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    for _ in 0..5 {
        rig.sup
            .set_wheel_setpoints(rig.now, [2.0, 2.0, 2.0])
            .unwrap();
        rig.step();
    }
    // The ODrive watchdog trips on wheel 0: error bit + IDLE.
    rig.axes[0].error = AXIS_ERROR_WATCHDOG_TIMER_EXPIRED;
    rig.axes[0].state = AxisState::IDLE;
    let t = rig.now;
    let hb_at = rig.axes[0].next_hb;
    for _ in 0..30 {
        let _ = rig.sup.set_wheel_setpoints(rig.now, [2.0, 2.0, 2.0]);
        rig.step();
    }
    assert_eq!(
        rig.sup.state(),
        State::Fault(Fault::AxisError {
            node: 3,
            error: AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
        })
    );
    let first_zero = rig
        .decoded_since(t + 1)
        .into_iter()
        .find(|x| is_zero_vel(&x.2))
        .unwrap()
        .0;
    assert!(
        first_zero >= hb_at && first_zero <= hb_at + TICK_US,
        "stop at {first_zero}, heartbeat at {hb_at}"
    );
    assert!(
        rig.axes
            .iter()
            .all(|a| a.vel == 0.0 && a.state == AxisState::IDLE)
    );
    assert_eq!(
        rig.sup.arm(rig.now),
        Err(CommandError::Latched(rig.sup.state()))
    );
}

#[test]
fn arming_timeout_latches_fault() {
    let mut rig = Rig::new();
    // Wheel 2 never answers.
    rig.axes[2].silent = true;
    rig.sup.arm(rig.now).unwrap();
    let t0 = rig.now;
    rig.run_for(1_200_000);
    assert_eq!(
        rig.sup.state(),
        State::Fault(Fault::ArmingTimeout { not_ready: 0b100 })
    );
    let first_idle = rig
        .decoded_since(t0 + 2 * TICK_US)
        .into_iter()
        .find(|x| x.2 == Message::SetAxisState(AxisState::IDLE))
        .unwrap()
        .0;
    let first_tick = t0 + TICK_US;
    assert!(first_idle > first_tick + 1_000_000 && first_idle <= first_tick + 1_000_000 + TICK_US);
    // While arming, only zero velocity was ever commanded.
    assert!(
        rig.decoded_since(t0)
            .iter()
            .all(|(_, _, m)| !matches!(m, Message::SetInputVel { vel, .. } if *vel != 0.0))
    );
}

#[test]
fn garbage_frames_are_ignored_and_counted_by_reason() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    let sid = |r: u16| StandardId::new(r).unwrap();
    let garbage: [(CanFrame, Rejection); 8] = [
        (
            CanFrame::new(ExtendedId::new(0x0000_0061).unwrap(), &[0; 8]).unwrap(),
            Rejection::ExtendedId,
        ),
        (
            CanFrame::new(sid(0x061), &[0; 5]).unwrap(),
            Rejection::WrongDlc,
        ), // node 3 heartbeat, DLC 5
        (
            CanFrame::new(sid(0x021), &[0, 0, 0, 0, 8, 0, 0, 0]).unwrap(),
            Rejection::UnknownNode,
        ), // node 1 not ours
        (
            CanFrame::new(sid(0x300), &[1]).unwrap(),
            Rejection::UnknownNode,
        ), // outside the id map
        (
            CanFrame::new(sid(0x07F), &[0; 8]).unwrap(),
            Rejection::UnknownCommand,
        ),
        (
            CanFrame::new(sid(0x069), &[0, 0, 0xC0, 0x7F, 0, 0, 0, 0]).unwrap(),
            Rejection::NonFinite,
        ),
        (
            CanFrame::new_remote(sid(0x06D), 8).unwrap(),
            Rejection::UnexpectedRemote,
        ),
        (
            CanFrame::new(sid(0x105), &[9]).unwrap(),
            Rejection::BadValue,
        ), // mode 9
    ];
    for (f, why) in &garbage {
        assert_eq!(rig.sup.on_frame(rig.now, f), Inbound::Ignored(*why), "{f}");
    }
    let c = *rig.sup.rx_counters();
    assert_eq!(
        (
            c.extended_id,
            c.wrong_dlc,
            c.unknown_node,
            c.unknown_command,
            c.non_finite,
            c.unexpected_remote,
            c.bad_value
        ),
        (1, 1, 2, 1, 1, 1, 1)
    );
    assert_eq!(c.total(), 8);
    assert_eq!(rig.sup.counters_message(0).rx_ignored, 8);
    // None of it disturbed the running supervisor.
    rig.sup.set_wheel_setpoints(rig.now, [0.5; 3]).unwrap();
    rig.step();
    assert_eq!(rig.sup.state(), State::Running);
    assert!(rig.axes.iter().all(|a| a.vel == 0.5));
}

#[test]
fn non_finite_and_too_fast_setpoints_are_rejected_and_zeroed() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(rig.now, [1.0; 3]).unwrap();
    rig.step();
    assert_eq!(
        rig.sup.set_wheel_setpoints(rig.now, [1.0, f32::NAN, 1.0]),
        Err(SetpointError::NonFinite { wheel: 1 })
    );
    rig.step();
    assert!(
        rig.axes.iter().all(|a| a.vel == 0.0),
        "a rejected setpoint must stop the wheels"
    );
    assert_eq!(
        rig.sup.set_wheel_setpoints(rig.now, [0.0, 0.0, 25.0]),
        Err(SetpointError::TooFast {
            wheel: 2,
            rev_s: 25.0
        })
    );
    rig.sup
        .set_wheel_setpoints(rig.now, [f32::INFINITY; 3])
        .unwrap_err();
    assert_eq!(rig.sup.event_counters().rejected_setpoints, 3);
    rig.step();
    assert!(rig.axes.iter().all(|a| a.vel == 0.0));
}

#[test]
fn comms_error_latches_fault_and_small_sink_retries_stop() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.on_tx_error(rig.now, TxError::BusOff);
    assert_eq!(rig.sup.state(), State::Fault(Fault::Comms(TxError::BusOff)));
    // A sink with room for only 2 frames: the burst does not fit, is reported,
    // and retried on the next tick with a proper buffer.
    let mut small: FrameBuf<CanFrame, 2> = FrameBuf::new();
    assert_eq!(
        rig.sup.tick(rig.now + TICK_US, &mut small),
        Err(TickError::SinkFull { dropped: 4 })
    );
    let mut buf: FrameBuf<CanFrame, MAX_FRAMES_PER_TICK> = FrameBuf::new();
    assert_eq!(rig.sup.tick(rig.now + 2 * TICK_US, &mut buf), Ok(6));
    assert_eq!(rig.sup.event_counters().tx_dropped, 4);
}

#[test]
fn disarm_stops_once_then_silence() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(rig.now, [1.0; 3]).unwrap();
    rig.step();
    rig.sup.disarm(rig.now);
    let t = rig.now;
    rig.run_for(500_000);
    let after = rig.decoded_since(t + 1);
    assert_eq!(after.len(), 6);
    assert!(after.iter().all(|x| x.0 == t + TICK_US));
    assert!(
        rig.axes
            .iter()
            .all(|a| a.vel == 0.0 && a.state == AxisState::IDLE)
    );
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
    assert_eq!(
        bad(|c| c.nodes = [0, 8, 1]),
        ConfigError::NodeOutOfRange { wheel: 1, node: 8 }
    );
    assert_eq!(
        bad(|c| c.nodes = [2, 1, 2]),
        ConfigError::DuplicateNode { node: 2 }
    );
    assert_eq!(
        bad(|c| c.heartbeat_period_us = 0),
        ConfigError::ZeroHeartbeatPeriod
    );
    assert_eq!(bad(|c| c.deadman_timeout_us = 0), ConfigError::ZeroDeadman);
    assert_eq!(
        bad(|c| c.arming_timeout_us = 150_000),
        ConfigError::ArmingTimeoutTooShort {
            arming_timeout_us: 150_000,
            min_us: 200_000
        }
    );
    assert_eq!(
        bad(|c| c.input_mode = InputMode(5)),
        ConfigError::UnsupportedInputMode { mode: 5 }
    );
    assert_eq!(
        bad(|c| c.max_wheel_rev_s = f32::NAN),
        ConfigError::BadMaxWheelSpeed
    );
    assert!(SupervisorConfig::default().validate().is_ok());
}

#[test]
fn time_going_backwards_is_clamped_not_trusted() {
    let mut rig = Rig::new();
    rig.arm_and_run();
    rig.sup.set_wheel_setpoints(rig.now, [1.0; 3]).unwrap();
    let t = rig.now;
    let mut buf: TickBuf<CanFrame> = FrameBuf::new();
    rig.sup.tick(t + 100_000, &mut buf).unwrap(); // deadman: zeros
    buf.clear();
    // A clock that jumps back must not make the old setpoint fresh again.
    rig.sup.tick(t + 10_000, &mut buf).unwrap();
    assert!(
        buf.iter()
            .all(|f| is_zero_vel(&cansimple::decode(f).unwrap().1))
    );
    assert_eq!(rig.sup.event_counters().time_backwards, 1);
}
