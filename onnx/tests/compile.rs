//! Compiler tests on models built in Rust: always run, no Python, no tract.

mod common;

use common::*;
use omnidrive_onnx::frames::{model_input, noise_frames};
use omnidrive_onnx::ir::{Dims, LayerKind};
use omnidrive_onnx::passes::PassOptions;
use omnidrive_onnx::{CompileError, CompileOptions, compile_onnx, reference};
use omnidrive_runtime::Model;
use omnidrive_runtime::format::{Normalisation, OpKind};

fn compile(bytes: &[u8]) -> omnidrive_onnx::Compiled {
    match compile_onnx(bytes, "tiny", &CompileOptions::default()) {
        Ok(c) => c,
        Err(e) => panic!("compile failed: {e}"),
    }
}

#[test]
fn tiny_student_compiles_with_every_fusion() {
    let c = compile(&tiny_model_bytes());
    let g = &c.optimised;
    assert!(g.dropped_softmax);
    assert!(g.layout.transpose_hw && g.layout.onnx_input_nhwc);
    assert_eq!((g.layout.image_height, g.layout.image_width), (20, 12));
    assert_eq!(g.values[g.input], Dims::Map { c: 3, h: 12, w: 20 });
    let kinds: Vec<&str> = g.layers.iter().map(|l| l.kind.name()).collect();
    // BN, both Relu after convs, the bias Add, the pool after conv1, the Relu after the Gemm,
    // the MatMul bias and the Flatten are all gone.
    assert_eq!(kinds, ["Conv", "Conv", "Conv", "Tanh", "Add", "Clip", "AvgPool", "Dense", "Dense"], "{kinds:?}");
    let LayerKind::Conv { relu, pool, bias, .. } = &g.layers[0].kind else { panic!() };
    assert!(*relu && pool.is_some() && bias.is_some());
    let model = Model::load(&c.blob).expect("blob loads");
    let h = model.header();
    assert_eq!(h.input_spec.height, 20);
    assert!(h.input_spec.transpose_hw);
    assert_eq!(h.input_spec.normalisation, Normalisation::IMAGENET);
    assert_eq!(h.actions.as_slice(), ["+x", "-x", "+y", "-y"]);
    assert_eq!(h.ops.len(), 9);
    assert!(matches!(h.ops[0].kind, OpKind::Conv2d(c) if c.pool.is_some() && c.relu));
    assert_eq!(c.report.macs, g.macs());
    // conv1 6x20x(6*3*5*3) + conv2 3x10x(6*6*9) + conv3 3x10x36 + fc 30*8 + 8*4
    assert_eq!(c.report.macs, 6 * 20 * 270 + 30 * 324 + 30 * 36 + 240 + 32);
    assert!(c.report.arena_bytes < c.report.unshared_arena_bytes);
    assert_eq!(c.report.blob_bytes as usize, c.blob.len());
}

#[test]
fn folding_and_fusion_are_exact_on_the_reference() {
    let c = compile(&tiny_model_bytes());
    let spec = Model::load(&c.blob).unwrap().header().input_spec;
    for f in noise_frames(20, 12, 4, 7) {
        let x = model_input(&spec, &f);
        let before = reference::run(&c.imported, &x).unwrap();
        let after = reference::run(&c.optimised, &x).unwrap();
        for (a, b) in before.iter().zip(&after) {
            assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{before:?} vs {after:?}");
        }
    }
}

#[test]
fn fusions_can_be_switched_off() {
    let opts = CompileOptions { passes: PassOptions { fuse_relu: false, fuse_maxpool: false, drop_flatten: false }, ..Default::default() };
    let c = compile_onnx(&tiny_model_bytes(), "tiny", &opts).unwrap();
    let kinds: Vec<&str> = c.optimised.layers.iter().map(|l| l.kind.name()).collect();
    assert_eq!(kinds.iter().filter(|k| **k == "Relu").count(), 3);
    assert!(kinds.contains(&"MaxPool") && kinds.contains(&"Flatten"));
    Model::load(&c.blob).expect("unfused blob loads too");
}

fn expect_err(bytes: &[u8]) -> CompileError {
    match compile_onnx(bytes, "bad", &CompileOptions::default()) {
        Ok(_) => panic!("compiled a bad model"),
        Err(e) => e,
    }
}

