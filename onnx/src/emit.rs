//! [`Graph`] (after the passes) → the runtime's blob: channel-last tensor refs from the arena
//! plan, weights in the runtime's layouts (conv HWIO, dense columns in memory order), and the
//! header, written with the runtime's own [`encode_blob`](omnidrive_runtime::format::write::encode_blob)
//! (the one definition of the byte layout).

use omnidrive_runtime::format::{
    Conv2d, Dense, FlattenOrder, FusedMaxPool, Op, OpKind, Pool2d, Shape, TensorRef, WeightRef,
};

use crate::arena::{self, ALIGN_ELEMS, Request};
use crate::error::{CompileError, Result};
use crate::ir::{Dims, Graph, LayerKind, ValueId, Window};

/// The compiled graph before it is wrapped with a name, input spec and actions.
#[derive(Debug, Clone)]
pub struct Lowered {
    /// Ops in execution order.
    pub ops: Vec<Op>,
    /// The weight section.
    pub weights: Vec<f32>,
    /// Where preprocessing writes the input.
    pub input: TensorRef,
    /// Where the logits are after the last op.
    pub logits: TensorRef,
    /// Arena length in `f32` elements.
    pub arena_len: u32,
    /// Arena length if no buffer were shared (for the report).
    pub unshared_arena_len: u64,
    /// Multiply-accumulates per inference.
    pub macs: u64,
    /// ONNX node name of each op (for reports).
    pub op_nodes: Vec<String>,
}

/// The runtime's channel-last shape of an ONNX activation.
pub fn shape_of(d: Dims) -> Shape {
    match d {
        Dims::Map { c, h, w } => Shape { h, w, c },
        Dims::Vector(n) => Shape::vector(n),
    }
}

fn pool2d(w: &Window, count_include_pad: bool) -> Pool2d {
    Pool2d { kernel: w.kernel, stride: w.stride, pad: w.pad, count_include_pad }
}

fn limit(what: &str, v: u64) -> Result<u32> {
    u32::try_from(v).map_err(|_| CompileError::Limit(format!("{what} = {v} does not fit in 32 bits")))
}

