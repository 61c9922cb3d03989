//! ONNX `Conv` → [`LayerKind::Conv`] → the runtime's `Conv2d` (HWIO weights, optional fused
//! max pool with its ring buffer).

use omnidrive_runtime::format::{Conv2d, FusedMaxPool, OpKind};

use crate::emit::LowerCtx;
use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::{Dims, Graph, Layer, LayerKind};
use crate::proto::NodeProto;

use super::attrs::{Attrs, kernel_attr, window};
use super::pool::pool2d;

/// 2-D convolution with groups = 1 and dilation = 1; the weight (and bias) are constants.
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let x = imp.first(node)?;
    let Dims::Map { c, h, w } = imp.graph.values[x] else {
        return Err(shape_err(node, format!("input is {}, expected a 1xCxHxW map", imp.graph.values[x])));
    };
    let wt = imp.constant(node, 1, "the weight")?.ok_or_else(|| shape_err(node, "no weight"))?.clone();
    if attrs.int("group", 1)? != 1 {
        return Err(attrs.unsupported("group != 1 (grouped/depthwise convolution)"));
    }
    let [cout, cin, kh, kw] = wt.dims[..] else {
        return Err(shape_err(node, format!("weight dims {:?}, expected [Cout, Cin, kh, kw]", wt.dims)));
    };
    if cin != c as i64 {
        return Err(shape_err(node, format!("weight expects {cin} input channels, input has {c}")));
    }
    let kernel = match attrs.ints("kernel_shape") {
        Some(_) => kernel_attr(attrs)?,
        None => [kh as u32, kw as u32],
    };
    if kernel != [kh as u32, kw as u32] {
        return Err(shape_err(node, format!("kernel_shape {kernel:?} differs from the weight's {kh}x{kw}")));
    }
    let bias = match imp.constant(node, 2, "the bias")? {
        None => None,
        Some(b) if b.data.len() == cout as usize => Some(b.data.clone()),
        Some(b) => return Err(shape_err(node, format!("bias has {} values for {cout} output channels", b.data.len()))),
    };
    let win = window(attrs, kernel, h, w)?;
    let (oh, ow) = win.out_hw(h, w).ok_or_else(|| shape_err(node, format!("kernel {kernel:?} does not fit the {h}x{w} input")))?;
    let kind = LayerKind::Conv { weights: wt.data, cout: cout as u32, cin: cin as u32, bias, window: win, relu: false, pool: None };
    imp.push(node, kind, vec![x], Dims::Map { c: cout as u32, h: oh, w: ow })
}

/// Arena elements of the ring buffer a fused max pool needs (`kernel rows × conv output
/// width × cout`); `None` for every other layer.
pub(crate) fn scratch_len(g: &Graph, l: &Layer) -> Option<u64> {
    let LayerKind::Conv { pool: Some(p), cout, window, .. } = &l.kind else { return None };
    let Dims::Map { h, w, .. } = g.values[l.inputs[0]] else { return None };
    let (_, ow) = window.out_hw(h, w).unwrap_or((0, 0));
    Some(p.kernel[0] as u64 * ow as u64 * *cout as u64)
}

/// Conv weights `[cout][cin][kh][kw]` → HWIO `[kh][kw][cin][cout]`.
pub fn oihw_to_hwio(w: &[f64], cout: usize, cin: usize, kh: usize, kw: usize) -> Vec<f64> {
    let mut out = vec![0.0; w.len()];
    for o in 0..cout {
        for i in 0..cin {
            for y in 0..kh {
                for x in 0..kw {
                    out[((y * kw + x) * cin + i) * cout + o] = w[((o * cin + i) * kh + y) * kw + x];
                }
            }
        }
    }
    out
}

/// Layer `i` (a [`LayerKind::Conv`]) as a runtime op: weights, then bias, into the section.
pub(super) fn lower(cx: &mut LowerCtx<'_>, i: usize, l: &Layer) -> Result<OpKind> {
    let LayerKind::Conv { weights: w, cout, cin, bias, window, relu, pool } = &l.kind else {
        return Err(super::not_this_layer(l, "Conv"));
    };
    let (kh, kw) = (window.kernel[0] as usize, window.kernel[1] as usize);
    let wr = cx.push_weights(oihw_to_hwio(w, *cout as usize, *cin as usize, kh, kw))?;
    let br = match bias {
        Some(b) => Some(cx.push_weights(b.iter().copied())?),
        None => None,
    };
    let pool = match (pool, cx.scratch_offset(i)?) {
        (Some(p), Some(scratch)) => Some(FusedMaxPool { pool: pool2d(p, false), scratch }),
        _ => None,
    };
    Ok(OpKind::Conv2d(Conv2d { kernel: window.kernel, stride: window.stride, pad: window.pad, weights: wr, bias: br, relu: *relu, pool }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hwio_puts_output_channels_innermost() {
        // cout=2, cin=1, 1x2 kernel: w[o][0][0][x] = 10*o + x
        let w = [0.0, 1.0, 10.0, 11.0];
        assert_eq!(oihw_to_hwio(&w, 2, 1, 1, 2), vec![0.0, 10.0, 1.0, 11.0]);
    }
}
