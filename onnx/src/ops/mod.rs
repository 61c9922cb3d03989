//! The op registry: which file imports each ONNX op type (ONNX node → IR layer) and lowers
//! each IR layer kind (IR layer → runtime op). Adding an op means one file here plus its
//! line in [`importer`] (and in [`lower`] if it makes a new layer kind).

pub(crate) mod attrs;

mod activation;
mod add;
mod batch_norm;
mod clip;
mod constant;
pub(crate) mod conv;
mod flatten;
pub(crate) mod gemm;
mod pool;
mod softmax;
pub(crate) mod transpose;

use omnidrive_runtime::format::OpKind;

use crate::emit::LowerCtx;
use crate::error::{CompileError, Result};
use crate::import::Importer;
use crate::ir::{Layer, LayerKind};
use crate::proto::NodeProto;

use attrs::Attrs;

/// Imports one node: checks it, infers its output shape and appends its layer (or constant).
pub(crate) type ImportFn = for<'m> fn(&mut Importer<'m>, &'m NodeProto, &Attrs<'m>) -> Result<()>;

/// The importer of an ONNX op type; `None` if the runtime does not implement it.
pub(crate) fn importer(op_type: &str) -> Option<ImportFn> {
    let f: ImportFn = match op_type {
        "Constant" => constant::import,
        "Conv" => conv::import,
        "BatchNormalization" => batch_norm::import,
        "Relu" | "Tanh" => activation::import,
        "Clip" => clip::import,
        "MaxPool" | "AveragePool" => pool::import,
        "GlobalAveragePool" => pool::import_global,
        "Flatten" => flatten::import,
        "Reshape" => flatten::import_reshape,
        "Gemm" | "MatMul" => gemm::import,
        "Add" => add::import,
        "Softmax" => softmax::import,
        "Transpose" => transpose::import,
        _ => return None,
    };
    Some(f)
}

/// The error of a lowering handed a layer of another kind: only a registry bug can cause it,
/// so it says so rather than panicking.
pub(crate) fn not_this_layer(l: &Layer, expected: &str) -> CompileError {
    CompileError::Unsupported {
        node: l.node.clone(),
        op: l.kind.name().into(),
        why: format!("lowered as {expected} (compiler bug: please report the ONNX file)"),
    }
}

/// Layer `i` of the graph as a runtime op (its input and output refs are the caller's).
pub(crate) fn lower(cx: &mut LowerCtx<'_>, i: usize, l: &Layer) -> Result<OpKind> {
    Ok(match &l.kind {
        LayerKind::Conv { .. } => conv::lower(cx, i, l)?,
        LayerKind::Dense { .. } => gemm::lower(cx, l)?,
        LayerKind::MaxPool(w) => OpKind::MaxPool(pool::pool2d(w, false)),
        LayerKind::AvgPool { window, count_include_pad } => OpKind::AvgPool(pool::pool2d(window, *count_include_pad)),
        LayerKind::GlobalAvgPool => OpKind::GlobalAvgPool,
        LayerKind::Flatten => OpKind::Flatten { order: cx.flatten_order(i) },
        LayerKind::Add => OpKind::Add { rhs: cx.tref(l.inputs[1])? },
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
    })
}
