//! ONNX protobuf → [`Graph`]: decodes constants, checks every node against the op set the
//! runtime implements, infers shapes (batch 1) and converts attributes, all with errors that
//! name the node. No rewriting happens here except the input-layout transpose, which
//! becomes [`InputLayout::transpose_hw`] instead of a node. Each op's checks and
//! conversion live in its own file under `ops`.

use std::collections::HashMap;

use crate::error::{CompileError, Result};
use crate::ir::{Dims, Graph, InputLayout, Layer, LayerKind, ValueId};
use crate::ops::{self, attrs::Attrs};
use crate::proto::{self, NodeProto, TensorProto};

/// A constant (initializer or `Constant` node output).
#[derive(Debug, Clone)]
pub(crate) struct Const {
    pub dims: Vec<i64>,
    /// Values converted to f64 (floats) or exactly (ints).
    pub data: Vec<f64>,
}

/// TensorProto data types this importer decodes.
const FLOAT: i32 = 1;
const INT32: i32 = 6;
const INT64: i32 = 7;
const DOUBLE: i32 = 11;

fn bad_tensor(name: &str, why: impl Into<String>) -> CompileError {
    CompileError::BadTensor { name: name.to_string(), why: why.into() }
}

/// Decodes an initializer or constant into f64 values.
pub(crate) fn decode_tensor(t: &TensorProto) -> Result<Const> {
    let name = t.name();
    if t.data_location == Some(proto::tensor_proto::DataLocation::External as i32) {
        return Err(bad_tensor(name, "weights are stored in an external file; re-export with external_data=False"));
    }
    let n: i64 = t.dims.iter().try_fold(1i64, |acc, &d| {
        if d < 0 { None } else { acc.checked_mul(d) }
    }).ok_or_else(|| bad_tensor(name, format!("invalid dims {:?}", t.dims)))?;
    let n = usize::try_from(n).map_err(|_| bad_tensor(name, "too many elements"))?;
    let raw = t.raw_data();
    let (width, data): (usize, Vec<f64>) = match t.data_type() {
        FLOAT => (4, if raw.is_empty() {
            t.float_data.iter().map(|&v| v as f64).collect()
        } else {
            raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect()
        }),
        DOUBLE => (8, if raw.is_empty() {
            t.double_data.clone()
        } else {
            raw.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))).collect()
        }),
        INT64 => (8, if raw.is_empty() {
            t.int64_data.iter().map(|&v| v as f64).collect()
        } else {
            raw.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f64).collect()
        }),
        INT32 => (4, if raw.is_empty() {
            t.int32_data.iter().map(|&v| v as f64).collect()
        } else {
            raw.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect()
        }),
        other => return Err(bad_tensor(name, format!("data type {other} is not supported (float, double, int32, int64 are)"))),
    };
    if !raw.is_empty() && raw.len() != n * width {
        return Err(bad_tensor(name, format!("raw_data has {} bytes, dims {:?} need {}", raw.len(), t.dims, n * width)));
    }
    if data.len() != n {
        return Err(bad_tensor(name, format!("has {} values, dims {:?} need {n}", data.len(), t.dims)));
    }
    if data.iter().any(|v| !v.is_finite()) {
        return Err(bad_tensor(name, "contains NaN or infinity"));
    }
    Ok(Const { dims: t.dims.clone(), data })
}

/// A node's name for messages (`#index op` when the exporter left it empty).
pub(crate) fn node_name(n: &NodeProto) -> String {
    if n.name().is_empty() {
        format!("<unnamed {}> -> {}", n.op_type(), n.output.first().map(String::as_str).unwrap_or("?"))
    } else {
        n.name().to_string()
    }
}

/// The image ↔ graph relation, read from the ONNX metadata or the command line.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// Treat a plain `N×C×H×W` input as robotics-rl-srl's transposed `N×C×W×H`.
    pub transpose_hw: bool,
}

/// The import state the op importers ([`crate::ops`]) read and extend.
pub(crate) struct Importer<'m> {
    /// Initializers and `Constant` outputs by name.
    pub(crate) consts: HashMap<&'m str, Const>,
    /// Activations by ONNX name.
    pub(crate) values: HashMap<&'m str, ValueId>,
    /// The graph built so far.
    pub(crate) graph: Graph,
}

