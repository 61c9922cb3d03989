//! Shared test helpers: a tiny model built with the runtime's blob writer, temp dirs and
//! a config text for them.
#![allow(dead_code)]

pub mod counting;

use std::path::{Path, PathBuf};

use omnidrive_runtime::format::write::encode_blob;
use omnidrive_runtime::format::*;

/// A 2×2 RGB model whose action is the dominant colour: red → 0 (+x), green → 1 (−x),
/// blue → 2 (+y), black → 3 (−y). Flatten(CHW) + Dense 12→4; any camera size is
/// area-resized to 2×2.
pub fn colour_model() -> Vec<u8> {
    let input = TensorRef {
        offset: 0,
        shape: Shape { h: 2, w: 2, c: 3 },
    };
    let flat = TensorRef {
        offset: 12,
        shape: Shape { h: 1, w: 1, c: 12 },
    };
    let logits = TensorRef {
        offset: 24,
        shape: Shape { h: 1, w: 1, c: 4 },
    };
    let mut header = Header::new(
        "colour",
        InputSpec::rgb(2, 2, Normalisation::Unit),
        input,
        logits,
    );
    header
        .ops
        .push(Op {
            kind: OpKind::Flatten {
                order: FlattenOrder::Chw,
            },
            input,
            output: flat,
        })
        .unwrap();
    header
        .ops
        .push(Op {
            kind: OpKind::Dense(Dense {
                weights: WeightRef { offset: 0, len: 48 },
                bias: Some(WeightRef { offset: 48, len: 4 }),
                relu: false,
            }),
            input: flat,
            output: logits,
        })
        .unwrap();
    for a in ["+x", "-x", "+y", "-y"] {
        header.actions.push(a).unwrap();
    }
    header.arena_len = 28;
    header.macs = 48;
    let mut w = vec![0.0f32; 52];
    for k in 0..3 {
        for p in 0..4 {
            w[k * 12 + k * 4 + p] = 1.0;
        }
    }
    w[48 + 3] = 0.5;
    encode_blob(&header, &w).expect("test model encodes")
}

/// A fresh empty directory under the system temp dir.
pub fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("omnidrive-fw-it-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The example config with the given interface, clock, frame source (`none`) and the
/// model at `dir/model.odm`.
pub fn config_text(iface: &str, clock: &str) -> String {
    let example = include_str!("../../../../config/firmware.hil.toml");
    example
        .replacen(
            "interface = \"vcan0\"",
            &format!("interface = \"{iface}\""),
            1,
        )
        .replacen("mode = \"lockstep\"", &format!("mode = \"{clock}\""), 1)
        .replacen("source = \"socket\"", "source = \"none\"", 1)
}

/// Writes `config.toml` and `model.odm` into `dir`; returns the config path.
pub fn write_setup(dir: &Path, iface: &str, clock: &str) -> PathBuf {
    std::fs::write(dir.join("model.odm"), colour_model()).unwrap();
    let p = dir.join("firmware.toml");
    std::fs::write(&p, config_text(iface, clock)).unwrap();
    p
}

/// A `w × h` frame of one colour.
pub fn solid(w: usize, h: usize, rgb: [u8; 3]) -> Vec<u8> {
    (0..w * h).flat_map(|_| rgb).collect()
}

#[allow(unused_imports)] // each test binary uses a part of this module
pub use omnidrive_virtual_odrive::{VirtualAxes, set_input_vels};

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_source::FrameMeta;
use omnidrive_firmware::frame_source::shared::{FramePublisher, SharedFrameSource, shared_frames};
use omnidrive_firmware::model::ModelPolicy;
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::{BusEndpoint, InProcessBus};
use omnidrive_firmware::transport::{RxEvent, Transport};
use omnidrive_runtime::control::{ControlLoop, TickReport};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{self, FwMessage, TimeSync};

/// The firmware's control loop on `blob` (verified for a `cam` = (width, height) camera)
/// with `cfg`'s settings: what `omnidrive-firmware` builds at start-up, for the tests' own
/// runners.
pub fn model_loop<'m>(blob: &'m [u8], cfg: &Config, cam: (u16, u16)) -> ControlLoop<ModelPolicy<'m>> {
    let (info, _) = omnidrive_firmware::model::verify(blob, Path::new("test"), cam.0, cam.1)
        .expect("the test model verifies");
    let policy = ModelPolicy::new(blob).expect("the test model loads");
    ControlLoop::new(policy, cfg.control_config(Some(info))).expect("the test config is valid")
}

