//! Glue between an [`Env`] and the renderer: which marker a task shows, and the scene
//! of the current state.
use crate::env::Env;
use crate::render::{MarkerKind, Scene};
use crate::task::Task;

/// The marker of a task's object: TR red square, TC blue square, TE yellow T.
pub fn object_marker(task: Task) -> MarkerKind {
    match task {
        Task::Reach => MarkerKind::RedSquare,
        Task::Circle => MarkerKind::BlueSquare,
        Task::Escape(_) => MarkerKind::YellowT,
    }
}

/// The scene the camera sees now (reported robot pose, task object).
pub fn scene_of(env: &Env, object_scale: f64) -> Scene {
    let w = env.world();
    Scene {
        robot: w.reported.pos,
        robot_yaw: w.reported.yaw,
        object: w.object,
        object_yaw: w.object_yaw,
        object_kind: object_marker(env.config().task),
        object_scale,
    }
}
