//! `omnidrive inspect`: what a blob contains, read back through the runtime's own loader
//! (so it shows exactly what the robot will see).

use omnidrive_runtime::Model;
use omnidrive_runtime::format::{OpKind, Shape, conv_out_shape};

/// Multiply-accumulates of one op, from the shapes in the blob.
pub fn op_macs(op: &omnidrive_runtime::format::Op) -> u64 {
    match &op.kind {
        OpKind::Conv2d(c) => conv_out_shape(op.input.shape, c, op.output.shape.c)
            .map_or(0, |o| o.numel() * (c.kernel[0] * c.kernel[1] * op.input.shape.c) as u64),
        OpKind::Dense(_) => op.input.shape.numel() * op.output.shape.c as u64,
        _ => 0,
    }
}

fn s(t: &Shape) -> String {
    format!("{}x{}x{}", t.h, t.w, t.c)
}

/// A human-readable description of a loaded blob: input spec, ops with shapes and MACs,
/// arena, weights and blob sizes.
pub fn describe(model: &Model<'_>, blob_len: usize) -> String {
    let h = model.header();
    let mut out = String::new();
    let spec = &h.input_spec;
    out.push_str(&format!(
        "model '{}': input {}x{} {:?} crop {:?} transpose_hw {} normalisation {:?}\n",
        h.name, spec.height, spec.width, spec.channel_order, spec.crop, spec.transpose_hw, spec.normalisation
    ));
    out.push_str(&format!("input tensor {} at {}, logits {} at {}\n", s(&h.input.shape), h.input.offset, s(&h.logits.shape), h.logits.offset));
    out.push_str(&format!("{:>3}  {:<16} {:>12} -> {:<12} {:>12}  {}\n", "#", "op", "input", "output", "MACs", "details"));
    for (i, op) in h.ops.iter().enumerate() {
        let (name, detail) = match &op.kind {
            OpKind::Conv2d(c) => (
                "Conv2d",
                format!(
                    "k{}x{} s{}x{} pad{:?}{}{}{}",
                    c.kernel[0], c.kernel[1], c.stride[0], c.stride[1], c.pad,
                    if c.bias.is_some() { " bias" } else { "" },
                    if c.relu { " relu" } else { "" },
                    c.pool.map_or(String::new(), |p| format!(" maxpool k{}x{} s{} pad{:?} (ring buffer at {})", p.pool.kernel[0], p.pool.kernel[1], p.pool.stride[0], p.pool.pad, p.scratch))
                ),
            ),
            OpKind::MaxPool(p) => ("MaxPool", format!("k{}x{} s{} pad{:?}", p.kernel[0], p.kernel[1], p.stride[0], p.pad)),
            OpKind::AvgPool(p) => ("AvgPool", format!("k{}x{} s{} pad{:?} include_pad {}", p.kernel[0], p.kernel[1], p.stride[0], p.pad, p.count_include_pad)),
            OpKind::GlobalAvgPool => ("GlobalAvgPool", String::new()),
            OpKind::Dense(d) => ("Dense", format!("{}{}", if d.bias.is_some() { "bias" } else { "" }, if d.relu { " relu" } else { "" })),
            OpKind::Flatten { order } => ("Flatten", format!("{order:?}")),
            OpKind::Add { rhs } => ("Add", format!("rhs at {}", rhs.offset)),
            OpKind::Relu => ("Relu", String::new()),
            OpKind::Tanh => ("Tanh", String::new()),
            OpKind::Clip { min, max } => ("Clip", format!("[{min}, {max}]")),
            OpKind::Softmax => ("Softmax", String::new()),
        };
        out.push_str(&format!(
            "{i:>3}  {name:<16} {:>12} -> {:<12} {:>12}  {detail}  (in@{}, out@{})\n",
            s(&op.input.shape), s(&op.output.shape), op_macs(op), op.input.offset, op.output.offset
        ));
    }
    let macs: u64 = h.ops.iter().map(op_macs).sum();
    out.push_str(&format!(
        "actions {:?}\nMACs {} ({:.1} MFLOP); arena {} bytes; weights {} bytes; blob {} bytes\n",
        h.actions.as_slice(), macs, 2.0 * macs as f64 / 1e6, model.required_arena_bytes(), model.weights().len() * 4, blob_len
    ));
    out
}
