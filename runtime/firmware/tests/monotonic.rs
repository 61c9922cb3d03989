//! The real-time path: the runner on the monotonic clock (10 ms ticks) against fake
//! ODrive axes served by a simulator thread, camera frames at 20 Hz from another
//! thread. Checks tick rate, arming, decisions on arrival and frame → CAN latency.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::{CAM, colour_model, config_text, solid};
use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_source::shared::shared_frames;
use omnidrive_firmware::runner::Runner;
use omnidrive_firmware::transport::inproc::InProcessBus;
use omnidrive_wheel_control::supervisor::State;

#[test]
fn real_time_ticks_arm_decide_and_measure_latency() {
    let blob = colour_model();
    let text =
        config_text("fake", "monotonic").replacen("motion = \"step\"", "motion = \"velocity\"", 1);
    let cfg = Config::parse(&text, Path::new("/tmp/m.toml")).unwrap();
    let control = common::model_loop(&blob, &cfg, CAM);
    let bus = InProcessBus::new(1024);
    let fw = bus.endpoint();
    let sim = bus.endpoint();
    let (camera, source) = shared_frames(CAM.0, CAM.1);
    let mut runner = Runner::new(
        control,
        fw,
        source,
        ClockMode::Monotonic,
        10_000,
        CAM.0,
        CAM.1,
    );
    let stop = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));

    let sim_thread = common::serve_in_real_time(
        sim,
        camera,
        solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]),
        done.clone(),
    );

    let t0 = Instant::now();
    let mut tick_decisions = 0;
    let mut running_ticks = 0;
    while t0.elapsed() < Duration::from_millis(1500) {
        let r = runner.step(&stop).unwrap();
        tick_decisions += r.decision.is_some() as u32;
        running_ticks += (r.state == State::Running) as u32;
    }
    let decisions = runner.control.counters().decisions;
    let elapsed = t0.elapsed();
    done.store(true, Ordering::Relaxed);
    let frames = sim_thread.join().unwrap();
    let s = *runner.stats();
    let l = runner.latency();
    println!(
        "monotonic: {} ticks in {:?} ({} overruns), {} running, {} decisions of {} frames; frame->CAN p50 {:?} µs p99 {:?} µs max {} µs",
        s.ticks,
        elapsed,
        s.overruns,
        running_ticks,
        decisions,
        frames,
        l.quantile_us(0.5),
        l.quantile_us(0.99),
        l.max_us()
    );
    // 10 ms ticks for 1.5 s: ~150; a loaded CI machine may lose a few to overruns.
    assert!((100..=152).contains(&s.ticks), "{} ticks", s.ticks);
    assert!(
        running_ticks > 50,
        "armed against the fake axes ({running_ticks} running ticks)"
    );
    assert!(decisions >= 10, "{decisions} decisions");
    // Every frame was decided in the wake-up it arrived in, none by a tick.
    assert_eq!(tick_decisions, 0);
    assert_eq!(s.decided_on_arrival, decisions as u64);
    assert_eq!(l.count(), decisions as u64);
    // Taken → written is the inference of a 4-pixel model plus three writes, not up to a
    // control period (10 ms) of waiting for the tick; 5 ms leaves room for scheduling.
    assert!(
        l.quantile_us(0.5).unwrap() <= 5_000,
        "p50 {:?}",
        l.quantile_us(0.5)
    );
}

/// A wall clock that moves `step_us` every time it is read: the runner's schedule in
/// virtual time, whatever the host's load.
struct MovesPerRead {
    now: std::cell::Cell<u64>,
    step_us: u64,
}

impl omnidrive_wheel_control::time::Clock for MovesPerRead {
    fn now(&self) -> omnidrive_wheel_control::time::Instant {
        self.now.set(self.now.get() + self.step_us);
        omnidrive_wheel_control::time::Instant::from_micros(self.now.get())
    }
}

