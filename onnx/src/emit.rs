//! [`Graph`] (after the passes) → the runtime's blob: channel-last tensor refs from the arena
//! plan, weights in the runtime's layouts (conv HWIO, dense columns in memory order), and the
//! header, written with the runtime's own [`encode_blob`](omnidrive_runtime::format::write::encode_blob)
//! (the one definition of the byte layout). The per-op conversions are in `ops`.

use omnidrive_runtime::format::{FlattenOrder, Op, Shape, TensorRef, WeightRef};

use crate::arena::{self, ALIGN_ELEMS, Plan, Request};
use crate::error::{CompileError, Result};
use crate::ir::{Dims, Graph, LayerKind, ValueId};
use crate::ops;

pub use crate::ops::conv::oihw_to_hwio;
pub use crate::ops::gemm::chw_columns_to_hwc;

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

fn limit(what: &str, v: u64) -> Result<u32> {
    u32::try_from(v).map_err(|_| CompileError::Limit(format!("{what} = {v} does not fit in 32 bits")))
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

/// Step of the first write and the last read of every value (the graph output is read after
/// the last op).
fn liveness(g: &Graph) -> (Vec<usize>, Vec<usize>) {
    let (n, nv) = (g.layers.len(), g.values.len());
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
    (first, last)
}

/// In place: element-wise ops (and a free Flatten) over an input that dies here share its
/// buffer. Also decides each Flatten's order.
fn share_buffers(g: &Graph, last: &[usize]) -> (Buffers, Vec<FlattenOrder>) {
    let mut bufs = Buffers { parent: (0..g.values.len()).collect() };
    let mut flatten_order = vec![FlattenOrder::Chw; g.layers.len()];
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
    (bufs, flatten_order)
}

/// The arena requests: one per buffer (+ one per fused pool's ring buffer). Returns them with
/// the request of each buffer root and each layer's scratch request.
fn requests(g: &Graph, bufs: &mut Buffers, first: &[usize], last: &[usize]) -> (Vec<Request>, Vec<usize>, Vec<Option<usize>>) {
    let mut req_of_root = vec![usize::MAX; g.values.len()];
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
    let mut scratch_req = vec![None; g.layers.len()];
    for (i, l) in g.layers.iter().enumerate() {
        if let Some(len) = ops::conv::scratch_len(g, l) {
            scratch_req[i] = Some(reqs.len());
            reqs.push(Request { len, first: i, last: i });
        }
    }
    (reqs, req_of_root, scratch_req)
}

/// What lowering one layer reads (the graph, the arena plan) and appends to (the weights).
pub(crate) struct LowerCtx<'g> {
    /// The graph being lowered.
    pub(crate) g: &'g Graph,
    /// The weight section so far.
    pub(crate) weights: Vec<f32>,
    bufs: Buffers,
    plan: Plan,
    req_of_root: Vec<usize>,
    scratch_req: Vec<Option<usize>>,
    flatten_order: Vec<FlattenOrder>,
}

impl LowerCtx<'_> {
    /// Where value `v` lives in the arena, with its runtime shape.
    pub(crate) fn tref(&mut self, v: ValueId) -> Result<TensorRef> {
        let r = self.bufs.find(v);
        Ok(TensorRef { offset: limit("tensor offset", self.plan.offsets[self.req_of_root[r]])?, shape: shape_of(self.g.values[v]) })
    }

    /// Appends `data` to the weight section at a 64-byte aligned offset.
    pub(crate) fn push_weights(&mut self, data: impl IntoIterator<Item = f64>) -> Result<WeightRef> {
        let section = &mut self.weights;
        let start = (section.len() as u64).div_ceil(ALIGN_ELEMS) * ALIGN_ELEMS;
        section.resize(start as usize, 0.0);
        section.extend(data.into_iter().map(|v| v as f32));
        Ok(WeightRef { offset: limit("weight offset", start)?, len: limit("weight length", section.len() as u64 - start)? })
    }

    /// Arena offset of layer `i`'s scratch (a fused max pool's ring buffer), if it has one.
    pub(crate) fn scratch_offset(&self, i: usize) -> Result<Option<u32>> {
        self.scratch_req[i].map(|q| limit("scratch offset", self.plan.offsets[q])).transpose()
    }

    /// The element order of layer `i` if it is a Flatten.
    pub(crate) fn flatten_order(&self, i: usize) -> FlattenOrder {
        self.flatten_order[i]
    }
}

/// Lowers the graph: plans the arena and converts every layer to a runtime op.
pub fn lower(g: &Graph) -> Result<Lowered> {
    let n = g.layers.len();
    if n > omnidrive_runtime::format::MAX_OPS {
        return Err(CompileError::Limit(format!("{n} ops after fusion, the format allows {}", omnidrive_runtime::format::MAX_OPS)));
    }
    let (first, last) = liveness(g);
    let (mut bufs, flatten_order) = share_buffers(g, &last);
    let (reqs, req_of_root, scratch_req) = requests(g, &mut bufs, &first, &last);
    let plan = arena::plan(&reqs);
    let arena_len = limit("arena length", plan.len)?;
    let mut cx = LowerCtx { g, weights: Vec::new(), bufs, plan, req_of_root, scratch_req, flatten_order };
    let mut ops = Vec::with_capacity(n);
    for (i, l) in g.layers.iter().enumerate() {
        let input = cx.tref(l.inputs[0])?;
        let output = cx.tref(l.output)?;
        let kind = ops::lower(&mut cx, i, l)?;
        ops.push(Op { kind, input, output });
    }
    let input = cx.tref(g.input)?;
    // A graph whose output is a 1x1xC map (GlobalAvgPool last) is a vector for the runtime.
    let mut logits = cx.tref(g.output)?;
    logits.shape = Shape::vector(g.values[g.output].numel() as u32);
    Ok(Lowered {
        ops,
        weights: cx.weights,
        input,
        logits,
        arena_len,
        unshared_arena_len: cx.plan.unshared_len,
        macs: g.macs(),
        op_nodes: g.layers.iter().map(|l| l.node.clone()).collect(),
    })
}
