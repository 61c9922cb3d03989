//! # omnidrive-runtime
//!
//! Loads a compiled model blob (`.odm`) from a byte slice without copying, runs the
//! CNN in a caller-provided arena and turns camera frames into actions. `#![no_std]`
//! and no `alloc`: the robot's control loop never touches the heap.
#![no_std]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod format;
mod model;

pub use format::LoadError;
pub use model::Model;
