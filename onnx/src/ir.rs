//! The compiler's intermediate representation: the ONNX graph after import, batch 1,
//! shapes known, weights as `f64` in ONNX's own layouts (conv `[Cout][Cin][kh][kw]`, dense
//! `[out][in]` with `in` in PyTorch's `C,H,W` flatten order). Passes rewrite it; the emitter
//! maps it onto the runtime's channel-last format at the very end, so every pass (and the
//! reference interpreter) reasons in ONNX terms.

/// Index of a value (activation tensor) in [`Graph::values`].
pub type ValueId = usize;

/// Shape of an activation with the batch dimension (always 1) dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dims {
    /// An `N×C×H×W` feature map.
    Map {
        /// Channels.
        c: u32,
        /// Rows.
        h: u32,
        /// Columns.
        w: u32,
    },
    /// An `N×K` vector.
    Vector(u32),
}

impl Dims {
    /// Number of elements.
    pub fn numel(&self) -> u64 {
        match *self {
            Dims::Map { c, h, w } => c as u64 * h as u64 * w as u64,
            Dims::Vector(n) => n as u64,
        }
    }
    /// Channels of a map, length of a vector.
    pub fn channels(&self) -> u32 {
        match *self {
            Dims::Map { c, .. } => c,
            Dims::Vector(n) => n,
        }
    }
}

impl std::fmt::Display for Dims {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dims::Map { c, h, w } => write!(f, "1x{c}x{h}x{w}"),
            Dims::Vector(n) => write!(f, "1x{n}"),
        }
    }
}

/// A sliding window (conv or pool): `pad` is `[top, left, bottom, right]` as in ONNX.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// `[kh, kw]`.
    pub kernel: [u32; 2],
    /// `[sh, sw]`.
    pub stride: [u32; 2],
    /// `[top, left, bottom, right]`.
    pub pad: [u32; 4],
}

impl Window {
    /// Output `(rows, cols)` for an `h×w` input (floor), `None` if the window does not fit.
    pub fn out_hw(&self, h: u32, w: u32) -> Option<(u32, u32)> {
        let axis = |n: u32, k: u32, s: u32, a: u32, b: u32| -> Option<u32> {
            let padded = n as u64 + a as u64 + b as u64;
            if k == 0 || s == 0 || padded < k as u64 {
                return None;
            }
            Some(((padded - k as u64) / s as u64 + 1) as u32)
        };
        Some((
            axis(h, self.kernel[0], self.stride[0], self.pad[0], self.pad[2])?,
            axis(w, self.kernel[1], self.stride[1], self.pad[1], self.pad[3])?,
        ))
    }
}

/// What a layer computes. Weights are `f64` so that folding loses nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum LayerKind {
    /// Convolution, groups = 1, dilation = 1, with optional fused ReLU and max pool.
    Conv {
        /// `[cout][cin][kh][kw]`.
        weights: Vec<f64>,
        /// Output channels.
        cout: u32,
        /// Input channels.
        cin: u32,
        /// Per-output-channel bias.
        bias: Option<Vec<f64>>,
        /// Kernel, stride, padding.
        window: Window,
        /// ReLU after the bias.
        relu: bool,
        /// Max pool after the ReLU.
        pool: Option<Window>,
    },
    /// Inference-mode BatchNorm as `y = x·scale[c] + shift[c]` (computed in f64 at import).
    BatchNorm {
        /// `gamma / sqrt(var + eps)`.
        scale: Vec<f64>,
        /// `beta − mean·scale`.
        shift: Vec<f64>,
    },
    /// A per-channel constant added to a conv or dense output (ONNX `Add` with an initializer).
    AddConst {
        /// One value per channel.
        value: Vec<f64>,
    },
    /// Max pooling (padding acts as −∞).
    MaxPool(Window),
    /// Average pooling.
    AvgPool {
        /// Window.
        window: Window,
        /// Divide by the full window including padding.
        count_include_pad: bool,
    },
    /// Mean over rows and columns.
    GlobalAvgPool,
    /// `y = W·x + b` with `x` flattened in `C,H,W` order.
    Dense {
        /// `[out][in]`.
        weights: Vec<f64>,
        /// Outputs.
        out: u32,
        /// Bias.
        bias: Option<Vec<f64>>,
        /// ReLU after the bias.
        relu: bool,
    },
    /// `C×H×W` → vector in `C,H,W` order.
    Flatten,
    /// Element-wise sum of the two inputs.
    Add,
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `min(max(x, min), max)`.
    Clip {
        /// Lower bound.
        min: f32,
        /// Upper bound.
        max: f32,
    },
    /// Softmax over a vector.
    Softmax,
}

