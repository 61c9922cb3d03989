//! A task teacher given as an ONNX policy on the ground-truth state (an RL-trained
//! teacher, or one fitted by `python -m omnidrive.teacher fit`), plugged in wherever the
//! simulator's oracles are: `--teacher onnx:PATH`.
//!
//! Contract (docs/pipeline/teachers.md): one `float32` input `[1, 6]` in the
//! [`STATE_LAYOUT`] layout, one output `[1, 4]` over the actions `+x, −x, +y, −y`, either
//! logits (softmax applied here) or probabilities. Which one is read from the metadata
//! `omnidrive.teacher_output` (`logits` | `probabilities`), a trailing `Softmax` node, or
//! the spec (`onnx-logits:` / `onnx-probs:`); an ambiguous or contradictory file is refused
//! rather than guessed, because a double softmax silently flattens the distribution the
//! student is distilled on.
//!
//! The graph is imported by omnidrive-onnx and run by its `f64` reference interpreter (no
//! tract, no onnxruntime: nothing heavy on the default build). That importer reads image
//! graphs (`[1, 3, H, W]`), so the state input is presented to it as a `1×3×1×2` map read
//! through an inserted `Flatten`, which is the identity on the C,H,W order: the six floats
//! reach the first layer in their layout order, and every op check, constant decoder and
//! error message of the compiler applies unchanged (an unsupported op is named).
//!
//! At load the policy is run on 27 probe states spanning the arena; a NaN/infinite output
//! or a "probabilities" output that is not a distribution is an error then, not mid-dataset.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use omnidrive_onnx::CompileError;
use omnidrive_onnx::compile::{decode, metadata_map};
use omnidrive_onnx::import::{ImportOptions, import};
use omnidrive_onnx::ir::Graph;
use omnidrive_onnx::proto::attribute_proto::AttributeType;
use omnidrive_onnx::proto::tensor_shape_proto::Dimension;
use omnidrive_onnx::proto::tensor_shape_proto::dimension::Value as DimValue;
use omnidrive_onnx::proto::type_proto::Value as TypeValue;
use omnidrive_onnx::proto::{AttributeProto, ModelProto, NodeProto};
use omnidrive_onnx::reference::{self, ReferenceError};
use omnidrive_sim::Env;
use omnidrive_sim::arena::Point2;
use omnidrive_sim::teacher::Teacher;

use omnidrive_sim::ground_truth::{GroundTruthState, STATE_FIELDS, STATE_LAYOUT, STATE_LEN};

/// Metadata key: what the output is (`logits` or `probabilities`).
pub const META_OUTPUT: &str = "omnidrive.teacher_output";
/// Metadata key: the input layout (must be [`STATE_LAYOUT`] when present).
pub const META_LAYOUT: &str = "omnidrive.state_layout";

/// The number of actions a teacher scores.
const N_ACTIONS: u64 = 4;

/// What the policy's output means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    /// Unnormalised scores; the teacher's distribution is their softmax.
    Logits,
    /// Already a distribution (non-negative, sums to 1).
    Probabilities,
}

impl OutputKind {
    /// The metadata spelling.
    pub fn name(self) -> &'static str {
        match self {
            OutputKind::Logits => "logits",
            OutputKind::Probabilities => "probabilities",
        }
    }
}

