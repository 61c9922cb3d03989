//! The real firmware loop in lockstep virtual time on an in-process bus: arming,
//! policy → three Set_Input_Vel frames in the commanded direction, determinism, comms
//! faults from bus-off and write errors.

mod common;

use common::fake_nodes::set_input_vels;
use common::{CAM, Rig, colour_model, solid};
use omnidrive_firmware::transport::BusError;
use omnidrive_wheel_control::kinematics::MotorVelocities;
use omnidrive_wheel_control::supervisor::{Fault, State, TxError};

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

#[test]
fn bus_off_and_write_errors_latch_a_comms_fault_and_stop() {
    let blob = colour_model();
    let px = solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]);
    let mut rig = Rig::new(&blob, "velocity");
    rig.arm();
    for _ in 0..20 {
        rig.step(Some(&px));
    }
    assert!(three_vels(&rig.out).iter().any(|v| v.abs() > 0.1));
    rig.bus.inject_bus_error(BusError::BusOff);
    let r = rig.step(Some(&px));
    assert_eq!(r.state, State::Fault(Fault::Comms(TxError::BusOff)));
    assert!(set_input_vels(rig.out.iter()).all(|(_, v)| v == 0.0));
    assert_eq!(rig.nodes.velocities(), [0.0; 3]);
    assert_eq!(rig.runner.stats().bus_errors, 1);

    let mut rig = Rig::new(&blob, "velocity");
    rig.arm();
    rig.step(Some(&px));
    rig.runner.transport_mut().set_tx_fault(true);
    rig.step(Some(&px));
    rig.runner.transport_mut().set_tx_fault(false);
    assert!(rig.runner.stats().tx_errors > 0);
    let r = rig.step(Some(&px));
    assert_eq!(r.state, State::Fault(Fault::Comms(TxError::WriteFailed)));
    assert!(set_input_vels(rig.out.iter()).all(|(_, v)| v == 0.0));
}
