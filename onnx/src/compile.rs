//! The compiler's front door: ONNX bytes → [`Compiled`] (blob bytes + report).
//!
//! ```no_run
//! let onnx = std::fs::read("student.onnx").unwrap();
//! let c = omnidrive_onnx::compile_onnx(&onnx, "student", &Default::default()).unwrap();
//! std::fs::write("student.odm", &c.blob).unwrap();
//! println!("{}", c.report);
//! ```

use std::collections::HashMap;

use omnidrive_runtime::format::{Header, InputSpec, write::encode_blob};
use prost::Message;

use crate::emit::{self, Lowered};
use crate::error::{CompileError, Result};
use crate::import::{self, ImportOptions};
use crate::ir::Graph;
use crate::metadata::{self, MetaOverrides, ModelMeta};
use crate::passes::{self, PassOptions};
use crate::proto::ModelProto;

/// Everything `compile_onnx` can be told besides the file.
#[derive(Debug, Clone, Default)]
pub struct CompileOptions {
    /// Replace metadata values.
    pub overrides: MetaOverrides,
    /// Fusion switches.
    pub passes: PassOptions,
}

/// A compiled model: the blob and what went into it.
#[derive(Debug, Clone)]
pub struct Compiled {
    /// The `.odm` bytes (loadable by `omnidrive_runtime::Model::load`).
    pub blob: Vec<u8>,
    /// The graph after import (before folding), for reference runs.
    pub imported: Graph,
    /// The graph after the passes.
    pub optimised: Graph,
    /// Metadata used.
    pub meta: ModelMeta,
    /// Numbers for people.
    pub report: Report,
}

/// Compile statistics (what `omnidrive compile` prints).
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// ONNX nodes in the file.
    pub onnx_nodes: usize,
    /// Runtime ops after fusion.
    pub ops: usize,
    /// Multiply-accumulates per inference.
    pub macs: u64,
    /// Arena bytes the runtime needs.
    pub arena_bytes: u64,
    /// Arena bytes without buffer sharing.
    pub unshared_arena_bytes: u64,
    /// Weight section bytes.
    pub weight_bytes: u64,
    /// Whole blob bytes.
    pub blob_bytes: u64,
    /// The graph's trailing softmax was dropped (the runtime computes probabilities itself).
    pub dropped_softmax: bool,
    /// One line per op: ONNX node, op, shapes.
    pub op_lines: Vec<String>,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for l in &self.op_lines {
            writeln!(f, "  {l}")?;
        }
        write!(
            f,
            "{} ONNX nodes -> {} ops; {:.1} M MACs ({:.1} MFLOP); arena {} bytes (without sharing {}); weights {} bytes; blob {} bytes{}",
            self.onnx_nodes,
            self.ops,
            self.macs as f64 / 1e6,
            2.0 * self.macs as f64 / 1e6,
            self.arena_bytes,
            self.unshared_arena_bytes,
            self.weight_bytes,
            self.blob_bytes,
            if self.dropped_softmax { "; trailing Softmax dropped (runtime returns logits and probabilities)" } else { "" }
        )
    }
}

/// Decodes an ONNX file's bytes.
pub fn decode(onnx: &[u8]) -> Result<ModelProto> {
    Ok(ModelProto::decode(onnx)?)
}

/// The `metadata_props` of a model as a map.
pub fn metadata_map(m: &ModelProto) -> HashMap<String, String> {
    m.metadata_props.iter().map(|p| (p.key().to_string(), p.value().to_string())).collect()
}

/// Import + metadata, no passes: the graph exactly as the ONNX file states it.
pub fn import_onnx(onnx: &[u8], opts: &CompileOptions) -> Result<(Graph, ModelMeta, usize)> {
    let model = decode(onnx)?;
    let meta = metadata::read(&metadata_map(&model), &opts.overrides)?;
    let graph = import::import(&model, &ImportOptions { transpose_hw: meta.rlsrl_layout })?;
    if let Some((h, w)) = meta.image_size {
        let l = graph.layout;
        if (l.image_height, l.image_width) != (h, w) {
            return Err(CompileError::Metadata(format!(
                "metadata says the image is {h}x{w} but the graph input implies {}x{}",
                l.image_height, l.image_width
            )));
        }
    }
    let nodes = model.graph.as_ref().map_or(0, |g| g.node.len());
    Ok((graph, meta, nodes))
}

fn op_line(op: &omnidrive_runtime::format::Op, node: &str) -> String {
    use omnidrive_runtime::format::OpKind;
    let s = |t: &omnidrive_runtime::format::Shape| format!("{}x{}x{}", t.h, t.w, t.c);
    let what = match &op.kind {
        OpKind::Conv2d(c) => format!(
            "Conv2d {}x{}/{} pad {:?}{}{}{}",
            c.kernel[0],
            c.kernel[1],
            c.stride[0],
            c.pad,
            if c.bias.is_some() { " +bias" } else { "" },
            if c.relu { " +relu" } else { "" },
            c.pool.map_or(String::new(), |p| format!(" +maxpool {}x{}/{}", p.pool.kernel[0], p.pool.kernel[1], p.pool.stride[0]))
        ),
        OpKind::Dense(d) => format!("Dense{}{}", if d.bias.is_some() { " +bias" } else { "" }, if d.relu { " +relu" } else { "" }),
        OpKind::MaxPool(p) => format!("MaxPool {}x{}/{}", p.kernel[0], p.kernel[1], p.stride[0]),
        OpKind::AvgPool(p) => format!("AvgPool {}x{}/{}", p.kernel[0], p.kernel[1], p.stride[0]),
        other => format!("{other:?}").split([' ', '{', '(']).next().unwrap_or("?").to_string(),
    };
    format!("{what:<44} {} -> {}   [{node}]", s(&op.input.shape), s(&op.output.shape))
}