/// Why an ONNX teacher was refused. Every message says what is wrong and what to do.
#[derive(Debug, thiserror::Error)]
pub enum OnnxTeacherError {
    /// The file could not be read.
    #[error("cannot read the file: {error}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The bytes are not an ONNX model.
    #[error(
        "not an ONNX model (protobuf decode failed: {0}); export the policy with torch.onnx.export (see docs/pipeline/teachers.md)"
    )]
    Decode(String),
    /// Not exactly one non-initializer input.
    #[error(
        "the graph has {0} inputs; a teacher has exactly one, the ground-truth state float32 [1, {STATE_LEN}]"
    )]
    InputCount(usize),
    /// The input is not a float32 tensor.
    #[error("input '{name}' is {what}; a teacher's input must be float32 [1, {STATE_LEN}]")]
    InputType {
        /// Input name.
        name: String,
        /// What it is instead.
        what: String,
    },
    /// The input's shape is not `[1, 6]` (wrong width, symbolic batch, image input …).
    #[error(
        "input '{name}' has shape [{dims}], expected [1, {STATE_LEN}] = layout {STATE_LAYOUT} ({fields}); export with a fixed batch of 1 (see docs/pipeline/teachers.md)",
        fields = STATE_FIELDS.join(", ")
    )]
    InputShape {
        /// Input name.
        name: String,
        /// The dims as found (symbolic ones by name).
        dims: String,
    },
    /// The metadata names another state layout.
    #[error(
        "metadata {META_LAYOUT} = {0:?}: this omnidrive feeds layout {STATE_LAYOUT}; re-export the teacher for it"
    )]
    Layout(String),
    /// The metadata's output kind is not one this reader knows.
    #[error("metadata {META_OUTPUT} = {0:?}: expected \"logits\" or \"probabilities\"")]
    BadOutputKind(String),
    /// Nothing says whether the output is logits or probabilities.
    #[error(
        "the model does not say whether it outputs logits or probabilities: add metadata {META_OUTPUT} = logits|probabilities, end the graph in Softmax, or use --teacher onnx-logits:PATH / onnx-probs:PATH"
    )]
    UnknownOutputKind,
    /// Told "logits" while the graph ends in a Softmax.
    #[error(
        "the graph ends in Softmax (it outputs probabilities) but it was declared to output logits; a softmax over probabilities flattens the teacher: drop the declaration or the Softmax"
    )]
    OutputKindConflict,
    /// The compiler's importer refused the graph (unsupported op → named).
    #[error("{0}")]
    Import(CompileError),
    /// The output is not 4 values.
    #[error("the graph outputs {0} values; a teacher outputs 4, one per action (+x, -x, +y, -y)")]
    OutputCount(u64),
    /// The interpreter refused to run.
    #[error("the reference interpreter failed: {0}")]
    Run(ReferenceError),
    /// NaN or infinity in the output (or its softmax).
    #[error(
        "output {output:?} for state {state:?} is not finite (NaN or infinity); check the weights and the state scaling"
    )]
    NonFinite {
        /// The input state.
        state: [f32; STATE_LEN],
        /// What came out.
        output: Vec<f64>,
    },
    /// Declared probabilities that are not a distribution.
    #[error(
        "output {output:?} for state {state:?} is not a probability distribution (values >= 0 summing to 1); if the model outputs logits, declare {META_OUTPUT} = logits or use onnx-logits:PATH"
    )]
    NotDistribution {
        /// The input state.
        state: [f32; STATE_LEN],
        /// What came out.
        output: Vec<f64>,
    },
}

/// An ONNX policy on [`GroundTruthState`] as a [`Teacher`].
#[derive(Debug)]
pub struct OnnxStateTeacher {
    name: String,
    graph: Graph,
    output: OutputKind,
}

/// Probe states checked at load: robot on a 3×3 grid spanning the arena (walls included),
/// object at three places.
fn probe_states() -> Vec<GroundTruthState> {
    let r = [-0.85, 0.0, 0.85];
    let objects = [
        Point2::new(-0.7, -0.7),
        Point2::new(0.0, 0.0),
        Point2::new(0.7, 0.35),
    ];
    let mut v = Vec::new();
    for &x in &r {
        for &y in &r {
            for &o in &objects {
                v.push(GroundTruthState::new(Point2::new(x, y), o));
            }
        }
    }
    v
}

