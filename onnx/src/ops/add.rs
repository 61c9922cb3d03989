//! ONNX `Add` → [`LayerKind::Add`] (two activations of one shape) or
//! [`LayerKind::AddConst`] (a per-channel constant, folded into a bias by the passes).

use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::LayerKind;
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// Two operands: activation + activation (same dims) or activation + per-channel constant.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let names: Vec<&str> = node.input.iter().map(String::as_str).collect();
    let [a, b] = names[..] else {
        return Err(shape_err(node, "Add needs two inputs"));
    };
    let (ca, cb) = (imp.consts.get(a).cloned(), imp.consts.get(b).cloned());
    match (ca, cb) {
        (None, None) => {
            let (va, vb) = (imp.value(node, a)?, imp.value(node, b)?);
            if imp.graph.values[va] != imp.graph.values[vb] {
                return Err(shape_err(node, format!("operands are {} and {}; broadcasting is not supported", imp.graph.values[va], imp.graph.values[vb])));
            }
            let dims = imp.graph.values[va];
            imp.push(node, LayerKind::Add, vec![va, vb], dims)
        }
        (Some(c), None) | (None, Some(c)) => {
            let x = imp.value(node, if imp.consts.contains_key(a) { b } else { a })?;
            let dims = imp.graph.values[x];
            let ch = dims.channels() as usize;
            // Per-channel: [C], [1, C], [1, C, 1, 1] (or a broadcast scalar).
            let per_channel = c.data.len() == ch && c.dims.iter().filter(|&&d| d != 1).count() <= 1
                && (c.dims.len() < 3 || c.dims.get(1) == Some(&(ch as i64)));
            let value = if per_channel {
                c.data.clone()
            } else if c.data.len() == 1 {
                vec![c.data[0]; ch]
            } else {
                return Err(attrs.unsupported(format!("adding a constant of dims {:?} to a {dims} tensor (only per-channel bias is supported)", c.dims)));
            };
            imp.push(node, LayerKind::AddConst { value }, vec![x], dims)
        }
        (Some(_), Some(_)) => Err(attrs.unsupported("both operands are constants")),
    }
}