/// The monotonic loop schedules on the clock it is given (`Runner::with_clock`): with a
/// clock that moves 1 ms per read a 10 ms tick is never late; with one that moves 25 ms
/// per read every tick after the first is an overrun. No CAN traffic, no camera frames.
#[test]
fn the_monotonic_schedule_runs_on_the_injected_clock() {
    let blob = colour_model();
    let cfg = Config::parse(&config_text("fake", "monotonic"), Path::new("/tmp/m.toml")).unwrap();
    for (step_us, overruns) in [(1_000, 0), (25_000, 19)] {
        let control = common::model_loop(&blob, &cfg, CAM);
        let bus = InProcessBus::new(64);
        let (_camera, source) = shared_frames(CAM.0, CAM.1);
        let clock = MovesPerRead { now: std::cell::Cell::new(0), step_us };
        let mut runner =
            Runner::with_clock(control, bus.endpoint(), source, ClockMode::Monotonic, 10_000, CAM, clock);
        let stop = AtomicBool::new(false);
        for _ in 0..20 {
            runner.step(&stop).unwrap();
        }
        let s = *runner.stats();
        assert_eq!((s.ticks, s.overruns), (20, overruns), "clock moving {step_us} µs per read");
        assert_eq!(runner.control.counters().overruns, overruns as u32);
        // 19 periods after the first tick at least, on the injected clock.
        assert!(runner.now().total_micros() >= 19 * 10_000, "{}", runner.now());
    }
}

/// A camera that always has a new frame: decisions on arrival must never hold the tick
/// back (supervision and heartbeats run on it).
struct AlwaysFresh {
    rgb: Vec<u8>,
    sequence: u64,
}

impl omnidrive_firmware::frame_source::FrameSource for AlwaysFresh {
    fn poll(
        &mut self,
        now_us: u64,
    ) -> Result<Option<omnidrive_firmware::frame_source::FrameView<'_>>, omnidrive_firmware::frame_source::FrameSourceError>
    {
        self.sequence += 1;
        let meta = omnidrive_firmware::frame_source::FrameMeta {
            width: CAM.0,
            height: CAM.1,
            sequence: self.sequence,
            timestamp_us: now_us,
        };
        Ok(Some(omnidrive_firmware::frame_source::FrameView { meta, rgb: &self.rgb }))
    }
}

/// [`MovesPerRead`] that sets `stop` after 10 000 reads.
struct StopsAfter {
    inner: MovesPerRead,
    reads: std::cell::Cell<u32>,
    stop: Arc<AtomicBool>,
}

impl omnidrive_wheel_control::time::Clock for StopsAfter {
    fn now(&self) -> omnidrive_wheel_control::time::Instant {
        self.reads.set(self.reads.get() + 1);
        if self.reads.get() > 10_000 {
            self.stop.store(true, Ordering::Relaxed);
        }
        self.inner.now()
    }
}

#[test]
fn frames_that_keep_arriving_never_hold_the_tick_back() {
    let blob = colour_model();
    let cfg = Config::parse(&config_text("fake", "monotonic"), Path::new("/tmp/m.toml")).unwrap();
    let control = common::model_loop(&blob, &cfg, CAM);
    let bus = InProcessBus::new(64);
    let camera = AlwaysFresh { rgb: solid(CAM.0 as usize, CAM.1 as usize, [255, 0, 0]), sequence: 0 };
    // Stops the loop (step returns None, the test fails) if 10 ticks take more than
    // 10 000 clock reads: a starved tick fails here instead of hanging.
    let stop = Arc::new(AtomicBool::new(false));
    let clock = StopsAfter { inner: MovesPerRead { now: std::cell::Cell::new(0), step_us: 1_000 }, reads: Default::default(), stop: stop.clone() };
    let mut runner =
        Runner::with_clock(control, bus.endpoint(), camera, ClockMode::Monotonic, 10_000, CAM, clock);
    for i in 0..10 {
        runner.step(&stop).unwrap_or_else(|| panic!("tick {i} never came: decisions held it back"));
    }
    let s = *runner.stats();
    assert_eq!(s.ticks, 10);
    assert!(s.camera_frames >= 10, "{s:?}");
}
