//! ONNX `Transpose`: only the image-layout transpose on the graph input, which becomes
//! [`InputLayout::transpose_hw`](crate::ir::InputLayout::transpose_hw) instead of a layer.

use crate::error::Result;
use crate::import::Importer;
use crate::ir::Dims;
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// The layout transpose's `perm` on an `N×H×W×C` input of `h×w×c`: whether rows and columns
/// are swapped (robotics-rl-srl), and the dims of the `N×C×·×·` tensor it produces.
pub(crate) fn input_layout(attrs: &Attrs<'_>, h: u32, w: u32, c: u32) -> Result<(bool, Dims)> {
    let perm = attrs.ints("perm").unwrap_or(&[]);
    match perm {
        [0, 3, 2, 1] => Ok((true, Dims::Map { c, h: w, w: h })),
        [0, 3, 1, 2] => Ok((false, Dims::Map { c, h, w })),
        _ => Err(attrs.unsupported(format!("perm {perm:?}: only the input layout transposes [0,3,2,1] (robotics-rl-srl) and [0,3,1,2] (NHWC) are supported"))),
    }
}

/// Any other Transpose is refused (the importer has already taken the layout one).
pub(super) fn import<'m>(_imp: &mut Importer<'m>, _node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    Err(attrs.unsupported("Transpose is supported only as the first node on the graph input (the image layout transpose)"))
}
