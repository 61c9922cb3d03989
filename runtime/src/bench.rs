//! Single-thread latency measurement of the runtime alone (`std` feature), reusable by the
//! cross-engine benchmark: [`bench_blob`] times any blob, [`fma_peak_gflops`] measures this
//! core's FMA throughput so results can be reported as % of peak, and [`discorl_blob`]
//! synthesises a DisCoRL-shaped student with random weights.
//!
//! `cargo run --release -p omnidrive-runtime --features std --bin omnidrive-rt-bench [blob.odm ...]`

use std::time::Instant;
use std::vec::Vec;

use crate::format::{
    Conv2d, Dense, FlattenOrder, FusedMaxPool, Header, InputSpec, Normalisation, Op, OpKind,
    Pool2d, Shape, TensorRef, WeightRef, conv_out_shape, pool_out_shape, write,
};
use crate::{Isa, Model, RunError};

/// Latency statistics of repeated runs.
#[derive(Debug, Clone, Copy)]
pub struct BenchResult {
    /// Kernel ISA used.
    pub isa: Isa,
    /// Median wall time per inference, seconds.
    pub median_s: f64,
    /// Fastest inference, seconds.
    pub min_s: f64,
    /// Mean on-CPU time per inference over the timed runs, seconds (Linux
    /// `/proc/thread-self/schedstat`): unlike wall time it excludes time the thread spent
    /// descheduled, so it stays meaningful on a loaded machine. `None` where unavailable.
    pub cpu_mean_s: Option<f64>,
    /// Multiply-accumulates per inference (from the blob header).
    pub macs: u64,
}

/// Nanoseconds this thread has spent on a CPU, from `/proc/thread-self/schedstat`.
pub fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

impl BenchResult {
    /// `2·MACs / median`, GFLOP/s.
    pub fn gflops(&self) -> f64 {
        2.0 * self.macs as f64 / self.median_s / 1e9
    }
}

/// Times `model.run` on a fixed input pattern `repeats` times after `warmup` runs on the
/// current thread. `run` consumes its input (the arena reuses the input's memory), so the
/// pattern is copied back before every run, outside the timed region: each timed run works
/// on the same tensor, as the comparison engines do.
pub fn bench_model(
    model: &Model<'_>,
    isa: Isa,
    warmup: usize,
    repeats: usize,
) -> Result<BenchResult, RunError> {
    let mut arena = std::vec![0.0f32; model.required_arena_len()];
    let pattern: Vec<f32> = (0..model.input_mut(&mut arena)?.len())
        .map(|i| ((i * 7919) % 255) as f32 / 255.0 - 0.5)
        .collect();
    let restore = |arena: &mut [f32]| -> Result<(), RunError> {
        model.input_mut(arena)?.copy_from_slice(&pattern);
        Ok(())
    };
    for _ in 0..warmup {
        restore(&mut arena)?;
        model.run_with_isa(isa, &mut arena)?;
    }
    let mut times = Vec::with_capacity(repeats);
    // CPU time of the timed runs only (the restores are outside it, like the wall time)
    let mut cpu_ns = thread_cpu_ns().map(|_| 0u64);
    for _ in 0..repeats.max(1) {
        restore(&mut arena)?;
        let c = thread_cpu_ns();
        let t = Instant::now();
        let out = model.run_with_isa(isa, &mut arena)?;
        times.push(t.elapsed().as_secs_f64());
        if let (Some(sum), Some(a), Some(b)) = (cpu_ns.as_mut(), c, thread_cpu_ns()) {
            *sum += b.saturating_sub(a);
        }
        std::hint::black_box(out);
    }
    let cpu_mean_s = cpu_ns.map(|ns| ns as f64 / 1e9 / times.len() as f64);
    times.sort_by(f64::total_cmp);
    Ok(BenchResult {
        isa,
        median_s: times[times.len() / 2],
        min_s: times[0],
        cpu_mean_s,
        macs: model.header().macs,
    })
}

/// (median, min) wall time (seconds) of preprocessing a `width × height` RGB8 frame into the
/// model's input tensor (crop, area resize, normalisation, layout).
pub fn bench_preprocess(
    model: &Model<'_>,
    width: usize,
    height: usize,
    repeats: usize,
) -> Result<(f64, f64), RunError> {
    let frame: Vec<u8> = (0..width * height * 3).map(|i| (i % 251) as u8).collect();
    let mut arena = std::vec![0.0f32; model.required_arena_len()];
    let f = crate::Image::rgb8(&frame, width, height);
    model.preprocess(&f, &mut arena)?;
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        model.preprocess(&f, &mut arena)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], times[0]))
}