impl<'m> Importer<'m> {
    /// The activation named `name` (an error if it is a constant or undefined).
    pub(crate) fn value(&self, node: &NodeProto, name: &str) -> Result<ValueId> {
        self.values.get(name).copied().ok_or_else(|| {
            if self.consts.contains_key(name) {
                CompileError::Unsupported {
                    node: node_name(node),
                    op: node.op_type().into(),
                    why: format!("input '{name}' is a constant where the runtime needs an activation"),
                }
            } else {
                CompileError::UndefinedValue { node: node_name(node), value: name.into() }
            }
        })
    }
    /// The node's first input as an activation.
    pub(crate) fn first(&self, node: &NodeProto) -> Result<ValueId> {
        let name = node.input.first().ok_or_else(|| shape_err(node, "node has no input"))?;
        self.value(node, name)
    }
    /// Input `idx` as a constant (`None` if absent or empty, an error if it is not constant).
    pub(crate) fn constant(&self, node: &NodeProto, idx: usize, what: &str) -> Result<Option<&Const>> {
        match node.input.get(idx).map(String::as_str) {
            None | Some("") => Ok(None),
            Some(name) => self.consts.get(name).map(Some).ok_or_else(|| CompileError::Unsupported {
                node: node_name(node),
                op: node.op_type().into(),
                why: format!("{what} ('{name}') must be an initializer or Constant"),
            }),
        }
    }
    fn new_value(&mut self, name: &'m str, dims: Dims) -> ValueId {
        let id = self.graph.values.len();
        self.graph.values.push(dims);
        self.graph.value_names.push(name.to_string());
        self.values.insert(name, id);
        id
    }
    /// Appends the node's layer, writing a new value of `dims` named after its first output.
    pub(crate) fn push(&mut self, node: &'m NodeProto, kind: LayerKind, inputs: Vec<ValueId>, dims: Dims) -> Result<()> {
        let out = node.output.first().ok_or_else(|| shape_err(node, "node has no output"))?;
        let output = self.new_value(out, dims);
        self.graph.layers.push(Layer { node: node_name(node), kind, inputs, output });
        Ok(())
    }
}

/// A shape error naming the node and its op.
pub(crate) fn shape_err(node: &NodeProto, why: impl Into<String>) -> CompileError {
    CompileError::Shape { node: node_name(node), op: node.op_type().into(), why: why.into() }
}

fn input_dims(inp: &proto::ValueInfoProto) -> Result<Vec<i64>> {
    let bad = |why: &str| CompileError::BadInput { name: inp.name().into(), why: why.into() };
    let Some(proto::type_proto::Value::TensorType(t)) = inp.r#type.as_ref().and_then(|t| t.value.as_ref()) else {
        return Err(bad("is not a tensor"));
    };
    if t.elem_type() != FLOAT {
        return Err(bad("must be float32"));
    }
    let shape = t.shape.as_ref().ok_or_else(|| bad("has no shape; export with a fixed input size"))?;
    shape
        .dim
        .iter()
        .map(|d| match d.value {
            Some(proto::tensor_shape_proto::dimension::Value::DimValue(v)) if v > 0 => Ok(v),
            _ => Err(bad("has a symbolic or zero dimension; export with a fixed batch of 1 and a fixed size")),
        })
        .collect()
}

