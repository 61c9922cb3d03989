//! The binary: SIGTERM → zero setpoints, axes IDLE, exit 0 (observed through the
//! `--can-log` candump log); clear errors for bad configs and missing SocketCAN.

mod common;
mod firmware_bin;

use std::process::Stdio;
use std::time::{Duration, Instant};

fn wait_exit(child: &mut std::process::Child, limit: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(
            t0.elapsed() < limit,
            "firmware did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn sigterm_zeroes_idles_and_exits_0() {
    let d = common::tmpdir("sigterm");
    let cfg = common::write_setup(&d, "fake", "monotonic");
    let log = d.join("can.log");
    let mut child = firmware_bin::command()
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--can-log",
            log.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the loop runs: telemetry (Fw_Status 0x110) shows up in the log.
    let t0 = Instant::now();
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains(" 110#")
    {
        assert!(t0.elapsed() < Duration::from_secs(20), "firmware never ran");
        assert!(child.try_wait().unwrap().is_none(), "firmware exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert_eq!(status.code(), Some(0), "exit status {status:?}");
    let text = std::fs::read_to_string(&log).unwrap();
    let tail: Vec<&str> = text
        .lines()
        .rev()
        .take(6)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    let frames: Vec<&str> = tail.iter().map(|l| l.rsplit(' ').next().unwrap()).collect();
    assert_eq!(
        frames,
        [
            "00D#0000000000000000",
            "02D#0000000000000000",
            "04D#0000000000000000",
            "007#0100000000000000",
            "027#0100000000000000",
            "047#0100000000000000",
        ],
        "log tail: {tail:?}"
    );
    // Lines are candump -L: "(secs.micros) iface ID#DATA".
    assert!(
        tail[0].starts_with('(') && tail[0].contains(") fake "),
        "{}",
        tail[0]
    );
}

#[test]
fn socketcan_without_af_can_is_a_clear_error() {
    if omnidrive_firmware::transport::socketcan::af_can_supported() {
        // the no-CAN error cannot be produced on a kernel with CAN (the VM suites run the
        // binary on vcan0 there)
        eprintln!("NOT RUN: this kernel has AF_CAN, so the missing-AF_CAN error cannot be checked");
        return;
    }
    let d = common::tmpdir("nocan");
    let cfg = common::write_setup(&d, "vcan0", "lockstep");
    let out = firmware_bin::command()
        .args(["--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("AF_CAN not supported by this kernel: run inside tests/vm/run-in-vm"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_config_and_check_mode() {
    let d = common::tmpdir("badcfg");
    let cfg = common::write_setup(&d, "fake", "lockstep");
    let out = firmware_bin::command()
        .args(["--config", cfg.to_str().unwrap(), "--check"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("config ok; model"));
    let text =
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replacen("deadman_ms = 150", "deadman_ms = 0", 1);
    std::fs::write(&cfg, text).unwrap();
    let out = firmware_bin::command()
        .args(["--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("supervisor.deadman_ms") && err.contains("firmware.toml"),
        "{err}"
    );
    let out = firmware_bin::command().arg("--help").output().unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("Examples:"));
}
