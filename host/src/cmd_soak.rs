//! `omnidrive soak`: the real-time soak benchmark — the firmware's main loop on its
//! monotonic clock runs the bundled student on 20 Hz camera frames of the simulated
//! robot for ten minutes (by default), and reports deadline misses, frame → CAN latency
//! (p50 / p99 / max) and RSS drift. Not part of the test run: it takes real time.
//!
//! ```text
//! cargo run --release -p omnidrive-host -- soak                   # 10 min at 20 Hz
//! omnidrive soak --minutes 1 --fps 30 --task TC --out out/soak-tc
//! omnidrive soak --realtime --out out/soak-rt       # + mlockall, SCHED_FIFO 50, last CPU
//! omnidrive soak --decide-on-tick --out out/soak-tick   # the old path, for comparison
//! ```
//!
//! Writes `soak.json` and `soak.png` (latency histogram + RSS over time) into `--out`.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use omnidrive_sim::Task;
use omnidrive_sim::hil::report_png::plot_soak;
use omnidrive_sim::hil::soak::{SoakOptions, SoakReport, run_soak};
use omnidrive_firmware::realtime::{Outcome, RealtimeReport};

use crate::cmd_demo::load_config;

/// `omnidrive soak` arguments.
#[derive(Args, Debug, Clone)]
pub struct SoakArgs {
    /// Measured minutes of real time.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Camera frames per second.
    #[arg(long, default_value_t = 20.0)]
    pub fps: f64,
    /// Task scene the camera shows.
    #[arg(long, default_value = "TR")]
    pub task: Task,
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Firmware configuration.
    #[arg(long, default_value = "config/firmware.hil.toml")]
    pub config: PathBuf,
    /// Student model blob.
    #[arg(long, default_value = "models/student.odm")]
    pub model: PathBuf,
    /// Output directory (soak.json, soak.png).
    #[arg(long, default_value = "out/soak")]
    pub out: PathBuf,
    /// Turn `[realtime]` on for the firmware thread: mlockall, SCHED_FIFO priority 50,
    /// pinned to the last CPU (over the config's `[realtime]`). Without the permissions
    /// the soak says which are missing and runs anyway.
    #[arg(long)]
    pub realtime: bool,
    /// Decide on each frame at the next control tick instead of on arrival
    /// (`clock.decide_on_arrival = false`), to compare the two.
    #[arg(long)]
    pub decide_on_tick: bool,
}

/// `omnidrive soak`.
pub fn soak(a: &SoakArgs) -> Result<()> {
    if !(a.minutes.is_finite() && a.minutes > 0.0) {
        bail!("--minutes {}: give a positive duration", a.minutes);
    }
    let mut cfg = load_config(&a.config)?;
    if a.realtime {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        cfg.realtime.lock_memory = true;
        cfg.realtime.fifo_priority = 50;
        cfg.realtime.cpus = vec![cpus - 1];
    }
    if a.decide_on_tick {
        cfg.clock.decide_on_arrival = false;
    }
    let blob = std::fs::read(&a.model).with_context(|| format!("reading model blob {}", a.model.display()))?;
    let opts = SoakOptions {
        duration: Duration::from_secs_f64(a.minutes * 60.0),
        fps: a.fps,
        task: a.task,
        seed: a.seed,
        ..SoakOptions::default()
    };
    println!(
        "soak: {} for {:.1} min of real time, {} camera at {} fps, firmware loop every {} ms (monotonic clock)",
        a.model.display(),
        a.minutes,
        a.task.name(),
        a.fps,
        cfg.clock.control_period_ms
    );
    let secs = opts.duration.as_secs();
    let pb = ProgressBar::new(secs);
    pb.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} s real time")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let r = run_soak(&cfg, &blob, &opts, |s| pb.set_position(s as u64))?;
    pb.finish_and_clear();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    print_report(&r, cfg.clock.control_period_ms);
    let json = a.out.join("soak.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report_json(&r))?)?;
    let png = a.out.join("soak.png");
    plot_soak(&png, &r)?;
    println!("-> {}\n-> {}", json.display(), png.display());
    Ok(())
}

fn ms(us: Option<u64>) -> String {
    us.map_or("-".into(), |v| format!("{:.2}", v as f64 / 1000.0))
}

