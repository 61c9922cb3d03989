//! `omnidrive verify`: the compiled blob on the runtime vs tract vs onnxruntime (and the
//! `f64` reference interpreter, and optionally stored reference logits) on the same frames.
//!
//! onnxruntime runs in the project's Python venv (`onnxruntime` from PyPI, one thread); the
//! inputs are built here and handed over as `.npy`, so both sides see identical tensors.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::Command;

use ndarray::{ArrayD, IxDyn};
use omnidrive_runtime::Model;

use crate::compile::{CompileOptions, Compiled, compile_onnx};
use crate::frames::{self, Agreement, Frame, compare, noise_frames, onnx_input, widen};
use crate::run::{run_reference, run_runtime};
use crate::tract_ref::TractModel;

/// Parity tolerances of the project: 1e-4 relative or 1e-3 absolute.
pub const REL: f64 = 1e-4;
/// See [`REL`].
pub const ABS: f64 = 1e-3;

/// Why verification could not run (a parity *failure* is a report, not an error).
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// Compile failed.
    #[error(transparent)]
    Compile(#[from] crate::CompileError),
    /// Frames or logits file.
    #[error(transparent)]
    Frames(#[from] frames::FramesError),
    /// tract failed.
    #[error(transparent)]
    Tract(#[from] crate::tract_ref::TractError),
    /// The runtime refused the blob or the frame.
    #[error(transparent)]
    Runtime(#[from] crate::run::RunFailed),
    /// The onnxruntime subprocess failed.
    #[error("onnxruntime via {python}: {why}")]
    OnnxRuntime {
        /// Interpreter used.
        python: String,
        /// What happened.
        why: String,
    },
    /// File I/O.
    #[error("{0}")]
    Io(String),
}

/// Logits of every engine on every frame, and their agreement.
#[derive(Debug, Clone)]
pub struct VerifyReport {
    /// Frames used.
    pub frames: usize,
    /// Engine name → logits per frame.
    pub logits: Vec<(String, Vec<Vec<f64>>)>,
    /// `(engine, baseline, agreement)`.
    pub rows: Vec<(String, String, Agreement)>,
}

impl VerifyReport {
    /// Every comparison within tolerance with 100 % argmax agreement.
    pub fn all_ok(&self) -> bool {
        self.rows.iter().all(|(_, _, a)| a.within_tolerance && a.argmax_agreement == 1.0)
    }
    /// The agreement of `engine` against `baseline`.
    pub fn get(&self, engine: &str, baseline: &str) -> Option<Agreement> {
        self.rows.iter().find(|(e, b, _)| e == engine && b == baseline).map(|r| r.2)
    }
}

impl fmt::Display for VerifyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} frames; tolerance: |d| <= max({ABS:e}, {REL:e}*|ref|)", self.frames)?;
        for (e, b, a) in &self.rows {
            writeln!(f, "  {e:>12} vs {b:<12} {a}")?;
        }
        Ok(())
    }
}

/// The ONNX inputs for `frames`, stacked as `(N, …)`.
pub fn onnx_inputs(c: &Compiled, frames: &[Frame]) -> Result<(Vec<usize>, Vec<f32>), VerifyError> {
    let spec = Model::load(&c.blob).map_err(crate::run::RunFailed::from_load)?.header().input_spec;
    let mut dims = Vec::new();
    let mut data = Vec::new();
    for f in frames {
        let (d, x) = onnx_input(&spec, &c.optimised.layout, f);
        dims = d;
        data.extend(x);
    }
    dims[0] = frames.len();
    Ok((dims, data))
}

/// tract on the ONNX file.
pub fn run_tract(onnx: &Path, c: &Compiled, frames: &[Frame]) -> Result<Vec<Vec<f64>>, VerifyError> {
    let m = TractModel::load(onnx)?;
    let (dims, data) = onnx_inputs(c, frames)?;
    let per = data.len() / frames.len().max(1);
    let mut one = dims.clone();
    one[0] = 1;
    let mut st = m.state()?;
    data.chunks(per)
        .map(|x| Ok(st.run(&one, x)?.iter().map(|&v| v as f64).collect()))
        .collect()
}

