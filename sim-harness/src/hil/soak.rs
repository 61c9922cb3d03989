//! The real-time soak: the firmware's own main loop ([`Runner`] on its **monotonic**
//! clock, on its own thread, with the model policy timing real inference) against the
//! simulated robot served in real time ([`serve`]) with camera frames at a fixed rate,
//! for minutes. It measures what a robot owner worries about after a long run:
//!
//! * deadline misses — firmware ticks that started more than one period late
//!   (`RunStats::overruns`) and simulator ticks that did (`ServeStats::late_ticks`);
//! * frame → CAN latency — inside the firmware, from taking a camera frame to having
//!   written that tick's CAN frames (its histogram, 50 µs buckets), and end to end, from
//!   the simulator publishing a frame to the firmware's `Fw_Action_Probs` for it arriving
//!   back on the bus (exact samples);
//! * RSS drift — the process's resident set sampled every few seconds after warm-up
//!   (the soak's own sample buffers are made resident up front, so they do not count).
//!
//! The firmware is the same code as the binary (`Runner` + `ControlLoop` + supervisor +
//! `ModelPolicy`); the bus is the in-process bus because this machine's kernel has no
//! CAN (on a CAN kernel the same numbers come from the binary + `omnidrive sim robot`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use omnidrive_firmware::config::{ClockMode, Config};
use omnidrive_firmware::frame_source::shared::shared_frames;
use omnidrive_firmware::model::{ModelPolicy, verify};
use omnidrive_firmware::realtime::{self, RealtimeReport};
use omnidrive_firmware::runner::{LatencyHistogram, RunStats, Runner};
use omnidrive_firmware::transport::inproc::InProcessBus;
use omnidrive_runtime::control::ControlLoop;
use omnidrive_wheel_control::protocol::firmware::{FwMessage, FwState, Mode};
use omnidrive_wheel_control::protocol::ids;

use super::camera_link::{CameraLink, InProcessCamera};
use super::failure::{HilError, HilResult};
use super::realtime::{CameraFeed, Pacer, ServeOptions, ServeStats, rss_kib, serve};
use super::session::sim_for;
use crate::env::{Env, EnvConfig};
use crate::render::{Image, Look, RenderConfig, Renderer};
use crate::rng::SimRng;
use crate::task::Task;

/// What to soak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoakOptions {
    /// Length of the measured part.
    pub duration: Duration,
    /// Camera frames per second.
    pub fps: f64,
    /// Task scene the camera shows.
    pub task: Task,
    /// Scene seed.
    pub seed: u64,
    /// RSS sampling period.
    pub rss_every: Duration,
}

impl Default for SoakOptions {
    /// Ten minutes at 20 Hz on TR, RSS every 10 s.
    fn default() -> Self {
        Self { duration: Duration::from_secs(600), fps: 20.0, task: Task::Reach, seed: 0, rss_every: Duration::from_secs(10) }
    }
}

/// The soak's measurements.
#[derive(Debug, Clone)]
pub struct SoakReport {
    /// Measured wall time, s.
    pub wall_s: f64,
    /// The firmware loop's counters.
    pub firmware: RunStats,
    /// Firmware frame → CAN latency histogram.
    pub firmware_latency: LatencyHistogram,
    /// Model decisions the firmware took.
    pub decisions: u64,
    /// The simulator's counters.
    pub sim: ServeStats,
    /// Camera frames published.
    pub frames_published: u64,
    /// End-to-end latency samples (publish → `Fw_Action_Probs` on the bus), µs.
    pub e2e_us: Vec<u64>,
    /// Published frames no `Fw_Action_Probs` answered before the next frame.
    pub frames_unanswered: u64,
    /// (seconds since start, RSS KiB) samples.
    pub rss_kib: Vec<(f64, u64)>,
    /// Firmware state at the end.
    pub final_state: Option<FwState>,
    /// Inference time per decision as the firmware's policy measured it.
    pub inference: LatencyHistogram,
    /// Whether frames were decided on arrival (`clock.decide_on_arrival`) or on the tick.
    pub decide_on_arrival: bool,
    /// What `[realtime]` achieved on the firmware thread.
    pub realtime: RealtimeReport,
}

impl SoakReport {
    /// Exact quantile of the end-to-end samples, µs.
    pub fn e2e_quantile_us(&self, q: f64) -> Option<u64> {
        quantile(&self.e2e_us, q)
    }
    /// Last RSS sample minus the one at half time, KiB: growth once the process settled
    /// (a leak keeps growing; allocator and page-cache settling does not).
    pub fn rss_drift_second_half_kib(&self) -> i64 {
        let n = self.rss_kib.len();
        match (self.rss_kib.get(n / 2), self.rss_kib.last()) {
            (Some(a), Some(b)) => b.1 as i64 - a.1 as i64,
            _ => 0,
        }
    }
    /// Last RSS sample minus the first, KiB (after warm-up).
    pub fn rss_drift_kib(&self) -> i64 {
        match (self.rss_kib.first(), self.rss_kib.last()) {
            (Some(a), Some(b)) => b.1 as i64 - a.1 as i64,
            _ => 0,
        }
    }
}

