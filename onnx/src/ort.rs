//! onnxruntime as the industry baseline, run in the project's Python venv (`onnxruntime`
//! from PyPI, one thread): the inputs are built here and handed over as `.npy`, so every
//! engine sees identical tensors. Used by `verify`, the parity tests and the benchmark.

use std::path::{Path, PathBuf};
use std::process::Command;

use ndarray::{ArrayD, IxDyn};
use omnidrive_runtime::Model;

use crate::compile::Compiled;
use crate::frames::{Image, onnx_input};

/// The onnxruntime subprocess or its files failed.
#[derive(Debug, thiserror::Error)]
pub enum OrtError {
    /// The Python side failed.
    #[error("onnxruntime via {python}: {why}")]
    Python {
        /// Interpreter used.
        python: String,
        /// What happened.
        why: String,
    },
    /// Files.
    #[error("{0}")]
    Io(String),
}

/// The ONNX inputs for `frames`, stacked as `(N, …)`.
pub fn onnx_inputs(c: &Compiled, frames: &[Image]) -> Result<(Vec<usize>, Vec<f32>), OrtError> {
    let spec = Model::load(&c.blob).map_err(|e| OrtError::Io(e.to_string()))?.header().input_spec;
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

fn scratch_dir() -> Result<PathBuf, OrtError> {
    let d = std::env::temp_dir().join(format!("omnidrive-verify-{}", std::process::id()));
    std::fs::create_dir_all(&d).map_err(|e| OrtError::Io(format!("{}: {e}", d.display())))?;
    Ok(d)
}

/// Writes the stacked ONNX inputs as `.npy` for the onnxruntime script.
pub fn write_inputs_npy(path: &Path, dims: &[usize], data: Vec<f32>) -> Result<(), OrtError> {
    let arr = ArrayD::from_shape_vec(IxDyn(dims), data).map_err(|e| OrtError::Io(e.to_string()))?;
    ndarray_npy::write_npy(path, &arr).map_err(|e| OrtError::Io(format!("{}: {e}", path.display())))
}

/// Runs `ORT_SCRIPT` with `python`; returns its stdout.
pub fn run_ort_script(python: &Path, onnx: &Path, inputs: &Path, mode: &str) -> Result<String, OrtError> {
    let out = Command::new(python)
        .arg("-c")
        .arg(ORT_SCRIPT)
        .arg(onnx)
        .arg(inputs)
        .arg(mode)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .map_err(|e| OrtError::Python { python: python.display().to_string(), why: format!("cannot start: {e} (run scripts/setup-python)") })?;
    if !out.status.success() {
        return Err(OrtError::Python {
            python: python.display().to_string(),
            why: String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// onnxruntime on the ONNX file, in the Python venv.
pub fn run_onnxruntime(python: &Path, onnx: &Path, c: &Compiled, frames: &[Image]) -> Result<Vec<Vec<f64>>, OrtError> {
    let dir = scratch_dir()?;
    let (dims, data) = onnx_inputs(c, frames)?;
    let inp = dir.join("inputs.npy");
    let outp = dir.join("logits.npy");
    write_inputs_npy(&inp, &dims, data)?;
    run_ort_script(python, onnx, &inp, outp.to_str().unwrap_or("logits.npy"))?;
    let arr: ndarray::Array2<f32> = ndarray_npy::read_npy(&outp).map_err(|e| OrtError::Io(format!("{}: {e}", outp.display())))?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(arr.outer_iter().map(|r| r.iter().map(|&v| v as f64).collect()).collect())
}

