//! # omnidrive-runtime
//!
//! Loads a compiled model blob (`.odm`) from a byte slice without copying, runs the
//! CNN in a caller-provided arena and turns camera frames into actions. `#![no_std]`
//! and no `alloc`: the robot's control loop never touches the heap.
//!
//! ```
//! use omnidrive_runtime::{Frame, Model, include_model};
//!
//! // The bundled student, linked into the binary with the alignment the loader needs.
//! let model = Model::load(include_model!("../../models/student.odm"))?;
//! // On a microcontroller: a `static mut [f32; N]` with N ≥ required_arena_len().
//! let mut arena = [0.0f32; 40_000];
//! assert!(arena.len() >= model.required_arena_len());
//! let pixels = [128u8; 640 * 480 * 3];                 // one RGB8 camera frame
//! let out = model.infer(&Frame::rgb8(&pixels, 640, 480), &mut arena)?;
//! assert!(out.action < 4 && out.probabilities().iter().sum::<f32>() > 0.99);
//! let sampled = out.sample(0.5);                        // or the argmax, out.action
//! # assert!(sampled < 4);
//! # Ok::<(), Box<dyn core::error::Error>>(())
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