/// Nearest-rank quantile of unsorted samples.
pub fn quantile(samples: &[u64], q: f64) -> Option<u64> {
    if samples.is_empty() {
        return None;
    }
    let mut v = samples.to_vec();
    v.sort_unstable();
    let rank = ((q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

/// A camera link that remembers when each frame was published (serving clock, µs).
struct StampedCamera<'a> {
    inner: InProcessCamera,
    clock: &'a WallClockShared,
    published: Vec<u64>,
}

/// The serving clock, readable from the camera link while the pacer is borrowed.
struct WallClockShared {
    start: Instant,
}

impl WallClockShared {
    fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
}

impl CameraLink for StampedCamera<'_> {
    fn send(&mut self, width: u16, height: u16, timestamp_us: u64, rgb: &[u8]) -> HilResult<u64> {
        let seq = self.inner.send(width, height, timestamp_us, rgb)?;
        self.published.push(self.clock.now_us());
        Ok(seq)
    }
}

struct SharedPacer<'a>(&'a WallClockShared);

impl Pacer for SharedPacer<'_> {
    fn now_us(&mut self) -> u64 {
        self.0.now_us()
    }
}

/// Runs the soak (see the module docs); `progress` is called about once a second with
/// the elapsed measured seconds.
pub fn run_soak(cfg: &Config, blob: &[u8], opts: &SoakOptions, mut progress: impl FnMut(f64)) -> HilResult<SoakReport> {
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(HilError::Setup(format!("soak: frame rate {} must be positive", opts.fps)));
    }
    let (info, _) = verify(blob, std::path::Path::new("<soak>"), cfg.frames.width, cfg.frames.height)
        .map_err(|e| HilError::Setup(format!("soak: model does not verify: {e}")))?;
    let policy = ModelPolicy::new(blob).map_err(|e| HilError::Setup(format!("soak: model: {e:?}")))?;
    let control = ControlLoop::new(policy, cfg.control_config(Some(info)))
        .map_err(|e| HilError::Setup(format!("soak: control loop refused the config: {e}")))?;
    let bus = InProcessBus::new(4096);
    let fw_bus = bus.endpoint();
    let sim_bus = bus.endpoint();
    let (publisher, source) = shared_frames(cfg.frames.width, cfg.frames.height);
    let period_us = u64::from(cfg.clock.control_period_ms) * 1000;
    let mut runner = Runner::new(control, fw_bus, source, ClockMode::Monotonic, period_us, cfg.frames.width, cfg.frames.height)
        .with_decide_on_arrival(cfg.clock.decide_on_arrival);
    let mut sim = sim_for(cfg, sim_bus)?;
    let stop_fw = AtomicBool::new(false);
    let stop_sim = AtomicBool::new(false);
    let clock = WallClockShared { start: Instant::now() };
    let mut renderer = Renderer::new(&Look::procedural(), RenderConfig::new(u32::from(cfg.frames.width), u32::from(cfg.frames.height)))?;
    let mut frame = Image { width: 0, height: 0, data: Vec::new() };
    let every_ticks = ((1e6 / opts.fps) / period_us as f64).round().max(1.0) as u32;
    let measured_ticks = (opts.duration.as_micros() as u64 / period_us).max(1);
    let expected_frames = measured_ticks / u64::from(every_ticks) + 2;
    let mut cam = StampedCamera { inner: InProcessCamera::new(publisher), clock: &clock, published: resident_vec(expected_frames as usize) };

    std::thread::scope(|s| -> HilResult<SoakReport> {
        let stop_ref = &stop_fw;
        let rt_cfg = &cfg.realtime;
        let fw = s.spawn(move || {
            // As the firmware binary does: last before the loop, on the loop's thread.
            let rt = realtime::apply(rt_cfg);
            while runner.step(stop_ref).is_some() {}
            runner.shutdown();
            (runner, rt)
        });
        let mut pacer = SharedPacer(&clock);
        // 1. arm (up to 3 s) and switch to auto.
        sim.send_fw(&FwMessage::Arm)?;
        let mut armed = false;
        for _ in 0..30 {
            serve(&mut sim, &mut pacer, None, ServeOptions { max_ticks: Some(10), ..ServeOptions::default() }, &stop_sim, |_, _| {}, |_, _| {})?;
            if sim.last_status.is_some_and(|st| st.state == FwState::Running) {
                armed = true;
                break;
            }
        }
        if !armed {
            stop_fw.store(true, Ordering::Relaxed);
            let _ = fw.join();
            return Err(HilError::Setup(format!("soak: the firmware did not arm within 3 s (status {:?})", sim.last_status)));
        }
        sim.send_fw(&FwMessage::SetMode(Mode::Auto))?;
        // 2. the measured run, camera on.
        let mut feed = CameraFeed {
            link: &mut cam,
            renderer: &mut renderer,
            frame: &mut frame,
            env: Env::new(EnvConfig::new(opts.task), opts.seed)?,
            rng: SimRng::from_seed(opts.seed ^ 0x50a4),
            every_ticks,
        };
        let t0 = clock.now_us();
        let mut probs_at: Vec<u64> = resident_vec(2 * expected_frames as usize);
        let rss_samples = (opts.duration.as_micros() / opts.rss_every.as_micros().max(1)) as usize + 2;
        let mut rss: Vec<(f64, u64)> = Vec::with_capacity(rss_samples);
        rss.resize(rss_samples, (f64::NAN, u64::MAX));
        rss.clear();
        let rss_ticks = (opts.rss_every.as_micros() as u64 / period_us).max(1);
        let warmup_ticks = (5_000_000 / period_us).min(measured_ticks / 4);
        let second = 1_000_000 / period_us;
        let st = serve(
            &mut sim,
            &mut pacer,
            Some(&mut feed),
            ServeOptions { max_ticks: Some(measured_ticks), ..ServeOptions::default() },
            &stop_sim,
            |now, f| {
                if f.raw_id() == ids::ACTION_PROBS as u32 {
                    probs_at.push(now);
                }
            },
            |_, st| {
                if st.ticks % second == 0 {
                    progress(st.ticks as f64 * period_us as f64 * 1e-6);
                }
                if st.ticks >= warmup_ticks && (st.ticks - warmup_ticks) % rss_ticks == 0
                    && let Some(k) = rss_kib()
                {
                    rss.push(((clock.now_us() - t0) as f64 * 1e-6, k));
                }
            },
        )?;
        drop(feed);
        let wall_s = (clock.now_us() - t0) as f64 * 1e-6;
        let final_state = sim.last_status.map(|s| s.state);
        stop_fw.store(true, Ordering::Relaxed);
        let (runner, realtime) = fw.join().map_err(|_| HilError::Setup("soak: the firmware thread panicked".into()))?;
        let (e2e_us, unanswered) = match_answers(&cam.published, &probs_at);
        Ok(SoakReport {
            wall_s,
            firmware: *runner.stats(),
            firmware_latency: runner.latency().clone(),
            decisions: u64::from(runner.control.counters().decisions),
            sim: st,
            frames_published: cam.published.len() as u64,
            e2e_us,
            frames_unanswered: unanswered,
            rss_kib: rss,
            final_state,
            inference: runner.inference().clone(),
            decide_on_arrival: cfg.clock.decide_on_arrival,
            realtime,
        })
    })
}

