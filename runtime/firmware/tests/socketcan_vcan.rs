//! SocketCAN on a real `vcan0`. The host kernel here has no CAN, so these tests are
//! `#[ignore]`d in a plain `cargo test` (reported as ignored, never as a silent pass) and
//! run by `scripts/test.d/65-firmware-vcan.sh` inside the QEMU VM with `--ignored`
//! (`tests/vm/run-in-vm TEST_BINARY --ignored`); there, no AF_CAN or no vcan0 is a failure.

mod common;
mod firmware_bin;

use std::process::Stdio;
use std::time::{Duration, Instant};

use embedded_can::{ExtendedId, Frame, StandardId};
use omnidrive_firmware::transport::socketcan::{SocketCanTransport, af_can_supported};
use omnidrive_firmware::transport::{RxEvent, Transport};
use omnidrive_wheel_control::cansimple::{self, Message, NodeId};
use omnidrive_wheel_control::protocol::CanFrame;

fn open_pair() -> (SocketCanTransport, SocketCanTransport) {
    assert!(af_can_supported(), "no AF_CAN on this kernel: run inside tests/vm/run-in-vm (scripts/test.d/65-firmware-vcan.sh)");
    let a = SocketCanTransport::open("vcan0", true).unwrap_or_else(|e| panic!("vcan0: {e} (tests/vm/run-in-vm brings it up)"));
    let b = SocketCanTransport::open("vcan0", false).expect("second socket on vcan0");
    (a, b)
}

fn recv_frame(t: &mut SocketCanTransport, within: Duration) -> Option<CanFrame> {
    let end = Instant::now() + within;
    while Instant::now() < end {
        if let Some(RxEvent::Frame(f)) = t.recv(Duration::from_millis(10)).unwrap() {
            return Some(f);
        }
    }
    None
}

#[test]
#[ignore = "needs SocketCAN vcan0: scripts/test.d/65-firmware-vcan.sh runs it in the VM"]
fn frames_cross_vcan0_and_the_kernel_filter_drops_foreign_ids() {
    let (mut fw, mut other) = open_pair();
    println!("vcan0 open: AF_CAN supported");
    // Firmware → bus: the DESIGN.md test vector.
    let f: CanFrame = cansimple::encode(
        NodeId::new(1).unwrap(),
        &Message::SetInputVel {
            vel: -2.5,
            torque_ff: 0.25,
        },
    )
    .unwrap();
    fw.send(&f).unwrap();
    let got = recv_frame(&mut other, Duration::from_secs(2)).expect("frame on vcan0");
    assert_eq!(got.to_string(), "02D#000020C00000803E");
    // Bus → firmware: a heartbeat passes the filter; foreign and extended ids do not.
    other
        .send(&CanFrame::new(StandardId::new(0x300).unwrap(), &[1]).unwrap())
        .unwrap();
    other
        .send(&CanFrame::new(ExtendedId::new(0x041).unwrap(), &[2]).unwrap())
        .unwrap();
    let hb = CanFrame::parse_candump("041#0000000008000000").unwrap();
    other.send(&hb).unwrap();
    let got = recv_frame(&mut fw, Duration::from_secs(2)).expect("heartbeat");
    assert_eq!(
        got, hb,
        "foreign 0x300 and extended 0x041 must be filtered out"
    );
    // A remote request round-trips as RTR.
    other
        .send(&CanFrame::new_remote(StandardId::new(0x029).unwrap(), 8).unwrap())
        .unwrap();
    let got = recv_frame(&mut fw, Duration::from_secs(2)).expect("rtr");
    assert!(got.is_remote_frame() && got.dlc() == 8);
    // recv honours its timeout: it blocks, then returns None. Loose bounds on purpose: in
    // an emulated guest the kernel's socket timer and CLOCK_MONOTONIC disagree by several
    // ms (measured: 42.4 ms for a 50 ms timeout under load), and a loaded host only makes
    // the wait longer; the test is that it neither returns at once nor blocks for good.
    let t0 = Instant::now();
    assert!(fw.recv(Duration::from_millis(50)).unwrap().is_none());
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(25) && waited < Duration::from_secs(30),
        "{waited:?}"
    );
}

#[test]
#[ignore = "needs SocketCAN vcan0: scripts/test.d/65-firmware-vcan.sh runs it in the VM"]
fn firmware_binary_on_vcan0_reports_and_stops_on_sigterm() {
    let (_unused, mut bus) = open_pair();
    let d = common::tmpdir("vcan-bin");
    let cfg = common::write_setup(&d, "vcan0", "monotonic");
    let mut child = firmware_bin::command()
        .args(["--config", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    // Fw_Status (0x110) shows the loop is up.
    let t0 = Instant::now();
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no Fw_Status on vcan0"
        );
        if let Some(f) = recv_frame(&mut bus, Duration::from_millis(100))
            && f.raw_id() == 0x110
        {
            break;
        }
    }
    println!("firmware up on vcan0 after {:?}", t0.elapsed());
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let mut seen = Vec::new();
    let t1 = Instant::now();
    while t1.elapsed() < Duration::from_secs(10) {
        if let Some(f) = recv_frame(&mut bus, Duration::from_millis(50)) {
            seen.push(f.to_string());
        }
        if child.try_wait().unwrap().is_some() {
            // vcan delivers on send: everything the firmware sent before it exited is queued
            // on our socket already, however far behind this reader runs (a loaded VM once
            // stopped reading three frames short of the IDLE requests). Drain it.
            loop {
                match bus.recv(Duration::from_millis(50)).unwrap() {
                    Some(RxEvent::Frame(f)) => seen.push(f.to_string()),
                    Some(_) => {}
                    None => break, // the queue is empty
                }
            }
            break;
        }
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let tail: Vec<&str> = seen
        .iter()
        .rev()
        .take(6)
        .rev()
        .map(|s| s.as_str())
        .collect();
    assert_eq!(
        tail,
        [
            "00D#0000000000000000",
            "02D#0000000000000000",
            "04D#0000000000000000",
            "007#0100000000000000",
            "027#0100000000000000",
            "047#0100000000000000",
        ],
        "{seen:?}"
    );
    println!(
        "SIGTERM -> exit 0 with zero setpoints + IDLE seen on vcan0 after {:?}",
        t1.elapsed()
    );
}
