//! `omnidrive-bench`: single-thread latency of the omnidrive runtime vs onnxruntime (and
//! tract with `--features tract`) on the same ONNX files and the same input tensors, in
//! one process, interleaved: every repeat times each engine for `--iters` runs in turn,
//! so a slow phase of a noisy machine hits all engines alike. Medians and minima over all
//! timed runs, ratios to onnxruntime, GFLOP/s and % of this core's measured FMA peak.
//!
//! ```text
//! cargo run --release -p omnidrive-onnx --features bench --bin omnidrive-bench -- \
//!     [--ort-lib .venv/.../libonnxruntime.so.1.32.0] [--repeats 9] [--iters 30] \
//!     [--json out/bench/bench.json] [--plot out/bench/latency.png] \
//!     [--max-slowdown 1.5] [MODEL.onnx ...]
//! ```
//! Without model arguments: the bundled student (`models/student.onnx`, 64×64) and the
//! published DisCoRL student (224×224, exported from `../shared/discorl` with
//! `python -m omnidrive.export`, if present).
//!
//! * The runtime's `run` consumes its input (the arena planner reuses the input's memory
//!   for later activations), so the preprocessed tensor is copied back before every timed
//!   run, outside the timer; onnxruntime and tract get the same tensor, which their `run`
//!   leaves intact. `omnidrive+pre` times the firmware's path, `infer` = preprocessing of
//!   the camera frame + `run`.
//! * onnxruntime runs in this process through the `ort` crate with the venv's
//!   `libonnxruntime.so` (loaded at run time: `--ort-lib`, else `ORT_DYLIB_PATH`, else
//!   found under `.venv`): one intra-op and one inter-op thread, sequential execution, all
//!   graph optimisations — the settings `omnidrive verify` uses from Python.
//! * `--max-slowdown R` exits non-zero if the runtime's median is more than R× the
//!   onnxruntime median on any model: a ratio within one run, never an absolute time.
//! * The JSON (`--json`) holds the machine (CPU model from /proc/cpuinfo, cores, ISA,
//!   measured FMA peak), every engine's median/min/per-repeat medians and the ratios;
//!   `scripts/bench-table` turns it into the docs' table.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use omnidrive_onnx::frames::noise_frames;
use omnidrive_onnx::ort::onnx_inputs;
#[cfg(feature = "tract")]
use omnidrive_onnx::tract_ref::TractModel;
use omnidrive_onnx::{CompileOptions, compile_file};
use omnidrive_runtime::bench::cpu_model;
use omnidrive_runtime::{Isa, Model};
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::Tensor;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// The engine name of the preprocessing timing (640×480 RGB8 → the model's input).
const PREPROCESS_VGA: &str = "preprocess 640x480";

#[derive(Debug, Clone, Copy)]
struct Stats {
    median_s: f64,
    min_s: f64,
}

fn stats(t: &[f64]) -> Stats {
    let mut t = t.to_vec();
    t.sort_by(f64::total_cmp);
    Stats {
        median_s: t[t.len() / 2],
        min_s: t[0],
    }
}

/// One engine under test: `prepare` puts its input back (untimed), `run` is timed.
struct Engine<'a> {
    name: String,
    prepare: Box<dyn FnMut() -> Res<()> + 'a>,
    run: Box<dyn FnMut() -> Res<()> + 'a>,
    /// Every timed run, seconds.
    times: Vec<f64>,
    /// Median of each repeat, seconds.
    repeat_medians: Vec<f64>,
}

impl<'a> Engine<'a> {
    fn new(
        name: impl Into<String>,
        prepare: impl FnMut() -> Res<()> + 'a,
        run: impl FnMut() -> Res<()> + 'a,
    ) -> Self {
        Self {
            name: name.into(),
            prepare: Box::new(prepare),
            run: Box::new(run),
            times: Vec::new(),
            repeat_medians: Vec::new(),
        }
    }

    /// `iters` timed runs, each after an untimed `prepare`.
    fn time(&mut self, iters: usize) -> Res<()> {
        let mut t = Vec::with_capacity(iters);
        for _ in 0..iters {
            (self.prepare)()?;
            let a = Instant::now();
            (self.run)()?;
            t.push(a.elapsed().as_secs_f64());
        }
        self.repeat_medians.push(stats(&t).median_s);
        self.times.extend(t);
        Ok(())
    }
}

