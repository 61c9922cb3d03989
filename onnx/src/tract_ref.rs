//! tract as an independent second implementation (feature `tract`): parity checks in
//! `omnidrive verify` and the tests, and the benchmark's tract column.

use std::path::Path;
use std::sync::Arc;

use tract_onnx::prelude::*;

/// tract could not load or run the model.
#[derive(Debug, thiserror::Error)]
#[error("tract: {0}")]
pub struct TractError(String);

fn te(e: impl std::fmt::Display) -> TractError {
    TractError(format!("{e:#}"))
}

/// An ONNX file optimised and planned by tract (single-threaded, tract's default executor).
pub struct TractModel {
    plan: Arc<TypedRunnableModel>,
}

impl TractModel {
    /// Loads, types, optimises and plans `path`.
    pub fn load(path: &Path) -> Result<Self, TractError> {
        let plan = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(te)?
            .into_optimized()
            .map_err(te)?
            .into_runnable()
            .map_err(te)?;
        Ok(TractModel { plan })
    }

    /// A reusable state, so repeated runs (the benchmark) do not re-plan.
    pub fn state(&self) -> Result<TractState, TractError> {
        Ok(TractState { state: self.plan.spawn().map_err(te)? })
    }

    /// One inference: `data` laid out as `dims` (the ONNX input), returns the first output.
    pub fn run(&self, dims: &[usize], data: &[f32]) -> Result<Vec<f32>, TractError> {
        self.state()?.run(dims, data)
    }
}

/// A tract run state (owns its scratch memory).
pub struct TractState {
    state: TypedSimpleState,
}

impl TractState {
    /// One inference.
    pub fn run(&mut self, dims: &[usize], data: &[f32]) -> Result<Vec<f32>, TractError> {
        let t = tract_ndarray::ArrayD::from_shape_vec(dims.to_vec(), data.to_vec()).map_err(te)?;
        let out = self.state.run(tvec![Tensor::from(t).into_tvalue()]).map_err(te)?;
        let view = out[0].to_plain_array_view::<f32>().map_err(te)?;
        Ok(view.iter().copied().collect())
    }
}