/// Imports a decoded ONNX model. `opts` fills in what the graph cannot say (see
/// [`ImportOptions`]); a leading Transpose overrides it.
pub fn import(model: &proto::ModelProto, opts: &ImportOptions) -> Result<Graph> {
    let g = model.graph.as_ref().ok_or(CompileError::EmptyGraph)?;
    if g.node.is_empty() {
        return Err(CompileError::EmptyGraph);
    }
    let mut imp = Importer {
        consts: HashMap::new(),
        values: HashMap::new(),
        graph: Graph {
            values: vec![],
            value_names: vec![],
            layers: vec![],
            input: 0,
            output: 0,
            layout: InputLayout { image_height: 0, image_width: 0, transpose_hw: false, onnx_input_nhwc: false },
            dropped_softmax: false,
        },
    };
    for t in &g.initializer {
        imp.consts.insert(t.name(), decode_tensor(t)?);
    }
    let real_inputs: Vec<&proto::ValueInfoProto> =
        g.input.iter().filter(|i| !imp.consts.contains_key(i.name())).collect();
    if real_inputs.len() != 1 || g.output.len() != 1 {
        return Err(CompileError::InputOutputCount { inputs: real_inputs.len(), outputs: g.output.len() });
    }
    let inp = real_inputs[0];
    let dims = input_dims(inp)?;
    let bad_in = |why: String| CompileError::BadInput { name: inp.name().into(), why };
    if dims.len() != 4 || dims[0] != 1 {
        return Err(bad_in(format!("shape {dims:?}: expected [1, C, H, W] (or [1, H, W, C] with a layout Transpose)")));
    }
    let d = |i: usize| u32::try_from(dims[i]).map_err(|_| bad_in(format!("dimension {} too large", dims[i])));

    // The layout transpose: only as the first consumer of the graph input.
    let mut nodes: Vec<&NodeProto> = g.node.iter().collect();
    let first_transpose = nodes.iter().position(|n| n.op_type() == "Transpose" && n.input.first().map(String::as_str) == Some(inp.name()));
    if let Some(pos) = first_transpose {
        let t = nodes.remove(pos);
        let attrs = Attrs::new(t);
        let (h, w, c) = (d(1)?, d(2)?, d(3)?);
        let (transpose_hw, dims) = ops::transpose::input_layout(&attrs, h, w, c)?;
        if nodes.iter().any(|n| n.input.iter().any(|i| i == inp.name())) {
            return Err(attrs.unsupported("the graph input is also read without the layout Transpose"));
        }
        let out = t.output.first().ok_or_else(|| shape_err(t, "Transpose has no output"))?;
        imp.graph.input = imp.new_value(out, dims);
        imp.graph.layout = InputLayout { image_height: h, image_width: w, transpose_hw, onnx_input_nhwc: true };
    } else {
        let (c, h, w) = (d(1)?, d(2)?, d(3)?);
        imp.graph.input = imp.new_value(inp.name(), Dims::Map { c, h, w });
        imp.graph.layout = if opts.transpose_hw {
            InputLayout { image_height: w, image_width: h, transpose_hw: true, onnx_input_nhwc: false }
        } else {
            InputLayout { image_height: h, image_width: w, transpose_hw: false, onnx_input_nhwc: false }
        };
    }
    if imp.graph.values[imp.graph.input].channels() != 3 {
        return Err(bad_in(format!("has {} channels; the runtime feeds RGB images (3 channels)", imp.graph.values[imp.graph.input].channels())));
    }

    for node in nodes {
        import_node(&mut imp, node)?;
    }
    let out_name = g.output[0].name();
    let mut output = *imp.values.get(out_name).ok_or_else(|| CompileError::UndefinedValue {
        node: "<graph output>".into(),
        value: out_name.into(),
    })?;
    // A trailing softmax is dropped: the runtime returns logits and probabilities anyway.
    if let Some(last) = imp.graph.layers.last() {
        if last.output == output && last.kind == LayerKind::Softmax {
            output = last.inputs[0];
            imp.graph.layers.pop();
            imp.graph.dropped_softmax = true;
        }
    }
    if !matches!(imp.graph.values[output], Dims::Vector(_) | Dims::Map { h: 1, w: 1, .. }) {
        return Err(CompileError::Shape {
            node: "<graph output>".into(),
            op: "output".into(),
            why: format!("the output '{out_name}' is {}, expected 1xN logits", imp.graph.values[output]),
        });
    }
    imp.graph.output = output;
    Ok(imp.graph)
}

/// Imports one node through the op registry ([`ops::importer`]).
fn import_node<'m>(imp: &mut Importer<'m>, node: &'m NodeProto) -> Result<()> {
    let attrs = Attrs::new(node);
    match ops::importer(node.op_type()) {
        Some(import) => import(imp, node, &attrs),
        None => Err(CompileError::UnsupportedOp { node: node_name(node), op: node.op_type().to_string() }),
    }
}
