//! Why a model could not be compiled. Every message names the ONNX node (or tensor) at fault
//! and says what to do, so a researcher can fix the export rather than read compiler code.

use omnidrive_runtime::format::write::EncodeError;

/// Everything that can go wrong between an ONNX file and a model blob.
#[derive(Debug, thiserror::Error)]
pub enum CompileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File that failed.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bytes are not an ONNX `ModelProto`.
    #[error("not an ONNX model (protobuf decode failed: {0}); export it with `python -m omnidrive.export`")]
    Decode(#[from] prost::DecodeError),
    /// The model has no graph, or the graph has no nodes.
    #[error("the ONNX model has no graph or an empty graph")]
    EmptyGraph,
    /// The graph does not have exactly one image input and one output.
    #[error("the graph must have exactly one (non-initializer) input and one output, found {inputs} inputs and {outputs} outputs")]
    InputOutputCount {
        /// Real inputs found.
        inputs: usize,
        /// Outputs found.
        outputs: usize,
    },
    /// An op the runtime does not implement.
    #[error("node '{node}': op '{op}' is not supported (supported: Conv, BatchNormalization, Relu, MaxPool, AveragePool, GlobalAveragePool, Gemm, MatMul+Add, Flatten, Reshape, Softmax, Add, Tanh, Clip, and Transpose of the input only)")]
    UnsupportedOp {
        /// ONNX node name (or `#index` if unnamed).
        node: String,
        /// ONNX op type.
        op: String,
    },
    /// A supported op used in a way the runtime does not implement (attribute, constant input).
    #[error("node '{node}' ({op}): {why}")]
    Unsupported {
        /// ONNX node name.
        node: String,
        /// ONNX op type.
        op: String,
        /// What exactly is not supported.
        why: String,
    },
    /// A node's input shape does not fit the op.
    #[error("node '{node}' ({op}): wrong shape: {why}")]
    Shape {
        /// ONNX node name.
        node: String,
        /// ONNX op type.
        op: String,
        /// What was expected and found.
        why: String,
    },
    /// A node reads a value that no earlier node, input or initializer defines.
    #[error("node '{node}' reads '{value}', which is not defined before it (graph not topologically sorted or truncated)")]
    UndefinedValue {
        /// ONNX node name.
        node: String,
        /// Missing value name.
        value: String,
    },
    /// An initializer or constant that cannot be decoded.
    #[error("tensor '{name}': {why}")]
    BadTensor {
        /// Tensor name.
        name: String,
        /// What is wrong with it.
        why: String,
    },
    /// The graph input is not a fixed-size image tensor.
    #[error("graph input '{name}': {why}")]
    BadInput {
        /// Input name.
        name: String,
        /// What is wrong.
        why: String,
    },
    /// Required metadata missing and not given on the command line.
    #[error("{0}")]
    Metadata(String),
    /// A limit of the blob format (ops, actions, arena, window sizes) is exceeded.
    #[error("model exceeds a limit of the blob format: {0}")]
    Limit(String),
    /// The runtime's blob writer refused the result (a compiler bug: please report it).
    #[error("the blob writer refused the compiled model: {0}")]
    Encode(EncodeError),
}

impl From<EncodeError> for CompileError {
    fn from(e: EncodeError) -> Self {
        CompileError::Encode(e)
    }
}

/// Result alias for the compiler.
pub type Result<T> = std::result::Result<T, CompileError>;