fn print_report(r: &SoakReport, period_ms: u32) {
    let fw = &r.firmware;
    let l = &r.firmware_latency;
    println!("\n| measure | value |\n|---|---:|");
    println!("| real time measured | {:.1} s |", r.wall_s);
    println!("| firmware ticks | {} ({:.2} per {} ms period) |", fw.ticks, fw.ticks as f64 * f64::from(period_ms) / (r.wall_s * 1000.0), period_ms);
    println!(
        "| decisions | {} |",
        if r.decide_on_arrival { "on arrival" } else { "on the next tick" }
    );
    println!("| real-time settings | {} |", realtime_line(&r.realtime));
    println!("| firmware deadline misses (tick > 1 period late) | {} |", fw.overruns);
    println!("| simulator late ticks | {} (max {:.2} ms behind) |", r.sim.late_ticks, r.sim.max_late_us as f64 / 1000.0);
    println!("| camera frames published / taken by the firmware | {} / {} |", r.frames_published, fw.camera_frames);
    println!("| model decisions | {} |", r.decisions);
    println!("| frames without an answer before the next frame | {} |", r.frames_unanswered);
    println!(
        "| frame -> CAN inside the firmware p50 / p99 / max | {} / {} / {} ms |",
        ms(l.quantile_us(0.5)),
        ms(l.quantile_us(0.99)),
        ms(Some(l.max_us()))
    );
    let inf = &r.inference;
    println!(
        "| inference (policy's own timing) p50 / p99 / max | {} / {} / {} ms |",
        ms(inf.quantile_us(0.5)),
        ms(inf.quantile_us(0.99)),
        ms(Some(inf.max_us()))
    );
    println!(
        "| frame published -> Fw_Action_Probs on the bus p50 / p99 / max | {} / {} / {} ms |",
        ms(r.e2e_quantile_us(0.5)),
        ms(r.e2e_quantile_us(0.99)),
        ms(r.e2e_quantile_us(1.0))
    );
    let (first, last) = (r.rss_kib.first().map(|x| x.1), r.rss_kib.last().map(|x| x.1));
    let peak = r.rss_kib.iter().map(|x| x.1).max();
    println!(
        "| RSS after warm-up first / last / peak (drift) | {} / {} / {} KiB ({:+} KiB) |",
        first.unwrap_or(0),
        last.unwrap_or(0),
        peak.unwrap_or(0),
        r.rss_drift_kib()
    );
    println!("| RSS drift over the second half | {:+} KiB |", r.rss_drift_second_half_kib());
    println!("| CAN frames rx / tx / errors | {} / {} / {} |", fw.rx_frames, fw.tx_frames, fw.rx_errors + fw.tx_errors + fw.bus_errors);
    println!("| firmware state at the end | {:?} |", r.final_state);
}

fn outcome(o: &Outcome) -> String {
    match o {
        Outcome::Off => "off".into(),
        Outcome::Applied => "applied".into(),
        Outcome::Refused(why) => format!("refused: {why}"),
    }
}

fn realtime_line(r: &RealtimeReport) -> String {
    format!(
        "mlockall {}, SCHED_FIFO {}, affinity {}",
        outcome(&r.lock_memory),
        outcome(&r.fifo),
        outcome(&r.affinity)
    )
}

fn report_json(r: &SoakReport) -> serde_json::Value {
    let l = &r.firmware_latency;
    let inf = &r.inference;
    serde_json::json!({
        "machine": {
            "cpu": omnidrive_runtime::bench::cpu_model(),
            "logical_cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            "arch": std::env::consts::ARCH,
        },
        "wall_s": r.wall_s,
        "decide_on_arrival": r.decide_on_arrival,
        "realtime": {
            "lock_memory": outcome(&r.realtime.lock_memory),
            "fifo": outcome(&r.realtime.fifo),
            "affinity": outcome(&r.realtime.affinity),
            "prefaulted_stack_bytes": r.realtime.prefaulted_stack_bytes,
        },
        "inference_us": {"p50": inf.quantile_us(0.5), "p99": inf.quantile_us(0.99), "max": inf.max_us(), "count": inf.count()},
        "firmware": {
            "ticks": r.firmware.ticks, "overruns": r.firmware.overruns,
            "camera_frames": r.firmware.camera_frames, "frame_errors": r.firmware.frame_errors,
            "rx_frames": r.firmware.rx_frames, "tx_frames": r.firmware.tx_frames,
            "rx_errors": r.firmware.rx_errors, "tx_errors": r.firmware.tx_errors,
            "decided_on_arrival": r.firmware.decided_on_arrival,
            "latency_us": {"p50": l.quantile_us(0.5), "p99": l.quantile_us(0.99), "max": l.max_us(), "count": l.count()},
        },
        "decisions": r.decisions,
        "sim": {"ticks": r.sim.ticks, "late_ticks": r.sim.late_ticks, "max_late_us": r.sim.max_late_us},
        "frames_published": r.frames_published,
        "frames_unanswered": r.frames_unanswered,
        "e2e_latency_us": {"p50": r.e2e_quantile_us(0.5), "p99": r.e2e_quantile_us(0.99), "max": r.e2e_quantile_us(1.0), "count": r.e2e_us.len()},
        "rss_kib": r.rss_kib,
        "rss_drift_kib": r.rss_drift_kib(),
        "rss_drift_second_half_kib": r.rss_drift_second_half_kib(),
        "final_state": r.final_state.map(|s| format!("{s:?}")),
    })
}