impl LayerKind {
    /// Short op name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            LayerKind::Conv { .. } => "Conv",
            LayerKind::BatchNorm { .. } => "BatchNorm",
            LayerKind::AddConst { .. } => "AddConst",
            LayerKind::MaxPool(_) => "MaxPool",
            LayerKind::AvgPool { .. } => "AvgPool",
            LayerKind::GlobalAvgPool => "GlobalAvgPool",
            LayerKind::Dense { .. } => "Dense",
            LayerKind::Flatten => "Flatten",
            LayerKind::Add => "Add",
            LayerKind::Relu => "Relu",
            LayerKind::Tanh => "Tanh",
            LayerKind::Clip { .. } => "Clip",
            LayerKind::Softmax => "Softmax",
        }
    }
}

/// One computation with its operands.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Name of the ONNX node it came from (fused layers keep the first node's name).
    pub node: String,
    /// What it computes.
    pub kind: LayerKind,
    /// Values read (one, or two for `Add`).
    pub inputs: Vec<ValueId>,
    /// Value written.
    pub output: ValueId,
}

/// How the graph input relates to the camera image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputLayout {
    /// Image rows.
    pub image_height: u32,
    /// Image columns.
    pub image_width: u32,
    /// The model's tensor rows are the image's columns (robotics-rl-srl's transpose).
    pub transpose_hw: bool,
    /// The ONNX file's input is `N×H×W×C` (a layout Transpose follows it in the file).
    pub onnx_input_nhwc: bool,
}

/// The whole model.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// Shape of every value, indexed by [`ValueId`].
    pub values: Vec<Dims>,
    /// ONNX name of every value (for messages).
    pub value_names: Vec<String>,
    /// Layers in execution order (ONNX nodes are topologically sorted).
    pub layers: Vec<Layer>,
    /// The model's input tensor (after any layout transpose).
    pub input: ValueId,
    /// The logits (before a dropped trailing softmax).
    pub output: ValueId,
    /// Image ↔ tensor relation.
    pub layout: InputLayout,
    /// The ONNX graph ended in a Softmax that was dropped (the runtime always computes it).
    pub dropped_softmax: bool,
}

impl Graph {
    /// Layers reading `v`, plus one if `v` is the graph output.
    pub fn use_count(&self, v: ValueId) -> usize {
        self.layers.iter().filter(|l| l.inputs.contains(&v)).count() + usize::from(v == self.output)
    }

    /// Index of the layer writing `v`.
    pub fn producer(&self, v: ValueId) -> Option<usize> {
        self.layers.iter().position(|l| l.output == v)
    }

    /// Multiply-accumulates of one inference (convs and dense layers).
    pub fn macs(&self) -> u64 {
        self.layers
            .iter()
            .map(|l| match &l.kind {
                LayerKind::Conv { cout, cin, window, .. } => {
                    let Some(Dims::Map { h, w, .. }) = self.values.get(l.inputs[0]) else { return 0 };
                    let (oh, ow) = window.out_hw(*h, *w).unwrap_or((0, 0));
                    oh as u64 * ow as u64 * *cout as u64 * *cin as u64 * window.kernel[0] as u64 * window.kernel[1] as u64
                }
                LayerKind::Dense { out, .. } => self.values[l.inputs[0]].numel() * *out as u64,
                _ => 0,
            })
            .sum()
    }
}
