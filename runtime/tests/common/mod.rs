//! Shared test helpers: tiny models written with the real writer, and a deterministic RNG.
#![allow(dead_code)]

pub mod reference;

use omnidrive_runtime::format::*;

/// xorshift32: deterministic pseudo-random weights without a dependency.
#[derive(Debug)]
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
#[derive(Debug)]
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

/// A sequential network builder over the real format types (plans a bump arena).
#[derive(Debug)]
pub struct Net {
    pub b: Builder,
    pub ops: Vec<Op>,
    pub cur: TensorRef,
    pub rng: Rng,
    pub spec: InputSpec,
    pub input: TensorRef,
    pub macs: u64,
}

impl Net {
    pub fn new(spec: InputSpec, seed: u32) -> Self {
        let mut b = Builder::new();
        let input = b.t(spec.tensor_shape());
        Net {
            b,
            ops: Vec::new(),
            cur: input,
            rng: Rng(seed | 1),
            spec,
            input,
            macs: 0,
        }
    }
    fn push(&mut self, kind: OpKind, out: Shape) -> TensorRef {
        let output = self.b.t(out);
        self.ops.push(Op {
            kind,
            input: self.cur,
            output,
        });
        self.cur = output;
        output
    }
    #[allow(clippy::too_many_arguments)]
    pub fn conv(
        &mut self,
        cout: u32,
        k: [u32; 2],
        s: [u32; 2],
        pad: [u32; 4],
        bias: bool,
        relu: bool,
        fused: Option<Pool2d>,
    ) -> &mut Self {
        let cin = self.cur.shape.c;
        let n = (k[0] * k[1] * cin * cout) as usize;
        let scale = 1.0 / ((k[0] * k[1] * cin) as f32).sqrt();
        let wv = self.rng.vec(n, scale * 1.5);
        let weights = self.b.w(&wv);
        let bias = if bias {
            let bv = self.rng.vec(cout as usize, 0.2);
            Some(self.b.w(&bv))
        } else {
            None
        };
        let mut c = Conv2d {
            kernel: k,
            stride: s,
            pad,
            weights,
            bias,
            relu,
            pool: None,
        };
        let co = conv_out_shape(self.cur.shape, &c, cout).expect("conv geometry");
        self.macs += co.numel() * (k[0] * k[1] * cin) as u64;
        let out = match fused {
            None => co,
            Some(p) => {
                let scratch = self.b.scratch(p.kernel[0] * co.w * cout);
                c.pool = Some(FusedMaxPool { pool: p, scratch });
                pool_out_shape(co, &p).expect("pool geometry")
            }
        };
        self.push(OpKind::Conv2d(c), out);
        self
    }
    pub fn maxpool(&mut self, p: Pool2d) -> &mut Self {
        let o = pool_out_shape(self.cur.shape, &p).unwrap();
        self.push(OpKind::MaxPool(p), o);
        self
    }
    pub fn avgpool(&mut self, p: Pool2d) -> &mut Self {
        let o = pool_out_shape(self.cur.shape, &p).unwrap();
        self.push(OpKind::AvgPool(p), o);
        self
    }
    pub fn gap(&mut self) -> &mut Self {
        let c = self.cur.shape.c;
        self.push(OpKind::GlobalAvgPool, Shape::vector(c));
        self
    }
    pub fn flatten(&mut self, order: FlattenOrder) -> &mut Self {
        let n = self.cur.shape.numel() as u32;
        self.push(OpKind::Flatten { order }, Shape::vector(n));
        self
    }
    pub fn dense(&mut self, out: u32, relu: bool) -> &mut Self {
        let n = self.cur.shape.numel() as usize;
        let wv = self.rng.vec(n * out as usize, 1.5 / (n as f32).sqrt());
        let weights = self.b.w(&wv);
        let bv = self.rng.vec(out as usize, 0.2);
        let bias = Some(self.b.w(&bv));
        self.macs += (n * out as usize) as u64;
        self.push(
            OpKind::Dense(Dense {
                weights,
                bias,
                relu,
            }),
            Shape::vector(out),
        );
        self
    }
    /// Element-wise op into a new tensor (`in_place = false`) or over the current one.
    pub fn unary(&mut self, kind: OpKind, in_place: bool) -> &mut Self {
        if in_place {
            self.ops.push(Op {
                kind,
                input: self.cur,
                output: self.cur,
            });
        } else {
            let s = self.cur.shape;
            self.push(kind, s);
        }
        self
    }
    /// `cur = cur + other`, written to a new tensor or in place into `cur`.
    pub fn add(&mut self, other: TensorRef, in_place: bool) -> &mut Self {
        let kind = OpKind::Add { rhs: other };
        if in_place {
            self.ops.push(Op {
                kind,
                input: self.cur,
                output: self.cur,
            });
        } else {
            let s = self.cur.shape;
            self.push(kind, s);
        }
        self
    }
    pub fn header(&self, names: &[&'static str]) -> Header<'static> {
        let mut h = Header::new("test-net", self.spec, self.input, self.cur);
        for op in &self.ops {
            h.ops.push(*op).unwrap();
        }
        for n in names {
            h.actions.push(n).unwrap();
        }
        h.arena_len = self.b.arena;
        h.macs = self.macs;
        h
    }
    pub fn blob(&self, names: &[&'static str]) -> Vec<u8> {
        write::encode_blob(&self.header(names), &self.b.weights).unwrap()
    }
}

pub fn pool2d(k: u32, s: u32, p: u32) -> Pool2d {
    Pool2d {
        kernel: [k, k],
        stride: [s, s],
        pad: [p, p, p, p],
        count_include_pad: false,
    }
}

/// The DisCoRL student's layer structure (`CustomCNN`) at `side × side`, with `c` channels
/// (64 in the published student) and random weights, conv + fused max pool where `fuse`.
pub fn discorl_net(side: u32, c: u32, fuse: bool, seed: u32) -> Net {
    let mut spec = InputSpec::rgb(side, side, Normalisation::IMAGENET);
    spec.transpose_hw = true;
    let mut n = Net::new(spec, seed);
    let pools = [pool2d(3, 2, 1), pool2d(3, 2, 0), pool2d(3, 2, 0)];
    let convs: [([u32; 2], [u32; 2], [u32; 4]); 3] = [
        ([7, 7], [2, 2], [3; 4]),
        ([3, 3], [1, 1], [1; 4]),
        ([3, 3], [2, 2], [1; 4]),
    ];
    for (i, (k, s, p)) in convs.into_iter().enumerate() {
        if fuse {
            n.conv(c, k, s, p, true, true, Some(pools[i]));
        } else {
            n.conv(c, k, s, p, true, true, None);
            n.maxpool(pools[i]);
        }
    }
    n.flatten(FlattenOrder::Chw).dense(4, false);
    n
}