/// Appends `data` to the weight section at a 64-byte aligned offset.
fn push_weights(section: &mut Vec<f32>, data: impl IntoIterator<Item = f64>) -> Result<WeightRef> {
    let start = (section.len() as u64).div_ceil(ALIGN_ELEMS) * ALIGN_ELEMS;
    section.resize(start as usize, 0.0);
    section.extend(data.into_iter().map(|v| v as f32));
    Ok(WeightRef { offset: limit("weight offset", start)?, len: limit("weight length", section.len() as u64 - start)? })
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

struct Buffers {
    parent: Vec<usize>,
}

impl Buffers {
    fn find(&mut self, mut v: usize) -> usize {
        while self.parent[v] != v {
            v = self.parent[v];
        }
        v
    }
}

/// Lowers the graph: plans the arena and converts every layer to a runtime op.
pub fn lower(g: &Graph) -> Result<Lowered> {
    let n = g.layers.len();
    if n > omnidrive_runtime::format::MAX_OPS {
        return Err(CompileError::Limit(format!("{n} ops after fusion, the format allows {}", omnidrive_runtime::format::MAX_OPS)));
    }
    let nv = g.values.len();
    // Liveness per value: written at `first`, last read at `last`.
    let mut first = vec![usize::MAX; nv];
    let mut last = vec![0usize; nv];
    first[g.input] = 0;
    for (i, l) in g.layers.iter().enumerate() {
        first[l.output] = i;
        for &v in &l.inputs {
            last[v] = last[v].max(i);
        }
    }
    last[g.output] = n; // read after the last op
    last[g.input] = last[g.input].max(first[g.input]);

    // In place: element-wise ops (and a free Flatten) over an input that dies here.
    let mut bufs = Buffers { parent: (0..nv).collect() };
    let mut flatten_order = vec![FlattenOrder::Chw; n];
    for (i, l) in g.layers.iter().enumerate() {
        let x = l.inputs[0];
        let dies_here = |v: ValueId| last[v] == i && v != g.output;
        let elementwise = matches!(l.kind, LayerKind::Relu | LayerKind::Tanh | LayerKind::Clip { .. } | LayerKind::Softmax);
        if l.kind == LayerKind::Flatten {
            // Memory order equals C,H,W order when the map is 1x1 (after a global pool).
            if matches!(g.values[x], Dims::Map { h: 1, w: 1, .. } | Dims::Vector(_)) {
                flatten_order[i] = FlattenOrder::Hwc;
            }
        }
        let may_alias = elementwise || (l.kind == LayerKind::Flatten && flatten_order[i] == FlattenOrder::Hwc);
        if may_alias && dies_here(x) {
            let r = bufs.find(x);
            bufs.parent[l.output] = r;
        } else if l.kind == LayerKind::Add {
            if let Some(&v) = l.inputs.iter().find(|&&v| dies_here(v)) {
                let r = bufs.find(v);
                bufs.parent[l.output] = r;
            }
        }
    }
    // One request per buffer (+ one per fused pool's ring buffer).
    let mut req_of_root = vec![usize::MAX; nv];
    let mut reqs: Vec<Request> = Vec::new();
    let live_values: Vec<ValueId> = std::iter::once(g.input).chain(g.layers.iter().map(|l| l.output)).collect();
    for &v in &live_values {
        let r = bufs.find(v);
        let len = g.values[v].numel();
        if req_of_root[r] == usize::MAX {
            req_of_root[r] = reqs.len();
            reqs.push(Request { len, first: first[v], last: last[v] });
        } else {
            let q = &mut reqs[req_of_root[r]];
            q.len = q.len.max(len);
            q.first = q.first.min(first[v]);
            q.last = q.last.max(last[v]);
        }
    }
    let mut scratch_req = vec![None; n];
    for (i, l) in g.layers.iter().enumerate() {
        if let LayerKind::Conv { pool: Some(p), cout, window, .. } = &l.kind {
            let Dims::Map { h, w, .. } = g.values[l.inputs[0]] else { continue };
            let (_, ow) = window.out_hw(h, w).unwrap_or((0, 0));
            scratch_req[i] = Some(reqs.len());
            reqs.push(Request { len: p.kernel[0] as u64 * ow as u64 * *cout as u64, first: i, last: i });
        }
    }
    let plan = arena::plan(&reqs);
    let arena_len = limit("arena length", plan.len)?;
    let tref = |bufs: &mut Buffers, v: ValueId| -> Result<TensorRef> {
        let r = bufs.find(v);
        Ok(TensorRef { offset: limit("tensor offset", plan.offsets[req_of_root[r]])?, shape: shape_of(g.values[v]) })
    };

    let mut weights = Vec::new();
    let mut ops = Vec::with_capacity(n);
    for (i, l) in g.layers.iter().enumerate() {
        let input = tref(&mut bufs, l.inputs[0])?;
        let output = tref(&mut bufs, l.output)?;
        let kind = match &l.kind {
            LayerKind::Conv { weights: w, cout, cin, bias, window, relu, pool } => {
                let (kh, kw) = (window.kernel[0] as usize, window.kernel[1] as usize);
                let wr = push_weights(&mut weights, oihw_to_hwio(w, *cout as usize, *cin as usize, kh, kw))?;
                let br = match bias {
                    Some(b) => Some(push_weights(&mut weights, b.iter().copied())?),
                    None => None,
                };
                let pool = match (pool, scratch_req[i]) {
                    (Some(p), Some(q)) => Some(FusedMaxPool { pool: pool2d(p, false), scratch: limit("scratch offset", plan.offsets[q])? }),
                    _ => None,
                };
                OpKind::Conv2d(Conv2d { kernel: window.kernel, stride: window.stride, pad: window.pad, weights: wr, bias: br, relu: *relu, pool })
            }
            LayerKind::Dense { weights: w, out, bias, relu } => {
                let cols = match g.values[l.inputs[0]] {
                    Dims::Map { c, h, w: wd } if h * wd > 1 => chw_columns_to_hwc(w, *out as usize, c as usize, h as usize, wd as usize),
                    _ => w.clone(),
                };
                let wr = push_weights(&mut weights, cols)?;
                let br = match bias {
                    Some(b) => Some(push_weights(&mut weights, b.iter().copied())?),
                    None => None,
                };
                OpKind::Dense(Dense { weights: wr, bias: br, relu: *relu })
            }
            LayerKind::MaxPool(w) => OpKind::MaxPool(pool2d(w, false)),
            LayerKind::AvgPool { window, count_include_pad } => OpKind::AvgPool(pool2d(window, *count_include_pad)),
            LayerKind::GlobalAvgPool => OpKind::GlobalAvgPool,
            LayerKind::Flatten => OpKind::Flatten { order: flatten_order[i] },
            LayerKind::Add => OpKind::Add { rhs: tref(&mut bufs, l.inputs[1])? },
            LayerKind::Relu => OpKind::Relu,
            LayerKind::Tanh => OpKind::Tanh,
            LayerKind::Clip { min, max } => OpKind::Clip { min: *min, max: *max },
            LayerKind::Softmax => OpKind::Softmax,
            LayerKind::BatchNorm { .. } | LayerKind::AddConst { .. } => {
                return Err(CompileError::Unsupported {
                    node: l.node.clone(),
                    op: l.kind.name().into(),
                    why: "left over after folding (compiler bug: please report the ONNX file)".into(),
                });
            }
        };
        // A graph whose output is a 1x1xC map (GlobalAvgPool last) is a vector for the runtime.
        ops.push(Op { kind, input, output });
    }
    let input = tref(&mut bufs, g.input)?;
    let mut logits = tref(&mut bufs, g.output)?;
    logits.shape = Shape::vector(g.values[g.output].numel() as u32);
    Ok(Lowered {
        ops,
        weights,
        input,
        logits,
        arena_len,
        unshared_arena_len: plan.unshared_len,
        macs: g.macs(),
        op_nodes: g.layers.iter().map(|l| l.node.clone()).collect(),
    })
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

    #[test]
    fn dense_columns_follow_memory_order() {
        // 1 output, c=2, h=1, w=2: CHW column k*2+x -> HWC column x*2+k.
        let w = [0.0, 1.0, 2.0, 3.0]; // (k0,x0) (k0,x1) (k1,x0) (k1,x1)
        assert_eq!(chw_columns_to_hwc(&w, 1, 2, 1, 2), vec![0.0, 2.0, 1.0, 3.0]);
    }
}