/// Warm-up, then `repeats` rounds in which every engine runs `iters` times in turn.
fn interleave(engines: &mut [Engine<'_>], repeats: usize, iters: usize) -> Res<()> {
    for e in engines.iter_mut() {
        e.time(iters.div_ceil(2).max(3))?;
        e.times.clear();
        e.repeat_medians.clear();
    }
    for r in 0..repeats {
        // Rotate the order so no engine always runs right after another one.
        let n = engines.len();
        for k in 0..n {
            engines[(r + k) % n].time(iters)?;
        }
    }
    Ok(())
}

fn export(python: &Path, root: &Path, args: &[&str], out: &Path) -> Res<()> {
    if out.exists() {
        return Ok(());
    }
    let st = Command::new(python)
        .current_dir(root.join("host/python"))
        .args(["-m", "omnidrive.export"])
        .args(args)
        .arg("-o")
        .arg(out)
        .status()?;
    if !st.success() {
        return Err(format!("python -m omnidrive.export {args:?} failed").into());
    }
    Ok(())
}

/// The venv's onnxruntime library: `ORT_DYLIB_PATH`, else the newest
/// `.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*`.
fn find_ort_lib(root: &Path) -> Res<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return Ok(PathBuf::from(p));
    }
    let lib = root.join(".venv/lib");
    let mut found = Vec::new();
    for py in std::fs::read_dir(&lib).map_err(|e| format!("{}: {e} (run scripts/setup-python, or pass --ort-lib)", lib.display()))? {
        let capi = py?.path().join("site-packages/onnxruntime/capi");
        if let Ok(rd) = std::fs::read_dir(&capi) {
            for f in rd {
                let f = f?.path();
                let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
                if name.starts_with("libonnxruntime.so") {
                    found.push(f);
                }
            }
        }
    }
    found.sort();
    found.pop().ok_or_else(|| {
        format!(
            "no libonnxruntime.so under {}/python3*/site-packages/onnxruntime/capi: install the venv \
             (scripts/setup-python) or pass --ort-lib / set ORT_DYLIB_PATH",
            lib.display()
        )
        .into()
    })
}

struct Row {
    model: String,
    engine: String,
    s: Stats,
    repeat_medians: Vec<f64>,
    macs: u64,
}

