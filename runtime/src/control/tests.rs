//! Scenario tests of the control loop in virtual time against the project's virtual
//! ODrives (ideal drives: velocity = setpoint; factory defaults otherwise, so every
//! arming configures their watchdogs first).

use omnidrive_virtual_odrive::{VirtualAxes, set_input_vels};
use omnidrive_wheel_control::cansimple::{self, Message};
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, TeleopVelocity};
use omnidrive_wheel_control::protocol::ids;

use super::*;

const TICK_US: u64 = 10_000;

/// The rig keeps virtual time as µs (the virtual ODrives' unit); the loop takes an
/// [`Instant`], which is also the stopped clock lockstep ticks on.
fn at(us: u64) -> Instant {
    Instant::from_micros(us)
}

#[derive(Debug, Clone, Copy)]
struct Scripted {
    action: u8,
    calls: u32,
    fail: bool,
}

impl Policy for Scripted {
    type Error = ();
    fn decide(&mut self, _clock: &dyn Clock, frame: &CameraFrame<'_>) -> Result<Decision, ()> {
        self.calls += 1;
        if self.fail || frame.width != 4 {
            return Err(());
        }
        let mut probs = [0.0; 4];
        if let Some(p) = probs.get_mut(self.action as usize) {
            *p = 1.0;
        }
        Ok(Decision {
            action: self.action,
            probs,
            inference_us: 123,
        })
    }
}

fn config(policy_motion: PolicyMotion) -> ControlConfig {
    ControlConfig {
        geometry: RobotGeometry::rl_srl_omnirobot(),
        motion: MotionConfig::default(),
        supervisor: SupervisorConfig::default(),
        policy_motion,
        start_mode: Mode::Auto,
        decision_timeout_us: 150_000,
        status_period_us: 100_000,
        model_info: Some(ModelInfo {
            blob_crc32: 0xDEAD_BEEF,
            input_width: 4,
            input_height: 2,
        }),
        lockstep: true,
    }
}

fn fw(msg: FwMessage) -> CanFrame {
    firmware::encode::<CanFrame>(&msg).unwrap()
}

/// The loop, the fake axes and the bus in between, advanced tick by tick.
struct Rig {
    cl: ControlLoop<Scripted>,
    nodes: VirtualAxes,
    now: u64,
    inbox: [Option<CanFrame>; 32],
    last_out: OutFrames,
    seq: u64,
}

const RGB: [u8; 24] = [7; 24];

impl Rig {
    fn new(action: u8, pm: PolicyMotion) -> Self {
        let cl = ControlLoop::new(
            Scripted {
                action,
                calls: 0,
                fail: false,
            },
            config(pm),
        )
        .unwrap();
        Self {
            cl,
            nodes: VirtualAxes::ideal([0, 1, 2]).unwrap(),
            now: 0,
            inbox: [None; 32],
            last_out: OutFrames::new(),
            seq: 0,
        }
    }

    fn push(&mut self, f: CanFrame) {
        let slot = self
            .inbox
            .iter_mut()
            .find(|s| s.is_none())
            .expect("inbox full");
        *slot = Some(f);
    }

    /// One tick: the axes report, the loop runs, the axes take the loop's frames.
    fn tick(&mut self, camera: bool) -> TickReport {
        self.now += TICK_US;
        let mut emitted = [None; 32];
        let mut n = 0;
        self.nodes.advance(self.now, &mut |f| {
            emitted[n] = Some(f);
            n += 1;
        });
        for f in emitted.iter().flatten() {
            self.push(*f);
        }
        let mut frames = [fw(FwMessage::Disarm); 32]; // filler; only [..k] is passed
        let mut k = 0;
        for f in self.inbox.iter_mut() {
            if let Some(x) = f.take() {
                frames[k] = x;
                k += 1;
            }
        }
        let cam = self.next_camera(self.now);
        let mut out = OutFrames::new();
        let r = self.cl.tick(
            &at(self.now),
            TickInput {
                frames: &frames[..k],
                camera: camera.then_some(cam),
            },
            &mut out,
        );
        self.deliver(self.now, out);
        r
    }

