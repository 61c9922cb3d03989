//! Engine vs the naive f64 reference, on every ISA this CPU has; arena and output errors;
//! determinism; sampling.

mod common;

use common::reference;
use common::{Net, Rng, discorl_net, pool2d};
use omnidrive_runtime::format::*;
use omnidrive_runtime::{Isa, Model, RunError};

const ISAS: [Isa; 4] = Isa::ALL;

fn close(got: &[f32], want: &[f64], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let tol = 1e-4 * w.abs().max(1.0);
        assert!(
            ((g as f64) - w).abs() <= tol,
            "{what}: element {i}: got {g}, want {w}"
        );
    }
}

/// Runs `net` on random input with every available ISA and checks the logits against f64.
fn check_net(net: &Net, names: &[&'static str], seed: u32, what: &str) {
    let blob = net.blob(names);
    let model = Model::load(&blob).unwrap();
    let mut arena = vec![0.0f32; model.required_arena_len()];
    let mut rng = Rng(seed);
    let input: Vec<f32> = (0..net.input.shape.numel())
        .map(|_| rng.f() * 2.0)
        .collect();
    let want = reference::run(model.header(), model.weights(), &input);
    let mut tested = 0;
    for isa in ISAS.into_iter().filter(|i| i.available()) {
        arena.fill(f32::NAN); // the arena's previous contents must not matter
        model.input_mut(&mut arena).unwrap().copy_from_slice(&input);
        let out = model.run_with_isa(isa, &mut arena).unwrap();
        close(out.logits(), &want, &format!("{what} {isa:?}"));
        close(
            out.probabilities(),
            &reference::softmax(&want),
            &format!("{what} {isa:?} probs"),
        );
        tested += 1;
    }
    assert!(tested >= 1);
}

#[test]
fn discorl_shaped_student_matches_reference_fused_and_unfused() {
    for (fuse, seed) in [(true, 3), (false, 4)] {
        let net = discorl_net(64, 16, fuse, seed);
        check_net(
            &net,
            &["+x", "-x", "+y", "-y"],
            seed,
            &format!("discorl64 fuse={fuse}"),
        );
    }
    // Full channel width (64: whole AVX-512 blocks) at a small size.
    check_net(
        &discorl_net(48, 64, true, 9),
        &["+x", "-x", "+y", "-y"],
        9,
        "discorl48x64",
    );
}

#[test]
fn conv_geometries_match_reference() {
    let mut cfg_rng = Rng(12345);
    // kernel, stride, pads, cin, cout (odd sizes exercise vector tails and borders)
    type Case = ([u32; 2], [u32; 2], [u32; 4], u32, u32);
    let cases: [Case; 10] = [
        ([1, 1], [1, 1], [0, 0, 0, 0], 5, 7),
        ([3, 3], [1, 1], [1, 1, 1, 1], 3, 8),
        ([3, 3], [2, 2], [1, 1, 1, 1], 8, 33),
        ([5, 3], [1, 2], [2, 1, 0, 2], 4, 17),
        ([7, 7], [2, 2], [3, 3, 3, 3], 3, 64),
        ([2, 2], [2, 2], [0, 0, 1, 1], 6, 16),
        ([3, 1], [3, 1], [0, 0, 2, 0], 2, 3),
        ([4, 4], [1, 1], [3, 0, 0, 3], 9, 40),
        ([3, 3], [1, 1], [0, 0, 0, 0], 64, 64),
        ([1, 7], [1, 1], [0, 3, 0, 3], 1, 96),
    ];
    for (i, (k, s, p, cin, cout)) in cases.into_iter().enumerate() {
        let h = 5 + cfg_rng.next_u32() % 14;
        let w = 5 + cfg_rng.next_u32() % 17;
        // Input tensor with `cin` channels: a first 1x1 conv from the RGB input makes it.
        let mut net = Net::new(InputSpec::rgb(h, w, Normalisation::Unit), 100 + i as u32);
        net.conv(cin, [1, 1], [1, 1], [0; 4], true, false, None);
        net.conv(cout, k, s, p, i % 2 == 0, i % 3 != 0, None);
        net.flatten(FlattenOrder::Hwc).dense(3, false);
        check_net(
            &net,
            &["a", "b", "c"],
            i as u32 + 1,
            &format!("conv case {i} ({h}x{w})"),
        );
    }
}

#[test]
fn pools_elementwise_and_dense_match_reference() {
    let mut net = Net::new(InputSpec::rgb(13, 11, Normalisation::Raw255), 77);
    net.conv(12, [3, 3], [1, 1], [1; 4], true, false, None);
    let skip = net.cur;
    net.unary(OpKind::Relu, false);
    net.add(skip, true); // in place: relu(x) + x
    net.unary(OpKind::Tanh, true);
    net.unary(
        OpKind::Clip {
            min: -0.5,
            max: 0.7,
        },
        false,
    );
    net.maxpool(Pool2d {
        kernel: [3, 2],
        stride: [2, 1],
        pad: [1, 0, 2, 1],
        count_include_pad: false,
    });
    net.avgpool(Pool2d {
        kernel: [2, 3],
        stride: [1, 2],
        pad: [1, 1, 0, 1],
        count_include_pad: true,
    });
    let branch = net.cur;
    net.avgpool(pool2d(3, 1, 1)); // count_include_pad = false at the borders
    net.add(branch, false);
    net.conv(
        10,
        [3, 3],
        [2, 2],
        [1; 4],
        true,
        true,
        Some(pool2d(2, 1, 1)),
    );
    net.gap().dense(9, true).dense(5, false);
    net.unary(OpKind::Softmax, false).dense(2, false);
    check_net(&net, &["l", "r"], 5, "mixed ops");
}

#[test]
fn tiny_blob_and_isas_agree_closely() {
    let blob = common::tiny_blob();
    let model = Model::load(&blob).unwrap();
    let mut arena = vec![0.0f32; model.required_arena_len()];
    let input: Vec<f32> = (0..model.header().input.shape.numel())
        .map(|i| (i % 17) as f32 / 17.0)
        .collect();
    let want = reference::run(model.header(), model.weights(), &input);
    for isa in ISAS.into_iter().filter(|i| i.available()) {
        model.input_mut(&mut arena).unwrap().copy_from_slice(&input);
        close(
            model.run_with_isa(isa, &mut arena).unwrap().logits(),
            &want,
            &format!("{isa:?}"),
        );
    }
}

#[test]
fn runs_are_bit_identical() {
    let net = discorl_net(64, 16, true, 21);
    let blob = net.blob(&["+x", "-x", "+y", "-y"]);
    let model = Model::load(&blob).unwrap();
    let mut a = vec![0.0f32; model.required_arena_len()];
    let mut b = vec![1.0e30f32; model.required_arena_len() + 100];
    let input: Vec<f32> = (0..64 * 64 * 3)
        .map(|i| ((i * 7919) % 255) as f32)
        .collect();
    for isa in ISAS.into_iter().filter(|i| i.available()) {
        model.input_mut(&mut a).unwrap().copy_from_slice(&input);
        model.input_mut(&mut b).unwrap().copy_from_slice(&input);
        let x = model.run_with_isa(isa, &mut a).unwrap();
        let y = model.run_with_isa(isa, &mut b).unwrap();
        let z = model.run_with_isa(isa, &mut a).unwrap(); // second run on a dirty arena
        let bits = |o: &omnidrive_runtime::Output| {
            o.logits().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(bits(&x), bits(&y), "{isa:?}");
        assert_eq!(bits(&x), bits(&z), "{isa:?}");
    }
}

#[test]
fn arena_and_isa_errors_are_typed() {
    let blob = common::tiny_blob();
    let model = Model::load(&blob).unwrap();
    let need = model.required_arena_len();
    assert_eq!(model.required_arena_bytes(), need * 4);
    let mut empty: [f32; 0] = [];
    assert_eq!(
        model.run(&mut empty).unwrap_err(),
        RunError::ArenaTooSmall {
            needed: need,
            got: 0
        }
    );
    let mut small = vec![0.0; need - 1];
    assert_eq!(
        model.run(&mut small).unwrap_err(),
        RunError::ArenaTooSmall {
            needed: need,
            got: need - 1
        }
    );
    assert!(model.input_mut(&mut small).is_err());
    for isa in ISAS.into_iter().filter(|i| !i.available()) {
        let mut arena = vec![0.0; need];
        assert_eq!(
            model.run_with_isa(isa, &mut arena).unwrap_err(),
            RunError::IsaUnavailable(isa)
        );
    }
    let msg = RunError::ArenaTooSmall {
        needed: need,
        got: 0,
    }
    .to_string();
    assert!(msg.contains("required_arena_len"), "{msg}");
}

#[test]
fn non_finite_logits_are_refused() {
    let mut net = Net::new(InputSpec::rgb(4, 4, Normalisation::Unit), 3);
    net.flatten(FlattenOrder::Hwc).dense(2, false);
    // Finite weights (NaN ones are refused at load) whose sum overflows to infinity.
    net.b.weights.iter_mut().for_each(|w| *w = f32::MAX);
    let blob = net.blob(&["a", "b"]);
    let model = Model::load(&blob).unwrap();
    let mut arena = vec![0.0; model.required_arena_len()];
    model.input_mut(&mut arena).unwrap().fill(1.0);
    assert_eq!(
        model.run(&mut arena).unwrap_err(),
        RunError::NonFiniteOutput
    );
}

#[test]
fn argmax_and_sampling_follow_the_probabilities() {
    // Dense with zero weights: logits = bias, set by hand.
    let mut net = Net::new(InputSpec::rgb(1, 1, Normalisation::Unit), 3);
    net.flatten(FlattenOrder::Hwc).dense(4, false);
    let n = net.b.weights.len();
    net.b.weights[..12].fill(0.0);
    net.b.weights[n - 4..].copy_from_slice(&[0.0, 2.0f32.ln(), 1.0f32.ln() - 40.0, 1.0f32.ln()]);
    let blob = net.blob(&["a", "b", "c", "d"]);
    let model = Model::load(&blob).unwrap();
    let mut arena = vec![0.0; model.required_arena_len()];
    let out = model.run(&mut arena).unwrap();
    assert_eq!(out.action, 1);
    let p = out.probabilities();
    assert!(
        (p[0] - 0.25).abs() < 1e-6 && (p[1] - 0.5).abs() < 1e-6 && (p[3] - 0.25).abs() < 1e-6,
        "{p:?}"
    );
    assert_eq!(out.sample(0.0), 0);
    assert_eq!(out.sample(0.24), 0);
    assert_eq!(out.sample(0.26), 1);
    assert_eq!(out.sample(0.74), 1);
    assert_eq!(out.sample(0.76), 3);
    assert_eq!(out.sample(1.0), 3);
    assert_eq!(out.sample(f32::NAN), 0);
    // Empirical frequencies from an injected uniform source.
    struct Lcg(u64);
    impl omnidrive_runtime::UniformSource for Lcg {
        fn next_unit(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }
    let mut rng = Lcg(1);
    let mut counts = [0usize; 4];
    for _ in 0..20000 {
        counts[out.sample_with(&mut rng)] += 1;
    }
    assert!(
        (counts[1] as f64 / 20000.0 - 0.5).abs() < 0.02,
        "{counts:?}"
    );
    assert!(counts[2] < 5, "{counts:?}");
}

/// The loaded model lives on the caller's stack (or in a static): keep it small.
#[test]
fn model_and_output_sizes_are_bounded() {
    let model = std::mem::size_of::<Model<'static>>();
    let out = std::mem::size_of::<omnidrive_runtime::Output>();
    println!("size_of Model = {model} bytes, Output = {out} bytes");
    assert!(model <= 16 * 1024, "Model is {model} bytes");
    assert!(out <= 256, "Output is {out} bytes");
}

/// `run` consumes its input (documented on `Model::run`): on the bundled student the arena
/// planner puts the first conv's output where the input sat, so a second run without
/// refilling works on stale activations. Benchmarks restore the input before each run.
#[test]
fn run_consumes_its_input_so_a_rerun_needs_a_refill() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/student.odm");
    let blob = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e} (the bundled student is in git)"));
    let model = Model::load(&blob).unwrap();
    let mut arena = vec![0.0f32; model.required_arena_len()];
    let n = model.input_mut(&mut arena).unwrap().len();
    let input: Vec<f32> = (0..n).map(|i| ((i * 7919) % 255) as f32 / 64.0 - 2.0).collect();
    model.input_mut(&mut arena).unwrap().copy_from_slice(&input);
    let first = model.run(&mut arena).unwrap().logits().to_vec();
    assert_ne!(model.input_mut(&mut arena).unwrap(), &input[..], "the input region was reused");
    model.input_mut(&mut arena).unwrap().copy_from_slice(&input);
    let refilled = model.run(&mut arena).unwrap().logits().to_vec();
    assert_eq!(first, refilled, "same input, same logits");
}

/// The SIMD kernels of this architecture are among those the tests above run (on aarch64
/// under qemu-aarch64 in CI: NEON; on x86_64 the AVX ones where the CPU has them), so a
/// dispatch bug cannot hide behind the portable fallback.
#[test]
fn the_architectures_own_kernels_are_the_ones_detected() {
    if cfg!(target_arch = "aarch64") {
        assert!(Isa::Neon.available() && Isa::detect() == Isa::Neon, "{:?}", Isa::detect());
    } else {
        assert!(!Isa::Neon.available());
    }
    assert!(Isa::Portable.available());
}