fn main() -> Res<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .ok_or("no workspace")?
        .to_path_buf();
    let mut python = root.join(".venv/bin/python");
    let mut ort_lib: Option<PathBuf> = None;
    let mut repeats = 9usize;
    let mut iters = 30usize;
    let mut models: Vec<PathBuf> = Vec::new();
    let mut plot = root.join("out/bench/latency.png");
    let mut json: Option<PathBuf> = None;
    let mut max_slowdown: Option<f64> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = |what: &str| args.next().ok_or_else(|| format!("{a} needs {what}"));
        match a.as_str() {
            "--python" => python = PathBuf::from(val("a path")?),
            "--ort-lib" => ort_lib = Some(PathBuf::from(val("a path")?)),
            "--repeats" => repeats = val("a number")?.parse()?,
            "--iters" => iters = val("a number")?.parse()?,
            "--plot" => plot = PathBuf::from(val("a path")?),
            "--json" => json = Some(PathBuf::from(val("a path")?)),
            "--max-slowdown" => max_slowdown = Some(val("a ratio")?.parse()?),
            "-h" | "--help" => {
                println!(
                    "omnidrive-bench [--ort-lib LIB] [--python PY] [--repeats N] [--iters N] [--json FILE] [--plot PNG] [--max-slowdown R] [MODEL.onnx ...]\n\n\
                     examples:\n  omnidrive-bench                                  # bundled + DisCoRL students\n  \
                     omnidrive-bench --repeats 3 --iters 10 --max-slowdown 1.5   # the CI gate\n  \
                     omnidrive-bench --json out/bench/bench.json && scripts/bench-table out/bench/bench.json"
                );
                return Ok(());
            }
            _ if a.starts_with('-') => return Err(format!("unknown option {a} (see --help)").into()),
            _ => models.push(PathBuf::from(a)),
        }
    }
    if repeats == 0 || iters == 0 {
        return Err("--repeats and --iters must be at least 1".into());
    }
    if models.is_empty() {
        models.push(root.join("models/student.onnx"));
        let discorl = root.join("../shared/discorl/distillation_model.pkl");
        if discorl.exists() {
            let dir = std::env::temp_dir().join("omnidrive-bench");
            std::fs::create_dir_all(&dir)?;
            let p = dir.join("discorl_224.onnx");
            export(
                &python,
                &root,
                &["--pickle", discorl.to_str().ok_or("path")?, "--input-norm", "raw255"],
                &p,
            )?;
            models.push(p);
        } else {
            println!("note: ../shared/discorl absent: the DisCoRL student is not benchmarked");
        }
    }
    let ort_lib = match ort_lib {
        Some(p) => p,
        None => find_ort_lib(&root)?,
    };
    let ort_env = ort::init_from(&ort_lib)
        .map_err(|e| format!("loading onnxruntime from {}: {e}", ort_lib.display()))?
        .build()
        .map_err(|e| format!("onnxruntime environment: {e}"))?;

    let isa = Isa::detect();
    let peak = omnidrive_runtime::bench::fma_peak_gflops(isa);
    let simd: Vec<Isa> = Isa::ALL
        .into_iter()
        .filter(|i| i.available() && *i != Isa::Portable)
        .collect();
    println!(
        "{}; single thread; runtime ISA {isa:?} (also timed: {simd:?}); measured FMA peak {peak:.1} GFLOP/s; \
         {repeats} interleaved repeats x {iters} timed runs per engine; onnxruntime {}",
        cpu_model(),
        ort_lib.display()
    );
    let mut rows = Vec::new();
    for onnx in &models {
        let name = onnx.file_stem().and_then(|s| s.to_str()).unwrap_or("?").to_string();
        let c = compile_file(onnx, &CompileOptions::default())
            .map_err(|e| format!("{}: {e}", onnx.display()))?;
        let macs = c.report.macs;
        eprintln!(
            "{name}: {:.1} M MACs, arena {} B, blob {} B",
            macs as f64 / 1e6,
            c.report.arena_bytes,
            c.report.blob_bytes
        );
        let l = c.optimised.layout;
        let frames = noise_frames(l.image_height as usize, l.image_width as usize, 1, 9);
        let f = &frames[0];
        let frame = omnidrive_runtime::Image::rgb8(&f.rgb, f.width, f.height);

        // The runtime: one arena per ISA variant, the preprocessed input kept aside.
        let model = Model::load(&c.blob).map_err(|e| e.to_string())?;
        let mut input_arena = vec![0f32; model.required_arena_len()];
        model.preprocess(&frame, &mut input_arena).map_err(|e| e.to_string())?;
        let input: Vec<f32> = model.input_mut(&mut input_arena).map_err(|e| e.to_string())?.to_vec();
        let arenas: Vec<std::cell::RefCell<Vec<f32>>> = (0..=simd.len())
            .map(|_| std::cell::RefCell::new(vec![0f32; model.required_arena_len()]))
            .collect();

        // onnxruntime and tract: the same tensor, built once.
        let (dims, data) = onnx_inputs(&c, &frames)?;
        let mut session = Session::builder(&ort_env)
            .map_err(|e| e.to_string())?
            .with_intra_threads(1)
            .map_err(|e| e.to_string())?
            .with_inter_threads(1)
            .map_err(|e| e.to_string())?
            .with_parallel_execution(false)
            .map_err(|e| e.to_string())?
            .with_optimization_level(GraphOptimizationLevel::All)
            .map_err(|e| e.to_string())?
            .commit_from_file(onnx)
            .map_err(|e| format!("onnxruntime refused {}: {e}", onnx.display()))?;
        let tensor = Tensor::from_array((dims.clone(), data.clone())).map_err(|e| e.to_string())?;
        let session = std::cell::RefCell::new(&mut session);
        #[cfg(feature = "tract")]
        let tract = {
            let t = TractModel::load(onnx)?;
            std::cell::RefCell::new(t.state()?)
        };

        // The firmware's preprocessing of a VGA camera frame into this model's input.
        let vga = noise_frames(480, 640, 1, 11).remove(0);
        let vga_frame = omnidrive_runtime::Image::rgb8(&vga.rgb, vga.width, vga.height);
        let mut engines: Vec<Engine<'_>> = Vec::new();
        for (k, variant) in simd.iter().enumerate() {
            let (arena, model, input) = (&arenas[k], &model, &input);
            let label = if *variant == isa { "omnidrive".to_string() } else { format!("omnidrive[{variant:?}]") };
            engines.push(Engine::new(
                label,
                move || {
                    model.input_mut(&mut arena.borrow_mut()).map_err(|e| e.to_string())?.copy_from_slice(input);
                    Ok(())
                },
                move || {
                    std::hint::black_box(model.run_with_isa(*variant, &mut arena.borrow_mut()).map_err(|e| e.to_string())?);
                    Ok(())
                },
            ));
        }
        {
            let (arena, model, frame) = (&arenas[simd.len()], &model, &frame);
            engines.push(Engine::new(
                "omnidrive+pre",
                || Ok(()),
                move || {
                    std::hint::black_box(model.infer(frame, &mut arena.borrow_mut()).map_err(|e| e.to_string())?);
                    Ok(())
                },
            ));
        }
        {
            let (arena, model, vga_frame) = (&arenas[0], &model, &vga_frame);
            engines.push(Engine::new(
                PREPROCESS_VGA,
                || Ok(()),
                move || {
                    model.preprocess(vga_frame, &mut arena.borrow_mut()).map_err(|e| e.to_string())?;
                    std::hint::black_box(&arena);
                    Ok(())
                },
            ));
        }
        {
            let (session, tensor) = (&session, &tensor);
            engines.push(Engine::new(
                "onnxruntime",
                || Ok(()),
                move || {
                    let mut s = session.borrow_mut();
                    let out = s.run(ort::inputs![tensor]).map_err(|e| e.to_string())?;
                    std::hint::black_box(&out);
                    Ok(())
                },
            ));
        }
        #[cfg(feature = "tract")]
        {
            let (tract, dims, data) = (&tract, &dims, &data);
            engines.push(Engine::new("tract", || Ok(()), move || {
                std::hint::black_box(tract.borrow_mut().run(dims, data)?);
                Ok(())
            }));
        }
        #[cfg(not(feature = "tract"))]
        eprintln!("(tract column: build with --features bench,tract)");

        interleave(&mut engines, repeats, iters)?;
        for e in &engines {
            rows.push(Row {
                model: name.clone(),
                engine: e.name.clone(),
                s: stats(&e.times),
                repeat_medians: e.repeat_medians.clone(),
                macs,
            });
        }
    }

    println!();
    println!("| model | engine | median ms | min ms | onnxruntime / engine (median) | GFLOP/s | % of FMA peak |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    let ort_median = |model: &str| {
        rows.iter()
            .find(|o| o.model == model && o.engine == "onnxruntime")
            .map(|o| o.s.median_s)
            .unwrap_or(f64::NAN)
    };
    let mut json_models = Vec::new();
    let mut failures = Vec::new();
    let mut json_pre = Vec::new();
    for r in rows.iter().filter(|r| r.engine == PREPROCESS_VGA) {
        json_pre.push(serde_json::json!({
            "model": r.model, "frame": "640x480 RGB8",
            "median_ms": r.s.median_s * 1e3, "min_ms": r.s.min_s * 1e3,
            "repeat_medians_ms": r.repeat_medians.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
        }));
    }
    for r in rows.iter().filter(|r| r.engine != PREPROCESS_VGA) {
        let gf = 2.0 * r.macs as f64 / r.s.median_s / 1e9;
        let speedup = ort_median(&r.model) / r.s.median_s;
        println!(
            "| {} | {} | {:.3} | {:.3} | {:.2}x | {:.1} | {:.1} % |",
            r.model,
            r.engine,
            r.s.median_s * 1e3,
            r.s.min_s * 1e3,
            speedup,
            gf,
            100.0 * gf / peak
        );
        if r.engine == "omnidrive"
            && let Some(limit) = max_slowdown
            && 1.0 / speedup > limit
        {
            failures.push(format!(
                "{}: the runtime's median is {:.2}x onnxruntime's (limit {limit}x)",
                r.model,
                1.0 / speedup
            ));
        }
        json_models.push(serde_json::json!({
            "model": r.model, "engine": r.engine, "macs": r.macs,
            "median_ms": r.s.median_s * 1e3, "min_ms": r.s.min_s * 1e3,
            "repeat_medians_ms": r.repeat_medians.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
            "onnxruntime_over_engine": speedup, "gflops": gf, "pct_fma_peak": 100.0 * gf / peak,
        }));
    }
    if let Some(path) = &json {
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d)?;
        }
        let doc = serde_json::json!({
            "machine": {
                "cpu": cpu_model(),
                "logical_cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
                "arch": std::env::consts::ARCH,
                "isa": format!("{isa:?}"),
                "isas_timed": simd.iter().map(|i| format!("{i:?}")).collect::<Vec<_>>(),
                "fma_peak_gflops": peak,
            },
            "settings": {
                "threads": 1, "repeats": repeats, "iters": iters,
                "onnxruntime_lib": ort_lib.display().to_string(),
                "interleaved": true, "input_restored_before_each_run": true,
            },
            "rows": json_models,
            "preprocess": json_pre,
            "max_slowdown": max_slowdown,
            "failures": failures,
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)?;
        println!("\njson: {}", path.display());
    }
    println!();
    for r in rows.iter().filter(|r| r.engine == PREPROCESS_VGA) {
        println!(
            "{}: preprocessing a 640x480 RGB8 frame into its input: median {:.3} ms, min {:.3} ms",
            r.model,
            r.s.median_s * 1e3,
            r.s.min_s * 1e3
        );
    }
    let rows: Vec<Row> = rows.into_iter().filter(|r| r.engine != PREPROCESS_VGA).collect();
    plot_rows(&plot, &rows, repeats * iters)?;
    println!("plot: {}", plot.display());
    if !failures.is_empty() {
        for f in &failures {
            eprintln!("FAIL: {f}");
        }
        return Err(format!("{} model(s) over the --max-slowdown limit", failures.len()).into());
    }
    Ok(())
}

