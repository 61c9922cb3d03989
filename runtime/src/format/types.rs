//! The header's types: what a blob says about its input, graph and outputs.
//!
//! All of them are `serde` types encoded with postcard; borrowed strings (`&str`) are
//! read zero-copy from the blob, lists are fixed-capacity [`heapless::Vec`]s.

use serde::{Deserialize, Serialize};

use super::{MAX_ACTIONS, MAX_OPS};

/// Channel-last tensor extent: `h` rows × `w` columns × `c` channels. A vector is `1×1×n`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Rows (ONNX `H`).
    pub h: u32,
    /// Columns (ONNX `W`).
    pub w: u32,
    /// Channels (ONNX `C`), innermost in memory.
    pub c: u32,
}

impl Shape {
    /// A `1×1×n` vector.
    pub const fn vector(n: u32) -> Self {
        Shape { h: 1, w: 1, c: n }
    }
    /// Number of elements (`h·w·c`), without overflow.
    pub const fn numel(&self) -> u64 {
        self.h as u64 * self.w as u64 * self.c as u64
    }
}

/// A tensor in the arena: `offset` counts `f32` elements from the arena's start.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct TensorRef {
    /// First element, in `f32` elements from the start of the arena.
    pub offset: u32,
    /// Extent (channel-last).
    pub shape: Shape,
}

/// A weight tensor: `len` `f32` elements starting `offset` elements into the weight section.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct WeightRef {
    /// First element, in `f32` elements from the start of the weight section.
    pub offset: u32,
    /// Number of `f32` elements (checked against what the op needs).
    pub len: u32,
}

/// Order of the three colour channels in the model's input tensor.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChannelOrder {
    /// Red, green, blue (PyTorch / robotics-rl-srl).
    Rgb,
    /// Blue, green, red (OpenCV-trained models).
    Bgr,
}

/// How a camera frame of any size becomes the model's `height × width` image.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crop {
    /// Resize the whole frame (aspect ratio may change).
    None,
    /// Cut the largest centred square first (robotics-rl-srl: 640×480 → 480×480), then resize.
    CentreSquare,
}

/// Pixel value mapping applied after resizing (`p` is the area-averaged 0..255 value).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub enum Normalisation {
    /// `x = p` (robotics-rl-srl evaluation: raw 0..255 floats).
    Raw255,
    /// `x = p / 255`.
    Unit,
    /// `x = (p / 255 − mean[k]) / std[k]` per channel `k` in the model's channel order
    /// (training: ImageNet, see [`Normalisation::IMAGENET`]).
    MeanStd {
        /// Per-channel mean of `p / 255`.
        mean: [f32; 3],
        /// Per-channel standard deviation of `p / 255` (> 0).
        std: [f32; 3],
    },
    /// `x = (p − μ[k]) / (σ[k] + eps)` with `μ[k]`, `σ[k]` the mean and (population)
    /// standard deviation of channel `k` over this frame's model input (after crop and
    /// resize), in grey levels. Why: a camera's exposure, gain and white balance scale and
    /// shift each channel, and this removes exactly that, so a student trained with it does
    /// not have to learn every lighting it may meet; `eps` (grey levels) keeps a flat frame
    /// finite. Appended last, so blobs of the earlier variants decode unchanged.
    PerFrame {
        /// Added to σ, grey levels (> 0); [`Normalisation::PER_FRAME`] uses 1.
        eps: f32,
    },
}

impl Normalisation {
    /// Per-frame, per-channel standardisation with `eps` = 1 grey level, as
    /// `omnidrive.distill --norm perframe` trains with.
    pub const PER_FRAME: Normalisation = Normalisation::PerFrame { eps: 1.0 };

    /// ImageNet mean/std (RGB order), as torchvision and robotics-rl-srl training use.
    pub const IMAGENET: Normalisation = Normalisation::MeanStd {
        mean: [0.485, 0.456, 0.406],
        std: [0.229, 0.224, 0.225],
    };
}

/// What the model expects as input; the firmware's preprocessing follows it exactly.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct InputSpec {
    /// Image rows after crop + resize.
    pub height: u32,
    /// Image columns after crop + resize.
    pub width: u32,
    /// Colour channels; always 3 in format version 1.
    pub channels: u32,
    /// Channel order of the input tensor.
    pub channel_order: ChannelOrder,
    /// Cropping before the area-average resize.
    pub crop: Crop,
    /// robotics-rl-srl's `(N,H,W,C) → (N,C,W,H)`: the input tensor's rows are the image's
    /// columns, i.e. tensor element `(x, y, k)` = image pixel `(y, x)` channel `k`.
    pub transpose_hw: bool,
    /// Value mapping.
    pub normalisation: Normalisation,
}

impl InputSpec {
    /// RGB, no crop, no transpose.
    pub const fn rgb(height: u32, width: u32, normalisation: Normalisation) -> Self {
        InputSpec {
            height,
            width,
            channels: 3,
            channel_order: ChannelOrder::Rgb,
            crop: Crop::None,
            transpose_hw: false,
            normalisation,
        }
    }
    /// The shape of the model's input tensor (rows/columns swapped when `transpose_hw`).
    pub const fn tensor_shape(&self) -> Shape {
        if self.transpose_hw {
            Shape {
                h: self.width,
                w: self.height,
                c: self.channels,
            }
        } else {
            Shape {
                h: self.height,
                w: self.width,
                c: self.channels,
            }
        }
    }
}