    /// The next camera frame (a new sequence number), taken at `at_us`.
    fn next_camera(&mut self, at_us: u64) -> CameraFrame<'static> {
        self.seq += 1;
        CameraFrame {
            rgb: &RGB,
            width: 4,
            height: 2,
            sequence: self.seq,
            timestamp_us: at_us,
        }
    }

    /// The axes take the loop's frames; their answers wait in the inbox for the next tick.
    fn deliver(&mut self, now: u64, out: OutFrames) {
        let mut answers = [None; 8];
        let mut a = 0;
        self.nodes.deliver(now, out.iter(), &mut |f| {
            answers[a] = Some(f);
            a += 1;
        });
        for f in answers.into_iter().flatten() {
            self.push(f);
        }
        self.last_out = out;
    }

    /// A camera frame `after_us` into the current tick, decided on arrival
    /// ([`ControlLoop::on_camera`]); the axes take what it wrote.
    fn camera_now(&mut self, after_us: u64) -> CameraReport {
        assert!(after_us < TICK_US);
        let now = self.now + after_us;
        let cam = self.next_camera(now);
        let mut out = OutFrames::new();
        let r = self.cl.on_camera(&at(now), cam, &mut out);
        self.deliver(now, out);
        r
    }

    fn probs_sent(&self) -> usize {
        self.last_out
            .iter()
            .filter(|f| matches!(firmware::decode::<CanFrame>(*f), Ok(FwMessage::ActionProbs(_))))
            .count()
    }

    fn arm(&mut self) {
        self.push(fw(FwMessage::Arm));
        for _ in 0..50 {
            if self.tick(false).state == State::Running {
                return;
            }
        }
        panic!("did not arm: {:?}", self.cl.supervisor().state());
    }

    fn vels(&self) -> [(u8, f32); 3] {
        let mut v = [(0u8, 0.0f32); 3];
        let mut n = 0;
        for s in set_input_vels(self.last_out.iter()) {
            assert!(n < 3, "more than three Set_Input_Vel in one tick");
            v[n] = s;
            n += 1;
        }
        assert_eq!(n, 3, "expected three Set_Input_Vel frames, got {n}");
        v
    }
}

#[test]
fn nothing_is_commanded_before_arm() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    for _ in 0..100 {
        let rep = r.tick(true);
        assert_eq!(rep.state, State::Disarmed);
        assert_eq!(set_input_vels(r.last_out.iter()).count(), 0);
        assert!(
            r.last_out
                .iter()
                .all(|f| ids::is_firmware_id(f.raw_id() as u16)),
            "only telemetry before arm"
        );
    }
    assert_eq!(r.cl.policy().calls, 0, "policy not run while disarmed");
    assert_eq!(r.cl.counters().frames_skipped, 100);
}

#[test]
fn action_gives_three_setpoints_in_its_direction_and_a_closed_loop_step() {
    for (action, dir) in [
        (0u8, (1.0f32, 0.0f32)),
        (1, (-1.0, 0.0)),
        (2, (0.0, 1.0)),
        (3, (0.0, -1.0)),
    ] {
        let mut r = Rig::new(action, PolicyMotion::Step);
        r.arm();
        let rep = r.tick(true);
        assert_eq!(rep.decision.map(|d| d.action), Some(action));
        // A few ticks into the step: the slew limit has let some speed through.
        for _ in 0..5 {
            r.tick(false);
        }
        let v = r.vels();
        assert_eq!([v[0].0, v[1].0, v[2].0], [0, 1, 2]);
        let body = r.cl.kinematics().body_from_motor(
            omnidrive_wheel_control::kinematics::MotorVelocities([v[0].1, v[1].1, v[2].1]),
        );
        let speed = body.linear_speed();
        assert!(speed > 0.02, "action {action}: speed {speed}");
        let cos = (body.vx * dir.0 + body.vy * dir.1) / speed;
        assert!(
            cos > 0.999,
            "action {action}: body velocity {body:?} not along {dir:?}"
        );
        // Let the step finish, closed on the fake encoders.
        let mut done = None;
        for i in 0..300 {
            let rep = r.tick(false);
            if rep.motion.step_finished() {
                done = Some((i, rep));
                break;
            }
        }
        let (ticks, rep) = done.expect("step never finished");
        assert!(
            matches!(rep.motion, MotionStatus::StepDone { .. }),
            "{:?}",
            rep.motion
        );
        let p = rep.pose;
        assert!(
            (p.x - 0.1 * dir.0).abs() < 0.003 && (p.y - 0.1 * dir.1).abs() < 0.003,
            "action {action}: pose {p:?}"
        );
        // 0.1 m at <= 0.25 m/s with a 1 m/s² ramp takes at least 0.4 s.
        assert!(ticks >= 40 && ticks < 200, "step took {ticks} ticks");
        assert!(
            r.last_out.iter().any(|f| f.raw_id() == ids::STATUS as u32),
            "status on step finish"
        );
    }
}