#[test]
fn unsupported_op_names_node_and_op() {
    let mut b = tiny_student(20, 12);
    b.node(node("my_lrn", "LRN", &["a"], &["lrn"], vec![]));
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::UnsupportedOp { node, op } if node == "my_lrn" && op == "LRN"), "{e}");
    assert!(e.to_string().contains("my_lrn") && e.to_string().contains("LRN"));
}

#[test]
fn transpose_inside_the_graph_is_refused() {
    let mut b = tiny_student(20, 12);
    b.node(node("late_t", "Transpose", &["a"], &["tt"], vec![ints("perm", &[0, 1, 3, 2])]));
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::Unsupported { node, .. } if node == "late_t"), "{e}");
}

#[test]
fn wrong_shapes_are_typed_errors() {
    // Gemm weight for the wrong flatten size.
    let mut b = tiny_student(20, 12);
    finish_tiny(&mut b, 31);
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::Shape { node, .. } if node == "fc1"), "{e}");
    // Conv weight for 4 input channels on an RGB input.
    let mut b = Builder::new("x", &[1, 3, 8, 8], "y", &[1, 2]);
    b.standard_meta("raw255", &["a", "b"]);
    b.init(tensor("w", &[2, 4, 3, 3], &rand_vec(72, 1, 0.1)));
    b.node(node("c", "Conv", &["x", "w"], &["y"], vec![]));
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::Shape { node, .. } if node == "c"), "{e}");
    // Non-RGB input.
    let b = Builder::new("x", &[1, 1, 8, 8], "y", &[1, 2]);
    assert!(matches!(expect_err(&b.bytes()), CompileError::BadInput { .. } | CompileError::Metadata(_)));
}

#[test]
fn malformed_protobuf_and_tensors_are_typed_errors() {
    let bytes = tiny_model_bytes();
    assert!(matches!(expect_err(&bytes[..bytes.len() / 3]), CompileError::Decode(_) | CompileError::UndefinedValue { .. } | CompileError::EmptyGraph | CompileError::BadTensor { .. } | CompileError::InputOutputCount { .. }));
    assert!(matches!(expect_err(&[0xff, 0xff, 0xff]), CompileError::Decode(_)));
    let mut b = tiny_student(20, 12);
    finish_tiny(&mut b, 30);
    b.inits[0].raw_data.as_mut().unwrap().pop();
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::BadTensor { name, .. } if name == "w1"), "{e}");
}

#[test]
fn missing_metadata_needs_overrides() {
    let mut b = Builder::new("x", &[1, 3, 8, 8], "y", &[1, 2]);
    b.init(tensor("w", &[2, 192], &rand_vec(384, 1, 0.1)));
    b.node(node("f", "Flatten", &["x"], &["fx"], vec![]));
    b.node(node("fc", "Gemm", &["fx", "w"], &["y"], vec![int("transB", 1)]));
    let e = expect_err(&b.bytes());
    assert!(matches!(&e, CompileError::Metadata(m) if m.contains("--input-norm")), "{e}");
    let mut opts = CompileOptions::default();
    opts.overrides.normalisation = Some(Normalisation::Unit);
    opts.overrides.actions = Some(vec!["l".into(), "r".into()]);
    let c = compile_onnx(&b.bytes(), "m", &opts).unwrap();
    assert_eq!(c.report.macs, 384);
    // Wrong number of action names.
    opts.overrides.actions = Some(vec!["only".into()]);
    assert!(matches!(compile_onnx(&b.bytes(), "m", &opts), Err(CompileError::Metadata(_))));
}

#[test]
fn rust_source_embeds_the_blob() {
    let c = compile(&tiny_model_bytes());
    let src = omnidrive_onnx::rust_source("tiny.odm", &c, "tiny.onnx");
    assert!(src.contains("include_bytes!(\"tiny.odm\")"));
    assert!(src.contains(&format!("Aligned<[u8; {}]>", c.blob.len())));
    assert!(src.contains(&format!("pub const ARENA_LEN: usize = {};", c.report.arena_bytes / 4)));
    assert!(src.contains("[\"+x\", \"-x\", \"+y\", \"-y\"]"));
}

#[test]
fn inspect_describes_the_blob() {
    let c = compile(&tiny_model_bytes());
    let m = Model::load(&c.blob).unwrap();
    let text = omnidrive_onnx::inspect::describe(&m, c.blob.len());
    assert!(text.contains("Conv2d") && text.contains("maxpool") && text.contains("Dense"), "{text}");
    assert!(text.contains(&format!("MACs {}", c.report.macs)), "{text}");
    assert!(text.contains(&format!("blob {} bytes", c.blob.len())));
}
