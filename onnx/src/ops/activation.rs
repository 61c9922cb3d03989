//! ONNX `Relu` and `Tanh` → [`LayerKind::Relu`] / [`LayerKind::Tanh`] (element-wise, same
//! shape).

use crate::error::Result;
use crate::import::Importer;
use crate::ir::LayerKind;
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// `Relu` or `Tanh` on any activation.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, _attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let dims = imp.graph.values[x];
    let kind = if node.op_type() == "Relu" { LayerKind::Relu } else { LayerKind::Tanh };
    imp.push(node, kind, vec![x], dims)
}