/// A simulator thread in real time for the monotonic-clock tests: sends `Fw_Arm`, serves
/// ideal ODrive axes on nodes 0..=2 (heartbeats and encoders every 10 ms, answers to
/// their frames) and publishes `frame` at 20 Hz from 300 ms on, until `done`. Returns
/// the number of camera frames published.
pub fn serve_in_real_time(
    mut sim: BusEndpoint,
    camera: FramePublisher,
    frame: Vec<u8>,
    done: std::sync::Arc<AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    use std::sync::atomic::Ordering;
    use std::time::Instant;
    std::thread::spawn(move || {
        let t0 = Instant::now();
        let mut nodes = VirtualAxes::ideal([0, 1, 2]).unwrap();
        sim.send(&firmware::encode::<CanFrame>(&FwMessage::Arm).unwrap()).unwrap();
        let mut next = Duration::ZERO;
        let mut seq = 0;
        let mut next_frame = Duration::from_millis(300);
        while !done.load(Ordering::Relaxed) {
            let el = t0.elapsed();
            if let Ok(Some(RxEvent::Frame(f))) = sim.recv(Duration::from_millis(1)) {
                nodes.receive(el.as_micros() as u64, &f, &mut |a| {
                    let _ = sim.send(&a);
                });
            }
            if el >= next {
                nodes.advance(el.as_micros() as u64, &mut |f| {
                    let _ = sim.send(&f);
                });
                next += Duration::from_millis(10);
            }
            if el >= next_frame {
                seq += 1;
                let meta = FrameMeta {
                    width: CAM.0,
                    height: CAM.1,
                    sequence: seq,
                    timestamp_us: el.as_micros() as u64,
                };
                camera.publish(meta, &frame).unwrap();
                next_frame += Duration::from_millis(50);
            }
        }
        seq
    })
}

/// Camera size used by the rig.
pub const CAM: (u16, u16) = (64, 48);
/// Control tick, µs.
pub const TICK_US: u64 = 10_000;

/// The real firmware loop (Runner + ControlLoop + ModelPolicy with [`colour_model`]) on an
/// in-process bus in lockstep, with fake ODrive axes and a simulator-side endpoint.
pub struct Rig<'m> {
    pub bus: InProcessBus,
    pub sim: BusEndpoint,
    pub nodes: VirtualAxes,
    pub runner: Runner<BusEndpoint, SharedFrameSource, ModelPolicy<'m>>,
    pub camera: FramePublisher,
    pub now: u64,
    pub tick: u16,
    pub seq: u64,
    pub stop: AtomicBool,
    /// Frames the firmware sent in the last tick (capacity reserved up front).
    pub out: Vec<CanFrame>,
    rx: Vec<RxEvent>,
}

impl<'m> Rig<'m> {
    pub fn new(blob: &'m [u8], policy_motion: &str) -> Self {
        let text = config_text("fake", "lockstep").replacen(
            "motion = \"step\"",
            &format!("motion = \"{policy_motion}\""),
            1,
        );
        let cfg = Config::parse(&text, Path::new("/tmp/rig.toml")).expect("rig config");
        let control = model_loop(blob, &cfg, CAM);
        let bus = InProcessBus::new(256);
        let fw = bus.endpoint();
        let sim = bus.endpoint();
        let (camera, source) = shared_frames(CAM.0, CAM.1);
        let runner = Runner::new(
            control,
            fw,
            source,
            ClockMode::Lockstep,
            TICK_US,
            CAM.0,
            CAM.1,
        );
        let nodes = VirtualAxes::ideal(cfg.robot.node_ids()).expect("node ids");
        Self {
            bus,
            sim,
            nodes,
            runner,
            camera,
            now: 0,
            tick: 0,
            seq: 0,
            stop: AtomicBool::new(false),
            out: Vec::with_capacity(64),
            rx: Vec::with_capacity(256),
        }
    }

    pub fn send(&mut self, msg: FwMessage) {
        let f = firmware::encode::<CanFrame>(&msg).expect("encode");
        self.sim.send(&f).expect("send");
    }

    /// One lockstep tick: axes report, optional camera frame, sync, firmware tick, axes
    /// take the firmware's frames.
    pub fn step(&mut self, rgb: Option<&[u8]>) -> TickReport {
        self.now += TICK_US;
        self.tick = self.tick.wrapping_add(1);
        let sim = &mut self.sim;
        self.nodes.advance(self.now, &mut |f| {
            let _ = sim.send(&f);
        });
        if let Some(px) = rgb {
            self.seq += 1;
            let meta = FrameMeta {
                width: CAM.0,
                height: CAM.1,
                sequence: self.seq,
                timestamp_us: self.now,
            };
            self.camera.publish(meta, px).expect("publish");
        }
        self.send(FwMessage::TimeSync(TimeSync {
            time_us: self.now,
            tick: self.tick,
        }));
        let report = self.runner.step(&self.stop).expect("tick");
        self.out.clear();
        self.rx.clear();
        self.sim.drain_into(&mut self.rx);
        let (sim, now) = (&mut self.sim, self.now);
        for ev in self.rx.iter() {
            if let RxEvent::Frame(f) = ev {
                // The nodes' answers (Get_Version, TxSdo) reach the firmware before the
                // next sync, as on a bus.
                self.nodes.receive(now, f, &mut |a| {
                    let _ = sim.send(&a);
                });
                self.out.push(*f);
            }
        }
        report
    }

    pub fn arm(&mut self) {
        self.send(FwMessage::Arm);
        for _ in 0..100 {
            if self.step(None).state == omnidrive_wheel_control::supervisor::State::Running {
                return;
            }
        }
        panic!("rig did not arm");
    }

    /// Waits briefly for nothing; keeps the bus alive in threads.
    pub fn idle(d: Duration) {
        std::thread::sleep(d);
    }
}
