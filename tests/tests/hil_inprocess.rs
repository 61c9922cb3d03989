//! The HIL scenarios in-process (no VM, no SocketCAN): the firmware's own main loop
//! (`Runner` + `ControlLoop` + supervisor + model policy) on an in-process CAN bus against
//! the HIL simulator (virtual ODrive axes, physical robot, tasks), lockstep virtual time.
//! The same scenarios run against the firmware binary on vcan0 in scripts/test.d/70-hil-vm.sh.

use std::path::{Path, PathBuf};
use std::time::Instant;

use omnidrive_sim::Task;
use omnidrive_sim::hil::episode::{Driver, EpisodeOptions, TickChecks, arm};
use omnidrive_sim::hil::firmware::config::Config;
use omnidrive_sim::hil::firmware::model::{ModelPolicy, verify};
use omnidrive_sim::hil::firmware::transport::inproc::BusEndpoint;
use omnidrive_sim::hil::link::{InProcessFirmware, in_process};
use omnidrive_sim::hil::model::placeholder_blob;
use omnidrive_sim::hil::scenario::{InProcessInjector, Scenario, run_scenario};
use omnidrive_sim::hil::session::{bounds_for, run_tasks, sim_for};
use omnidrive_sim::hil::HilSim;
use omnidrive_sim::teacher::Selection;
use omnidrive_wheel_control::cansimple::{self, AxisState, Message};
use omnidrive_wheel_control::protocol::CanFrame;
use omnidrive_wheel_control::protocol::firmware::{FaultCode, FaultKind, FwState};

fn config() -> Config {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/firmware.hil.toml");
    Config::load(&p).expect("example config")
}

struct Rig<'m> {
    fw: InProcessFirmware<ModelPolicy<'m>>,
    sim: HilSim<BusEndpoint>,
    inj: InProcessInjector,
}

fn rig<'m>(cfg: &Config, blob: &'m [u8]) -> Rig<'m> {
    let (info, _) = verify(blob, Path::new("placeholder"), cfg.frames.width, cfg.frames.height).expect("verify");
    let policy = ModelPolicy::new(blob).expect("policy");
    let r = in_process(cfg, policy, Some(info)).expect("rig");
    let inj = InProcessInjector::new(r.firmware.bus.clone(), r.foreign_bus);
    let sim = sim_for(cfg, r.sim_bus).expect("sim");
    Rig { fw: r.firmware, sim, inj }
}

