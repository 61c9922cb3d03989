//! `omnidrive replay` on a recording made here: the real firmware runner (ControlLoop +
//! ModelPolicy) in lockstep on an in-process bus against fake ODrive axes, its traffic
//! logged by the firmware's own `LoggingTransport` and its camera frames by
//! `RecordingWriter`. The replay must reproduce every firmware frame bit for bit; one
//! mutated byte must be reported as the first mismatch.

mod common;

use common::omnidrive;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_header::{FrameHeader, PixelFormat};
use omnidrive_firmware::frame_source::FrameMeta;
use omnidrive_firmware::frame_source::replay::RecordingWriter;
use omnidrive_firmware::frame_source::shared::shared_frames;
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::InProcessBus;
use omnidrive_firmware::transport::log::LoggingTransport;
use omnidrive_firmware::transport::{RxEvent, Transport};
use omnidrive_wheel_control::cansimple::{self, Message};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, TimeSync};

use common::VirtualAxes;

const CAM: (u16, u16) = (32, 24);
const TICK_US: u64 = 10_000;

/// Runs 240 lockstep ticks (arm, then a new camera colour every 20 ticks so the policy
/// steps the robot around) and a SIGTERM-style shutdown; writes `run.log`, `frames/`.
fn make_recording(dir: &Path, cfg_path: &Path, blob: &[u8]) -> usize {
    let cfg = Config::load(cfg_path).expect("config");
    let control = common::fw::model_loop(blob, &cfg, CAM);
    let bus = InProcessBus::new(512);
    let log = std::fs::File::create(dir.join("run.log")).unwrap();
    let fw = LoggingTransport::new(bus.endpoint(), log, "vcan0");
    let mut sim = bus.endpoint();
    let (camera, source) = shared_frames(CAM.0, CAM.1);
    let mut runner = Runner::new(
        control,
        fw,
        source,
        ClockMode::Lockstep,
        TICK_US,
        CAM.0,
        CAM.1,
    );
    let mut nodes = VirtualAxes::ideal(cfg.robot.node_ids()).unwrap();
    let mut rec = RecordingWriter::create(&dir.join("frames")).unwrap();
    let stop = AtomicBool::new(false);
    let colours = [[255, 0, 0], [0, 0, 255], [0, 255, 0], [0, 0, 0]];
    let mut rx = Vec::with_capacity(512);
    let mut moving = 0usize;
    let mut seq = 0u64;
    for k in 1..=240u64 {
        let now = k * TICK_US;
        nodes.advance(now, &mut |f| {
            sim.send(&f).unwrap();
        });
        if k == 3 {
            let f: CanFrame = firmware::encode(&FwMessage::Arm).unwrap();
            sim.send(&f).unwrap();
        }
        if k >= 20 && k % 20 == 0 {
            seq += 1;
            let c = colours[(k / 20) as usize % colours.len()];
            let px: Vec<u8> = (0..CAM.0 as usize * CAM.1 as usize)
                .flat_map(|_| c)
                .collect();
            let meta = FrameMeta {
                width: CAM.0,
                height: CAM.1,
                sequence: seq,
                timestamp_us: now,
            };
            camera.publish(meta, &px).unwrap();
            let h = FrameHeader {
                width: CAM.0,
                height: CAM.1,
                pixel_format: PixelFormat::Rgb8,
                sequence: seq,
                timestamp_us: now,
            };
            rec.write(&h, &px).unwrap();
        }
        let sync: CanFrame = firmware::encode(&FwMessage::TimeSync(TimeSync {
            time_us: now,
            tick: k as u16,
        }))
        .unwrap();
        sim.send(&sync).unwrap();
        runner.step(&stop).expect("tick");
        rx.clear();
        sim.drain_into(&mut rx);
        for ev in &rx {
            if let RxEvent::Frame(f) = ev {
                nodes.receive(now, f, &mut |a| sim.send(&a).unwrap());
                if let Ok((_, Message::SetInputVel { vel, .. })) = cansimple::decode(f)
                    && vel.abs() > 1e-3
                {
                    moving += 1;
                }
            }
        }
    }
    runner.shutdown();
    runner.transport_mut().flush().unwrap();
    moving
}


#[test]
fn replay_is_bit_identical_and_reports_the_first_mutated_byte() {
    let dir = common::tmpdir("replay");
    let blob = common::colour_model();
    std::fs::write(dir.join("model.odm"), &blob).unwrap();
    let cfg = common::write_config(&dir, CAM.0, CAM.1);
    let moving = make_recording(&dir, &cfg, &blob);
    assert!(
        moving > 30,
        "the recorded robot must move ({moving} non-zero setpoints)"
    );
    let log = dir.join("run.log");
    let (l, f, m, c) = (
        log.to_str().unwrap(),
        dir.join("frames"),
        dir.join("model.odm"),
        cfg.to_str().unwrap(),
    );
    let out = omnidrive(&[
        "replay",
        "--log",
        l,
        "--frames",
        f.to_str().unwrap(),
        "--model",
        m.to_str().unwrap(),
        "--config",
        c,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("replayed 240 ticks"), "{stdout}");
    assert!(stdout.contains("(incl. shutdown)"), "{stdout}");
    let n: usize = stdout
        .split("bit-identical: all ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("frame count");
    // At least three setpoints per running tick.
    assert!(n > 3 * 200, "{n} frames compared");

    // Without the camera frames the policy never decides: the output must differ.
    let out = omnidrive(&[
        "replay",
        "--log",
        l,
        "--model",
        m.to_str().unwrap(),
        "--config",
        c,
    ]);
    assert_eq!(out.status.code(), Some(1));

    // Flip one data byte of the 100th nonzero Set_Input_Vel.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut hits = 0;
    let mut mutated_line = 0;
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let (_, _, fr) =
                omnidrive_wheel_control::protocol::frame::parse_candump_log_line(line).unwrap();
            if let Ok((_, Message::SetInputVel { vel, .. })) = cansimple::decode(&fr)
                && vel.abs() > 1e-3
            {
                hits += 1;
                if hits == 100 {
                    mutated_line = i + 1;
                    let (head, data) = line.split_once('#').unwrap();
                    let b = u8::from_str_radix(&data[0..2], 16).unwrap() ^ 0x01;
                    return format!("{head}#{b:02X}{}", &data[2..]);
                }
            }
            line.to_string()
        })
        .collect();
    assert!(mutated_line > 0);
    let bad = dir.join("bad.log");
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    let out = omnidrive(&[
        "replay",
        "--log",
        bad.to_str().unwrap(),
        "--frames",
        f.to_str().unwrap(),
        "--model",
        m.to_str().unwrap(),
        "--config",
        c,
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("first mismatch"), "{stderr}");
    assert!(
        stderr.contains(&format!("log line {mutated_line}")),
        "{stderr}"
    );
    assert!(stderr.contains("Set_Input_Vel"), "{stderr}");
}

#[test]
fn replay_refuses_a_log_without_sync_frames() {
    let dir = common::tmpdir("replay-nosync");
    std::fs::write(dir.join("model.odm"), common::colour_model()).unwrap();
    std::fs::write(dir.join("x.log"), "(1.000000) vcan0 041#0000000008000000\n").unwrap();
    let out = omnidrive(&[
        "replay",
        "--log",
        dir.join("x.log").to_str().unwrap(),
        "--model",
        dir.join("model.odm").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no Fw_Time_Sync"));
}
