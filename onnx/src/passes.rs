//! Graph rewrites, each one exact in real arithmetic and done in `f64`:
//!
//! * [`fold_batchnorm`]: `BN(conv(x))` → `conv'(x)` with `w' = w·scale`, `b' = b·scale + shift`;
//! * [`fold_bias`]: `conv(x) + c` / `dense(x) + c` → bias;
//! * [`fuse_relu`]: ReLU into the conv or dense before it;
//! * [`fuse_maxpool`]: a max pool into the conv before it when that saves arena memory (the
//!   runtime keeps only `kh` conv rows in a ring buffer);
//! * [`drop_flatten_before_dense`]: a dense layer reads the feature map directly (the emitter
//!   permutes its weight columns to the map's memory order instead).
//!
//! A layer is only folded into its producer when the producer's output has no other reader.

use crate::error::{CompileError, Result};
use crate::ir::{Dims, Graph, LayerKind};

/// Which fusions to apply (all on by default; tests turn them off to compare).
#[derive(Debug, Clone, Copy)]
pub struct PassOptions {
    /// Fuse ReLU into conv/dense.
    pub fuse_relu: bool,
    /// Fuse max pools into convs where that saves memory.
    pub fuse_maxpool: bool,
    /// Let dense layers read feature maps without a Flatten copy.
    pub drop_flatten: bool,
}

impl Default for PassOptions {
    fn default() -> Self {
        PassOptions { fuse_relu: true, fuse_maxpool: true, drop_flatten: true }
    }
}

/// Runs every pass; afterwards no `BatchNorm` or `AddConst` layer is left (or an error says
/// which node could not be folded).
pub fn run_all(g: &mut Graph, opts: PassOptions) -> Result<()> {
    fold_batchnorm(g)?;
    fold_bias(g)?;
    if opts.fuse_relu {
        fuse_relu(g);
    }
    if opts.fuse_maxpool {
        fuse_maxpool(g);
    }
    if opts.drop_flatten {
        drop_flatten_before_dense(g);
    }
    Ok(())
}

/// Replaces layer `consumer` by making `producer` write its output (the consumer's effect
/// must already be merged into the producer).
fn absorb(g: &mut Graph, producer: usize, consumer: usize) {
    g.layers[producer].output = g.layers[consumer].output;
    g.layers.remove(consumer);
}

/// The producer of `layers[i]`'s single input if that input has no other reader.
fn sole_producer(g: &Graph, i: usize) -> Option<usize> {
    let v = g.layers[i].inputs[0];
    if g.use_count(v) != 1 {
        return None;
    }
    g.producer(v)
}

/// Folds every BatchNorm into the convolution feeding it.
pub fn fold_batchnorm(g: &mut Graph) -> Result<()> {
    let mut i = 0;
    while i < g.layers.len() {
        let LayerKind::BatchNorm { scale, shift } = g.layers[i].kind.clone() else {
            i += 1;
            continue;
        };
        let p = sole_producer(g, i).filter(|&p| matches!(g.layers[p].kind, LayerKind::Conv { relu: false, pool: None, .. }));
        let Some(p) = p else {
            return Err(CompileError::Unsupported {
                node: g.layers[i].node.clone(),
                op: "BatchNormalization".into(),
                why: "BatchNorm must directly follow a Conv whose output nothing else reads (it is folded into the conv)".into(),
            });
        };
        if let LayerKind::Conv { weights, cout, bias, .. } = &mut g.layers[p].kind {
            let per_out = weights.len() / *cout as usize;
            for (o, chunk) in weights.chunks_mut(per_out).enumerate() {
                chunk.iter_mut().for_each(|w| *w *= scale[o]);
            }
            let b = bias.get_or_insert_with(|| vec![0.0; *cout as usize]);
            for o in 0..*cout as usize {
                b[o] = b[o] * scale[o] + shift[o];
            }
        }
        absorb(g, p, i);
        i = p + 1;
    }
    Ok(())
}

