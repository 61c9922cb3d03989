//! ONNX `Clip` → [`LayerKind::Clip`], bounds from the inputs (opset ≥ 11) or the attributes.

use crate::error::Result;
use crate::import::{Const, Importer, shape_err};
use crate::ir::LayerKind;
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// Scalar `min`/`max` (constant inputs win over attributes); unbounded when absent.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let scalar = |c: Option<&Const>, what: &str, default: f32| -> Result<f32> {
        match c {
            None => Ok(default),
            Some(c) if c.data.len() == 1 => Ok(c.data[0] as f32),
            Some(_) => Err(shape_err(node, format!("{what} must be a scalar"))),
        }
    };
    let min = scalar(imp.constant(node, 1, "min")?, "min", attrs.float("min", f32::NEG_INFINITY)?)?;
    let max = scalar(imp.constant(node, 2, "max")?, "max", attrs.float("max", f32::INFINITY)?)?;
    if min.is_nan() || max.is_nan() || min > max {
        return Err(shape_err(node, format!("bounds min {min} > max {max}")));
    }
    let dims = imp.graph.values[x];
    imp.push(node, LayerKind::Clip { min, max }, vec![x], dims)
}
