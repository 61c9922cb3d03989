//! Single-thread latency of the omnidrive runtime, per kernel ISA, with % of this core's
//! measured FMA peak. With no arguments it benchmarks synthetic DisCoRL-shaped students at
//! 224×224 and 64×64; otherwise each argument is a `.odm` blob path.
//!
//! `cargo run --release -p omnidrive-runtime --features std --bin omnidrive-rt-bench -- [--repeats N] [--isa avx512|avx2|neon|portable] [--profile] [blob.odm ...]`

use omnidrive_runtime::bench::{
    bench_blob, bench_preprocess, discorl_blob, fma_peak_gflops, thread_cpu_ns,
};
use omnidrive_runtime::{Isa, Model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut repeats = 50usize;
    if let Some(i) = args.iter().position(|a| a == "--repeats") {
        repeats = args.get(i + 1).ok_or("--repeats needs a number")?.parse()?;
        args.drain(i..i + 2);
    }
    let mut only: Option<Isa> = None;
    if let Some(i) = args.iter().position(|a| a == "--isa") {
        only = Some(match args.get(i + 1).map(String::as_str) {
            Some("avx512") => Isa::Avx512,
            Some("avx2") => Isa::Avx2Fma,
            Some("neon") => Isa::Neon,
            Some("portable") => Isa::Portable,
            _ => return Err("--isa takes avx512, avx2, neon or portable".into()),
        });
        args.drain(i..i + 2);
    }
    let profile = args.iter().any(|a| a == "--profile");
    args.retain(|a| a != "--profile");
    let mut models: Vec<(String, Vec<u8>)> = Vec::new();
    if args.is_empty() {
        models.push(("discorl-224 (random w.)".into(), discorl_blob(224, 64, 1)));
        models.push(("discorl-64 (random w.)".into(), discorl_blob(64, 64, 2)));
    }
    for path in &args {
        models.push((
            path.clone(),
            std::fs::read(path).map_err(|e| format!("{path}: {e}"))?,
        ));
    }
    let isas: Vec<Isa> = Isa::ALL
        .into_iter()
        .filter(|i| i.available() && only.is_none_or(|o| o == *i))
        .collect();
    if isas.is_empty() {
        return Err("the requested ISA is not available on this CPU".into());
    }
    println!("single-core FMA peak:");
    let peaks: Vec<(Isa, f64)> = isas.iter().map(|&i| (i, fma_peak_gflops(i))).collect();
    for (i, p) in &peaks {
        println!("  {i:?}: {p:.1} GFLOP/s");
    }
    let best_peak = peaks.iter().map(|p| p.1).fold(0.0, f64::max);
    println!(
        "{:<30} {:>8} {:>9} {:>8} {:>8} {:>8} {:>7} {:>7} {:>7} {:>9} {:>8}",
        "model",
        "isa",
        "median ms",
        "min ms",
        "cpu ms",
        "GFLOP/s",
        "%pk med",
        "%pk min",
        "%pk cpu",
        "arena KiB",
        "blob KiB"
    );
    for (name, blob) in &models {
        let model = Model::load(blob)?;
        let warmup = (repeats / 5).max(3);
        for &isa in &isas {
            let r = bench_blob(blob, isa, warmup, repeats)?;
            let pct = |secs: f64| 100.0 * 2.0 * r.macs as f64 / secs / 1e9 / best_peak;
            let cpu = r.cpu_mean_s.unwrap_or(f64::NAN);
            println!(
                "{:<30} {:>8} {:>9.3} {:>8.3} {:>8.3} {:>8.1} {:>6.1}% {:>6.1}% {:>6.1}% {:>9.1} {:>8.1}",
                name,
                format!("{isa:?}"),
                r.median_s * 1e3,
                r.min_s * 1e3,
                cpu * 1e3,
                r.gflops(),
                pct(r.median_s),
                pct(r.min_s),
                pct(cpu),
                model.required_arena_bytes() as f64 / 1024.0,
                blob.len() as f64 / 1024.0
            );
        }
        let spec = model.header().input_spec;
        let (pre_med, pre_min) = bench_preprocess(&model, 640, 480, repeats.min(50))?;
        println!(
            "  ({:.1} MMAC; preprocess 640x480 RGB8 -> {}x{}: median {:.3} ms, min {:.3} ms)",
            model.header().macs as f64 / 1e6,
            spec.height,
            spec.width,
            pre_med * 1e3,
            pre_min * 1e3
        );
        if profile {
            // Per op: fastest wall time, and mean on-CPU time (thread schedstat) per run.
            let mut arena = vec![0.0f32; model.required_arena_len()];
            let n = model.header().ops.len();
            let mut best = vec![f64::INFINITY; n];
            let mut cpu = vec![0.0; n];
            let mut t = vec![0.0; n];
            for _ in 0..repeats {
                model.run_profiled(isas[0], &mut arena, &mut t)?;
                for (b, x) in best.iter_mut().zip(&t) {
                    *b = b.min(*x);
                }
                let clock = || thread_cpu_ns().map_or(f64::NAN, |ns| ns as f64 / 1e9);
                model.run_timed(isas[0], &mut arena, &mut t, clock)?;
                for (c, x) in cpu.iter_mut().zip(&t) {
                    *c += x / repeats as f64;
                }
            }
            println!("    {:>9} {:>9}  op ({:?})", "min ms", "cpu ms", isas[0]);
            for ((op, b), c) in model.header().ops.iter().zip(&best).zip(&cpu) {
                let kind = format!("{:?}", op.kind);
                println!(
                    "    {:>9.3} {:>9.3}  {:?} -> {:?}  {}",
                    b * 1e3,
                    c * 1e3,
                    op.input.shape,
                    op.output.shape,
                    &kind[..kind.len().min(40)]
                );
            }
        }
    }
    Ok(())
}
