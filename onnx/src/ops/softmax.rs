//! ONNX `Softmax` → [`LayerKind::Softmax`] over a 1xN vector (a trailing one is dropped by
//! the importer: the runtime computes probabilities itself).

use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::{Dims, LayerKind};
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// Softmax over the last axis of a vector.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let Dims::Vector(n) = imp.graph.values[x] else {
        return Err(shape_err(node, "softmax is supported on 1xN vectors only"));
    };
    let axis = attrs.int("axis", -1)?;
    if axis != -1 && axis != 1 {
        return Err(attrs.unsupported(format!("axis {axis} (only the last axis of a 1xN vector)")));
    }
    imp.push(node, LayerKind::Softmax, vec![x], Dims::Vector(n))
}
