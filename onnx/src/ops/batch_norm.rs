//! ONNX `BatchNormalization` (inference mode) → [`LayerKind::BatchNorm`], which the passes
//! fold into the preceding conv or dense layer.

use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::LayerKind;
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// Precomputes `scale = gamma / sqrt(var + eps)` and `shift = beta − mean·scale` in f64.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let c = imp.graph.values[x].channels() as usize;
    if attrs.int("training_mode", 0)? != 0 {
        return Err(attrs.unsupported("training_mode = 1; export the model in eval() mode"));
    }
    if node.output.iter().skip(1).any(|o| !o.is_empty()) {
        return Err(attrs.unsupported("running mean/var outputs are used (training-mode BatchNorm)"));
    }
    let eps = attrs.float("epsilon", 1e-5)? as f64;
    let mut p = Vec::new();
    for (i, what) in [(1, "scale"), (2, "bias"), (3, "mean"), (4, "var")] {
        let t = imp.constant(node, i, what)?.ok_or_else(|| shape_err(node, format!("no {what} input")))?;
        if t.data.len() != c {
            return Err(shape_err(node, format!("{what} has {} values for {c} channels", t.data.len())));
        }
        p.push(t.data.clone());
    }
    if p[3].iter().any(|&v| v + eps <= 0.0) {
        return Err(shape_err(node, "var + epsilon must be > 0"));
    }
    let scale: Vec<f64> = (0..c).map(|k| p[0][k] / (p[3][k] + eps).sqrt()).collect();
    let shift: Vec<f64> = (0..c).map(|k| p[1][k] - p[2][k] * scale[k]).collect();
    let dims = imp.graph.values[x];
    imp.push(node, LayerKind::BatchNorm { scale, shift }, vec![x], dims)
}
