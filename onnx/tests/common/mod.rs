//! Builds small ONNX models in Rust (prost types), so compiler tests need no Python.
#![allow(dead_code)]

use omnidrive_onnx::proto::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto::AttributeType,
    tensor_shape_proto::{Dimension, dimension::Value as DimValue},
    type_proto::{Tensor as TensorType, Value as TypeValue},
};
use prost::Message;

/// Deterministic pseudo-random values in [-scale, scale].
pub fn rand_vec(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

pub fn tensor(name: &str, dims: &[i64], data: &[f32]) -> TensorProto {
    TensorProto {
        name: Some(name.into()),
        dims: dims.to_vec(),
        data_type: Some(1),
        raw_data: Some(data.iter().flat_map(|v| v.to_le_bytes()).collect()),
        ..Default::default()
    }
}

pub fn tensor_i64(name: &str, dims: &[i64], data: &[i64]) -> TensorProto {
    TensorProto { name: Some(name.into()), dims: dims.to_vec(), data_type: Some(7), int64_data: data.to_vec(), ..Default::default() }
}

pub fn ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto { name: Some(name.into()), r#type: Some(AttributeType::Ints as i32), ints: v.to_vec(), ..Default::default() }
}
pub fn int(name: &str, v: i64) -> AttributeProto {
    AttributeProto { name: Some(name.into()), r#type: Some(AttributeType::Int as i32), i: Some(v), ..Default::default() }
}
pub fn float(name: &str, v: f32) -> AttributeProto {
    AttributeProto { name: Some(name.into()), r#type: Some(AttributeType::Float as i32), f: Some(v), ..Default::default() }
}

pub fn node(name: &str, op: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        name: Some(name.into()),
        op_type: Some(op.into()),
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        attribute: attrs,
        ..Default::default()
    }
}

pub fn value_info(name: &str, dims: &[i64]) -> ValueInfoProto {
    ValueInfoProto {
        name: Some(name.into()),
        r#type: Some(TypeProto {
            value: Some(TypeValue::TensorType(TensorType {
                elem_type: Some(1),
                shape: Some(TensorShapeProto {
                    dim: dims.iter().map(|&d| Dimension { value: Some(DimValue::DimValue(d)), ..Default::default() }).collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

pub struct Builder {
    pub nodes: Vec<NodeProto>,
    pub inits: Vec<TensorProto>,
    pub input: ValueInfoProto,
    pub output: ValueInfoProto,
    pub metadata: Vec<(String, String)>,
}

impl Builder {
    pub fn new(input: &str, dims: &[i64], output: &str, out_dims: &[i64]) -> Self {
        Builder { nodes: vec![], inits: vec![], input: value_info(input, dims), output: value_info(output, out_dims), metadata: vec![] }
    }
    pub fn init(&mut self, t: TensorProto) -> &mut Self {
        self.inits.push(t);
        self
    }
    pub fn node(&mut self, n: NodeProto) -> &mut Self {
        self.nodes.push(n);
        self
    }
    pub fn meta(&mut self, k: &str, v: &str) -> &mut Self {
        self.metadata.push((k.into(), v.into()));
        self
    }
    pub fn standard_meta(&mut self, norm: &str, actions: &[&str]) -> &mut Self {
        let a = format!("[{}]", actions.iter().map(|s| format!("{s:?}")).collect::<Vec<_>>().join(", "));
        self.meta("omnidrive.normalisation", norm).meta("omnidrive.action_names", &a)
    }
    pub fn model(&self) -> ModelProto {
        ModelProto {
            ir_version: Some(8),
            opset_import: vec![OperatorSetIdProto { domain: Some(String::new()), version: Some(18) }],
            producer_name: Some("omnidrive-onnx tests".into()),
            graph: Some(GraphProto {
                name: Some("g".into()),
                node: self.nodes.clone(),
                initializer: self.inits.clone(),
                input: vec![self.input.clone()],
                output: vec![self.output.clone()],
                ..Default::default()
            }),
            metadata_props: self
                .metadata
                .iter()
                .map(|(k, v)| StringStringEntryProto { key: Some(k.clone()), value: Some(v.clone()) })
                .collect(),
            ..Default::default()
        }
    }
    pub fn bytes(&self) -> Vec<u8> {
        self.model().encode_to_vec()
    }
}

/// A CustomCNN-shaped student in miniature, exercising every fusion:
/// NHWC input + layout Transpose(0,3,2,1) (rectangular, so H/W mix-ups show), Conv (no bias)
/// + BatchNorm + Relu + MaxPool, Conv+bias + Relu, AveragePool, Conv + Add-const (bias as a
/// separate node) + Tanh, Add (residual), Clip, Flatten, Gemm (transB) + Relu, MatMul + Add,
/// Softmax at the end.
pub fn tiny_student(h: i64, w: i64) -> Builder {
    let mut b = Builder::new("frame", &[1, h, w, 3], "probs", &[1, 4]);
    b.standard_meta("imagenet", &["+x", "-x", "+y", "-y"]).meta("omnidrive.layout", "rlsrl");
    b.node(node("layout", "Transpose", &["frame"], &["t"], vec![ints("perm", &[0, 3, 2, 1])]));
    b.init(tensor("w1", &[6, 3, 5, 3], &rand_vec(6 * 3 * 5 * 3, 1, 0.3)));
    b.node(node("conv1", "Conv", &["t", "w1"], &["c1"], vec![ints("kernel_shape", &[5, 3]), ints("strides", &[2, 1]), ints("pads", &[2, 1, 2, 1])]));
    let bn: Vec<f32> = rand_vec(6, 2, 0.5);
    b.init(tensor("g", &[6], &bn.iter().map(|v| 1.0 + v).collect::<Vec<_>>()));
    b.init(tensor("be", &[6], &rand_vec(6, 3, 0.2)));
    b.init(tensor("mu", &[6], &rand_vec(6, 4, 0.1)));
    b.init(tensor("var", &[6], &rand_vec(6, 5, 0.4).iter().map(|v| 0.6 + v).collect::<Vec<_>>()));
    b.node(node("bn1", "BatchNormalization", &["c1", "g", "be", "mu", "var"], &["b1"], vec![float("epsilon", 1e-5)]));
    b.node(node("relu1", "Relu", &["b1"], &["r1"], vec![]));
    b.node(node("pool1", "MaxPool", &["r1"], &["p1"], vec![ints("kernel_shape", &[3, 3]), ints("strides", &[2, 2]), ints("pads", &[1, 1, 1, 1])]));
    b.init(tensor("w2", &[6, 6, 3, 3], &rand_vec(6 * 6 * 9, 6, 0.3)));
    b.init(tensor("bias2", &[6], &rand_vec(6, 7, 0.1)));
    b.node(node("conv2", "Conv", &["p1", "w2", "bias2"], &["c2"], vec![ints("kernel_shape", &[3, 3]), ints("pads", &[1, 1, 1, 1])]));
    b.node(node("relu2", "Relu", &["c2"], &["r2"], vec![]));
    b.init(tensor("w3", &[6, 6, 1, 1], &rand_vec(36, 8, 0.4)));
    b.init(tensor("add3", &[1, 6, 1, 1], &rand_vec(6, 9, 0.2)));
    b.node(node("conv3", "Conv", &["r2", "w3"], &["c3"], vec![ints("kernel_shape", &[1, 1])]));
    b.node(node("bias3", "Add", &["c3", "add3"], &["c3b"], vec![]));
    b.node(node("tanh3", "Tanh", &["c3b"], &["t3"], vec![]));
    b.node(node("res", "Add", &["t3", "r2"], &["s"], vec![]));
    b.init(tensor("lo", &[], &[-0.5]));
    b.init(tensor("hi", &[], &[1.5]));
    b.node(node("clip", "Clip", &["s", "lo", "hi"], &["cl"], vec![]));
    b.node(node("avg", "AveragePool", &["cl"], &["a"], vec![ints("kernel_shape", &[2, 2]), ints("strides", &[2, 2])]));
    b
}

/// Finishes `tiny_student` for an `h×w` image: the flatten size depends on the input.
pub fn finish_tiny(b: &mut Builder, flat: i64) {
    b.node(node("flat", "Flatten", &["a"], &["f"], vec![int("axis", 1)]));
    b.init(tensor("wf", &[8, flat], &rand_vec(8 * flat as usize, 10, 0.2)));
    b.init(tensor("bf", &[8], &rand_vec(8, 11, 0.1)));
    b.node(node("fc1", "Gemm", &["f", "wf", "bf"], &["g1"], vec![int("transB", 1), float("alpha", 1.0), float("beta", 1.0)]));
    b.node(node("relu_fc", "Relu", &["g1"], &["rg"], vec![]));
    b.init(tensor("wm", &[8, 4], &rand_vec(32, 12, 0.5)));
    b.init(tensor("bm", &[4], &rand_vec(4, 13, 0.1)));
    b.node(node("fc2", "MatMul", &["rg", "wm"], &["m"], vec![]));
    b.node(node("fc2_bias", "Add", &["m", "bm"], &["logits"], vec![]));
    b.node(node("softmax", "Softmax", &["logits"], &["probs"], vec![int("axis", -1)]));
}

/// 20x12 image -> tensor 12x20 (transposed) -> conv1 s(2,1): 6x20 -> pool 3x10 -> avg 1x5.
pub fn tiny_model_bytes() -> Vec<u8> {
    let mut b = tiny_student(20, 12);
    finish_tiny(&mut b, 6 * 1 * 5);
    b.bytes()
}
