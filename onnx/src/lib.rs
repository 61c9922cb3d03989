//! # omnidrive-onnx
//!
//! Host-only model compiler: reads an ONNX graph (protobuf, decoded with prost from the
//! vendored `proto/onnx.proto`), checks that every op is one the runtime implements, folds
//! BatchNorm in `f64`, fuses Conv+bias+ReLU(+MaxPool), maps weights to the runtime's
//! channel-last layouts, plans the arena and writes the runtime's model blob with
//! `omnidrive_runtime::format::write::encode_blob`.
//!
//! ```text
//! omnidrive compile student.onnx -o student.odm     # compile_file + Compiled::blob
//! omnidrive inspect student.odm                     # inspect::describe
//! omnidrive verify  student.onnx --frames ref.npz   # verify (feature `tract`)
//! ```
//!
//! tract is only used behind the `tract` feature, for parity checks and the benchmark.
#![warn(missing_docs)]

pub mod arena;
pub mod compile;
pub mod emit;
pub mod error;
pub mod import;
pub mod inspect;
pub mod ir;
pub mod metadata;
mod ops;
pub mod passes;
pub mod proto;
pub mod ort;
pub mod reference;
pub mod run;
pub mod frames;
#[cfg(feature = "tract")]
pub mod tract_ref;
#[cfg(feature = "tract")]
pub mod verify;

pub use compile::{CompileOptions, Compiled, Report, compile_file, compile_onnx, rust_source};
pub use error::CompileError;
