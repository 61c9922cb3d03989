//! `omnidrive-bench`: single-thread latency of the omnidrive runtime vs onnxruntime vs tract
//! on the same ONNX files, same machine, same run; medians, minima, ratios and % of this
//! core's measured FMA peak.
//!
//! ```text
//! cargo run --release -p omnidrive-onnx --features bench --bin omnidrive-bench -- \
//!     [--python .venv/bin/python] [--iters 200] [--plot out/bench/latency.png] [MODEL.onnx ...]
//! ```
//! The table is printed as Markdown and drawn as a PNG (one panel per model: median bar,
//! minimum tick, ratio to onnxruntime).
//! Without model arguments it exports the DisCoRL student (from ../shared/discorl, if
//! present) and a generated 64×64 CustomCNN student with `python -m omnidrive.export`.
//! onnxruntime is timed inside the venv's Python (`session.run` per call, which includes a
//! few µs of Python overhead per inference).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use omnidrive_onnx::frames::noise_frames;
use omnidrive_onnx::ort::{onnx_inputs, run_ort_script, write_inputs_npy};
#[cfg(feature = "tract")]
use omnidrive_onnx::tract_ref::TractModel;
use omnidrive_onnx::{CompileOptions, compile_file};
use omnidrive_runtime::{Isa, Model};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

#[derive(Debug, Clone, Copy)]
struct Stats {
    median_s: f64,
    min_s: f64,
}

fn stats(mut t: Vec<f64>) -> Stats {
    t.sort_by(f64::total_cmp);
    Stats {
        median_s: t[t.len() / 2],
        min_s: t[0],
    }
}

fn time_n(iters: usize, mut f: impl FnMut() -> Res<()>) -> Res<Stats> {
    time_prepared(iters, &mut (), |_| Ok(()), |_| f())
}

