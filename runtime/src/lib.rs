#![doc = include_str!("../README.md")]
//!
//! Modules: [`format`] (the blob: layout, loader, writer), [`preprocess`] (frame → input
//! tensor), the engine ([`Model::run`], [`Output`], [`RunError`]) and the kernels ([`Isa`]).
#![no_std]
#![warn(missing_docs)]

#[cfg(any(feature = "std", test))]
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
pub use preprocess::{Image, ImageError};
