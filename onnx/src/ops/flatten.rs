//! ONNX `Flatten` and a flattening `Reshape` → [`LayerKind::Flatten`] (`C×H×W` → vector).

use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::{Dims, LayerKind};
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// `Flatten` with `axis = 1`.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    if attrs.int("axis", 1)? != 1 {
        return Err(attrs.unsupported("axis != 1 (only flattening everything but the batch is supported)"));
    }
    let n = imp.graph.values[x].numel() as u32;
    imp.push(node, LayerKind::Flatten, vec![x], Dims::Vector(n))
}

/// `Reshape` to `[1, n]` (or `[0|1, -1]`, `[-1, n]`) with a constant target shape.
pub(super) fn import_reshape<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let shape = imp.constant(node, 1, "the target shape")?.ok_or_else(|| shape_err(node, "no shape input"))?;
    let n = imp.graph.values[x].numel() as i64;
    let target: Vec<i64> = shape.data.iter().map(|&v| v as i64).collect();
    let ok = match target[..] {
        [1, k] | [0, k] if k == -1 || k == n => true,
        [-1, k] if k == n => true,
        _ => false,
    };
    if !ok {
        return Err(attrs.unsupported(format!("target shape {target:?}: only flattening to [1, {n}] is supported")));
    }
    imp.push(node, LayerKind::Flatten, vec![x], Dims::Vector(n as u32))
}
