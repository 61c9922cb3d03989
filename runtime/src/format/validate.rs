//! Semantic checks of a decoded header: after these pass, every tensor and weight access the
//! engine makes is in bounds, every shape is consistent, and no op reads what it overwrites.
//! The engine relies on this (it still re-checks slice lengths before its unsafe kernels).

use core::ops::Range;

use super::{
    Conv2d, Dense, FlattenOrder, Header, InvalidModel, MAX_ARENA_LEN, MAX_IMAGE_SIDE, MAX_WINDOW,
    Normalisation, Op, OpKind, Pool2d, Shape, TensorRef, WeightRef,
};

type R<T> = Result<T, InvalidModel>;

fn bad<T>(op: Option<usize>, reason: &'static str) -> R<T> {
    Err(InvalidModel { op, reason })
}

/// One spatial axis of a sliding window: output length, or `None` if the parameters are
/// outside what the format allows (zero/oversized kernel or stride, padding ≥ kernel, window
/// larger than the padded input).
fn out_len(input: u32, kernel: u32, stride: u32, pad_begin: u32, pad_end: u32) -> Option<u32> {
    if kernel == 0 || stride == 0 || kernel > MAX_WINDOW || stride > MAX_WINDOW {
        return None;
    }
    if pad_begin >= kernel || pad_end >= kernel {
        return None;
    }
    let padded = input as u64 + pad_begin as u64 + pad_end as u64;
    if padded < kernel as u64 {
        return None;
    }
    Some(((padded - kernel as u64) / stride as u64 + 1) as u32)
}

/// Output shape of a convolution over `input` with `cout` output channels (before any fused
/// pool), or `None` if the window parameters are not allowed. The compiler uses this too.
pub fn conv_out_shape(input: Shape, conv: &Conv2d, cout: u32) -> Option<Shape> {
    Some(Shape {
        h: out_len(
            input.h,
            conv.kernel[0],
            conv.stride[0],
            conv.pad[0],
            conv.pad[2],
        )?,
        w: out_len(
            input.w,
            conv.kernel[1],
            conv.stride[1],
            conv.pad[1],
            conv.pad[3],
        )?,
        c: cout,
    })
}

/// Output shape of a pooling window over `input`, or `None` if the parameters are not allowed.
pub fn pool_out_shape(input: Shape, pool: &Pool2d) -> Option<Shape> {
    Some(Shape {
        h: out_len(
            input.h,
            pool.kernel[0],
            pool.stride[0],
            pool.pad[0],
            pool.pad[2],
        )?,
        w: out_len(
            input.w,
            pool.kernel[1],
            pool.stride[1],
            pool.pad[1],
            pool.pad[3],
        )?,
        c: input.c,
    })
}

fn tensor_range(t: &TensorRef, arena_len: u32, op: Option<usize>) -> R<Range<u64>> {
    let s = t.shape;
    if s.h == 0 || s.w == 0 || s.c == 0 {
        return bad(op, "a tensor has a zero dimension");
    }
    let end = t.offset as u64 + s.numel();
    if end > arena_len as u64 {
        return bad(op, "a tensor extends past the end of the arena");
    }
    Ok(t.offset as u64..end)
}

fn weight_in_bounds(w: &WeightRef, expected: u64, weights_len: usize, op: usize) -> R<()> {
    if w.len as u64 != expected {
        return bad(
            Some(op),
            "a weight tensor has the wrong number of elements for its shape",
        );
    }
    if w.offset as u64 + w.len as u64 > weights_len as u64 {
        return bad(
            Some(op),
            "a weight tensor extends past the end of the weight section",
        );
    }
    Ok(())
}

fn disjoint(a: &Range<u64>, b: &Range<u64>) -> bool {
    a.end <= b.start || b.end <= a.start
}

fn same_or_disjoint(a: &Range<u64>, b: &Range<u64>) -> bool {
    a == b || disjoint(a, b)
}

fn check_norm(n: &Normalisation) -> R<()> {
    if let Normalisation::PerFrame { eps } = n {
        if !(eps.is_finite() && *eps > 0.0) {
            return bad(None, "per-frame normalisation eps must be finite and > 0");
        }
    }
    if let Normalisation::MeanStd { mean, std } = n {
        let ok =
            mean.iter().all(|m| m.is_finite()) && std.iter().all(|s| s.is_finite() && *s > 0.0);
        if !ok {
            return bad(
                None,
                "normalisation mean must be finite and std finite and > 0",
            );
        }
    }
    Ok(())
}

/// Checks the header against a weight section of `weights_len` `f32` elements.
pub(crate) fn validate(h: &Header<'_>, weights_len: usize) -> R<()> {
    if h.arena_len == 0 || h.arena_len > MAX_ARENA_LEN {
        return bad(None, "arena_len must be between 1 and 2^28 elements");
    }
    let spec = &h.input_spec;
    if spec.channels != 3 {
        return bad(None, "input must have 3 colour channels");
    }
    if spec.height == 0
        || spec.width == 0
        || spec.height > MAX_IMAGE_SIDE
        || spec.width > MAX_IMAGE_SIDE
    {
        return bad(
            None,
            "input image size must be between 1 and 8192 pixels per side",
        );
    }
    check_norm(&spec.normalisation)?;
    if h.input.shape != spec.tensor_shape() {
        return bad(
            None,
            "input tensor shape does not match input_spec (mind transpose_hw)",
        );
    }
    tensor_range(&h.input, h.arena_len, None)?;
    if h.actions.is_empty() {
        return bad(None, "the model names no actions");
    }
    if h.logits.shape != Shape::vector(h.actions.len() as u32) {
        return bad(
            None,
            "logits must be a 1x1xN vector with one element per action",
        );
    }
    tensor_range(&h.logits, h.arena_len, None)?;
    for (i, op) in h.ops.iter().enumerate() {
        validate_op(i, op, h.arena_len, weights_len)?;
    }
    Ok(())
}