/// An empty vector whose whole capacity is already resident (written once), so filling
/// it during the run does not show up as RSS growth: the drift measured is the
/// firmware's and the simulator's, not the soak's own bookkeeping.
fn resident_vec(n: usize) -> Vec<u64> {
    let mut v = Vec::with_capacity(n);
    v.resize(n, u64::MAX);
    v.clear();
    v
}

/// Pairs each published frame with the first answer after it and before the next frame.
fn match_answers(published: &[u64], answers: &[u64]) -> (Vec<u64>, u64) {
    let mut out = Vec::with_capacity(published.len());
    let mut missed = 0;
    let mut j = 0;
    for (i, &t) in published.iter().enumerate() {
        let next = published.get(i + 1).copied().unwrap_or(u64::MAX);
        while j < answers.len() && answers[j] < t {
            j += 1;
        }
        if j < answers.len() && answers[j] < next {
            out.push(answers[j] - t);
            j += 1;
        } else {
            missed += 1;
        }
    }
    (out, missed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_pair_with_the_frame_before_them() {
        let (lat, missed) = match_answers(&[0, 100, 200, 300], &[40, 150, 160, 390]);
        assert_eq!(lat, vec![40, 50, 90]);
        assert_eq!(missed, 1, "frame at 200 got no answer before 300");
    }

    #[test]
    fn nearest_rank_quantiles() {
        let v = [5, 1, 4, 2, 3];
        assert_eq!(quantile(&v, 0.5), Some(3));
        assert_eq!(quantile(&v, 0.99), Some(5));
        assert_eq!(quantile(&v, 0.0), Some(1));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