/// Builds the runtime header (borrowing names from `meta` and `name`).
pub fn header<'a>(name: &'a str, meta: &'a ModelMeta, graph: &Graph, low: &Lowered) -> Result<Header<'a>> {
    let spec = InputSpec {
        height: graph.layout.image_height,
        width: graph.layout.image_width,
        channels: 3,
        channel_order: meta.channel_order,
        crop: meta.crop,
        transpose_hw: graph.layout.transpose_hw,
        normalisation: meta.normalisation,
    };
    let n_out = low.logits.shape.c as usize;
    if meta.actions.len() != n_out {
        return Err(CompileError::Metadata(format!(
            "the model has {n_out} outputs but {} action names ({:?})",
            meta.actions.len(),
            meta.actions
        )));
    }
    let mut h = Header::new(name, spec, low.input, low.logits);
    for op in &low.ops {
        h.ops.push(*op).map_err(|_| CompileError::Limit("too many ops".into()))?;
    }
    for a in &meta.actions {
        h.actions.push(a.as_str()).map_err(|_| CompileError::Limit(format!("{} actions, the format allows {}", meta.actions.len(), omnidrive_runtime::format::MAX_ACTIONS)))?;
    }
    h.arena_len = low.arena_len;
    h.macs = low.macs;
    Ok(h)
}

/// ONNX bytes → blob. `name` is stored in the blob (e.g. the file stem).
pub fn compile_onnx(onnx: &[u8], name: &str, opts: &CompileOptions) -> Result<Compiled> {
    let (imported, meta, onnx_nodes) = import_onnx(onnx, opts)?;
    let mut optimised = imported.clone();
    passes::run_all(&mut optimised, opts.passes)?;
    let low = emit::lower(&optimised)?;
    let blob = {
        let header = header(name, &meta, &optimised, &low)?;
        encode_blob(&header, &low.weights)?
    };
    let report = Report {
        onnx_nodes,
        ops: low.ops.len(),
        macs: low.macs,
        arena_bytes: low.arena_len as u64 * 4,
        unshared_arena_bytes: low.unshared_arena_len * 4,
        weight_bytes: low.weights.len() as u64 * 4,
        blob_bytes: blob.len() as u64,
        dropped_softmax: optimised.dropped_softmax,
        op_lines: low.ops.iter().zip(&low.op_nodes).map(|(o, n)| op_line(o, n)).collect(),
    };
    Ok(Compiled { blob, imported, optimised, meta, report })
}

/// Reads and compiles a file; the blob's name is the file stem.
pub fn compile_file(path: &std::path::Path, opts: &CompileOptions) -> Result<Compiled> {
    let bytes = std::fs::read(path).map_err(|source| CompileError::Io { path: path.display().to_string(), source })?;
    let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    compile_onnx(&bytes, name, opts)
}

/// Rust source that links the blob into firmware (`omnidrive compile --emit rust`): the blob
/// is `include_bytes!`'d from `blob_file_name` (next to the `.rs` file) with 64-byte
/// alignment, plus the constants a firmware needs to size its static arena.
pub fn rust_source(blob_file_name: &str, c: &Compiled, source_name: &str) -> String {
    let arena_elems = c.report.arena_bytes / 4;
    let actions: Vec<String> = c.meta.actions.iter().map(|a| format!("{a:?}")).collect();
    format!(
        "// Generated by `omnidrive compile --emit rust` from {source_name}. Do not edit.\n\
         //\n\
         // {ops} ops, {macs} MACs, arena {arena} bytes, blob {blob} bytes.\n\n\
         /// The compiled model blob, 64-byte aligned: `omnidrive_runtime::Model::load(MODEL_BLOB)`.\n\
         pub static MODEL_BLOB: &[u8] = {{\n    \
             static ALIGNED: &omnidrive_runtime::format::Aligned<[u8; {blob}]> =\n        \
                 &omnidrive_runtime::format::Aligned(*include_bytes!({file:?}));\n    \
             &ALIGNED.0\n\
         }};\n\n\
         /// `f32` elements of arena the model needs (`Model::required_arena_len`).\n\
         pub const ARENA_LEN: usize = {arena_elems};\n\n\
         /// Multiply-accumulates per inference.\n\
         pub const MACS: u64 = {macs};\n\n\
         /// Action names, one per output.\n\
         pub const ACTIONS: [&str; {n}] = [{acts}];\n",
        source_name = source_name,
        ops = c.report.ops,
        macs = c.report.macs,
        arena = c.report.arena_bytes,
        blob = c.blob.len(),
        file = blob_file_name,
        arena_elems = arena_elems,
        n = actions.len(),
        acts = actions.join(", "),
    )
}