fn validate_op(i: usize, op: &Op, arena_len: u32, weights_len: usize) -> R<()> {
    let at = Some(i);
    let inr = tensor_range(&op.input, arena_len, at)?;
    let outr = tensor_range(&op.output, arena_len, at)?;
    let (ins, outs) = (op.input.shape, op.output.shape);
    match &op.kind {
        OpKind::Conv2d(conv) => validate_conv(i, conv, op, &inr, &outr, arena_len, weights_len)?,
        OpKind::MaxPool(p) | OpKind::AvgPool(p) => {
            if pool_out_shape(ins, p) != Some(outs) {
                return bad(
                    at,
                    "pool output shape does not match its input, kernel, stride and padding",
                );
            }
            if !disjoint(&inr, &outr) {
                return bad(at, "pool output overlaps its input");
            }
        }
        OpKind::GlobalAvgPool => {
            if outs != Shape::vector(ins.c) {
                return bad(at, "global average pool output must be 1x1xC");
            }
            if !disjoint(&inr, &outr) {
                return bad(at, "global average pool output overlaps its input");
            }
        }
        OpKind::Dense(d) => validate_dense(i, d, op, &inr, &outr, weights_len)?,
        OpKind::Flatten { order } => {
            if outs != Shape::vector(ins.numel() as u32) {
                return bad(at, "flatten output must be 1x1x(h*w*c)");
            }
            let ok = match order {
                FlattenOrder::Hwc => same_or_disjoint(&inr, &outr),
                FlattenOrder::Chw => disjoint(&inr, &outr),
            };
            if !ok {
                return bad(
                    at,
                    "flatten output overlaps its input (Hwc may be in place, Chw may not)",
                );
            }
        }
        OpKind::Add { rhs } => {
            let rr = tensor_range(rhs, arena_len, at)?;
            if rhs.shape != ins || outs != ins {
                return bad(at, "add operands and output must have the same shape");
            }
            let ok = outr == inr || outr == rr || (disjoint(&outr, &inr) && disjoint(&outr, &rr));
            if !ok {
                return bad(
                    at,
                    "add output must equal one operand or be disjoint from both",
                );
            }
        }
        OpKind::Relu | OpKind::Tanh | OpKind::Clip { .. } | OpKind::Softmax => {
            if outs != ins {
                return bad(at, "element-wise op output shape differs from its input");
            }
            if !same_or_disjoint(&inr, &outr) {
                return bad(at, "element-wise op output partly overlaps its input");
            }
            if let OpKind::Clip { min, max } = op.kind
                && (min.is_nan() || max.is_nan() || min > max)
            {
                return bad(at, "clip bounds must not be NaN and min <= max");
            }
            if matches!(op.kind, OpKind::Softmax) && (ins.h != 1 || ins.w != 1) {
                return bad(at, "softmax is supported on 1x1xN vectors only");
            }
        }
    }
    Ok(())
}

fn validate_conv(
    i: usize,
    conv: &Conv2d,
    op: &Op,
    inr: &Range<u64>,
    outr: &Range<u64>,
    arena_len: u32,
    weights_len: usize,
) -> R<()> {
    let at = Some(i);
    let (ins, outs) = (op.input.shape, op.output.shape);
    let cout = outs.c;
    let Some(conv_out) = conv_out_shape(ins, conv, cout) else {
        return bad(
            at,
            "conv kernel/stride/padding not allowed (kernel, stride 1..=64, padding < kernel)",
        );
    };
    let n = conv.kernel[0] as u64 * conv.kernel[1] as u64 * ins.c as u64 * cout as u64;
    weight_in_bounds(&conv.weights, n, weights_len, i)?;
    if let Some(b) = &conv.bias {
        weight_in_bounds(b, cout as u64, weights_len, i)?;
    }
    if !disjoint(inr, outr) {
        return bad(at, "conv output overlaps its input");
    }
    match &conv.pool {
        None => {
            if conv_out != outs {
                return bad(
                    at,
                    "conv output shape does not match its input, kernel, stride and padding",
                );
            }
        }
        Some(fp) => {
            if pool_out_shape(conv_out, &fp.pool) != Some(outs) {
                return bad(
                    at,
                    "fused pool output shape does not match the conv output and pool window",
                );
            }
            if fp.pool.stride[0] > fp.pool.kernel[0] {
                return bad(at, "fused pool needs row stride <= row kernel");
            }
            let scratch = TensorRef {
                offset: fp.scratch,
                shape: Shape {
                    h: fp.pool.kernel[0],
                    w: conv_out.w,
                    c: cout,
                },
            };
            let sr = tensor_range(&scratch, arena_len, at)?;
            if !disjoint(&sr, inr) || !disjoint(&sr, outr) {
                return bad(at, "fused pool scratch overlaps the conv input or output");
            }
        }
    }
    Ok(())
}

fn validate_dense(
    i: usize,
    d: &Dense,
    op: &Op,
    inr: &Range<u64>,
    outr: &Range<u64>,
    weights_len: usize,
) -> R<()> {
    let at = Some(i);
    let outs = op.output.shape;
    if outs.h != 1 || outs.w != 1 {
        return bad(at, "dense output must be a 1x1xN vector");
    }
    weight_in_bounds(
        &d.weights,
        op.input.shape.numel() * outs.c as u64,
        weights_len,
        i,
    )?;
    if let Some(b) = &d.bias {
        weight_in_bounds(b, outs.c as u64, weights_len, i)?;
    }
    if !disjoint(inr, outr) {
        return bad(at, "dense output overlaps its input");
    }
    Ok(())
}