/// One panel per model: a bar per engine at its median latency, a black tick at its
/// minimum, the ratio to onnxruntime's median as the label.
fn plot_rows(path: &Path, rows: &[Row], iters: usize) -> Res<()> {
    use plotters::prelude::*;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    let mut models: Vec<&str> = Vec::new();
    for r in rows {
        if !models.contains(&r.model.as_str()) {
            models.push(&r.model);
        }
    }
    let root = BitMapBackend::new(path, (900, 300 * models.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((models.len().max(1), 1));
    for (panel, model) in panels.iter().zip(&models) {
        let rs: Vec<&Row> = rows.iter().filter(|r| r.model == *model).collect();
        let ort = rs.iter().find(|r| r.engine == "onnxruntime").map(|r| r.s.median_s);
        let xmax = rs.iter().map(|r| r.s.median_s * 1e3).fold(0.0, f64::max) * 1.6;
        let n = rs.len();
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{model}: single-thread latency, {iters} interleaved runs (bar = median, tick = min)"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(10)
            .build_cartesian_2d(0.0..xmax.max(1e-3), 0.0..n as f64)?;
        chart.configure_mesh().disable_y_mesh().y_labels(0).x_desc("ms").draw()?;
        for (i, r) in rs.iter().enumerate() {
            let y0 = i as f64 + 0.15;
            let y1 = i as f64 + 0.85;
            let med = r.s.median_s * 1e3;
            let colour = if r.engine.starts_with("omnidrive") { BLUE.mix(0.7) } else { RGBColor(150, 150, 150).mix(0.9) };
            chart.draw_series([Rectangle::new([(0.0, y0), (med, y1)], colour.filled())])?;
            let min = r.s.min_s * 1e3;
            chart.draw_series([PathElement::new(vec![(min, y0), (min, y1)], BLACK.stroke_width(3))])?;
            let label = match ort {
                Some(o) => format!("{}: {med:.3} ms  ({:.2}x onnxruntime's time)", r.engine, r.s.median_s / o),
                None => format!("{}: {med:.3} ms", r.engine),
            };
            chart.draw_series([Text::new(label, (med + xmax * 0.01, i as f64 + 0.35), ("sans-serif", 14))])?;
        }
    }
    root.present()?;
    Ok(())
}
