//! ONNX protobuf → [`Graph`]: decodes constants, checks every node against the op set the
//! runtime implements, infers shapes (batch 1) and converts attributes, all with errors that
//! name the node. No rewriting happens here except the input-layout transpose, which
//! becomes [`InputLayout::transpose_hw`] instead of a node.

use std::collections::HashMap;

use crate::error::{CompileError, Result};
use crate::ir::{Dims, Graph, InputLayout, Layer, LayerKind, ValueId, Window};
use crate::proto::{self, AttributeProto, NodeProto, TensorProto, attribute_proto::AttributeType};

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

/// Attribute lookup for one node, with typed accessors and errors naming the node.
struct Attrs<'a> {
    node: &'a NodeProto,
    map: HashMap<&'a str, &'a AttributeProto>,
}

impl<'a> Attrs<'a> {
    fn new(node: &'a NodeProto) -> Self {
        Attrs { node, map: node.attribute.iter().map(|a| (a.name(), a)).collect() }
    }
    fn unsupported(&self, why: impl Into<String>) -> CompileError {
        CompileError::Unsupported { node: node_name(self.node), op: self.node.op_type().to_string(), why: why.into() }
    }
    fn int(&self, key: &str, default: i64) -> Result<i64> {
        match self.map.get(key) {
            None => Ok(default),
            Some(a) if a.r#type() == AttributeType::Int || a.i.is_some() => Ok(a.i()),
            Some(_) => Err(self.unsupported(format!("attribute {key} must be an int"))),
        }
    }
    fn float(&self, key: &str, default: f32) -> Result<f32> {
        match self.map.get(key) {
            None => Ok(default),
            Some(a) if a.r#type() == AttributeType::Float || a.f.is_some() => Ok(a.f()),
            Some(_) => Err(self.unsupported(format!("attribute {key} must be a float"))),
        }
    }
    fn ints(&self, key: &str) -> Option<&'a [i64]> {
        self.map.get(key).map(|a| a.ints.as_slice())
    }
    fn string(&self, key: &str) -> Option<String> {
        self.map.get(key).map(|a| String::from_utf8_lossy(a.s()).into_owned())
    }
    fn tensor(&self, key: &str) -> Option<&'a TensorProto> {
        self.map.get(key).and_then(|a| a.t.as_ref())
    }
}

/// A node's name for messages (`#index op` when the exporter left it empty).
pub(crate) fn node_name(n: &NodeProto) -> String {
    if n.name().is_empty() {
        format!("<unnamed {}> -> {}", n.op_type(), n.output.first().map(String::as_str).unwrap_or("?"))
    } else {
        n.name().to_string()
    }
}

fn u32_of(v: i64, what: &str, attrs: &Attrs<'_>) -> Result<u32> {
    u32::try_from(v).map_err(|_| attrs.unsupported(format!("{what} = {v} is out of range")))
}

/// Parses kernel/stride/pad/dilation/auto_pad of a Conv or pool node for an `h×w` input.
fn window(attrs: &Attrs<'_>, kernel: [u32; 2], h: u32, w: u32) -> Result<Window> {
    if let Some(d) = attrs.ints("dilations") {
        if d.iter().any(|&x| x != 1) {
            return Err(attrs.unsupported(format!("dilations {d:?} (only 1 is supported)")));
        }
    }
    let stride = match attrs.ints("strides") {
        None => [1, 1],
        Some([a, b]) => [u32_of(*a, "stride", attrs)?, u32_of(*b, "stride", attrs)?],
        Some(s) => return Err(attrs.unsupported(format!("strides {s:?} must have 2 values (2-D only)"))),
    };
    let auto = attrs.string("auto_pad").unwrap_or_else(|| "NOTSET".into());
    let pad = match auto.as_str() {
        "NOTSET" => match attrs.ints("pads") {
            None => [0; 4],
            Some([a, b, c, d]) => [
                u32_of(*a, "pad", attrs)?,
                u32_of(*b, "pad", attrs)?,
                u32_of(*c, "pad", attrs)?,
                u32_of(*d, "pad", attrs)?,
            ],
            Some(p) => return Err(attrs.unsupported(format!("pads {p:?} must have 4 values (2-D only)"))),
        },
        "VALID" => [0; 4],
        "SAME_UPPER" | "SAME_LOWER" => {
            let total = |n: u32, k: u32, s: u32| -> u32 {
                let out = n.div_ceil(s);
                ((out.saturating_sub(1)) * s + k).saturating_sub(n)
            };
            let (th, tw) = (total(h, kernel[0], stride[0]), total(w, kernel[1], stride[1]));
            if auto == "SAME_UPPER" {
                [th / 2, tw / 2, th - th / 2, tw - tw / 2]
            } else {
                [th - th / 2, tw - tw / 2, th / 2, tw / 2]
            }
        }
        other => return Err(attrs.unsupported(format!("auto_pad {other}"))),
    };
    Ok(Window { kernel, stride, pad })
}