/// [`bench_model`] on a blob's bytes.
pub fn bench_blob(
    blob: &[u8],
    isa: Isa,
    warmup: usize,
    repeats: usize,
) -> Result<BenchResult, std::boxed::Box<dyn std::error::Error>> {
    let model = Model::load(blob)?;
    Ok(bench_model(&model, isa, warmup, repeats)?)
}

/// The CPU's model name from `/proc/cpuinfo` (`model name` on x86, `Model` on ARM
/// boards), else the architecture: the machine line of every benchmark report.
pub fn cpu_model() -> std::string::String {
    use std::string::ToString;
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name") || l.starts_with("Model"))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Measured single-core peak of fused multiply-adds for `isa`, GFLOP/s (2 FLOP per lane per
/// FMA), from a loop of independent FMA chains that never touches memory.
pub fn fma_peak_gflops(isa: Isa) -> f64 {
    if !isa.available() {
        return 0.0;
    }
    // Many short trials, best kept: on a shared machine some trial gets the core to itself.
    let iters: u64 = 2_000_000;
    let mut best = f64::INFINITY;
    for _ in 0..60 {
        let t = Instant::now();
        let lanes_fmas = match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `isa.available()` checked the CPU features.
            Isa::Avx512 => unsafe { peak::avx512(iters / 3) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx2Fma => unsafe { peak::avx2(iters / 3) },
            _ => peak::portable(iters / 12),
        };
        best = best.min(t.elapsed().as_secs_f64() / lanes_fmas);
    }
    2.0 / best / 1e9
}

#[cfg(target_arch = "x86_64")]
mod peak {
    use core::arch::x86_64::*;
    use std::hint::black_box;

    /// Twelve independent accumulator chains in named locals (kept in registers): enough to
    /// cover 2 FMA ports × 4-6 cycles latency.
    macro_rules! fma_loop {
        ($iters:expr, $set1:ident, $fma:ident, $add:ident, $lanes:expr) => {{
            let a = black_box($set1(0.999_999));
            let b = black_box($set1(1e-7));
            let (mut c0, mut c1, mut c2, mut c3, mut c4, mut c5) = (
                $set1(0.0),
                $set1(0.1),
                $set1(0.2),
                $set1(0.3),
                $set1(0.4),
                $set1(0.5),
            );
            let (mut c6, mut c7, mut c8, mut c9, mut c10, mut c11) = (
                $set1(0.6),
                $set1(0.7),
                $set1(0.8),
                $set1(0.9),
                $set1(1.0),
                $set1(1.1),
            );
            for _ in 0..$iters {
                c0 = $fma(c0, a, b);
                c1 = $fma(c1, a, b);
                c2 = $fma(c2, a, b);
                c3 = $fma(c3, a, b);
                c4 = $fma(c4, a, b);
                c5 = $fma(c5, a, b);
                c6 = $fma(c6, a, b);
                c7 = $fma(c7, a, b);
                c8 = $fma(c8, a, b);
                c9 = $fma(c9, a, b);
                c10 = $fma(c10, a, b);
                c11 = $fma(c11, a, b);
            }
            let s = $add(
                $add($add(c0, c1), $add(c2, c3)),
                $add($add(c4, c5), $add(c6, c7)),
            );
            black_box($add(s, $add($add(c8, c9), $add(c10, c11))));
            ($iters as usize * 12 * $lanes) as f64
        }};
    }

    /// Returns the number of lane-FMAs performed.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512(iters: u64) -> f64 {
        fma_loop!(iters, _mm512_set1_ps, _mm512_fmadd_ps, _mm512_add_ps, 16)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2(iters: u64) -> f64 {
        fma_loop!(iters, _mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps, 8)
    }

    pub(super) fn portable(iters: u64) -> f64 {
        let mut acc = [[0.0f32; 8]; 12];
        let a = black_box(0.999_999f32);
        let b = black_box(1e-7f32);
        for _ in 0..iters {
            for v in acc.iter_mut() {
                for x in v.iter_mut() {
                    *x = *x * a + b;
                }
            }
        }
        black_box(acc);
        // mul + add counted as one "FMA" so the ratio is comparable.
        (iters as usize * 12 * 8) as f64
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod peak {
    pub(super) fn portable(iters: u64) -> f64 {
        let mut acc = [[0.0f32; 8]; 16];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                for x in v.iter_mut() {
                    *x = *x * 0.999_999 + 1e-7;
                }
            }
        }
        std::hint::black_box(acc);
        (iters as usize * 16 * 8) as f64
    }
}

/// A blob with the DisCoRL student's structure (`CustomCNN`: conv7×7/2 → maxpool 3/2 p1 →
/// conv3×3 → maxpool 3/2 → conv3×3/2 → maxpool 3/2 → Linear → 4 logits) at `side × side`
/// with `c` channels (64 published) and deterministic random weights; the conv + max pool
/// pairs are fused. At 224×224, c = 64: 240.9 M MACs.
pub fn discorl_blob(side: u32, c: u32, seed: u32) -> Vec<u8> {
    let mut rng = seed | 1;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 17;
        rng ^= rng << 5;
        (rng >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    };
    let mut weights: Vec<f32> = Vec::new();
    let mut arena = 0u32;
    let tensor = |shape: Shape, arena: &mut u32| {
        let t = TensorRef {
            offset: *arena,
            shape,
        };
        *arena += shape.numel() as u32;
        t
    };
    let mut spec = InputSpec::rgb(side, side, Normalisation::IMAGENET);
    spec.transpose_hw = true;
    let input = tensor(spec.tensor_shape(), &mut arena);
    let mut ops: Vec<Op> = Vec::new();
    let mut macs = 0u64;
    let mut cur = input;
    let layers: [([u32; 2], [u32; 2], u32, Pool2d); 3] = [
        ([7, 7], [2, 2], 3, pool(1)),
        ([3, 3], [1, 1], 1, pool(0)),
        ([3, 3], [2, 2], 1, pool(0)),
    ];
    for (k, s, p, mp) in layers {
        let cin = cur.shape.c;
        let n = (k[0] * k[1] * cin * c) as usize;
        let scale = 1.5 / ((k[0] * k[1] * cin) as f32).sqrt();
        let w = WeightRef {
            offset: weights.len() as u32,
            len: n as u32,
        };
        weights.extend((0..n).map(|_| next() * scale));
        let b = WeightRef {
            offset: weights.len() as u32,
            len: c,
        };
        weights.extend((0..c).map(|_| next() * 0.1));
        let mut conv = Conv2d {
            kernel: k,
            stride: s,
            pad: [p; 4],
            weights: w,
            bias: Some(b),
            relu: true,
            pool: None,
        };
        let co = conv_out_shape(cur.shape, &conv, c).expect("discorl geometry");
        macs += co.numel() * (k[0] * k[1] * cin) as u64;
        let scratch = arena;
        arena += mp.kernel[0] * co.w * c;
        conv.pool = Some(FusedMaxPool { pool: mp, scratch });
        let out = tensor(pool_out_shape(co, &mp).expect("discorl pool"), &mut arena);
        ops.push(Op {
            kind: OpKind::Conv2d(conv),
            input: cur,
            output: out,
        });
        cur = out;
    }
    let n = cur.shape.numel() as u32;
    let flat = tensor(Shape::vector(n), &mut arena);
    ops.push(Op {
        kind: OpKind::Flatten {
            order: FlattenOrder::Chw,
        },
        input: cur,
        output: flat,
    });
    let w = WeightRef {
        offset: weights.len() as u32,
        len: 4 * n,
    };
    weights.extend((0..4 * n).map(|_| next() / (n as f32).sqrt()));
    let b = WeightRef {
        offset: weights.len() as u32,
        len: 4,
    };
    weights.extend((0..4).map(|_| next() * 0.1));
    macs += 4 * n as u64;
    let logits = tensor(Shape::vector(4), &mut arena);
    ops.push(Op {
        kind: OpKind::Dense(Dense {
            weights: w,
            bias: Some(b),
            relu: false,
        }),
        input: flat,
        output: logits,
    });
    let mut h = Header::new("discorl-random", spec, input, logits);
    for op in ops {
        h.ops.push(op).expect("few ops");
    }
    for a in ["+x", "-x", "+y", "-y"] {
        h.actions.push(a).expect("4 actions");
    }
    h.arena_len = arena;
    h.macs = macs;
    write::encode_blob(&h, &weights).expect("discorl blob is valid")
}

fn pool(p: u32) -> Pool2d {
    Pool2d {
        kernel: [3, 3],
        stride: [2, 2],
        pad: [p; 4],
        count_include_pad: false,
    }
}
