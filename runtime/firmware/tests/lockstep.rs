//! The real firmware loop in lockstep virtual time on an in-process bus: arming,
//! policy → three Set_Input_Vel frames in the commanded direction, determinism, comms
//! faults from bus-off and write errors.

mod common;

use common::set_input_vels;
use common::{CAM, Rig, colour_model, solid};
use omnidrive_firmware::transport::BusError;
use omnidrive_wheel_control::bus_fault::BusFaultKind;
use omnidrive_wheel_control::kinematics::MotorVelocities;
use omnidrive_wheel_control::supervisor::{Fault, State};

fn three_vels(out: &[omnidrive_wheel_control::protocol::CanFrame]) -> [f32; 3] {
    let v: Vec<(u8, f32)> = set_input_vels(out.iter()).collect();
    assert_eq!(v.len(), 3, "three Set_Input_Vel per tick, got {v:?}");
    assert_eq!([v[0].0, v[1].0, v[2].0], [0, 1, 2]);
    [v[0].1, v[1].1, v[2].1]
}

#[test]
fn camera_colour_drives_the_robot_in_the_action_direction() {
    let blob = colour_model();
    for (rgb, dir) in [
        ([255, 0, 0], (1.0f32, 0.0f32)),
        ([0, 255, 0], (-1.0, 0.0)),
        ([0, 0, 255], (0.0, 1.0)),
        ([0, 0, 0], (0.0, -1.0)),
    ] {
        let mut rig = Rig::new(&blob, "step");
        // Nothing before arm, even with frames.
        let px = solid(CAM.0 as usize, CAM.1 as usize, rgb);
        for _ in 0..10 {
            rig.step(Some(&px));
            assert_eq!(set_input_vels(rig.out.iter()).count(), 0);
        }
        rig.arm();
        let rep = rig.step(Some(&px));
        assert!(rep.decision.is_some(), "frame ran the model");
        for _ in 0..8 {
            rig.step(None);
        }
        let v = three_vels(&rig.out);
        let body = rig
            .runner
            .control
            .kinematics()
            .body_from_motor(MotorVelocities(v));
        let s = body.linear_speed();
        assert!(
            s > 0.02 && (body.vx * dir.0 + body.vy * dir.1) / s > 0.999,
            "{rgb:?}: {body:?}"
        );
        // The step lands 0.1 m away, closed on the fake encoders.
        let mut landed = false;
        for _ in 0..200 {
            let r = rig.step(None);
            if r.motion.step_finished() {
                assert!(
                    (r.pose.x - 0.1 * dir.0).abs() < 0.003
                        && (r.pose.y - 0.1 * dir.1).abs() < 0.003,
                    "{:?}",
                    r.pose
                );
                landed = true;
                break;
            }
        }
        assert!(landed);
        assert_eq!(rig.runner.stats().sync_gaps, 0);
    }
}

#[test]
fn lockstep_runs_are_bit_for_bit_repeatable() {
    let blob = colour_model();
    let run = || {
        let mut rig = Rig::new(&blob, "velocity");
        rig.arm();
        let mut log = Vec::new();
        for i in 0..150u32 {
            let colour = match (i / 30) % 3 {
                0 => [255, 0, 0],
                1 => [0, 0, 255],
                _ => [0, 255, 0],
            };
            let px = solid(CAM.0 as usize, CAM.1 as usize, colour);
            rig.step((i % 5 == 0).then_some(&px[..]));
            log.extend(rig.out.iter().map(|f| f.to_string()));
        }
        log
    };
    let a = run();
    let b = run();
    assert!(a.len() > 450, "{} frames", a.len());
    // Compare without dumping thousands of frames on failure.
    let first_diff = a.iter().zip(b.iter()).position(|(x, y)| x != y);
    assert_eq!(
        (a.len(), first_diff),
        (b.len(), None),
        "runs differ at frame {first_diff:?}"
    );
}

/// An armed rig driving on `px` (velocity motion), 20 ticks in: the wheels are turning.
fn driving_rig<'m>(blob: &'m [u8], px: &[u8]) -> Rig<'m> {
    let mut rig = Rig::new(blob, "velocity");
    rig.arm();
    for _ in 0..20 {
        rig.step(Some(px));
    }
    assert!(three_vels(&rig.out).iter().any(|v| v.abs() > 0.1));
    rig
}

