//! Fuzzes `Model::load` and, for whatever loads, preprocessing and `run` on every ISA.
//!
//! First byte selects the mode:
//! * even: the rest is a raw blob (almost always stopped by the CRC: tests the outer checks);
//! * odd: the rest is a postcard `Header` followed by weight bytes; the target writes it
//!   with `encode_blob` (fixing both CRCs), so the fuzzer reaches header validation and the
//!   kernels with arbitrary geometry.
//!
//! Invariants: never a panic; a blob that loads runs without panicking and either returns an
//! error or finite logits with probabilities summing to 1.
#![no_main]

use libfuzzer_sys::fuzz_target;
use omnidrive_runtime::format::{Header, write};
use omnidrive_runtime::{Image, Isa, Model};

/// Keeps each input fast: bigger arenas are loaded and validated but not run.
const MAX_RUN_ARENA: usize = 1 << 14;

fn exercise(blob: &[u8]) {
    // A fresh Vec<u8> is 8+-byte aligned, as the loader requires.
    let Ok(model) = Model::load(blob) else { return };
    if model.required_arena_len() > MAX_RUN_ARENA || model.header().macs > 50_000_000 {
        return;
    }
    let spec = model.header().input_spec;
    let frame_bytes = vec![77u8; 3 * 9 * 7];
    let mut arena = vec![0.0f32; model.required_arena_len()];
    for isa in Isa::ALL {
        if !isa.available() {
            continue;
        }
        if model
            .preprocess(&Image::rgb8(&frame_bytes, 9, 7), &mut arena)
            .is_err()
        {
            // Only a too-large spec can fail here; it was validated to be ≤ 8192².
            assert!(spec.height * spec.width > 0);
        }
        if let Ok(out) = model.run_with_isa(isa, &mut arena) {
            assert!(out.logits().iter().all(|x| x.is_finite()));
            let s: f32 = out.probabilities().iter().sum();
            assert!((s - 1.0).abs() < 1e-3, "probabilities sum to {s}");
            assert!(out.action < out.logits().len());
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode % 2 == 0 {
        exercise(&rest.to_vec());
        return;
    }
    let Ok((header, weight_bytes)) = postcard::take_from_bytes::<Header<'_>>(rest) else {
        return;
    };
    let weights: Vec<f32> = weight_bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if let Ok(blob) = write::encode_blob(&header, &weights) {
        exercise(&blob);
    }
});
