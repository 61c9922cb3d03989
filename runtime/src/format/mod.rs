//! The model blob (`.odm`): one definition of the byte layout, read here without copying
//! and written (behind the `std` feature) by [`write::encode_blob`].
//!
//! # Layout (format version 1)
//!
//! All integers are little-endian. Offsets are from the first byte of the blob.
//!
//! | bytes | field | meaning |
//! |---|---|---|
//! | `0..8` | magic | [`MAGIC`] = `b"OMNIDRV\x01"` |
//! | `8..10` | version | `u16`, [`FORMAT_VERSION`]; any other value is refused |
//! | `10..12` | reserved | `u16`, must be 0 |
//! | `12..16` | header_len | `u32`, bytes of the postcard header that starts at byte 32 |
//! | `16..20` | weights_offset | `u32`, multiple of [`WEIGHT_ALIGN`] (64), ≥ 32 + header_len |
//! | `20..24` | weights_len | `u32`, bytes of the weight section, multiple of 4 |
//! | `24..28` | total_len | `u32`, = weights_offset + weights_len = length of the blob |
//! | `28..32` | crc32 | CRC-32/ISO-HDLC over bytes `0..28` followed by `32..total_len` |
//! | `32..32+header_len` | header | [`Header`], serialised with postcard |
//! | `..weights_offset` | padding | zero bytes |
//! | `weights_offset..` | weights | raw `f32` little-endian, 64-byte aligned *within the blob* |
//!
//! The weight section is handed to the kernels as `&[f32]` without copying, so the blob's
//! *memory* must be at least 4-byte aligned ([`Aligned`] / [`include_model!`](crate::include_model)
//! give 64); a `Vec<u8>` from the system allocator always is.
//!
//! # Tensors
//!
//! Every tensor lives in the caller's arena (`&mut [f32]`) at an element offset the compiler
//! planned ([`TensorRef`]). Tensors are **channel-last**: element `(y, x, k)` of a tensor of
//! [`Shape`] `{h, w, c}` is at `offset + (y * w + x) * c + k`. A vector is `{h: 1, w: 1, c: n}`.
//! An ONNX `N×C×H×W` activation maps to `Shape { h: H, w: W, c: C }`.
//!
//! # Ops (see [`OpKind`] for each one's weight layout)
//!
//! Ops run in list order; each reads `input` (and `Add`'s `rhs`) and writes `output`.
//! Aliasing rules checked at load: convolution, pooling, dense and `Flatten{Chw}` need
//! `output` disjoint from `input`; element-wise ops (`Relu`, `Tanh`, `Clip`, `Softmax`,
//! `Flatten{Hwc}`) allow `output == input` exactly (in place) or disjoint; `Add` allows
//! `output` equal to `input` or `rhs`, or disjoint from both. A fused pool's scratch is
//! disjoint from both input and output.
//!
//! # How the compiler writes a blob
//!
//! 1. Map every ONNX activation `N×C×H×W` (N = 1) to a [`Shape`] `{h: H, w: W, c: C}`.
//! 2. Fill an [`InputSpec`] from the export's metadata. With robotics-rl-srl's transpose
//!    (`(N,H,W,C) → (N,C,W,H)`) set `transpose_hw = true`; then the *image* is
//!    `height × width` and the model's input tensor is `Shape { h: width, w: height, c: 3 }`
//!    (ONNX `H` axis = image columns). Without the transpose the tensor is
//!    `{h: height, w: width, c: 3}`.
//! 3. Fold BatchNorm into the conv weights and bias; convert the conv weights from ONNX's
//!    `[Cout][Cin][kh][kw]` to this format's `[kh][kw][Cin][Cout]` (HWIO).
//! 4. A `Flatten` of an `N×C×H×W` tensor feeding a `Gemm`: emit
//!    `Flatten { order: FlattenOrder::Chw }` (the runtime permutes the 1-D data into PyTorch's
//!    `C,H,W` order, so the Dense weights stay exactly as in ONNX), *or* permute the Dense
//!    weight columns from `c*H*W + y*W + x` to `(y*W + x)*C + c` and emit
//!    `FlattenOrder::Hwc` (a no-op in memory). Dense weights are `[out][in]` row-major
//!    (ONNX `Gemm` with `transB = 1` as is; `MatMul`'s `[in][out]` must be transposed).
//! 5. Append every weight tensor to one `Vec<f32>` at offsets you choose ([`WeightRef`]
//!    counts `f32` elements from the start of the weight section); plan the arena
//!    ([`TensorRef`] offsets in `f32` elements, `arena_len` = the high-water mark);
//!    drop a trailing `Softmax` and point `logits` at the scores before it (the runtime
//!    always returns both logits and softmax probabilities).
//! 6. Call [`write::encode_blob`]`(&header, &weights)`; it fills in `weights_crc32`, lays
//!    the bytes out as above, and re-loads the result with [`Model::load`](crate::Model::load)
//!    so an inconsistent header fails at compile time with the same [`LoadError`] the robot
//!    would report.
//!
//! ```
//! # #[cfg(feature = "std")] {
//! use omnidrive_runtime::format::*;
//! let input = TensorRef { offset: 0, shape: Shape { h: 2, w: 2, c: 3 } };
//! let flat = TensorRef { offset: 12, shape: Shape { h: 1, w: 1, c: 12 } };
//! let logits = TensorRef { offset: 24, shape: Shape { h: 1, w: 1, c: 2 } };
//! let mut header = Header::new("tiny", InputSpec::rgb(2, 2, Normalisation::Unit), input, logits);
//! header.ops.push(Op { kind: OpKind::Flatten { order: FlattenOrder::Chw }, input, output: flat }).unwrap();
//! header.ops.push(Op {
//!     kind: OpKind::Dense(Dense { weights: WeightRef { offset: 0, len: 24 },
//!                                 bias: Some(WeightRef { offset: 24, len: 2 }), relu: false }),
//!     input: flat, output: logits }).unwrap();
//! header.actions.push("left").unwrap();
//! header.actions.push("right").unwrap();
//! header.arena_len = 26;
//! header.macs = 24;
//! let blob = write::encode_blob(&header, &[0.5f32; 26]).unwrap();
//! let model = omnidrive_runtime::Model::load(&blob).unwrap();
//! assert_eq!(model.header().actions.len(), 2);
//! # }
//! ```

mod aligned;
mod error;
pub(crate) mod load;
mod types;
mod validate;
#[cfg(feature = "std")]
pub mod write;

pub use aligned::Aligned;
pub use error::{InvalidModel, LoadError};
pub use load::{Preamble, parse_preamble};
pub use types::*;
pub use validate::{conv_out_shape, pool_out_shape};

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"OMNIDRV\x01";
/// The only format version this runtime reads; bumped on any layout or header change.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes of the fixed preamble before the postcard header.
pub const PREAMBLE_LEN: usize = 32;
/// Alignment (within the blob) of the weight section.
pub const WEIGHT_ALIGN: usize = 64;
/// Most ops a graph may have.
pub const MAX_OPS: usize = 64;
/// Most actions (policy outputs) a model may have.
pub const MAX_ACTIONS: usize = 16;
/// Largest arena (in `f32` elements, 1 GiB) a blob may ask for.
pub const MAX_ARENA_LEN: u32 = 1 << 28;
/// Largest image side (pixels) an [`InputSpec`] may name.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// Largest kernel side, stride or padding a conv or pool may use.
pub const MAX_WINDOW: u32 = 64;

/// The CRC used for the blob and the weight checksum.
pub(crate) const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
