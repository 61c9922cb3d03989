//! # omnidrive-sim
//!
//! The OmniRobot world of robotics-rl-srl re-built for hardware-in-the-loop tests:
//! tasks and rewards, a camera renderer, virtual ODrive motor controllers on a CAN
//! bus, oracle teachers and the dataset writer.
#![warn(missing_docs)]

pub mod arena;
pub mod dataset;
pub mod drive;
pub mod env;
pub mod env_scene;
pub mod error;
pub mod eval;
pub mod ground_truth;
pub mod hil;
pub mod image_env;
pub mod render;
pub mod npy_text;
pub mod perturb;
pub mod plot;
pub mod progress;
pub mod randomize;
pub mod rng;
pub mod runner;
pub mod task;
pub mod teacher;
pub mod world;

pub use arena::{Action, Point2};
pub use env::{Env, EnvConfig, StepResult};
pub use error::{SimError, SimResult};
pub use task::{EscapeVariant, Task};
pub use world::{NoiseConfig, Pose, World};
pub use render::{Image, Look, MarkerKind, RenderConfig, Renderer, Scene};