#[test]
fn bus_off_and_write_errors_latch_a_comms_fault_and_stop() {
    let blob = colour_model();
    let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    let mut rig = driving_rig(&blob, &px);
    rig.bus.inject_bus_error(BusError::BusOff);
    let r = rig.step(Some(&px));
    assert_eq!(r.state, State::Fault(Fault::Comms(BusFaultKind::BusOff)));
    assert!(set_input_vels(rig.out.iter()).all(|(_, v)| v == 0.0));
    assert!((0..3).all(|i| rig.nodes.axis(i).setpoint == 0.0 && !rig.nodes.axis(i).closed_loop()));
    assert_eq!(rig.runner.stats().bus_errors, 1);

    let mut rig = Rig::new(&blob, "velocity");
    rig.arm();
    rig.step(Some(&px));
    rig.runner.transport_mut().set_tx_fault(true);
    rig.step(Some(&px));
    rig.runner.transport_mut().set_tx_fault(false);
    assert!(rig.runner.stats().tx_errors > 0);
    assert_write_fault_stops(&mut rig, &px);
}

/// The runner acts on an error frame's `kind()`: warnings and restarts are counted and
/// leave it driving; no-ack is a write fault.
#[test]
fn error_frames_latch_by_their_kind() {
    let blob = colour_model();
    let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    let mut rig = driving_rig(&blob, &px);
    for e in [
        BusError::Controller(0x10),
        BusError::Other(0x8),
        BusError::Restarted,
    ] {
        rig.bus.inject_bus_error(e);
        let r = rig.step(Some(&px));
        assert_eq!(r.state, State::Running, "{e:?}");
    }
    assert_eq!(rig.runner.stats().bus_errors, 3);
    rig.bus.inject_bus_error(BusError::NoAck);
    assert_write_fault_stops(&mut rig, &px);
}