/// The Python program that runs onnxruntime on `.npy` inputs (one thread). With a third
/// argument `bench:N` it times N runs of the first input and prints the seconds as JSON.
pub const ORT_SCRIPT: &str = r#"
import json, sys, time
import numpy as np, onnxruntime as ort
so = ort.SessionOptions(); so.intra_op_num_threads = 1; so.inter_op_num_threads = 1
so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
s = ort.InferenceSession(sys.argv[1], so, providers=["CPUExecutionProvider"])
name = s.get_inputs()[0].name
x = np.load(sys.argv[2]).astype(np.float32)
if sys.argv[3].startswith("bench:"):
    n = int(sys.argv[3][6:]); one = {name: x[:1]}
    for _ in range(max(3, n // 10)): s.run(None, one)
    t = []
    for _ in range(n):
        a = time.perf_counter(); s.run(None, one); t.append(time.perf_counter() - a)
    print(json.dumps({"onnxruntime": ort.__version__, "seconds": t}))
else:
    np.save(sys.argv[3], np.concatenate([s.run(None, {name: x[i:i+1]})[0] for i in range(len(x))]))
"#;

fn scratch_dir() -> Result<PathBuf, VerifyError> {
    let d = std::env::temp_dir().join(format!("omnidrive-verify-{}", std::process::id()));
    std::fs::create_dir_all(&d).map_err(|e| VerifyError::Io(format!("{}: {e}", d.display())))?;
    Ok(d)
}

/// Writes the stacked ONNX inputs as `.npy` for the onnxruntime script.
pub fn write_inputs_npy(path: &Path, dims: &[usize], data: Vec<f32>) -> Result<(), VerifyError> {
    let arr = ArrayD::from_shape_vec(IxDyn(dims), data).map_err(|e| VerifyError::Io(e.to_string()))?;
    ndarray_npy::write_npy(path, &arr).map_err(|e| VerifyError::Io(format!("{}: {e}", path.display())))
}

/// Runs `ORT_SCRIPT` with `python`; returns its stdout.
pub fn run_ort_script(python: &Path, onnx: &Path, inputs: &Path, mode: &str) -> Result<String, VerifyError> {
    let out = Command::new(python)
        .arg("-c")
        .arg(ORT_SCRIPT)
        .arg(onnx)
        .arg(inputs)
        .arg(mode)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .map_err(|e| VerifyError::OnnxRuntime { python: python.display().to_string(), why: format!("cannot start: {e} (run scripts/setup-python)") })?;
    if !out.status.success() {
        return Err(VerifyError::OnnxRuntime {
            python: python.display().to_string(),
            why: String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// onnxruntime on the ONNX file, in the Python venv.
pub fn run_onnxruntime(python: &Path, onnx: &Path, c: &Compiled, frames: &[Frame]) -> Result<Vec<Vec<f64>>, VerifyError> {
    let dir = scratch_dir()?;
    let (dims, data) = onnx_inputs(c, frames)?;
    let inp = dir.join("inputs.npy");
    let outp = dir.join("logits.npy");
    write_inputs_npy(&inp, &dims, data)?;
    run_ort_script(python, onnx, &inp, outp.to_str().unwrap_or("logits.npy"))?;
    let arr: ndarray::Array2<f32> = ndarray_npy::read_npy(&outp).map_err(|e| VerifyError::Io(format!("{}: {e}", outp.display())))?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(arr.outer_iter().map(|r| r.iter().map(|&v| v as f64).collect()).collect())
}

/// Compiles `onnx` and compares runtime, tract, onnxruntime and the f64 interpreter on the
/// frames (from `frames_npz`'s `frames_hwc_rgb_u8`, or 8 noise frames), and against the
/// npz's `reference_key` logits when given.
pub fn verify_file(
    onnx: &Path,
    frames_npz: Option<&Path>,
    reference_key: Option<&str>,
    python: &Path,
    opts: &CompileOptions,
) -> Result<VerifyReport, VerifyError> {
    let bytes = std::fs::read(onnx).map_err(|e| VerifyError::Io(format!("{}: {e}", onnx.display())))?;
    let name = onnx.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    let c = compile_onnx(&bytes, name, opts)?;
    let l = c.optimised.layout;
    let frames = match frames_npz {
        Some(p) => frames::read_npz_frames(p, "frames_hwc_rgb_u8")?,
        None => noise_frames(l.image_height as usize, l.image_width as usize, 8, 1),
    };
    let mut logits = vec![
        ("runtime".to_string(), run_runtime(&c.blob, &frames)?),
        ("tract".to_string(), run_tract(onnx, &c, &frames)?),
        ("onnxruntime".to_string(), run_onnxruntime(python, onnx, &c, &frames)?),
        ("f64-interp".to_string(), run_reference(&c, &frames)?),
    ];
    let mut rows = Vec::new();
    let baseline = match (frames_npz, reference_key) {
        (Some(p), Some(k)) => {
            logits.push(("reference".to_string(), widen(&frames::read_npz_logits(p, k)?)));
            "reference"
        }
        _ => "f64-interp",
    };
    let base = logits.iter().find(|(n, _)| n == baseline).map(|(_, v)| v.clone()).unwrap_or_default();
    for (n, v) in &logits {
        if n != baseline {
            rows.push((n.clone(), baseline.to_string(), compare(v, &base, REL, ABS)));
        }
    }
    let get = |name: &str| logits.iter().find(|(n, _)| n == name).map(|(_, v)| v.clone()).unwrap_or_default();
    rows.push(("runtime".into(), "onnxruntime".into(), compare(&get("runtime"), &get("onnxruntime"), REL, ABS)));
    rows.push(("runtime".into(), "tract".into(), compare(&get("runtime"), &get("tract"), REL, ABS)));
    Ok(VerifyReport { frames: frames.len(), logits, rows })
}
