//! ONNX `Gemm` and `MatMul` → [`LayerKind::Dense`] → the runtime's `Dense` (columns in the
//! input's memory order).

use omnidrive_runtime::format::{Dense, OpKind};

use crate::emit::LowerCtx;
use crate::error::Result;
use crate::import::{Importer, shape_err};
use crate::ir::{Dims, Layer, LayerKind};
use crate::proto::NodeProto;

use super::attrs::Attrs;

/// A 1xK vector times a constant B (`alpha`, `beta` and `transB` folded in; `transA` refused).
pub(super) fn import<'m>(imp: &mut Importer<'m>, node: &'m NodeProto, attrs: &Attrs<'m>) -> Result<()> {
    let op = node.op_type();
    let x = imp.first(node)?;
    let Dims::Vector(k) = imp.graph.values[x] else {
        return Err(shape_err(node, format!("input is {}, expected a 1xK vector (Flatten first)", imp.graph.values[x])));
    };
    let b = imp.constant(node, 1, "B")?.ok_or_else(|| shape_err(node, "no B input"))?.clone();
    let trans_b = op == "Gemm" && attrs.int("transB", 0)? != 0;
    if op == "Gemm" && attrs.int("transA", 0)? != 0 {
        return Err(attrs.unsupported("transA = 1"));
    }
    let [r, c] = b.dims[..] else {
        return Err(shape_err(node, format!("B dims {:?}, expected 2-D", b.dims)));
    };
    let (rows_in, out) = if trans_b { (c, r) } else { (r, c) };
    if rows_in != k as i64 {
        return Err(shape_err(node, format!("B is {r}x{c} (transB={}), input has {k} elements", trans_b as u8)));
    }
    let out = out as usize;
    let k = k as usize;
    let alpha = if op == "Gemm" { attrs.float("alpha", 1.0)? as f64 } else { 1.0 };
    let beta = if op == "Gemm" { attrs.float("beta", 1.0)? as f64 } else { 1.0 };
    // [out][in] with `in` = the input's element order.
    let weights: Vec<f64> = if trans_b {
        b.data.iter().map(|v| v * alpha).collect()
    } else {
        (0..out).flat_map(|o| (0..k).map(move |i| (o, i))).map(|(o, i)| b.data[i * out + o] * alpha).collect()
    };
    let bias = match if op == "Gemm" { imp.constant(node, 2, "C")? } else { None } {
        None => None,
        Some(cst) if cst.data.len() == out => Some(cst.data.iter().map(|v| v * beta).collect()),
        Some(cst) if cst.data.len() == 1 => Some(vec![cst.data[0] * beta; out]),
        Some(cst) => return Err(shape_err(node, format!("C has {} values for {out} outputs", cst.data.len()))),
    };
    imp.push(node, LayerKind::Dense { weights, out: out as u32, bias, relu: false }, vec![x], Dims::Vector(out as u32))
}

/// Dense weights whose columns follow PyTorch's `C,H,W` flatten → columns in channel-last
/// memory order `(y·w + x)·c + k`, so the dense layer can read the map as it lies.
pub fn chw_columns_to_hwc(w: &[f64], out: usize, c: usize, h: usize, wd: usize) -> Vec<f64> {
    let n = c * h * wd;
    let mut r = vec![0.0; w.len()];
    for o in 0..out {
        for k in 0..c {
            for y in 0..h {
                for x in 0..wd {
                    r[o * n + (y * wd + x) * c + k] = w[o * n + (k * h + y) * wd + x];
                }
            }
        }
    }
    r
}

/// A [`LayerKind::Dense`] layer as a runtime op: weights, then bias, into the section.
pub(super) fn lower(cx: &mut LowerCtx<'_>, l: &Layer) -> Result<OpKind> {
    let LayerKind::Dense { weights: w, out, bias, relu } = &l.kind else {
        return Err(super::not_this_layer(l, "Dense"));
    };
    let cols = match cx.g.values[l.inputs[0]] {
        Dims::Map { c, h, w: wd } if h * wd > 1 => chw_columns_to_hwc(w, *out as usize, c as usize, h as usize, wd as usize),
        _ => w.clone(),
    };
    let wr = cx.push_weights(cols)?;
    let br = match bias {
        Some(b) => Some(cx.push_weights(b.iter().copied())?),
        None => None,
    };
    Ok(OpKind::Dense(Dense { weights: wr, bias: br, relu: *relu }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_columns_follow_memory_order() {
        // 1 output, c=2, h=1, w=2: CHW column k*2+x -> HWC column x*2+k.
        let w = [0.0, 1.0, 2.0, 3.0]; // (k0,x0) (k0,x1) (k1,x0) (k1,x1)
        assert_eq!(chw_columns_to_hwc(&w, 1, 2, 1, 2), vec![0.0, 2.0, 1.0, 3.0]);
    }
}
