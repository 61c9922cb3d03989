//! HIL frame path: the simulator writes camera frames to the firmware's Unix socket and
//! then sends the lockstep sync; the firmware must decide on each frame in the tick of
//! that sync (deterministic, no frame lost or late), over the in-process bus.

mod common;

use std::io::Write;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use common::{VirtualAxes, set_input_vels};
use common::{CAM, TICK_US, colour_model, config_text, solid};
use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_header::FrameHeader;
use omnidrive_firmware::frame_source::socket::SocketFrameSource;
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::InProcessBus;
use omnidrive_firmware::transport::{RxEvent, Transport};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, TimeSync};
use omnidrive_wheel_control::supervisor::State;

#[test]
fn every_socket_frame_is_decided_in_the_tick_of_its_sync() {
    let blob = colour_model();
    let cfg = Config::parse(&config_text("fake", "lockstep"), Path::new("/tmp/x.toml")).unwrap();
    let control = common::model_loop(&blob, &cfg, CAM);
    let sock = common::tmpdir("socklock").join("frames.sock");
    let source = SocketFrameSource::bind(&sock, CAM.0, CAM.1).unwrap();
    let bus = InProcessBus::new(256);
    let fw = bus.endpoint();
    let mut sim = bus.endpoint();
    let mut runner = Runner::new(
        control,
        fw,
        source,
        ClockMode::Lockstep,
        TICK_US,
        CAM.0,
        CAM.1,
    );
    let mut nodes = VirtualAxes::ideal([0, 1, 2]).unwrap();
    let mut camera = UnixStream::connect(&sock).unwrap();
    let stop = AtomicBool::new(false);
    let send = |sim: &mut omnidrive_firmware::transport::inproc::BusEndpoint, m: FwMessage| {
        sim.send(&firmware::encode::<CanFrame>(&m).unwrap())
            .unwrap()
    };
    send(&mut sim, FwMessage::Arm);
    let (mut now, mut tick, mut seq) = (0u64, 0u16, 0u64);
    let mut written = 0;
    let mut decided = 0;
    let mut driving = 0;
    let colours = [[255, 0, 0], [0, 0, 255], [0, 255, 0], [0, 0, 0]];
    for i in 0..400u32 {
        now += TICK_US;
        tick = tick.wrapping_add(1);
        nodes.advance(now, &mut |f| sim.send(&f).unwrap());
        let running = runner
            .last_report()
            .is_some_and(|r| r.state == State::Running);
        let with_frame = running && i % 5 == 0;
        let colour = colours[(i as usize / 100) % 4];
        if with_frame {
            seq += 1;
            let h = FrameHeader::rgb8(CAM.0, CAM.1, seq, now);
            camera.write_all(&h.encode()).unwrap();
            camera
                .write_all(&solid(CAM.0 as usize, CAM.1 as usize, colour))
                .unwrap();
            written += 1;
        }
        send(
            &mut sim,
            FwMessage::TimeSync(TimeSync { time_us: now, tick }),
        );
        let r = runner.step(&stop).unwrap();
        if with_frame {
            let d = r
                .decision
                .expect("the frame written before the sync is decided in its tick");
            // red → 0 (+x), blue → 2 (+y), green → 1 (−x), black → 3 (−y)
            let expected = [0u8, 2, 1, 3][(i as usize / 100) % 4];
            assert_eq!(d.action, expected);
            decided += 1;
        } else {
            assert!(r.decision.is_none());
        }
        let mut evs = Vec::new();
        sim.drain_into(&mut evs);
        for ev in &evs {
            if let RxEvent::Frame(f) = ev {
                nodes.receive(now, f, &mut |a| sim.send(&a).unwrap());
            }
        }
        let frames: Vec<CanFrame> = evs
            .iter()
            .filter_map(|e| {
                if let RxEvent::Frame(f) = e {
                    Some(*f)
                } else {
                    None
                }
            })
            .collect();
        if set_input_vels(frames.iter()).any(|(_, v)| v != 0.0) {
            driving += 1;
        }
    }
    assert!(written >= 70, "{written} frames written");
    assert_eq!(decided, written);
    assert_eq!(runner.stats().camera_frames, written as u64);
    assert_eq!(runner.stats().frame_errors, 0);
    assert!(driving > 200, "{driving} driving ticks");
}
