//! ONNX `Constant`: a `value` tensor that later nodes read as weights or shapes.

use crate::error::Result;
use crate::import::{Importer, decode_tensor, shape_err};
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// Records the constant; no layer is created.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let t = attrs.tensor("value").ok_or_else(|| attrs.unsupported("only Constant with a 'value' tensor is supported"))?;
    let out = node.output.first().ok_or_else(|| shape_err(node, "Constant has no output"))?;
    let c = decode_tensor(t)?;
    imp.consts.insert(out.as_str(), c);
    Ok(())
}