#[test]
fn every_fault_scenario_stops_within_its_bound_in_virtual_time() {
    let cfg = config();
    let blob = placeholder_blob().unwrap();
    let bounds = bounds_for(&cfg);
    let mut checks = TickChecks::default();
    let t0 = Instant::now();
    for s in Scenario::ALL {
        let mut cfg = cfg.clone();
        if s == Scenario::SyncLoss {
            cfg.clock.sync_timeout_ms = 200;
        }
        let mut r = rig(&cfg, &blob);
        let res = run_scenario(&mut r.sim, &mut r.fw, &mut r.inj, s, &bounds, &mut checks).expect("scenario runs");
        println!(
            "{:<15} stop {:?} ms (bound {:?}) still {:?} ms state {:?} latched {} answered {}/{}",
            s.name(), res.stop_latency_ms, res.bound_ms, res.robot_still_ms, res.final_state, res.latched, res.ticks_answered, res.ticks_after
        );
        assert!(res.supported);
        assert_eq!(res.verdict, Ok(()), "{}: {res:?}", s.name());
        let stats = r.fw.runner.stats();
        match s {
            // One tick (10 ms) is the fastest possible answer; e-stops and bus-off take exactly that.
            Scenario::ForeignEstop
            | Scenario::HostEstop
            | Scenario::EstopDlc1
            | Scenario::EstopDlc8
            | Scenario::EstopRtr
            | Scenario::OdriveEstopDlc8
            | Scenario::BusOff => {
                assert_eq!(res.stop_latency_ms, Some(10.0));
                assert_eq!(res.final_state, Some(if s == Scenario::BusOff { FwState::Fault } else { FwState::EStop }));
            }
            Scenario::FirmwareStall => {
                // The ODrives' watchdogs (200 ms, written by the firmware at arming) idle the
                // axes one control tick after they expire; the expiry shows in the next heartbeat.
                assert_eq!(res.stop_latency_ms, Some(210.0));
                let w = res.watchdog_on_bus_ms.unwrap();
                assert!(w > 200.0 && w <= 310.0, "WATCHDOG_TIMER_EXPIRED on the bus after {w} ms");
                assert_eq!(res.final_fault.map(|f| f.kind), Some(FaultKind::AxisError));
            }
            Scenario::SyncLoss => {
                let w = res.wall_stop_ms.unwrap();
                assert!(w >= 200.0, "stopped {w} ms after the last sync, before its 200 ms timeout");
                assert_eq!(res.final_fault.map(|f| f.kind), Some(FaultKind::SyncLost));
            }
            Scenario::NoSdoAnswer => {
                let l = res.stop_latency_ms.unwrap();
                assert!((2000.0..=2020.0).contains(&l), "refused after {l} ms");
                assert_eq!(res.final_fault, Some(FaultCode { kind: FaultKind::OdriveNoAnswer, node: 1 }));
            }
            Scenario::SlowNode => {
                assert!(res.rearm_ms.unwrap() < 2000.0);
                assert!(res.max_queued_requests.unwrap() <= 2);
            }
            Scenario::Deadman => {
                let l = res.stop_latency_ms.unwrap();
                assert!((150.0..=160.0).contains(&l), "deadman {l}");
                assert_eq!(r.fw.runner.control.counters().decision_deadman_trips, 1);
            }
            Scenario::HeartbeatLoss => {
                let since = res.since_last_heartbeat_ms.unwrap();
                // The firmware stamps a frame with its clock before the sync of the tick that carries it (one tick early).
                assert!((300.0..=310.0).contains(&since), "heartbeat loss {since} ms after the last one");
                assert_eq!(res.final_state, Some(FwState::Fault));
            }
            Scenario::AxisError => {
                assert!(res.stop_latency_ms.unwrap() <= 110.0);
                assert_eq!(res.final_state, Some(FwState::Fault));
            }
            Scenario::Malformed => {
                assert!(res.stop_latency_ms.is_none());
                assert_eq!(res.final_state, Some(FwState::Running));
                assert!(stats.rx_frames > 0);
            }
            Scenario::Flood => {
                assert!(res.stop_latency_ms.is_none());
                assert_eq!(res.ticks_answered, res.ticks_after);
            }
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    println!("HIL in-process: {} ticks in {wall:.3} s = {:.0} steps/s", checks.ticks, checks.ticks as f64 / wall);
    assert!(checks.max_fk_error < 1e-5, "FK(setpoints) equals the commanded body velocity: {}", checks.max_fk_error);
    assert!(checks.running_ticks > 300);
    assert_eq!(checks.three_setpoint_ticks, checks.running_ticks, "three Set_Input_Vel every running tick");
}

#[test]
fn oracle_episodes_score_in_range_through_the_firmware() {
    let cfg = config();
    let blob = placeholder_blob().unwrap();
    let mut r = rig(&cfg, &blob);
    let mut checks = TickChecks::default();
    arm(&mut r.sim, &mut r.fw, 300).unwrap();
    let opts = EpisodeOptions { max_steps: Some(60), ..EpisodeOptions::default() };
    let mut driver = Driver::Oracle { selection: Selection::Greedy };
    let t0 = Instant::now();
    let res = run_tasks(&mut r.sim, &mut r.fw, &Task::PAPER, 1, 3, &mut driver, &opts, &mut checks, |_| {}).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    for e in &res {
        println!("{} seed {}: reward {:.2} steps {} bumps {} ticks {} odom err {:.4}", e.task, e.seed, e.total_reward, e.steps, e.bumps, e.ticks, e.max_odometry_error_m);
        assert_eq!(e.steps, 60);
        assert_eq!(e.step_timeouts, 0);
        assert!(e.max_odometry_error_m < 0.01, "odometry vs truth {}", e.max_odometry_error_m);
        // Each executed step moved the robot by ~0.1 m along a grid axis.
        for w in e.robot.windows(2) {
            let d = w[0].dist(w[1]);
            assert!(d < 0.105, "step length {d}");
        }
    }
    assert!(res[0].total_reward > 10.0, "TR oracle reaches the target: {}", res[0].total_reward);
    assert!(res[1].total_reward > 0.0, "TC oracle circles: {}", res[1].total_reward);
    assert!(res[2].total_reward > -30.0, "TE oracle escapes: {}", res[2].total_reward);
    assert!(checks.max_fk_error < 1e-5, "{}", checks.max_fk_error);
    assert!(checks.max_direction_error < 0.05, "steps go along the action: {}", checks.max_direction_error);
    assert_eq!(checks.three_setpoint_ticks, checks.running_ticks);
    println!("HIL in-process episodes: {} ticks in {wall:.3} s = {:.0} steps/s", checks.ticks, checks.ticks as f64 / wall);
}

#[test]
fn lockstep_episodes_are_repeatable_bit_for_bit() {
    let cfg = config();
    let blob = placeholder_blob().unwrap();
    let run = || {
        let mut r = rig(&cfg, &blob);
        let mut checks = TickChecks::default();
        arm(&mut r.sim, &mut r.fw, 300).unwrap();
        let opts = EpisodeOptions { max_steps: Some(20), ..EpisodeOptions::default() };
        let mut d = Driver::Oracle { selection: Selection::Greedy };
        run_tasks(&mut r.sim, &mut r.fw, &[Task::Reach], 1, 11, &mut d, &opts, &mut checks, |_| {}).unwrap()
    };
    assert_eq!(run(), run());
}

#[test]
fn shutdown_zeroes_and_idles_every_axis() {
    let cfg = config();
    let blob = placeholder_blob().unwrap();
    let mut r = rig(&cfg, &blob);
    let mut checks = TickChecks::default();
    // Driving, then the firmware's SIGTERM path.
    let _ = run_scenario(&mut r.sim, &mut r.fw, &mut r.inj, Scenario::Malformed, &bounds_for(&cfg), &mut checks).unwrap();
    assert!(!r.sim.nodes.commanded_stop());
    r.fw.runner.shutdown();
    let mut n = 0;
    use omnidrive_sim::hil::firmware::transport::{RxEvent, Transport};
    while let Ok(Some(RxEvent::Frame(f))) = r.sim.bus.recv(std::time::Duration::ZERO) {
        let f: CanFrame = f;
        if let Ok((_, m)) = cansimple::decode(&f)
            && matches!(m, Message::SetInputVel { vel: 0.0, .. } | Message::SetAxisState(AxisState::IDLE))
        {
            n += 1;
        }
        let now = r.sim.now_us();
        r.sim.nodes.receive(now, &f, &mut |_| {});
    }
    assert_eq!(n, 6, "zero velocity + IDLE for three axes");
    assert!((0..3).all(|i| r.sim.nodes.axis(i).state == AxisState::IDLE && r.sim.nodes.axis(i).setpoint == 0.0));
}

/// The bundled student drives every episode of a session from camera frames: the frame
/// link's sequence numbers keep increasing across episodes (the firmware drops a frame
/// whose sequence does not increase, which once left every episode after the first one
/// without a single decision), and each task's median episode scores near its oracle
/// teacher. The median of four, not the mean of two: the bundled student gets stuck in
/// about one TR episode in twenty (models/MODEL_CARD.md, whose 20-episode evaluation on
/// unseen seeds is the quality gate), and episode 0 of seed 0 is one of them.
#[test]
fn bundled_student_decides_every_step_of_every_episode() {
    let cfg = config();
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/student.odm");
    let blob = std::fs::read(&path).expect("bundled student models/student.odm");
    let (info, _) = verify(&blob, &path, cfg.frames.width, cfg.frames.height).expect("student verifies");
    let policy = ModelPolicy::new(&blob).expect("policy");
    let r = in_process(&cfg, policy, Some(info)).expect("rig");
    let (mut fw, mut cam) = (r.firmware, r.camera);
    let mut sim = sim_for(&cfg, r.sim_bus).expect("sim");
    let mut renderer = omnidrive_sim::Renderer::new(
        &omnidrive_sim::Look::procedural(),
        omnidrive_sim::RenderConfig::new(u32::from(cfg.frames.width), u32::from(cfg.frames.height)),
    )
    .unwrap();
    let mut frame = omnidrive_sim::Image { width: 0, height: 0, data: Vec::new() };
    let mut checks = TickChecks::default();
    arm(&mut sim, &mut fw, 300).unwrap();
    let mut driver = Driver::Camera { link: &mut cam, renderer: &mut renderer, frame: &mut frame };
    let opts = EpisodeOptions::default();
    let res = run_tasks(&mut sim, &mut fw, &Task::PAPER, 4, 0, &mut driver, &opts, &mut checks, |_| {}).unwrap();
    let steps: u32 = res.iter().map(|e| e.steps).sum();
    for e in &res {
        println!("{} seed {}: reward {:.2} steps {} idle {} bumps {}", e.task, e.seed, e.total_reward, e.steps, e.idle_steps, e.bumps);
        assert_eq!(e.steps, 251);
        assert_eq!(e.idle_steps, 0, "{} seed {}: steps without a decision", e.task, e.seed);
        assert_eq!(e.step_timeouts, 0);
    }
    let c = fw.runner.control.counters();
    assert_eq!(u64::from(c.decisions), u64::from(steps), "one model decision per agent step");
    let median = |t: &str| {
        let mut v: Vec<f64> = res.iter().filter(|e| e.task == t).map(|e| e.total_reward).collect();
        assert_eq!(v.len(), 4, "{t}");
        v.sort_by(f64::total_cmp);
        (v[1] + v[2]) / 2.0
    };
    // Oracle teachers over 20 seeded episodes: TR 245.4, TC 1864.0, TE 180.2 (docs/pipeline).
    assert!(median("TR") > 0.9 * 245.4, "TR {}", median("TR"));
    assert!(median("TC") > 0.9 * 1864.0, "TC {}", median("TC"));
    assert!(median("TE") > 0.6 * 180.2, "TE {}", median("TE"));
}

/// A short real-time soak (the benchmark is `omnidrive soak`, ten minutes): the firmware's
/// loop on its monotonic clock decides on (almost) every 20 Hz camera frame, stays
/// Running, and every answer comes back over the bus. Counts only, no timing thresholds.
#[test]
fn short_realtime_soak_decides_on_the_camera_frames() {
    use omnidrive_sim::hil::soak::{SoakOptions, run_soak};
    let cfg = config();
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/student.odm");
    let blob = std::fs::read(&path).expect("bundled student");
    let opts = SoakOptions { duration: std::time::Duration::from_secs(3), ..SoakOptions::default() };
    let r = run_soak(&cfg, &blob, &opts, |_| {}).expect("soak runs");
    println!(
        "soak 3 s: {} ticks, {} overruns, {} frames, {} decisions, {} unanswered, e2e p50 {:?} us",
        r.firmware.ticks, r.firmware.overruns, r.frames_published, r.decisions, r.frames_unanswered, r.e2e_quantile_us(0.5)
    );
    assert_eq!(r.final_state, Some(FwState::Running));
    assert!((58..=62).contains(&r.frames_published), "20 Hz for 3 s: {}", r.frames_published);
    assert!(r.decisions * 10 >= r.frames_published * 9, "{} decisions for {} frames", r.decisions, r.frames_published);
    assert_eq!(r.e2e_us.len() as u64 + r.frames_unanswered, r.frames_published);
    assert_eq!(r.firmware.rx_errors + r.firmware.tx_errors + r.firmware.bus_errors, 0);
    assert!(!r.rss_kib.is_empty());
}