/// A 2-D pooling window. Output size per axis: `(in + pad_begin + pad_end − kernel) / stride + 1`
/// (floor). ONNX `ceil_mode = 1` is expressed by the compiler as extra end padding (exact for
/// max pooling and for average pooling without `count_include_pad`). Padding must be smaller
/// than the kernel so every window sees at least one real pixel.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pool2d {
    /// `[kh, kw]`.
    pub kernel: [u32; 2],
    /// `[sh, sw]`.
    pub stride: [u32; 2],
    /// `[top, left, bottom, right]`.
    pub pad: [u32; 4],
    /// Average pooling only: divide by the full window (true) or by the real pixels (false).
    pub count_include_pad: bool,
}

/// A max pool fused into the convolution before it (conv → bias → ReLU → max pool).
/// The runtime keeps `pool.kernel[0]` conv output rows in a ring buffer at `scratch`
/// (`pool.kernel[0] × conv_out_w × cout` elements, disjoint from input and output) instead
/// of materialising the whole conv output. Requires `pool.stride[0] ≤ pool.kernel[0]`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct FusedMaxPool {
    /// The max pool applied to the conv output.
    pub pool: Pool2d,
    /// Arena element offset of the row ring buffer.
    pub scratch: u32,
}

/// 2-D convolution (groups = 1, dilation = 1), zero padding smaller than the kernel.
///
/// Weights: `[kh][kw][cin][cout]` row-major (HWIO), `kh·kw·cin·cout` elements; bias: `cout`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2d {
    /// `[kh, kw]`.
    pub kernel: [u32; 2],
    /// `[sh, sw]`.
    pub stride: [u32; 2],
    /// `[top, left, bottom, right]`.
    pub pad: [u32; 4],
    /// HWIO weights.
    pub weights: WeightRef,
    /// Per-output-channel bias (BatchNorm folded in by the compiler).
    pub bias: Option<WeightRef>,
    /// Apply ReLU to the biased output.
    pub relu: bool,
    /// Max pool fused after the ReLU; the op's `output` is then the pooled tensor.
    pub pool: Option<FusedMaxPool>,
}

/// Fully connected layer `y = W·x + b` over the input's `h·w·c` elements in memory order.
///
/// Weights: `[out][in]` row-major, `out·in` elements; bias: `out`. Output shape `1×1×out`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dense {
    /// `[out][in]` weights.
    pub weights: WeightRef,
    /// Bias, `out` elements.
    pub bias: Option<WeightRef>,
    /// Apply ReLU to the output.
    pub relu: bool,
}

/// Element order a `Flatten` produces.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlattenOrder {
    /// Memory order (`(y·w + x)·c + k`): free; the compiler permuted the next Dense's weights.
    Hwc,
    /// PyTorch/ONNX order (`k·h·w + y·w + x`): the runtime permutes the data.
    Chw,
}

/// One operation of the graph.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub enum OpKind {
    /// Convolution with fused bias, ReLU and optional max pool.
    Conv2d(Conv2d),
    /// Max pooling (padding acts as −∞).
    MaxPool(Pool2d),
    /// Average pooling.
    AvgPool(Pool2d),
    /// Mean over all rows and columns → `1×1×c`.
    GlobalAvgPool,
    /// Fully connected layer (ONNX `Gemm`, or `MatMul` + `Add`).
    Dense(Dense),
    /// `h×w×c` → `1×1×(h·w·c)` (ONNX `Flatten`, or `Reshape` to `[1, -1]`).
    Flatten {
        /// Element order of the output.
        order: FlattenOrder,
    },
    /// Element-wise `input + rhs`, same shape (no broadcasting).
    Add {
        /// The second operand.
        rhs: TensorRef,
    },
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `min(max(x, min), max)`.
    Clip {
        /// Lower bound (may be −∞).
        min: f32,
        /// Upper bound (may be +∞), ≥ `min`.
        max: f32,
    },
    /// Softmax over the channels of a `1×1×n` vector.
    Softmax,
}

/// An op with its planned input and output tensors.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Op {
    /// What to compute.
    pub kind: OpKind,
    /// The tensor read.
    pub input: TensorRef,
    /// The tensor written.
    pub output: TensorRef,
}

/// The postcard-encoded part of a blob: everything but the weights.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Header<'a> {
    /// Free-form model name (e.g. the ONNX file's stem).
    #[serde(borrow)]
    pub name: &'a str,
    /// Preprocessing the model expects.
    pub input_spec: InputSpec,
    /// Where preprocessing writes the input tensor (`input_spec.tensor_shape()`).
    pub input: TensorRef,
    /// Pre-softmax scores, `1×1×actions.len()`, read after the last op.
    pub logits: TensorRef,
    /// The graph, in execution order.
    pub ops: heapless::Vec<Op, MAX_OPS>,
    /// One name per output (e.g. `"+x"`, `"-x"`, `"+y"`, `"-y"`).
    #[serde(borrow)]
    pub actions: heapless::Vec<&'a str, MAX_ACTIONS>,
    /// Arena size in `f32` elements (the planner's high-water mark).
    pub arena_len: u32,
    /// Multiply-accumulates per inference, as counted by the compiler (informational).
    pub macs: u64,
    /// CRC-32/ISO-HDLC of the weight section's bytes ([`write::encode_blob`](super) fills it in).
    pub weights_crc32: u32,
}

impl<'a> Header<'a> {
    /// An empty graph reading `input` and producing `logits`; push ops and actions, then set
    /// `arena_len` and `macs`.
    pub fn new(name: &'a str, input_spec: InputSpec, input: TensorRef, logits: TensorRef) -> Self {
        Header {
            name,
            input_spec,
            input,
            logits,
            ops: heapless::Vec::new(),
            actions: heapless::Vec::new(),
            arena_len: 0,
            macs: 0,
            weights_crc32: 0,
        }
    }
}
