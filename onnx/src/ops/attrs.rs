//! Attribute access for one ONNX node, and the attribute parsers several ops share (kernel,
//! stride/pad/dilation window).

use std::collections::HashMap;

use crate::error::{CompileError, Result};
use crate::import::node_name;
use crate::ir::Window;
use crate::proto::{AttributeProto, NodeProto, TensorProto, attribute_proto::AttributeType};

/// Attribute lookup for one node, with typed accessors and errors naming the node.
pub(crate) struct Attrs<'a> {
    node: &'a NodeProto,
    map: HashMap<&'a str, &'a AttributeProto>,
}

impl<'a> Attrs<'a> {
    pub(crate) fn new(node: &'a NodeProto) -> Self {
        Attrs { node, map: node.attribute.iter().map(|a| (a.name(), a)).collect() }
    }
    pub(crate) fn unsupported(&self, why: impl Into<String>) -> CompileError {
        CompileError::Unsupported { node: node_name(self.node), op: self.node.op_type().to_string(), why: why.into() }
    }
    pub(crate) fn int(&self, key: &str, default: i64) -> Result<i64> {
        match self.map.get(key) {
            None => Ok(default),
            Some(a) if a.r#type() == AttributeType::Int || a.i.is_some() => Ok(a.i()),
            Some(_) => Err(self.unsupported(format!("attribute {key} must be an int"))),
        }
    }
    pub(crate) fn float(&self, key: &str, default: f32) -> Result<f32> {
        match self.map.get(key) {
            None => Ok(default),
            Some(a) if a.r#type() == AttributeType::Float || a.f.is_some() => Ok(a.f()),
            Some(_) => Err(self.unsupported(format!("attribute {key} must be a float"))),
        }
    }
    pub(crate) fn ints(&self, key: &str) -> Option<&'a [i64]> {
        self.map.get(key).map(|a| a.ints.as_slice())
    }
    pub(crate) fn string(&self, key: &str) -> Option<String> {
        self.map.get(key).map(|a| String::from_utf8_lossy(a.s()).into_owned())
    }
    pub(crate) fn tensor(&self, key: &str) -> Option<&'a TensorProto> {
        self.map.get(key).and_then(|a| a.t.as_ref())
    }
}

fn u32_of(v: i64, what: &str, attrs: &Attrs<'_>) -> Result<u32> {
    u32::try_from(v).map_err(|_| attrs.unsupported(format!("{what} = {v} is out of range")))
}

/// Parses kernel/stride/pad/dilation/auto_pad of a Conv or pool node for an `h×w` input.
pub(crate) fn window(attrs: &Attrs<'_>, kernel: [u32; 2], h: u32, w: u32) -> Result<Window> {
    if let Some(d) = attrs.ints("dilations") {
        if d.iter().any(|&x| x != 1) {
            return Err(attrs.unsupported(format!("dilations {d:?} (only 1 is supported)")));
        }
    }
    let stride = match attrs.ints("strides") {
        None => [1, 1],
        Some([a, b]) => [u32_of(*a, "stride", attrs)?, u32_of(*b, "stride", attrs)?],
        Some(s) => return Err(attrs.unsupported(format!("strides {s:?} must have 2 values (2-D only)"))),
    };
    let auto = attrs.string("auto_pad").unwrap_or_else(|| "NOTSET".into());
    let pad = match auto.as_str() {
        "NOTSET" => match attrs.ints("pads") {
            None => [0; 4],
            Some([a, b, c, d]) => [
                u32_of(*a, "pad", attrs)?,
                u32_of(*b, "pad", attrs)?,
                u32_of(*c, "pad", attrs)?,
                u32_of(*d, "pad", attrs)?,
            ],
            Some(p) => return Err(attrs.unsupported(format!("pads {p:?} must have 4 values (2-D only)"))),
        },
        "VALID" => [0; 4],
        "SAME_UPPER" | "SAME_LOWER" => {
            let total = |n: u32, k: u32, s: u32| -> u32 {
                let out = n.div_ceil(s);
                ((out.saturating_sub(1)) * s + k).saturating_sub(n)
            };
            let (th, tw) = (total(h, kernel[0], stride[0]), total(w, kernel[1], stride[1]));
            if auto == "SAME_UPPER" {
                [th / 2, tw / 2, th - th / 2, tw - tw / 2]
            } else {
                [th - th / 2, tw - tw / 2, th / 2, tw / 2]
            }
        }
        other => return Err(attrs.unsupported(format!("auto_pad {other}"))),
    };
    Ok(Window { kernel, stride, pad })
}

/// The required 2-D `kernel_shape`.
pub(crate) fn kernel_attr(attrs: &Attrs<'_>) -> Result<[u32; 2]> {
    match attrs.ints("kernel_shape") {
        Some([a, b]) => Ok([u32_of(*a, "kernel", attrs)?, u32_of(*b, "kernel", attrs)?]),
        Some(k) => Err(attrs.unsupported(format!("kernel_shape {k:?} must have 2 values (2-D only)"))),
        None => Err(attrs.unsupported("kernel_shape is required")),
    }
}
