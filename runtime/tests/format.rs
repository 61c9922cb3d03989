//! Blob format: round trip, and every kind of damage gives a typed error, never a panic.

mod common;

use omnidrive_runtime::format::*;
use omnidrive_runtime::{LoadError, Model};

/// Loads a copy: a fresh `Vec<u8>` from the system allocator is at least 8-byte aligned.
fn load_bytes(bytes: &[u8]) -> Result<(), LoadError> {
    Model::load(bytes).map(|_| ())
}

#[test]
fn round_trip_preserves_header_and_weights() {
    let blob = common::tiny_blob();
    assert_eq!(blob.len() % 4, 0);
    let m = Model::load(&blob).unwrap();
    let h = m.header();
    assert_eq!(h.name, "tiny");
    assert_eq!(h.ops.len(), 3);
    assert_eq!(m.actions(), &["a", "b", "c"]);
    let p = parse_preamble(&blob).unwrap();
    assert_eq!(p.weights_offset as usize % WEIGHT_ALIGN, 0);
    assert_eq!(p.weights_len as usize, m.weights().len() * 4);
    assert_eq!(m.required_arena_bytes(), h.arena_len as usize * 4);
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let blob = common::tiny_blob();
    for i in 0..blob.len() {
        for bit in [0u8, 3, 7] {
            let mut b = blob.clone();
            b[i] ^= 1 << bit;
            assert!(
                load_bytes(&b).is_err(),
                "flip of bit {bit} at byte {i} was accepted"
            );
        }
    }
}

#[test]
fn every_truncation_is_rejected() {
    let blob = common::tiny_blob();
    for n in 0..blob.len() {
        let e = load_bytes(&blob[..n]).unwrap_err();
        if n < PREAMBLE_LEN {
            assert_eq!(e, LoadError::TooShort { len: n });
        } else {
            assert!(matches!(e, LoadError::LengthMismatch { .. }), "{n}: {e:?}");
        }
    }
}

#[test]
fn oversized_and_wrong_version_blobs_are_rejected() {
    let blob = common::tiny_blob();
    let mut big = blob.clone();
    big.extend_from_slice(&[0; 64]);
    assert_eq!(
        load_bytes(&big).unwrap_err(),
        LoadError::LengthMismatch {
            declared: blob.len() as u64,
            actual: big.len()
        }
    );
    let mut v2 = blob.clone();
    v2[8] = 2;
    assert_eq!(
        load_bytes(&v2).unwrap_err(),
        LoadError::UnsupportedVersion {
            found: 2,
            supported: 1
        }
    );
    let mut magic = blob.clone();
    magic[0] = b'X';
    assert_eq!(load_bytes(&magic).unwrap_err(), LoadError::BadMagic);
    // The message tells the user what to do.
    let msg = std::format!(
        "{}",
        LoadError::UnsupportedVersion {
            found: 2,
            supported: 1
        }
    );
    assert!(msg.contains("recompile"), "{msg}");
}

#[test]
fn misaligned_buffer_is_a_typed_error() {
    let blob = common::tiny_blob();
    let mut v = vec![0u8; blob.len() + 1];
    let off = if (v.as_ptr() as usize).is_multiple_of(4) {
        1
    } else {
        0
    };
    v[off..off + blob.len()].copy_from_slice(&blob);
    let slice = &v[off..off + blob.len()];
    assert_eq!(Model::load(slice).unwrap_err(), LoadError::MisalignedBuffer);
}

/// The writer refuses inconsistent headers with the loader's error (compiler bugs surface early).
#[test]
fn writer_rejects_inconsistent_headers() {
    let spec = InputSpec::rgb(4, 4, Normalisation::Raw255);
    let input = TensorRef {
        offset: 0,
        shape: spec.tensor_shape(),
    };
    let logits = TensorRef {
        offset: 48,
        shape: Shape::vector(2),
    };
    let mut h = Header::new("bad", spec, input, logits);
    h.actions.push("x").unwrap();
    h.actions.push("y").unwrap();
    h.arena_len = 50;
    // Dense with too few weights.
    h.ops
        .push(Op {
            kind: OpKind::Dense(Dense {
                weights: WeightRef { offset: 0, len: 95 },
                bias: None,
                relu: false,
            }),
            input,
            output: logits,
        })
        .unwrap();
    let e = write::encode_blob(&h, &[0.0; 96]).unwrap_err();
    assert!(
        matches!(
            e,
            write::EncodeError::Invalid(LoadError::Invalid(InvalidModel { op: Some(0), .. }))
        ),
        "{e:?}"
    );
    // Arena too small for the logits.
    h.ops.clear();
    h.arena_len = 49;
    let e = write::encode_blob(&h, &[]).unwrap_err();
    assert!(
        matches!(
            e,
            write::EncodeError::Invalid(LoadError::Invalid(InvalidModel { op: None, .. }))
        ),
        "{e:?}"
    );
    // Transposed spec with an untransposed input tensor.
    let mut spec_t = InputSpec::rgb(4, 6, Normalisation::IMAGENET);
    spec_t.transpose_hw = true;
    let mut h2 = Header::new(
        "t",
        spec_t,
        TensorRef {
            offset: 0,
            shape: Shape { h: 4, w: 6, c: 3 },
        },
        logits,
    );
    h2.actions.push("x").unwrap();
    h2.actions.push("y").unwrap();
    h2.arena_len = 100;
    assert!(write::encode_blob(&h2, &[]).is_err());
    h2.input.shape = Shape { h: 6, w: 4, c: 3 };
    assert!(write::encode_blob(&h2, &[]).is_ok());
}
