//! Every semantic check of the loader, one mutation of a valid header each: the writer (which
//! re-loads what it writes) and the loader refuse it with `Invalid` naming the op.

mod common;

use omnidrive_runtime::format::*;
use omnidrive_runtime::{LoadError, Model};

type Mutation = (&'static str, Option<usize>, fn(&mut Header<'static>));

fn conv_of<'h>(h: &'h mut Header<'static>) -> &'h mut Conv2d {
    match &mut h.ops[0].kind {
        OpKind::Conv2d(c) => c,
        _ => unreachable!("op 0 of tiny_blob is a conv"),
    }
}

#[test]
fn each_inconsistency_is_refused_with_its_op() {
    let blob = common::tiny_blob();
    let model = Model::load(&blob).unwrap();
    let weights = model.weights().to_vec();
    // Header borrows from the blob; leak a copy so mutations can be 'static.
    let blob: &'static [u8] = Box::leak(blob.clone().into_boxed_slice());
    let base: Header<'static> = Model::load(blob).unwrap().header().clone();
    let t1 = base.ops[0].output;
    let mutations: [Mutation; 19] = [
        ("conv padding >= kernel", Some(0), |h| {
            conv_of(h).pad = [3, 1, 1, 1]
        }),
        ("conv stride 0", Some(0), |h| conv_of(h).stride = [0, 1]),
        ("conv kernel > 64", Some(0), |h| conv_of(h).kernel = [65, 3]),
        ("conv weights one short", Some(0), |h| {
            conv_of(h).weights.len -= 1
        }),
        ("conv weights past the section", Some(0), |h| {
            conv_of(h).weights.offset = 1_000_000
        }),
        ("conv bias wrong length", Some(0), |h| {
            conv_of(h).bias.as_mut().unwrap().len = 3
        }),
        ("fused pool scratch overlaps the output", Some(0), |h| {
            let out = h.ops[0].output.offset;
            conv_of(h).pool.as_mut().unwrap().scratch = out;
        }),
        ("fused pool stride > kernel", Some(0), |h| {
            conv_of(h).pool.as_mut().unwrap().pool.stride = [3, 2]
        }),
        ("flatten Chw in place", Some(1), |h| {
            h.ops[1].output.offset = h.ops[1].input.offset
        }),
        ("flatten wrong size", Some(1), |h| {
            h.ops[1].output.shape.c += 1
        }),
        ("dense output past the arena", Some(2), |h| {
            h.ops[2].output.offset = h.arena_len - 1
        }),
        ("dense output overlaps its input", Some(2), |h| {
            h.ops[2].output.offset = h.ops[2].input.offset + 1
        }),
        ("dense output not a vector", Some(2), |h| {
            h.ops[2].output.shape = Shape { h: 3, w: 1, c: 1 }
        }),
        ("zero-sized tensor", Some(1), |h| h.ops[1].input.shape.w = 0),
        ("arena_len 0", None, |h| h.arena_len = 0),
        ("no actions", None, |h| h.actions.clear()),
        ("std 0", None, |h| {
            h.input_spec.normalisation = Normalisation::MeanStd {
                mean: [0.0; 3],
                std: [1.0, 0.0, 1.0],
            }
        }),
        ("per-frame eps 0", None, |h| {
            h.input_spec.normalisation = Normalisation::PerFrame { eps: 0.0 }
        }),
        ("per-frame eps NaN", None, |h| {
            h.input_spec.normalisation = Normalisation::PerFrame { eps: f32::NAN }
        }),
    ];
    for (what, op, mutate) in mutations {
        let mut h = base.clone();
        mutate(&mut h);
        match write::encode_blob(&h, &weights) {
            Err(write::EncodeError::Invalid(LoadError::Invalid(e))) => {
                assert_eq!(e.op, op, "{what}: {e}");
                if let Some(i) = op {
                    assert!(e.to_string().contains(&format!("op {i}")), "{what}: {e}");
                }
            }
            other => panic!("{what}: expected Invalid, got {other:?}"),
        }
    }
    // Extra ops appended to the valid graph.
    let extra: [(OpKind, TensorRef); 3] = [
        (OpKind::Clip { min: 1.0, max: 0.0 }, base.logits),
        (
            OpKind::Clip {
                min: f32::NAN,
                max: 1.0,
            },
            base.logits,
        ),
        (OpKind::Softmax, t1),
    ];
    for (kind, t) in extra {
        let mut h = base.clone();
        h.ops
            .push(Op {
                kind,
                input: t,
                output: t,
            })
            .unwrap();
        let e = write::encode_blob(&h, &weights).unwrap_err();
        assert!(
            matches!(
                e,
                write::EncodeError::Invalid(LoadError::Invalid(InvalidModel { op: Some(3), .. }))
            ),
            "{kind:?}: {e:?}"
        );
    }
    // The unmutated header still writes.
    assert!(write::encode_blob(&base, &weights).is_ok());
}

#[test]
fn non_finite_weights_and_biases_are_refused_naming_op_and_element() {
    let blob = common::tiny_blob();
    let model = Model::load(&blob).unwrap();
    let header = model.header().clone();
    let base = model.weights().to_vec();
    let (conv, dense) = match (&header.ops[0].kind, &header.ops[2].kind) {
        (OpKind::Conv2d(c), OpKind::Dense(d)) => (*c, *d),
        _ => unreachable!("tiny_blob is conv, flatten, dense"),
    };
    let cases = [
        (conv.weights.offset + 5, f32::NAN, 0, "weights", 5),
        (conv.bias.unwrap().offset + 2, f32::INFINITY, 0, "bias", 2),
        (dense.weights.offset + 40, f32::NEG_INFINITY, 2, "weights", 40),
        (dense.bias.unwrap().offset, -f32::NAN, 2, "bias", 0),
    ];
    for (at, v, want_op, want_tensor, want_element) in cases {
        let mut w = base.clone();
        w[at as usize] = v;
        // CRC-valid, otherwise a perfect blob: only the finiteness check stands in the way.
        let bad = write::encode_blob_unchecked(&header, &w).unwrap();
        match Model::load(&bad) {
            Err(LoadError::NonFiniteWeight { op, tensor, element, bits }) => {
                assert_eq!((op, tensor, element), (want_op, want_tensor, want_element));
                assert_eq!(bits, v.to_bits());
                let msg = LoadError::NonFiniteWeight { op, tensor, element, bits }.to_string();
                assert!(msg.contains(&format!("op {want_op}")) && msg.contains(want_tensor), "{msg}");
            }
            other => panic!("{want_tensor} of op {want_op} = {v}: expected NonFiniteWeight, got {other:?}"),
        }
        // The writer refuses to produce such a blob at all.
        assert!(matches!(
            write::encode_blob(&header, &w),
            Err(write::EncodeError::Invalid(LoadError::NonFiniteWeight { .. }))
        ));
    }
    // Weights no op reads may be anything (they are never used).
    assert!(Model::load(&write::encode_blob_unchecked(&header, &base).unwrap()).is_ok());
}
