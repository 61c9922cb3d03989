//! `omnidrive verify`: the compiled blob on the runtime vs tract vs onnxruntime (and the
//! `f64` reference interpreter, and optionally stored reference logits) on the same frames.
//!
//! onnxruntime runs in the project's Python venv (`onnxruntime` from PyPI, one thread); the
//! inputs are built here and handed over as `.npy`, so both sides see identical tensors.

use std::fmt;
use std::path::Path;

use crate::compile::{CompileOptions, Compiled, compile_onnx};
use crate::frames::{self, Agreement, Image, compare, noise_frames, widen};
use crate::ort::{OrtError, onnx_inputs, run_onnxruntime};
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
    #[error(transparent)]
    OnnxRuntime(#[from] OrtError),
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

/// `logits` (runtime, f64 interpreter, stored references) in the ONNX file's own output
/// space: the compiler drops a trailing Softmax (the runtime returns logits and
/// probabilities), so when the file ends in one, tract and onnxruntime return
/// probabilities and the logits are turned into probabilities before comparing.
pub fn in_onnx_output_space(c: &Compiled, logits: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    if !c.optimised.dropped_softmax {
        return logits;
    }
    logits
        .into_iter()
        .map(|row| {
            let m = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = row.iter().map(|v| (v - m).exp()).collect();
            let s: f64 = e.iter().sum();
            e.into_iter().map(|v| v / s).collect()
        })
        .collect()
}

/// tract on the ONNX file (its first output, as the file defines it).
pub fn run_tract(onnx: &Path, c: &Compiled, frames: &[Image]) -> Result<Vec<Vec<f64>>, VerifyError> {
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
        ("runtime".to_string(), in_onnx_output_space(&c, run_runtime(&c.blob, &frames)?)),
        ("tract".to_string(), run_tract(onnx, &c, &frames)?),
        ("onnxruntime".to_string(), run_onnxruntime(python, onnx, &c, &frames)?),
        ("f64-interp".to_string(), in_onnx_output_space(&c, run_reference(&c, &frames)?)),
    ];
    let mut rows = Vec::new();
    let baseline = match (frames_npz, reference_key) {
        (Some(p), Some(k)) => {
            let r = widen(&frames::read_npz_logits(p, k)?);
            logits.push(("reference".to_string(), in_onnx_output_space(&c, r)));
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