#[test]
fn a_failing_receive_latches_a_comms_read_fault_and_stops() {
    let blob = colour_model();
    let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    let mut rig = driving_rig(&blob, &px);
    // While reads fail no sync arrives, so the runner waits (it must not spin or drive);
    // another thread ends that wait. The state is what is checked, not how long it took.
    rig.runner.transport_mut().set_rx_fault(true);
    let stop = std::sync::atomic::AtomicBool::new(false);
    let (runner, stop_ref) = (&mut rig.runner, &stop);
    let r = std::thread::scope(|s| {
        s.spawn(|| {
            std::thread::sleep(std::time::Duration::from_millis(50));
            stop_ref.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        runner.step(stop_ref)
    });
    assert!(r.is_none(), "no sync, no tick: {r:?}");
    assert_eq!(
        rig.runner.control.supervisor().state(),
        State::Fault(Fault::Comms(BusFaultKind::ReadFailed)),
        "a receive failure is a read fault, not a write fault"
    );
    rig.runner.transport_mut().set_rx_fault(false);
    assert!(rig.runner.stats().rx_errors > 0);
    let r = rig.step(Some(&px));
    assert_eq!(r.state, State::Fault(Fault::Comms(BusFaultKind::ReadFailed)));
    assert!(set_input_vels(rig.out.iter()).all(|(_, v)| v == 0.0));
}

#[test]
fn arming_configures_the_virtual_odrive_watchdogs_over_sdo() {
    let blob = colour_model();
    let mut rig = Rig::new(&blob, "velocity");
    assert!((0..3).all(|i| rig.nodes.axis(i).watchdog_us().is_none()), "factory default: off");
    rig.arm();
    assert!(rig.runner.control.supervisor().watchdog_verified());
    assert!((0..3).all(|i| rig.nodes.axis(i).watchdog_us() == Some(200_000)));
}

#[test]
fn a_stalled_firmware_is_stopped_by_the_watchdogs_it_configured() {
    let blob = colour_model();
    let mut rig = Rig::new(&blob, "velocity");
    let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    rig.arm();
    for _ in 0..30 {
        rig.step(Some(&px));
    }
    assert!(three_vels(&rig.out).iter().any(|v| v.abs() > 0.1), "driving");
    // The firmware stops (hung, SIGSTOP): the nodes keep advancing in virtual time.
    let last = rig.now;
    let mut idle_at = None;
    for _ in 0..40 {
        rig.now += common::TICK_US;
        rig.nodes.advance(rig.now, &mut |_| {});
        if idle_at.is_none() && (0..3).all(|i| !rig.nodes.axis(i).closed_loop()) {
            idle_at = Some(rig.now - last);
        }
    }
    let t = idle_at.expect("every axis idled itself");
    assert!(t > 200_000 && t <= 210_000, "{t} µs after the last setpoint");
    assert!((0..3).all(|i| rig.nodes.axis(i).error & omnidrive_wheel_control::cansimple::AXIS_ERROR_WATCHDOG_TIMER_EXPIRED != 0));
}

mod lockstep_guard {
    use super::*;
    use omnidrive_firmware::clock::LockstepGuard;
    use omnidrive_wheel_control::protocol::firmware::{FwMessage, TimeSync};
    use omnidrive_wheel_control::supervisor::ClockFault;

    fn driving_rig(blob: &[u8]) -> Rig<'_> {
        let mut rig = Rig::new(blob, "velocity");
        let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
        rig.arm();
        for _ in 0..20 {
            rig.step(Some(&px));
        }
        assert!(three_vels(&rig.out).iter().any(|v| v.abs() > 0.1));
        rig
    }

    #[test]
    fn a_sync_far_ahead_is_a_fault_and_stops() {
        let blob = colour_model();
        let mut rig = driving_rig(&blob);
        let before = rig.now;
        rig.now += 5_000_000; // 5 s ahead of a 1 s bound
        rig.tick = rig.tick.wrapping_add(1);
        rig.send(FwMessage::TimeSync(TimeSync { time_us: rig.now, tick: rig.tick }));
        let r = rig.runner.step(&rig.stop).unwrap();
        assert_eq!(
            r.state,
            State::Fault(Fault::Clock(ClockFault::SyncJump { from_us: before, to_us: before + 5_000_000 }))
        );
        assert!(set_input_vels(r_frames(&mut rig).iter()).all(|(_, v)| v == 0.0));
        assert_eq!(rig.runner.stats().sync_faults, 1);
    }

    #[test]
    fn syncs_that_repeat_one_time_are_a_fault() {
        let blob = colour_model();
        let mut rig = driving_rig(&blob);
        let mut last = None;
        for _ in 0..3 {
            rig.tick = rig.tick.wrapping_add(1);
            rig.send(FwMessage::TimeSync(TimeSync { time_us: rig.now, tick: rig.tick }));
            last = Some(rig.runner.step(&rig.stop).unwrap().state);
        }
        // The last normal step's sync was the first at this time; two repeats make three.
        assert!(matches!(last, Some(State::Fault(Fault::Clock(ClockFault::SyncStalled { repeats: 3, .. })))), "{last:?}");
    }

    #[test]
    fn a_lost_sync_source_latches_and_keeps_ticking_on_the_wall_clock() {
        let blob = colour_model();
        // Taken before the rig, whose arming sends the last sync: the silence the runner
        // measures starts after t0, so at least 50 ms of wall time pass before SyncLost,
        // however long the set-up takes (a lower bound only; emulation makes it longer).
        let t0 = std::time::Instant::now();
        let mut rig = driving_rig(&blob);
        rig.runner.set_lockstep_guard(LockstepGuard { sync_timeout_us: Some(50_000), ..LockstepGuard::default() });
        // No sync at all: after 50 ms of wall-clock silence the loop ticks by itself.
        let r = rig.runner.step(&rig.stop).unwrap();
        assert!(t0.elapsed() >= std::time::Duration::from_millis(50));
        assert!(matches!(r.state, State::Fault(Fault::Clock(ClockFault::SyncLost { silent_us })) if silent_us > 50_000));
        let out = r_frames(&mut rig);
        assert!(set_input_vels(out.iter()).all(|(_, v)| v == 0.0) && set_input_vels(out.iter()).count() == 3);
        // And again every control period, still without syncs (stop repeats, telemetry).
        rig.runner.step(&rig.stop).unwrap();
        assert_eq!(rig.runner.stats().sync_losses, 1);
        assert_eq!(rig.runner.stats().sync_lost_ticks, 2);
    }

    fn r_frames(rig: &mut Rig<'_>) -> Vec<omnidrive_wheel_control::protocol::CanFrame> {
        let mut evs = Vec::new();
        rig.sim.drain_into(&mut evs);
        evs.into_iter()
            .filter_map(|e| match e {
                omnidrive_firmware::transport::RxEvent::Frame(f) => Some(f),
                _ => None,
            })
            .collect()
    }
}

/// The next tick latches Fault(Comms(WriteFailed)) and commands zero on every wheel.
fn assert_write_fault_stops(rig: &mut Rig<'_>, px: &[u8]) {
    let r = rig.step(Some(px));
    assert_eq!(r.state, State::Fault(Fault::Comms(BusFaultKind::WriteFailed)));
    assert!(set_input_vels(rig.out.iter()).all(|(_, v)| v == 0.0));
}
