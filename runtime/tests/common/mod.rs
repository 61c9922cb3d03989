//! Shared test helpers: tiny models written with the real writer, and a deterministic RNG.
#![allow(dead_code)]

use omnidrive_runtime::format::*;

/// xorshift32: deterministic pseudo-random weights without a dependency.
pub struct Rng(pub u32);
impl Rng {
    pub fn next_u32(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }
    /// Uniform in [-1, 1).
    pub fn f(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    }
    pub fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.f() * scale).collect()
    }
}

/// Appends to the weight section and plans a bump arena.
pub struct Builder {
    pub weights: Vec<f32>,
    pub arena: u32,
}
impl Builder {
    pub fn new() -> Self {
        Builder {
            weights: Vec::new(),
            arena: 0,
        }
    }
    pub fn w(&mut self, data: &[f32]) -> WeightRef {
        let r = WeightRef {
            offset: self.weights.len() as u32,
            len: data.len() as u32,
        };
        self.weights.extend_from_slice(data);
        r
    }
    pub fn t(&mut self, shape: Shape) -> TensorRef {
        let r = TensorRef {
            offset: self.arena,
            shape,
        };
        self.arena += shape.numel() as u32;
        r
    }
    pub fn scratch(&mut self, n: u32) -> u32 {
        let o = self.arena;
        self.arena += n;
        o
    }
}

/// A small conv → fused max pool → conv → flatten(CHW) → dense model on an 9×11 image.
pub fn tiny_blob() -> Vec<u8> {
    let mut rng = Rng(7);
    let mut b = Builder::new();
    let spec = InputSpec::rgb(9, 11, Normalisation::Unit);
    let input = b.t(spec.tensor_shape());
    let conv = Conv2d {
        kernel: [3, 3],
        stride: [1, 1],
        pad: [1, 1, 1, 1],
        weights: b.w(&rng.vec(3 * 3 * 3 * 4, 0.5)),
        bias: Some(b.w(&rng.vec(4, 0.1))),
        relu: true,
        pool: None,
    };
    let pool = Pool2d {
        kernel: [2, 2],
        stride: [2, 2],
        pad: [0, 0, 0, 0],
        count_include_pad: false,
    };
    let c1 = conv_out_shape(input.shape, &conv, 4).unwrap();
    let p1 = pool_out_shape(c1, &pool).unwrap();
    let scratch = b.scratch(2 * c1.w * 4);
    let conv = Conv2d {
        pool: Some(FusedMaxPool { pool, scratch }),
        ..conv
    };
    let t1 = b.t(p1);
    let flat = b.t(Shape::vector(p1.numel() as u32));
    let logits = b.t(Shape::vector(3));
    let dense = Dense {
        weights: b.w(&rng.vec(p1.numel() as usize * 3, 0.3)),
        bias: Some(b.w(&rng.vec(3, 0.1))),
        relu: false,
    };
    let mut h = Header::new("tiny", spec, input, logits);
    h.ops
        .push(Op {
            kind: OpKind::Conv2d(conv),
            input,
            output: t1,
        })
        .unwrap();
    h.ops
        .push(Op {
            kind: OpKind::Flatten {
                order: FlattenOrder::Chw,
            },
            input: t1,
            output: flat,
        })
        .unwrap();
    h.ops
        .push(Op {
            kind: OpKind::Dense(dense),
            input: flat,
            output: logits,
        })
        .unwrap();
    for a in ["a", "b", "c"] {
        h.actions.push(a).unwrap();
    }
    h.arena_len = b.arena;
    h.macs = 0;
    write::encode_blob(&h, &b.weights).unwrap()
}
