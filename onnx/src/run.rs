//! Running a compiled model on frames: the runtime (the firmware's exact path: preprocess +
//! run) and the `f64` reference interpreter. Used by the parity tests, `verify` and the
//! benchmark.

use omnidrive_runtime::{Image as RtImage, Model};

use crate::compile::Compiled;
use crate::frames::{Image, model_input};
use crate::reference;

/// The runtime or the interpreter refused the blob or a frame.
#[derive(Debug, Clone, thiserror::Error)]
#[error("runtime: {0}")]
pub struct RunFailed(pub String);

impl RunFailed {
    /// From a blob load error.
    pub fn from_load(e: omnidrive_runtime::LoadError) -> Self {
        RunFailed(e.to_string())
    }
}

/// Runs a compiled blob on the runtime, frame by frame (full firmware path: preprocess + run).
pub fn run_runtime(blob: &[u8], frames: &[Image]) -> Result<Vec<Vec<f64>>, RunFailed> {
    let model = Model::load(blob).map_err(|e| RunFailed(e.to_string()))?;
    let mut arena = vec![0f32; model.required_arena_len()];
    frames
        .iter()
        .map(|f| {
            let out = model
                .infer(&RtImage::rgb8(&f.rgb, f.width, f.height), &mut arena)
                .map_err(|e| RunFailed(e.to_string()))?;
            Ok(out.logits().iter().map(|&v| v as f64).collect())
        })
        .collect()
}

/// The f64 reference interpreter on the imported (unfolded) graph.
pub fn run_reference(c: &Compiled, frames: &[Image]) -> Result<Vec<Vec<f64>>, RunFailed> {
    let spec = Model::load(&c.blob).map_err(RunFailed::from_load)?.header().input_spec;
    frames
        .iter()
        .map(|f| reference::run(&c.imported, &model_input(&spec, f)).map_err(|e| RunFailed(e.to_string())))
        .collect()
}