fn kernel_attr(attrs: &Attrs<'_>) -> Result<[u32; 2]> {
    match attrs.ints("kernel_shape") {
        Some([a, b]) => Ok([u32_of(*a, "kernel", attrs)?, u32_of(*b, "kernel", attrs)?]),
        Some(k) => Err(attrs.unsupported(format!("kernel_shape {k:?} must have 2 values (2-D only)"))),
        None => Err(attrs.unsupported("kernel_shape is required")),
    }
}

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

/// The image ↔ graph relation, read from the ONNX metadata or the command line.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// Treat a plain `N×C×H×W` input as robotics-rl-srl's transposed `N×C×W×H`.
    pub transpose_hw: bool,
}

struct Importer<'m> {
    consts: HashMap<&'m str, Const>,
    values: HashMap<&'m str, ValueId>,
    graph: Graph,
}

impl<'m> Importer<'m> {
    fn value(&self, node: &NodeProto, name: &str) -> Result<ValueId> {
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
    fn constant(&self, node: &NodeProto, idx: usize, what: &str) -> Result<Option<&Const>> {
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
    fn push(&mut self, node: &'m NodeProto, kind: LayerKind, inputs: Vec<ValueId>, dims: Dims) -> Result<()> {
        let out = node.output.first().ok_or_else(|| shape_err(node, "node has no output"))?;
        let output = self.new_value(out, dims);
        self.graph.layers.push(Layer { node: node_name(node), kind, inputs, output });
        Ok(())
    }
}

fn shape_err(node: &NodeProto, why: impl Into<String>) -> CompileError {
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
        let perm = attrs.ints("perm").unwrap_or(&[]);
        let (h, w, c) = (d(1)?, d(2)?, d(3)?);
        let (transpose_hw, dims) = match perm {
            [0, 3, 2, 1] => (true, Dims::Map { c, h: w, w: h }),
            [0, 3, 1, 2] => (false, Dims::Map { c, h, w }),
            _ => return Err(attrs.unsupported(format!("perm {perm:?}: only the input layout transposes [0,3,2,1] (robotics-rl-srl) and [0,3,1,2] (NHWC) are supported"))),
        };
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

fn import_node<'m>(imp: &mut Importer<'m>, node: &'m NodeProto) -> Result<()> {
    let attrs = Attrs::new(node);
    let op = node.op_type();
    let first = || -> Result<ValueId> {
        let name = node.input.first().ok_or_else(|| shape_err(node, "node has no input"))?;
        imp.value(node, name)
    };
    match op {
        "Constant" => {
            let t = attrs.tensor("value").ok_or_else(|| attrs.unsupported("only Constant with a 'value' tensor is supported"))?;
            let out = node.output.first().ok_or_else(|| shape_err(node, "Constant has no output"))?;
            let c = decode_tensor(t)?;
            imp.consts.insert(out.as_str(), c);
        }
        "Conv" => {
            let x = first()?;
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
                Some(_) => kernel_attr(&attrs)?,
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
            let win = window(&attrs, kernel, h, w)?;
            let (oh, ow) = win.out_hw(h, w).ok_or_else(|| shape_err(node, format!("kernel {kernel:?} does not fit the {h}x{w} input")))?;
            let kind = LayerKind::Conv { weights: wt.data, cout: cout as u32, cin: cin as u32, bias, window: win, relu: false, pool: None };
            imp.push(node, kind, vec![x], Dims::Map { c: cout as u32, h: oh, w: ow })?;
        }
        "BatchNormalization" => {
            let x = first()?;
            let c = imp.graph.values[x].channels() as usize;
            if attrs.int("training_mode", 0)? != 0 {
                return Err(attrs.unsupported("training_mode = 1; export the model in eval() mode"));
            }
            if node.output.iter().skip(1).any(|o| !o.is_empty()) {
                return Err(attrs.unsupported("running mean/var outputs are used (training-mode BatchNorm)"));
            }
            let eps = attrs.float("epsilon", 1e-5)? as f64;
            let mut p = Vec::new();
            for (i, what) in [(1, "scale"), (2, "bias"), (3, "mean"), (4, "var")] {
                let t = imp.constant(node, i, what)?.ok_or_else(|| shape_err(node, format!("no {what} input")))?;
                if t.data.len() != c {
                    return Err(shape_err(node, format!("{what} has {} values for {c} channels", t.data.len())));
                }
                p.push(t.data.clone());
            }
            if p[3].iter().any(|&v| v + eps <= 0.0) {
                return Err(shape_err(node, "var + epsilon must be > 0"));
            }
            let scale: Vec<f64> = (0..c).map(|k| p[0][k] / (p[3][k] + eps).sqrt()).collect();
            let shift: Vec<f64> = (0..c).map(|k| p[1][k] - p[2][k] * scale[k]).collect();
            let dims = imp.graph.values[x];
            imp.push(node, LayerKind::BatchNorm { scale, shift }, vec![x], dims)?;
        }
        "Relu" | "Tanh" => {
            let x = first()?;
            let dims = imp.graph.values[x];
            let kind = if op == "Relu" { LayerKind::Relu } else { LayerKind::Tanh };
            imp.push(node, kind, vec![x], dims)?;
        }
        "Clip" => {
            let x = first()?;
            let scalar = |c: Option<&Const>, what: &str, default: f32| -> Result<f32> {
                match c {
                    None => Ok(default),
                    Some(c) if c.data.len() == 1 => Ok(c.data[0] as f32),
                    Some(_) => Err(shape_err(node, format!("{what} must be a scalar"))),
                }
            };
            let min = scalar(imp.constant(node, 1, "min")?, "min", attrs.float("min", f32::NEG_INFINITY)?)?;
            let max = scalar(imp.constant(node, 2, "max")?, "max", attrs.float("max", f32::INFINITY)?)?;
            if min.is_nan() || max.is_nan() || min > max {
                return Err(shape_err(node, format!("bounds min {min} > max {max}")));
            }
            let dims = imp.graph.values[x];
            imp.push(node, LayerKind::Clip { min, max }, vec![x], dims)?;
        }
        "MaxPool" | "AveragePool" => {
            let x = first()?;
            let Dims::Map { c, h, w } = imp.graph.values[x] else {
                return Err(shape_err(node, format!("input is {}, expected a map", imp.graph.values[x])));
            };
            if node.output.get(1).is_some_and(|o| !o.is_empty()) {
                return Err(attrs.unsupported("the Indices output is not supported"));
            }
            if attrs.int("storage_order", 0)? != 0 {
                return Err(attrs.unsupported("storage_order = 1"));
            }
            let mut win = window(&attrs, kernel_attr(&attrs)?, h, w)?;
            let count_include_pad = attrs.int("count_include_pad", 0)? != 0;
            if attrs.int("ceil_mode", 0)? != 0 {
                if op == "AveragePool" && count_include_pad {
                    return Err(attrs.unsupported("ceil_mode = 1 together with count_include_pad = 1"));
                }
                apply_ceil_mode(&mut win, h, w);
            }
            let (oh, ow) = win.out_hw(h, w).ok_or_else(|| shape_err(node, format!("window {:?} does not fit the {h}x{w} input", win.kernel)))?;
            let kind = if op == "MaxPool" { LayerKind::MaxPool(win) } else { LayerKind::AvgPool { window: win, count_include_pad } };
            imp.push(node, kind, vec![x], Dims::Map { c, h: oh, w: ow })?;
        }
        "GlobalAveragePool" => {
            let x = first()?;
            let Dims::Map { c, .. } = imp.graph.values[x] else {
                return Err(shape_err(node, "input must be a map"));
            };
            imp.push(node, LayerKind::GlobalAvgPool, vec![x], Dims::Map { c, h: 1, w: 1 })?;
        }
        "Flatten" => {
            let x = first()?;
            if attrs.int("axis", 1)? != 1 {
                return Err(attrs.unsupported("axis != 1 (only flattening everything but the batch is supported)"));
            }
            let n = imp.graph.values[x].numel() as u32;
            imp.push(node, LayerKind::Flatten, vec![x], Dims::Vector(n))?;
        }
        "Reshape" => {
            let x = first()?;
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
            imp.push(node, LayerKind::Flatten, vec![x], Dims::Vector(n as u32))?;
        }
        "Gemm" | "MatMul" => {
            let x = first()?;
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
            imp.push(node, LayerKind::Dense { weights, out: out as u32, bias, relu: false }, vec![x], Dims::Vector(out as u32))?;
        }
        "Add" => {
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
                    imp.push(node, LayerKind::Add, vec![va, vb], dims)?;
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
                    imp.push(node, LayerKind::AddConst { value }, vec![x], dims)?;
                }
                (Some(_), Some(_)) => return Err(attrs.unsupported("both operands are constants")),
            }
        }
        "Softmax" => {
            let x = first()?;
            let Dims::Vector(n) = imp.graph.values[x] else {
                return Err(shape_err(node, "softmax is supported on 1xN vectors only"));
            };
            let axis = attrs.int("axis", -1)?;
            if axis != -1 && axis != 1 {
                return Err(attrs.unsupported(format!("axis {axis} (only the last axis of a 1xN vector)")));
            }
            imp.push(node, LayerKind::Softmax, vec![x], Dims::Vector(n))?;
        }
        "Transpose" => {
            return Err(attrs.unsupported("Transpose is supported only as the first node on the graph input (the image layout transpose)"));
        }
        other => {
            return Err(CompileError::UnsupportedOp { node: node_name(node), op: other.to_string() });
        }
    }
    Ok(())
}
