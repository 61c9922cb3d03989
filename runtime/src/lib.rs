//! # omnidrive-runtime
//!
//! Loads a compiled model blob (`.odm`) from a byte slice without copying, runs the
//! CNN in a caller-provided arena and turns camera frames into actions. `#![no_std]`
//! and no `alloc`: the robot's control loop never touches the heap.
//!
//! ```ignore
//! let model = Model::load(include_model!("student.odm"))?;
//! static mut ARENA: [f32; N] = [0.0; N];          // N >= model.required_arena_len()
//! let out = model.infer(&Frame::rgb8(&pixels, 640, 480), arena)?;
//! let action = out.action;                          // or out.sample(uniform_draw)
//! ```
//!
//! Modules: [`format`] (the blob: layout, loader, writer), [`preprocess`] (frame → input
//! tensor), the engine ([`Model::run`], [`Output`], [`RunError`]) and the kernels ([`Isa`]).
#![no_std]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod control;
mod engine;
pub mod format;
mod kernels;
mod model;
#[cfg(feature = "std")]
pub mod bench;
pub mod preprocess;

pub use engine::{Output, RunError, UniformSource};
pub use format::LoadError;
pub use kernels::Isa;
pub use model::Model;
pub use preprocess::{Frame, FrameError};
