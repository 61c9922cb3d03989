//! The ceiling-camera renderer and its parts.
pub mod camera;
pub mod effects;
pub mod lab;
pub mod look;
pub mod raster;
pub mod renderer;

pub use camera::Camera;
pub use look::{Look, MarkerKind};
pub use effects::{CameraJitter, ImageEffects};
pub use renderer::{Distractor, DistractorShape, Image, Paint, RenderConfig, Renderer, Scene};