fn dims_text(t: &omnidrive_onnx::proto::type_proto::Tensor) -> String {
    match &t.shape {
        None => "no shape".into(),
        Some(s) => s
            .dim
            .iter()
            .map(|d| match &d.value {
                Some(DimValue::DimValue(v)) => v.to_string(),
                Some(DimValue::DimParam(p)) => format!("{p:?}"),
                None => "?".into(),
            })
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// Checks the state input and rewrites it into the image-shaped form the importer reads
/// (see the module doc). Returns the rewritten model.
fn as_importable(model: &ModelProto) -> Result<ModelProto, OnnxTeacherError> {
    let mut m = model.clone();
    let g = m
        .graph
        .as_mut()
        .ok_or(OnnxTeacherError::Import(CompileError::EmptyGraph))?;
    let consts: Vec<String> = g.initializer.iter().map(|t| t.name().to_string()).collect();
    let real: Vec<usize> = (0..g.input.len())
        .filter(|&i| !consts.iter().any(|c| c == g.input[i].name()))
        .collect();
    let [idx] = real[..] else {
        return Err(OnnxTeacherError::InputCount(real.len()));
    };
    let name = g.input[idx].name().to_string();
    let Some(TypeValue::TensorType(t)) =
        g.input[idx].r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return Err(OnnxTeacherError::InputType {
            name,
            what: "not a tensor".into(),
        });
    };
    if t.elem_type() != 1 {
        return Err(OnnxTeacherError::InputType {
            name,
            what: format!(
                "a tensor of ONNX element type {}, not float32 (1)",
                t.elem_type()
            ),
        });
    }
    let fixed: Option<Vec<i64>> = t.shape.as_ref().and_then(|s| {
        s.dim
            .iter()
            .map(|d| match d.value {
                Some(DimValue::DimValue(v)) => Some(v),
                _ => None,
            })
            .collect()
    });
    if fixed.as_deref() != Some(&[1, STATE_LEN as i64]) {
        return Err(OnnxTeacherError::InputShape {
            name,
            dims: dims_text(t),
        });
    }
    // The importer's image input: 3 channels × 1 row × 2 columns = the 6 floats in order.
    const _: () = assert!(
        STATE_LEN == 3 * 2,
        "the state is presented as a 1x3x1x2 map"
    );
    if let Some(TypeValue::TensorType(t)) =
        g.input[idx].r#type.as_mut().and_then(|t| t.value.as_mut())
        && let Some(s) = t.shape.as_mut()
    {
        s.dim = [1i64, 3, 1, 2]
            .iter()
            .map(|&v| Dimension {
                value: Some(DimValue::DimValue(v)),
                ..Default::default()
            })
            .collect();
    }
    let flat = format!("{name}__omnidrive_state");
    for n in &mut g.node {
        for i in &mut n.input {
            if *i == name {
                i.clone_from(&flat);
            }
        }
    }
    for o in &mut g.output {
        if o.name() == name {
            o.name = Some(flat.clone());
        }
    }
    g.node.insert(
        0,
        NodeProto {
            name: Some("omnidrive_state_flatten".into()),
            op_type: Some("Flatten".into()),
            input: vec![name],
            output: vec![flat],
            attribute: vec![AttributeProto {
                name: Some("axis".into()),
                r#type: Some(AttributeType::Int as i32),
                i: Some(1),
                ..Default::default()
            }],
            ..Default::default()
        },
    );
    Ok(m)
}

/// The output kind from the override, the metadata and the graph, or an error.
fn resolve_output(
    md: &HashMap<String, String>,
    graph: &Graph,
    declared: Option<OutputKind>,
) -> Result<OutputKind, OnnxTeacherError> {
    let from_meta = match md.get(META_OUTPUT).map(String::as_str) {
        None => None,
        Some("logits") => Some(OutputKind::Logits),
        Some("probabilities") => Some(OutputKind::Probabilities),
        Some(other) => return Err(OnnxTeacherError::BadOutputKind(other.into())),
    };
    let said = declared.or(from_meta);
    if graph.dropped_softmax {
        // the importer dropped the trailing Softmax: the interpreter returns its input,
        // and our softmax reproduces the model's probabilities exactly
        return match said {
            Some(OutputKind::Logits) => Err(OnnxTeacherError::OutputKindConflict),
            _ => Ok(OutputKind::Logits),
        };
    }
    said.ok_or(OnnxTeacherError::UnknownOutputKind)
}

impl OnnxStateTeacher {
    /// Loads and validates the ONNX file at `path`; `declared` overrides the metadata.
    pub fn load(
        path: &Path,
        declared: Option<OutputKind>,
    ) -> Result<OnnxStateTeacher, OnnxTeacherError> {
        let bytes = std::fs::read(path).map_err(|error| OnnxTeacherError::Read {
            path: path.into(),
            error,
        })?;
        let file = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        OnnxStateTeacher::from_bytes(&bytes, format!("onnx:{file}"), declared)
    }

    /// From ONNX bytes; `name` is what datasets and tables record.
    pub fn from_bytes(
        bytes: &[u8],
        name: String,
        declared: Option<OutputKind>,
    ) -> Result<OnnxStateTeacher, OnnxTeacherError> {
        let model = decode(bytes).map_err(|e| {
            OnnxTeacherError::Decode(match e {
                CompileError::Decode(d) => d.to_string(),
                other => other.to_string(),
            })
        })?;
        OnnxStateTeacher::from_model(&model, name, declared)
    }

    /// From a decoded model.
    pub fn from_model(
        model: &ModelProto,
        name: String,
        declared: Option<OutputKind>,
    ) -> Result<OnnxStateTeacher, OnnxTeacherError> {
        let md = metadata_map(model);
        if let Some(l) = md.get(META_LAYOUT)
            && l != STATE_LAYOUT
        {
            return Err(OnnxTeacherError::Layout(l.clone()));
        }
        let graph = import(&as_importable(model)?, &ImportOptions::default())
            .map_err(OnnxTeacherError::Import)?;
        let n = graph.values[graph.output].numel();
        if n != N_ACTIONS {
            return Err(OnnxTeacherError::OutputCount(n));
        }
        let output = resolve_output(&md, &graph, declared)?;
        let t = OnnxStateTeacher {
            name,
            graph,
            output,
        };
        for s in probe_states() {
            t.try_probabilities(&s)?;
        }
        tracing::debug!(
            teacher = %t.name,
            output = t.output.name(),
            layers = t.graph.layers.len(),
            "ONNX teacher loaded and probed"
        );
        Ok(t)
    }

    /// The teacher's distribution over the 4 actions in state `s`.
    pub fn try_probabilities(&self, s: &GroundTruthState) -> Result<[f64; 4], OnnxTeacherError> {
        let x: Vec<f64> = s.values().iter().map(|&v| f64::from(v)).collect();
        let y = reference::run(&self.graph, &x).map_err(OnnxTeacherError::Run)?;
        let bad = |y: &[f64]| OnnxTeacherError::NonFinite {
            state: s.0,
            output: y.to_vec(),
        };
        if y.len() != N_ACTIONS as usize || y.iter().any(|v| !v.is_finite()) {
            return Err(bad(&y));
        }
        let mut p = [0.0; 4];
        match self.output {
            OutputKind::Logits => {
                let m = y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = y.iter().map(|v| (v - m).exp()).collect();
                let z: f64 = e.iter().sum();
                for i in 0..4 {
                    p[i] = e[i] / z;
                }
            }
            OutputKind::Probabilities => {
                let z: f64 = y.iter().sum();
                if y.iter().any(|&v| v < -1e-6) || (z - 1.0).abs() > 1e-3 {
                    return Err(OnnxTeacherError::NotDistribution {
                        state: s.0,
                        output: y,
                    });
                }
                for i in 0..4 {
                    p[i] = y[i].max(0.0) / z;
                }
            }
        }
        if p.iter().any(|v| !v.is_finite()) {
            return Err(bad(&y));
        }
        Ok(p)
    }
}

impl Teacher for OnnxStateTeacher {
    fn name(&self) -> String {
        self.name.clone()
    }
    /// `Teacher` cannot return errors: a failure is logged with its reason and reported as
    /// NaN probabilities, which datasets and evaluations refuse (naming the teacher).
    fn probabilities(&mut self, env: &Env) -> [f64; 4] {
        match self.try_probabilities(&GroundTruthState::of_env(env)) {
            Ok(p) => p,
            Err(e) => {
                tracing::error!(teacher = %self.name, "{e}");
                [f64::NAN; 4]
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use omnidrive_onnx::proto::tensor_proto::DataType;
    use omnidrive_onnx::proto::type_proto::Tensor as TensorType;
    use omnidrive_onnx::proto::{
        GraphProto, OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto,
        TypeProto, ValueInfoProto,
    };
    use omnidrive_sim::teacher::{Oracle, softmax};
    use omnidrive_sim::{EnvConfig, Task};
    use prost::Message;

    fn value_info(name: &str, dims: &[i64]) -> ValueInfoProto {
        ValueInfoProto {
            name: Some(name.into()),
            r#type: Some(TypeProto {
                value: Some(TypeValue::TensorType(TensorType {
                    elem_type: Some(DataType::Float as i32),
                    shape: Some(TensorShapeProto {
                        dim: dims
                            .iter()
                            .map(|&d| Dimension {
                                value: Some(DimValue::DimValue(d)),
                                ..Default::default()
                            })
                            .collect(),
                    }),
                })),
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    fn tensor(name: &str, dims: &[i64], data: &[f32]) -> TensorProto {
        TensorProto {
            name: Some(name.into()),
            dims: dims.to_vec(),
            data_type: Some(DataType::Float as i32),
            float_data: data.to_vec(),
            ..Default::default()
        }
    }

    fn node(op: &str, inputs: &[&str], output: &str, attrs: Vec<AttributeProto>) -> NodeProto {
        NodeProto {
            name: Some(format!("{op}_{output}")),
            op_type: Some(op.into()),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.into()],
            attribute: attrs,
            ..Default::default()
        }
    }

    fn int_attr(name: &str, v: i64) -> AttributeProto {
        AttributeProto {
            name: Some(name.into()),
            r#type: Some(AttributeType::Int as i32),
            i: Some(v),
            ..Default::default()
        }
    }

    /// A model from nodes, initializers, input dims, output name and metadata.
    pub(crate) fn model(
        nodes: Vec<NodeProto>,
        inits: Vec<TensorProto>,
        in_dims: &[i64],
        out: &str,
        meta: &[(&str, &str)],
    ) -> ModelProto {
        ModelProto {
            ir_version: Some(8),
            opset_import: vec![OperatorSetIdProto {
                domain: Some(String::new()),
                version: Some(18),
            }],
            graph: Some(GraphProto {
                name: Some("teacher".into()),
                node: nodes,
                initializer: inits,
                input: vec![value_info("state", in_dims)],
                output: vec![value_info(out, &[1, 4])],
                ..Default::default()
            }),
            metadata_props: meta
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: Some((*k).into()),
                    value: Some((*v).into()),
                })
                .collect(),
            ..Default::default()
        }
    }

    /// `logits = W·state + b` as one Gemm (transB = 1, W is [4, 6]), like torch's Linear.
    pub(crate) fn linear_teacher(w: &[f32; 24], b: &[f32; 4], meta: &[(&str, &str)]) -> ModelProto {
        model(
            vec![node(
                "Gemm",
                &["state", "W", "b"],
                "logits",
                vec![int_attr("transB", 1)],
            )],
            vec![tensor("W", &[4, 6], w), tensor("b", &[4], b)],
            &[1, 6],
            "logits",
            meta,
        )
    }

    /// Weights of a linear teacher that moves against robot − target (TR-like):
    /// logit(+x) = −10·rel_x, logit(−x) = 10·rel_x, logit(+y) = −10·rel_y, logit(−y) = 10·rel_y.
    fn toward_target() -> [f32; 24] {
        let mut w = [0.0f32; 24];
        // rows: +x, −x, +y, −y; columns 4, 5 = rel_x, rel_y
        w[4] = -10.0;
        w[6 + 4] = 10.0;
        w[12 + 5] = -10.0;
        w[18 + 5] = 10.0;
        w
    }

    #[test]
    fn linear_logits_are_computed_in_layout_order_and_softmaxed() {
        let mut w = [0.0f32; 24];
        for (k, v) in w.iter_mut().enumerate() {
            *v = (k as f32 * 0.37).sin();
        }
        let b = [0.1, -0.2, 0.3, 0.0];
        let t = OnnxStateTeacher::from_model(
            &linear_teacher(&w, &b, &[(META_OUTPUT, "logits")]),
            "t".into(),
            None,
        )
        .expect("valid teacher");
        let s = GroundTruthState::new(Point2::new(0.5, -0.3), Point2::new(0.2, 0.6));
        let mut logits = [0.0f64; 4];
        for a in 0..4 {
            logits[a] = f64::from(b[a])
                + (0..6)
                    .map(|i| f64::from(w[a * 6 + i]) * f64::from(s.values()[i]))
                    .sum::<f64>();
        }
        let want = softmax(&logits, 1.0);
        let got = t.try_probabilities(&s).expect("run");
        for a in 0..4 {
            assert!((got[a] - want[a]).abs() < 1e-12, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn a_teacher_in_the_env_picks_the_move_toward_the_target() {
        let cfg = EnvConfig::new(Task::Reach);
        let env = Env::with_positions(cfg, 1, Point2::new(-0.5, 0.0), Point2::new(0.4, 0.05))
            .expect("env");
        let mut t = OnnxStateTeacher::from_model(
            &linear_teacher(&toward_target(), &[0.0; 4], &[(META_OUTPUT, "logits")]),
            "onnx:test".into(),
            None,
        )
        .expect("teacher");
        let p = t.probabilities(&env);
        let o = Oracle::new(Task::Reach).probabilities(&env);
        let argmax = |p: &[f64; 4]| (0..4).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap_or(0);
        assert_eq!(argmax(&p), 0, "target is at +x: {p:?}");
        assert_eq!(argmax(&p), argmax(&o));
        assert!(p[0] > 0.99, "rel_x ≈ -0.9 → logit(+x) ≈ 9: {p:?}");
        assert_eq!(t.name(), "onnx:test");
    }

    #[test]
    fn trailing_softmax_means_probabilities_and_logits_declaration_conflicts() {
        let mut m = linear_teacher(&toward_target(), &[0.0; 4], &[]);
        let g = m.graph.as_mut().expect("graph");
        g.node[0].output = vec!["logits".into()];
        g.node.push(node(
            "Softmax",
            &["logits"],
            "probs",
            vec![int_attr("axis", 1)],
        ));
        g.output = vec![value_info("probs", &[1, 4])];
        let t = OnnxStateTeacher::from_model(&m, "t".into(), None).expect("softmax graph");
        let s = GroundTruthState::new(Point2::new(0.0, 0.0), Point2::new(0.0, 0.5));
        let p = t.try_probabilities(&s).expect("run");
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(p[2] > 0.95, "target at +y: {p:?}");
        let e = OnnxStateTeacher::from_model(&m, "t".into(), Some(OutputKind::Logits))
            .expect_err("conflict");
        assert!(matches!(e, OnnxTeacherError::OutputKindConflict), "{e}");
    }

    #[test]
    fn wrong_input_width_is_refused_with_the_expected_layout() {
        let mut m = model(
            vec![node(
                "Gemm",
                &["state", "W"],
                "logits",
                vec![int_attr("transB", 1)],
            )],
            vec![tensor("W", &[4, 2], &[0.0; 8])],
            &[1, 2],
            "logits",
            &[(META_OUTPUT, "logits")],
        );
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("width 2");
        assert!(
            matches!(&e, OnnxTeacherError::InputShape { dims, .. } if dims == "1, 2"),
            "{e}"
        );
        assert!(e.to_string().contains("robot_x, robot_y, object_x"), "{e}");
        // a symbolic batch (torch dynamic axes) is named
        if let Some(TypeValue::TensorType(t)) = m
            .graph
            .as_mut()
            .and_then(|g| g.input[0].r#type.as_mut())
            .and_then(|t| t.value.as_mut())
        {
            t.shape = Some(TensorShapeProto {
                dim: vec![
                    Dimension {
                        value: Some(DimValue::DimParam("batch".into())),
                        ..Default::default()
                    },
                    Dimension {
                        value: Some(DimValue::DimValue(6)),
                        ..Default::default()
                    },
                ],
            });
        }
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("symbolic");
        assert!(e.to_string().contains("[\"batch\", 6]"), "{e}");
    }

    #[test]
    fn not_four_outputs_is_refused() {
        let m = model(
            vec![node(
                "Gemm",
                &["state", "W"],
                "logits",
                vec![int_attr("transB", 1)],
            )],
            vec![tensor("W", &[5, 6], &[0.0; 30])],
            &[1, 6],
            "logits",
            &[(META_OUTPUT, "logits")],
        );
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("5 outputs");
        assert!(matches!(e, OnnxTeacherError::OutputCount(5)), "{e}");
    }

    #[test]
    fn unsupported_op_is_named() {
        let m = model(
            vec![
                node("Sigmoid", &["state"], "h", vec![]),
                node("Gemm", &["h", "W"], "logits", vec![int_attr("transB", 1)]),
            ],
            vec![tensor("W", &[4, 6], &[0.0; 24])],
            &[1, 6],
            "logits",
            &[(META_OUTPUT, "logits")],
        );
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("Sigmoid");
        assert!(
            matches!(&e, OnnxTeacherError::Import(CompileError::UnsupportedOp { op, .. }) if op == "Sigmoid"),
            "{e}"
        );
        assert!(e.to_string().contains("'Sigmoid' is not supported"), "{e}");
    }

    #[test]
    fn infinite_logits_are_caught_at_load() {
        // 12 layers multiplying by 1e30 overflow even f64 (1e360) for any non-zero state
        let mut nodes = Vec::new();
        let mut inits = Vec::new();
        let mut prev = "state".to_string();
        for k in 0..12 {
            let mut w = [0.0f32; 36];
            for i in 0..6 {
                w[i * 6 + i] = 1e30;
            }
            inits.push(tensor(&format!("W{k}"), &[6, 6], &w));
            let out = format!("h{k}");
            nodes.push(node(
                "Gemm",
                &[&prev, &format!("W{k}")],
                &out,
                vec![int_attr("transB", 1)],
            ));
            prev = out;
        }
        inits.push(tensor("Wo", &[4, 6], &[1.0; 24]));
        nodes.push(node(
            "Gemm",
            &[&prev, "Wo"],
            "logits",
            vec![int_attr("transB", 1)],
        ));
        let m = model(nodes, inits, &[1, 6], "logits", &[(META_OUTPUT, "logits")]);
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("overflow");
        assert!(matches!(e, OnnxTeacherError::NonFinite { .. }), "{e}");
    }

    #[test]
    fn declared_probabilities_must_be_a_distribution() {
        let m = linear_teacher(
            &toward_target(),
            &[0.0; 4],
            &[(META_OUTPUT, "probabilities")],
        );
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("not a distribution");
        assert!(matches!(e, OnnxTeacherError::NotDistribution { .. }), "{e}");
        // constant probabilities are fine (bias only)
        let ok = linear_teacher(&[0.0; 24], &[0.4, 0.3, 0.2, 0.1], &[]);
        let t = OnnxStateTeacher::from_model(&ok, "t".into(), Some(OutputKind::Probabilities))
            .expect("distribution");
        let p = t
            .try_probabilities(&GroundTruthState::new(
                Point2::new(0.1, 0.1),
                Point2::new(0.0, 0.0),
            ))
            .expect("run");
        assert!(
            (p[0] - 0.4).abs() < 1e-7 && (p[3] - 0.1).abs() < 1e-7,
            "{p:?}"
        );
    }

    #[test]
    fn output_kind_must_be_known_and_layout_must_match() {
        let m = linear_teacher(&toward_target(), &[0.0; 4], &[]);
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("ambiguous");
        assert!(matches!(e, OnnxTeacherError::UnknownOutputKind), "{e}");
        let m = linear_teacher(&toward_target(), &[0.0; 4], &[(META_OUTPUT, "scores")]);
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("bad kind");
        assert!(
            matches!(&e, OnnxTeacherError::BadOutputKind(k) if k == "scores"),
            "{e}"
        );
        let m = linear_teacher(
            &toward_target(),
            &[0.0; 4],
            &[(META_OUTPUT, "logits"), (META_LAYOUT, "rlsrl-relative")],
        );
        let e = OnnxStateTeacher::from_model(&m, "t".into(), None).expect_err("layout");
        assert!(
            matches!(&e, OnnxTeacherError::Layout(l) if l == "rlsrl-relative"),
            "{e}"
        );
    }

    #[test]
    fn load_reads_a_file_and_names_the_teacher_after_it() {
        let dir =
            std::env::temp_dir().join(format!("omnidrive-onnx-teacher-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp");
        let p = dir.join("tr_teacher.onnx");
        let m = linear_teacher(
            &toward_target(),
            &[0.0; 4],
            &[(META_OUTPUT, "logits"), (META_LAYOUT, STATE_LAYOUT)],
        );
        std::fs::write(&p, m.encode_to_vec()).expect("write");
        let t = OnnxStateTeacher::load(&p, None).expect("load");
        assert_eq!(t.name(), "onnx:tr_teacher.onnx");
        assert_eq!(t.output, OutputKind::Logits);
        std::fs::write(&p, b"not protobuf at all").expect("write");
        let e = OnnxStateTeacher::load(&p, None).expect_err("garbage");
        assert!(matches!(e, OnnxTeacherError::Decode(_)), "{e}");
        let e = OnnxStateTeacher::load(&dir.join("missing.onnx"), None).expect_err("missing");
        assert!(matches!(e, OnnxTeacherError::Read { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