#[test]
fn decision_arriving_during_a_step_waits_for_it() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    r.arm();
    r.tick(true);
    let mut finished_at = None;
    for i in 0..200 {
        // A new frame every 5 ticks (20 Hz at 100 Hz control): decisions keep coming.
        let rep = r.tick(i % 5 == 0);
        if rep.motion.step_finished() && finished_at.is_none() {
            finished_at = Some(rep.pose.x);
        }
        if i == 30 {
            // Mid-step the target is still the first 0.1 m.
            let t = r.cl.motion().step_target().expect("stepping");
            assert!((t.0 - 0.1).abs() < 1e-4, "target moved mid-step: {t:?}");
        }
    }
    assert!(finished_at.is_some());
    // The queued decisions went on to a second (and further) step on the 0.1 m grid.
    assert!(r.cl.pose().x > 0.15, "pose {:?}", r.cl.pose());
}

#[test]
fn decision_deadman_zeroes_within_one_tick() {
    let mut r = Rig::new(2, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.arm();
    let mut last_decision_tick = 0;
    for i in 0..40 {
        r.tick(true);
        last_decision_tick = i;
    }
    let v = r.vels();
    assert!(v.iter().any(|(_, x)| x.abs() > 0.1), "driving: {v:?}");
    // Frames stop. decision_timeout = 150 ms = 15 ticks.
    let mut zero_at = None;
    for i in 1..=30u64 {
        r.tick(false);
        let v = r.vels();
        if v.iter().all(|(_, x)| *x == 0.0) {
            zero_at = Some(i);
            break;
        }
    }
    let z = zero_at.expect("never zeroed");
    assert_eq!(
        z, 16,
        "zeroed {z} ticks after the last decision (timeout 15 ticks)"
    );
    assert_eq!(r.cl.counters().decision_deadman_trips, 1);
    let _ = last_decision_tick;
    // A fresh decision resumes driving.
    r.tick(true);
    for _ in 0..5 {
        r.tick(true);
    }
    assert!(r.vels().iter().any(|(_, x)| x.abs() > 0.05));
    // A second stall is a second trip; Fw_Counters reports exactly these trips (and
    // not the supervisor's setpoint backstop, which never fired here).
    for _ in 0..20 {
        r.tick(false);
    }
    let mut reported = None;
    for _ in 0..10 {
        r.tick(false);
        for f in r.last_out.iter() {
            if let Ok(FwMessage::Counters(c)) = firmware::decode::<CanFrame>(f) {
                reported = Some(c.deadman_trips);
            }
        }
    }
    assert_eq!(r.cl.counters().decision_deadman_trips, 2);
    assert_eq!(reported, Some(2));
    assert_eq!(r.cl.supervisor().event_counters().setpoint_deadman_trips, 0);
}

#[test]
fn host_estop_stops_all_wheels_next_tick_and_stays_latched() {
    let mut r = Rig::new(0, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.arm();
    for _ in 0..20 {
        r.tick(true);
    }
    r.push(fw(FwMessage::Estop));
    let rep = r.tick(true);
    assert!(matches!(rep.state, State::EStop(_)));
    let estops = r
        .last_out
        .iter()
        .filter(|f| matches!(cansimple::decode(*f), Ok((_, Message::Estop))))
        .count();
    assert_eq!(estops, 3);
    assert!(set_input_vels(r.last_out.iter()).all(|(_, v)| v == 0.0));
    assert!((0..3).all(|i| r.nodes.axis(i).setpoint == 0.0 && !r.nodes.axis(i).closed_loop()));
    // Arm is refused while latched; policy frames do nothing.
    r.push(fw(FwMessage::Arm));
    for _ in 0..20 {
        assert!(matches!(r.tick(true).state, State::EStop(_)));
    }
    r.push(fw(FwMessage::ClearFault));
    assert_eq!(r.tick(false).state, State::Disarmed);
    r.arm();
}

#[test]
fn heartbeat_loss_stops_everything() {
    let mut r = Rig::new(0, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.arm();
    for _ in 0..10 {
        r.tick(true);
    }
    r.nodes.faults_mut(1).silent = true;
    let mut faulted = None;
    for i in 0..60 {
        let rep = r.tick(true);
        if matches!(rep.state, State::Fault(_)) {
            faulted = Some(i);
            break;
        }
    }
    let i = faulted.expect("no fault");
    // Last heartbeat at most one period before; loss > 3 periods = 300 ms = 30 ticks.
    assert!((20..=31).contains(&i), "fault after {i} ticks");
    assert!(set_input_vels(r.last_out.iter()).all(|(_, v)| v == 0.0));
}

#[test]
fn teleop_commands_only_in_teleop_mode() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    r.arm();
    let vel = FwMessage::TeleopVelocity(TeleopVelocity {
        vx_mm_s: 0,
        vy_mm_s: 150,
        omega_mrad_s: 0,
    });
    r.push(fw(vel));
    r.tick(false);
    assert_eq!(r.cl.counters().teleop_ignored, 1);
    r.push(fw(FwMessage::SetMode(Mode::Teleop)));
    r.tick(true);
    assert_eq!(r.cl.mode(), Mode::Teleop);
    let calls = r.cl.policy().calls;
    for _ in 0..20 {
        r.push(fw(vel));
        r.tick(true);
    }
    assert_eq!(r.cl.policy().calls, calls, "policy not run in teleop");
    let v = r.vels();
    let body =
        r.cl.kinematics()
            .body_from_motor(omnidrive_wheel_control::kinematics::MotorVelocities([
                v[0].1, v[1].1, v[2].1,
            ]));
    assert!(
        (body.vy - 0.15).abs() < 0.01 && body.vx.abs() < 0.01,
        "{body:?}"
    );
}

#[test]
fn telemetry_at_the_status_rate() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    let mut status = 0;
    let mut info = 0;
    for _ in 0..100 {
        r.tick(false);
        status += r
            .last_out
            .iter()
            .filter(|f| f.raw_id() == ids::STATUS as u32)
            .count();
        info += r
            .last_out
            .iter()
            .filter(|f| f.raw_id() == ids::MODEL_INFO as u32)
            .count();
    }
    // 1 s at a 100 ms period.
    assert_eq!(status, 10);
    assert_eq!(info, 1);
}

#[test]
fn policy_errors_are_counted_and_drive_nothing() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    r.cl.policy_mut().fail = true;
    r.arm();
    for _ in 0..30 {
        r.tick(true);
    }
    assert_eq!(r.cl.counters().policy_errors, 30);
    assert!(set_input_vels(r.last_out.iter()).all(|(_, v)| v == 0.0));
}