/// Folds per-channel constant additions into the bias of the conv or dense feeding them.
pub fn fold_bias(g: &mut Graph) -> Result<()> {
    let mut i = 0;
    while i < g.layers.len() {
        let LayerKind::AddConst { value } = g.layers[i].kind.clone() else {
            i += 1;
            continue;
        };
        let p = sole_producer(g, i).filter(|&p| {
            matches!(g.layers[p].kind, LayerKind::Conv { relu: false, pool: None, .. } | LayerKind::Dense { relu: false, .. })
        });
        let Some(p) = p else {
            return Err(CompileError::Unsupported {
                node: g.layers[i].node.clone(),
                op: "Add".into(),
                why: "adding a constant is supported only as the bias of the Conv/Gemm/MatMul right before it".into(),
            });
        };
        match &mut g.layers[p].kind {
            LayerKind::Conv { bias, cout, .. } | LayerKind::Dense { bias, out: cout, .. } => {
                let b = bias.get_or_insert_with(|| vec![0.0; *cout as usize]);
                b.iter_mut().zip(&value).for_each(|(b, v)| *b += v);
            }
            _ => unreachable!("filtered above"),
        }
        absorb(g, p, i);
        i = p + 1;
    }
    Ok(())
}

/// Fuses each ReLU into the conv (without a pool yet) or dense layer before it.
pub fn fuse_relu(g: &mut Graph) {
    let mut i = 0;
    while i < g.layers.len() {
        if g.layers[i].kind != LayerKind::Relu {
            i += 1;
            continue;
        }
        let p = sole_producer(g, i).filter(|&p| {
            matches!(g.layers[p].kind, LayerKind::Conv { relu: false, pool: None, .. } | LayerKind::Dense { relu: false, .. })
        });
        match p {
            Some(p) => {
                match &mut g.layers[p].kind {
                    LayerKind::Conv { relu, .. } | LayerKind::Dense { relu, .. } => *relu = true,
                    _ => unreachable!("filtered above"),
                }
                absorb(g, p, i);
                i = p + 1;
            }
            None => i += 1,
        }
    }
}

/// Fuses a max pool into the conv before it when the ring buffer (`kh` conv rows) is smaller
/// than the conv output it replaces and the pool's row stride is at most its row kernel.
pub fn fuse_maxpool(g: &mut Graph) {
    let mut i = 0;
    while i < g.layers.len() {
        let LayerKind::MaxPool(win) = g.layers[i].kind else {
            i += 1;
            continue;
        };
        let p = sole_producer(g, i).filter(|&p| matches!(g.layers[p].kind, LayerKind::Conv { pool: None, .. }));
        let saves = |p: usize| match g.values[g.layers[p].output] {
            Dims::Map { h, .. } => win.kernel[0] < h && win.stride[0] <= win.kernel[0],
            Dims::Vector(_) => false,
        };
        match p.filter(|&p| saves(p)) {
            Some(p) => {
                if let LayerKind::Conv { pool, .. } = &mut g.layers[p].kind {
                    *pool = Some(win);
                }
                absorb(g, p, i);
                i = p + 1;
            }
            None => i += 1,
        }
    }
}

/// Removes a Flatten whose only reader is a dense layer; the dense layer then reads the map.
pub fn drop_flatten_before_dense(g: &mut Graph) {
    let mut i = 0;
    while i < g.layers.len() {
        if g.layers[i].kind != LayerKind::Flatten {
            i += 1;
            continue;
        }
        let out = g.layers[i].output;
        let readers: Vec<usize> = (0..g.layers.len()).filter(|&j| g.layers[j].inputs.contains(&out)).collect();
        let only_dense = g.use_count(out) == readers.len()
            && readers.len() == 1
            && matches!(g.layers[readers[0]].kind, LayerKind::Dense { .. });
        if only_dense {
            let src = g.layers[i].inputs[0];
            g.layers[readers[0]].inputs[0] = src;
            g.layers.remove(i);
        } else {
            i += 1;
        }
    }
}
