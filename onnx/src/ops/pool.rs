//! ONNX `MaxPool`, `AveragePool` and `GlobalAveragePool` → the pooling layers, and the
//! runtime's `Pool2d` (also used by a conv's fused max pool).

use omnidrive_runtime::format::Pool2d;

use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::{Dims, LayerKind, Window};
use crate::proto::NodeProto;

use super::attrs::{Attrs, kernel_attr, window};

/// ONNX `ceil_mode = 1` as extra end padding, exact when the padded cells never win (max
/// pool) or are not counted (average pool without count_include_pad).
fn apply_ceil_mode(win: &mut Window, h: u32, w: u32) {
    for (axis, n) in [(0usize, h), (1, w)] {
        let (k, s) = (win.kernel[axis] as u64, win.stride[axis] as u64);
        let padded = n as u64 + win.pad[axis] as u64 + win.pad[axis + 2] as u64;
        if padded < k {
            continue;
        }
        let mut out = (padded - k).div_ceil(s) + 1;
        // PyTorch/ONNX: the last window must start inside the input or the begin padding.
        if (out - 1) * s >= n as u64 + win.pad[axis] as u64 {
            out -= 1;
        }
        let need = (out - 1) * s + k;
        if need > padded {
            win.pad[axis + 2] += (need - padded) as u32;
        }
    }
}

/// `MaxPool` or `AveragePool` over a map (2-D, no Indices output, row-major storage).
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let op = node.op_type();
    let x = imp.first(node)?;
    let Dims::Map { c, h, w } = imp.graph.values[x] else {
        return Err(shape_err(node, format!("input is {}, expected a map", imp.graph.values[x])));
    };
    if node.output.get(1).is_some_and(|o| !o.is_empty()) {
        return Err(attrs.unsupported("the Indices output is not supported"));
    }
    if attrs.int("storage_order", 0)? != 0 {
        return Err(attrs.unsupported("storage_order = 1"));
    }
    let mut win = window(attrs, kernel_attr(attrs)?, h, w)?;
    let count_include_pad = attrs.int("count_include_pad", 0)? != 0;
    if attrs.int("ceil_mode", 0)? != 0 {
        if op == "AveragePool" && count_include_pad {
            return Err(attrs.unsupported("ceil_mode = 1 together with count_include_pad = 1"));
        }
        apply_ceil_mode(&mut win, h, w);
    }
    let (oh, ow) = win.out_hw(h, w).ok_or_else(|| shape_err(node, format!("window {:?} does not fit the {h}x{w} input", win.kernel)))?;
    let kind = if op == "MaxPool" { LayerKind::MaxPool(win) } else { LayerKind::AvgPool { window: win, count_include_pad } };
    imp.push(node, kind, vec![x], Dims::Map { c, h: oh, w: ow })
}

/// `GlobalAveragePool`: a map → `C×1×1`.
pub(super) fn import_global<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, _attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let Dims::Map { c, .. } = imp.graph.values[x] else {
        return Err(shape_err(node, "input must be a map"));
    };
    imp.push(node, LayerKind::GlobalAvgPool, vec![x], Dims::Map { c, h: 1, w: 1 })
}

/// The runtime's pooling window.
pub(super) fn pool2d(w: &Window, count_include_pad: bool) -> Pool2d {
    Pool2d { kernel: w.kernel, stride: w.stride, pad: w.pad, count_include_pad }
}