#[test]
fn shutdown_writes_zero_and_idle_for_every_wheel() {
    let mut r = Rig::new(0, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.arm();
    for _ in 0..10 {
        r.tick(true);
    }
    let mut out = OutFrames::new();
    assert_eq!(r.cl.shutdown(at(r.now), &mut out), 6);
    let msgs: [_; 6] =
        core::array::from_fn(|i| cansimple::decode(out.iter().nth(i).unwrap()).unwrap());
    for (i, (node, m)) in msgs.iter().enumerate() {
        assert_eq!(node.get() as usize, i % 3);
        if i < 3 {
            assert_eq!(
                *m,
                Message::SetInputVel {
                    vel: 0.0,
                    torque_ff: 0.0
                }
            );
        } else {
            assert_eq!(*m, Message::SetAxisState(cansimple::AxisState::IDLE));
        }
    }
    assert_eq!(r.cl.supervisor().state(), State::Disarmed);
}

#[test]
fn bad_config_is_refused() {
    let mut c = config(PolicyMotion::Step);
    c.decision_timeout_us = 0;
    assert_eq!(
        ControlLoop::new(
            Scripted {
                action: 0,
                calls: 0,
                fail: false
            },
            c
        )
        .err(),
        Some(ControlError::BadTiming("decision_timeout_us"))
    );
    let mut c = config(PolicyMotion::Velocity {
        speed_mps: f32::NAN,
    });
    c.decision_timeout_us = 1;
    assert!(
        ControlLoop::new(
            Scripted {
                action: 0,
                calls: 0,
                fail: false
            },
            c
        )
        .is_err()
    );
    let mut c = config(PolicyMotion::Step);
    c.geometry.wheels[1].node_id = c.geometry.wheels[0].node_id;
    assert!(matches!(
        ControlLoop::new(
            Scripted {
                action: 0,
                calls: 0,
                fail: false
            },
            c
        ),
        Err(ControlError::Geometry(_))
    ));
}

#[test]
fn model_policy_needs_a_big_enough_arena() {
    use crate::format::write::encode_blob;
    use crate::format::*;
    let input = TensorRef {
        offset: 0,
        shape: Shape { h: 1, w: 1, c: 3 },
    };
    let logits = TensorRef {
        offset: 3,
        shape: Shape { h: 1, w: 1, c: 4 },
    };
    let mut header = Header::new(
        "t",
        InputSpec::rgb(1, 1, Normalisation::Unit),
        input,
        logits,
    );
    header
        .ops
        .push(Op {
            kind: OpKind::Dense(Dense {
                weights: WeightRef { offset: 0, len: 12 },
                bias: Some(WeightRef { offset: 12, len: 4 }),
                relu: false,
            }),
            input,
            output: logits,
        })
        .unwrap();
    for a in ["+x", "-x", "+y", "-y"] {
        header.actions.push(a).unwrap();
    }
    header.arena_len = 7;
    // logit k = R·[k==0] + G·[k==1] + B·[k==2] + 0.5·[k==3]
    let mut w = [0.0f32; 16];
    w[0] = 1.0;
    w[3 + 1] = 1.0;
    w[6 + 2] = 1.0;
    w[15] = 0.5;
    let blob = encode_blob(&header, &w).unwrap();
    let model = crate::Model::load(&blob).unwrap();
    let mut small = [0.0f32; 6];
    assert!(matches!(
        ArenaPolicy::new(model.clone(), &mut small),
        Err(crate::RunError::ArenaTooSmall { needed: 7, got: 6 })
    ));
    let mut arena = [0.0f32; 7];
    let mut p = ArenaPolicy::new(model, &mut arena).unwrap();
    let green = [0u8, 255, 0, 0, 255, 0];
    let d = p
        .decide(&EveryRead(core::cell::Cell::new(0)), &CameraFrame {
            rgb: &green,
            width: 2,
            height: 1,
            sequence: 1,
            timestamp_us: 0,
        })
        .unwrap();
    assert_eq!(d.action, 1);
    assert_eq!(d.inference_us, 250, "timed on the clock it was given: one read before, one after");
    // softmax([0, 1, 0, 0.5]): p1 = e / (2 + e + e^0.5) = 0.4269
    assert!((d.probs.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    assert!((d.probs[1] - 0.4269).abs() < 1e-3, "{:?}", d.probs);
}

/// A clock that moves 250 µs every time it is read.
struct EveryRead(core::cell::Cell<u64>);

impl Clock for EveryRead {
    fn now(&self) -> Instant {
        self.0.set(self.0.get() + 250);
        at(self.0.get())
    }
}

#[test]
fn a_frame_between_ticks_drives_the_wheels_in_the_same_call() {
    let mut r = Rig::new(2, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.arm();
    for _ in 0..3 {
        r.tick(false);
    }
    assert!(r.vels().iter().all(|(_, x)| *x == 0.0), "no decision yet");
    let rep = r.camera_now(4_000);
    assert_eq!(rep.decision.map(|d| d.action), Some(2));
    // Three Set_Input_Vel along +y (the slew limit lets 4 ms worth through) and the probs.
    let v = r.vels();
    assert_eq!([v[0].0, v[1].0, v[2].0], [0, 1, 2]);
    let body = r.cl.kinematics().body_from_motor(
        omnidrive_wheel_control::kinematics::MotorVelocities([v[0].1, v[1].1, v[2].1]),
    );
    assert!(body.linear_speed() > 0.0, "{body:?}");
    assert!(body.vy / body.linear_speed() > 0.999, "{body:?}");
    assert_eq!(r.probs_sent(), 1);
    assert_eq!((rep.frames_out, rep.frames_dropped), (4, 0));
    // The next tick keeps driving on that decision and sends no second probs frame.
    r.tick(false);
    assert!(r.vels().iter().any(|(_, x)| x.abs() > 0.0));
    assert_eq!(r.probs_sent(), 0);
    assert_eq!(r.cl.counters().decisions, 1);
}

#[test]
fn a_frame_between_ticks_during_a_step_only_queues_its_decision() {
    let mut r = Rig::new(0, PolicyMotion::Step);
    r.arm();
    r.tick(true);
    for _ in 0..10 {
        r.tick(false);
    }
    let target = r.cl.motion().step_target().expect("stepping");
    let rep = r.camera_now(5_000);
    assert!(rep.decision.is_some());
    assert_eq!(set_input_vels(r.last_out.iter()).count(), 0, "the step is not interrupted");
    assert_eq!(r.probs_sent(), 1);
    assert_eq!(r.cl.motion().step_target(), Some(target));
    // The queued decision becomes the next step once this one finishes.
    for _ in 0..200 {
        r.tick(false);
    }
    assert!(r.cl.pose().x > 0.15, "pose {:?}", r.cl.pose());
}

#[test]
fn a_frame_between_ticks_is_skipped_unless_running_in_auto() {
    let mut r = Rig::new(0, PolicyMotion::Velocity { speed_mps: 0.2 });
    r.tick(false);
    let rep = r.camera_now(2_000);
    assert_eq!((rep.decision, rep.frames_out), (None, 0));
    assert_eq!(r.cl.counters().frames_skipped, 1);
    assert_eq!(r.cl.policy().calls, 0);
}