/// Times `f(state)` `iters` times after a warm-up, calling `prepare(state)` before every
/// call outside the timed region (the runtime's `run` consumes its input: `prepare` puts it
/// back).
fn time_prepared<S>(
    iters: usize,
    state: &mut S,
    mut prepare: impl FnMut(&mut S) -> Res<()>,
    mut f: impl FnMut(&mut S) -> Res<()>,
) -> Res<Stats> {
    for _ in 0..(iters / 10).max(3) {
        prepare(state)?;
        f(state)?;
    }
    let mut t = Vec::with_capacity(iters);
    for _ in 0..iters {
        prepare(state)?;
        let a = Instant::now();
        f(state)?;
        t.push(a.elapsed().as_secs_f64());
    }
    Ok(stats(t))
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

struct Row {
    model: String,
    engine: &'static str,
    s: Stats,
    macs: u64,
}

fn main() -> Res<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .ok_or("no workspace")?
        .to_path_buf();
    let mut python = root.join(".venv/bin/python");
    let mut iters = 200usize;
    let mut models: Vec<PathBuf> = Vec::new();
    let mut plot = root.join("out/bench/latency.png");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--python" => python = PathBuf::from(args.next().ok_or("--python needs a path")?),
            "--iters" => iters = args.next().ok_or("--iters needs a number")?.parse()?,
            "--plot" => plot = PathBuf::from(args.next().ok_or("--plot needs a path")?),
            "-h" | "--help" => {
                println!("omnidrive-bench [--python PY] [--iters N] [--plot PNG] [MODEL.onnx ...]");
                return Ok(());
            }
            _ => models.push(PathBuf::from(a)),
        }
    }
    if models.is_empty() {
        let dir = std::env::temp_dir().join("omnidrive-bench");
        std::fs::create_dir_all(&dir)?;
        let discorl = root.join("../shared/discorl/distillation_model.pkl");
        if discorl.exists() {
            let p = dir.join("discorl_224.onnx");
            export(
                &python,
                &root,
                &[
                    "--pickle",
                    discorl.to_str().ok_or("path")?,
                    "--input-norm",
                    "raw255",
                ],
                &p,
            )?;
            models.push(p);
        } else {
            println!("note: ../shared/discorl absent: DisCoRL student not benchmarked");
        }
        let p = dir.join("custom_cnn_64.onnx");
        export(
            &python,
            &root,
            &["--synth", "custom_cnn:64", "--input-norm", "imagenet"],
            &p,
        )?;
        models.push(p);
    }

    let isa = Isa::detect();
    let peak = omnidrive_runtime::bench::fma_peak_gflops(isa);
    println!(
        "single thread; runtime ISA {isa:?}; measured FMA peak {peak:.1} GFLOP/s; {iters} timed runs each"
    );
    let mut rows = Vec::new();
    for onnx in &models {
        let name = onnx
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("?")
            .to_string();
        let c = compile_file(onnx, &CompileOptions::default())?;
        let macs = c.report.macs;
        eprintln!(
            "{name}: {:.1} M MACs, arena {} B, blob {} B",
            macs as f64 / 1e6,
            c.report.arena_bytes,
            c.report.blob_bytes
        );
        let l = c.optimised.layout;
        let frames = noise_frames(l.image_height as usize, l.image_width as usize, 1, 9);

        // omnidrive runtime: run() on a preprocessed input (what the other two get), and the
        // firmware path infer() = preprocess + run, reported separately. run() consumes its
        // input, so the preprocessed tensor is copied back before every timed run (untimed).
        let model = Model::load(&c.blob).map_err(|e| e.to_string())?;
        let mut arena = vec![0f32; model.required_arena_len()];
        let f = &frames[0];
        let frame = omnidrive_runtime::Frame::rgb8(&f.rgb, f.width, f.height);
        model
            .preprocess(&frame, &mut arena)
            .map_err(|e| e.to_string())?;
        let input: Vec<f32> = model.input_mut(&mut arena).map_err(|e| e.to_string())?.to_vec();
        let s = time_prepared(
            iters,
            &mut arena,
            |a| {
                model.input_mut(a).map_err(|e| e.to_string())?.copy_from_slice(&input);
                Ok(())
            },
            |a| {
                std::hint::black_box(model.run_with_isa(isa, a).map_err(|e| e.to_string())?);
                Ok(())
            },
        )?;
        rows.push(Row {
            model: name.clone(),
            engine: "omnidrive",
            s,
            macs,
        });
        let s = time_n(iters, || {
            std::hint::black_box(model.infer(&frame, &mut arena).map_err(|e| e.to_string())?);
            Ok(())
        })?;
        rows.push(Row {
            model: name.clone(),
            engine: "omnidrive+pre",
            s,
            macs,
        });

        // onnxruntime, in the venv.
        let (dims, data) = onnx_inputs(&c, &frames)?;
        let npy = std::env::temp_dir().join(format!("omnidrive-bench-{name}.npy"));
        write_inputs_npy(&npy, &dims, data.clone())?;
        let out = run_ort_script(&python, onnx, &npy, &format!("bench:{iters}"))?;
        let secs: Vec<f64> = out
            .split("\"seconds\": [")
            .nth(1)
            .and_then(|s| s.split(']').next())
            .ok_or("unexpected onnxruntime output")?
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()?;
        rows.push(Row {
            model: name.clone(),
            engine: "onnxruntime",
            s: stats(secs),
            macs,
        });

        // tract.
        #[cfg(feature = "tract")]
        {
            let t = TractModel::load(onnx)?;
            let mut st = t.state()?;
            let s = time_n(iters, || {
                std::hint::black_box(st.run(&dims, &data)?);
                Ok(())
            })?;
            rows.push(Row {
                model: name.clone(),
                engine: "tract",
                s,
                macs,
            });
        }
        #[cfg(not(feature = "tract"))]
        eprintln!("(tract column: build with --features bench,tract)");
    }

    println!();
    println!(
        "| model | engine | median ms | min ms | vs onnxruntime (median) | GFLOP/s | % of FMA peak |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|");
    for r in &rows {
        let ort = rows
            .iter()
            .find(|o| o.model == r.model && o.engine == "onnxruntime")
            .map(|o| o.s.median_s)
            .unwrap_or(f64::NAN);
        let gf = 2.0 * r.macs as f64 / r.s.median_s / 1e9;
        println!(
            "| {} | {} | {:.3} | {:.3} | {:.2}x | {:.1} | {:.1} % |",
            r.model,
            r.engine,
            r.s.median_s * 1e3,
            r.s.min_s * 1e3,
            r.s.median_s / ort,
            gf,
            100.0 * gf / peak
        );
    }
    plot_rows(&plot, &rows, iters)?;
    println!("\nplot: {}", plot.display());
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
            .caption(format!("{model}: single-thread latency, {iters} runs (bar = median, tick = min)"), ("sans-serif", 18))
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
                Some(o) => format!("{}: {med:.3} ms  ({:.2}x onnxruntime)", r.engine, r.s.median_s / o),
                None => format!("{}: {med:.3} ms", r.engine),
            };
            chart.draw_series([Text::new(label, (med + xmax * 0.01, i as f64 + 0.35), ("sans-serif", 14))])?;
        }
    }
    root.present()?;
    Ok(())
}
