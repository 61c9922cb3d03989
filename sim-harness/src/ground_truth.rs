//! The ground-truth state a pluggable task teacher sees (one `float32` tensor of shape
//! `[1, 6]`) and the Python env's `state` observation: layout `omnidrive-state-v1`, also
//! documented in `docs/pipeline/teachers.md`. One definition, so a policy trained on the
//! Python env's state plugs into `--teacher onnx:` unchanged.
//!
//! | index | name       | value                                                  |
//! |-------|------------|--------------------------------------------------------|
//! | 0     | `robot_x`  | robot x (m), as the simulator reports it (noisy)       |
//! | 1     | `robot_y`  | robot y (m), reported                                  |
//! | 2     | `object_x` | task object x (m): TR target, TC centre (0, 0), TE chaser |
//! | 3     | `object_y` | task object y (m)                                      |
//! | 4     | `rel_x`    | `robot_x − object_x`                                   |
//! | 5     | `rel_y`    | `robot_y − object_y`                                   |
//!
//! Why this layout: robotics-rl-srl's OmniRobot env gives an RL agent on ground truth
//! `getGroundTruth() − getTargetPos()` (`RELATIVE_POS = True`: robot − target, 2 floats),
//! and the dataset saver stores the robot position (`ground_truth_states`) and the target
//! (`target_positions`). The relative pair alone cannot see the walls (TR's bump penalty,
//! TE's corners), so the absolute positions come first and robotics-rl-srl's relative pair
//! last: a policy trained on robotics-rl-srl's 2-float state plugs in through a fixed
//! selection layer reading indices 4..6 (`omnidrive.teacher.RelativeStateAdapter`).
//!
//! The robot position is the *reported* one (what robotics-rl-srl's simulator sends, with
//! its non-accumulating noise), exactly what the oracle teachers and the datasets'
//! `ground_truth_states` use, so a teacher fitted on a dataset sees the same numbers in
//! closed loop. Datasets store the per-step object as `object_positions`.
use crate::arena::Point2;
use crate::env::Env;

/// Name of the layout, stored as ONNX metadata `omnidrive.state_layout`.
pub const STATE_LAYOUT: &str = "omnidrive-state-v1";

/// Number of floats in the state (the ONNX input is `[1, STATE_LEN]`).
pub const STATE_LEN: usize = 6;

/// Names of the state's entries, in order (stored as `omnidrive.state_fields`).
pub const STATE_FIELDS: [&str; STATE_LEN] = [
    "robot_x", "robot_y", "object_x", "object_y", "rel_x", "rel_y",
];

/// One ground-truth state in layout [`STATE_LAYOUT`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthState(pub [f32; STATE_LEN]);

impl GroundTruthState {
    /// The state for a robot at `robot` and the task object at `object` (metres).
    pub fn new(robot: Point2, object: Point2) -> GroundTruthState {
        GroundTruthState([
            robot.x as f32,
            robot.y as f32,
            object.x as f32,
            object.y as f32,
            (robot.x - object.x) as f32,
            (robot.y - object.y) as f32,
        ])
    }

    /// The current state of an episode: reported robot position and the task object.
    pub fn of_env(env: &Env) -> GroundTruthState {
        let w = env.world();
        GroundTruthState::new(w.reported.pos, w.object)
    }

    /// The floats in layout order.
    pub fn values(&self) -> &[f32; STATE_LEN] {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvConfig, Task};

    #[test]
    fn layout_is_robot_object_then_robot_minus_object() {
        let s = GroundTruthState::new(Point2::new(0.5, -0.25), Point2::new(-0.125, 0.75));
        assert_eq!(s.values(), &[0.5, -0.25, -0.125, 0.75, 0.625, -1.0]);
        assert_eq!(STATE_FIELDS.len(), STATE_LEN);
    }

    #[test]
    fn of_env_reads_the_reported_robot_and_the_moving_chaser() {
        let cfg = EnvConfig::new(Task::PAPER[2]);
        let mut env = Env::with_positions(cfg, 4, Point2::new(0.3, 0.2), Point2::new(-0.4, 0.1))
            .expect("env");
        let s0 = GroundTruthState::of_env(&env);
        let w = env.world();
        assert_eq!(s0.values()[0], w.reported.pos.x as f32);
        assert_eq!(s0.values()[1], w.reported.pos.y as f32);
        // reported = commanded + noise of σ = 1 cm: within 5 cm of where the robot was put
        assert!((s0.values()[0] - 0.3).abs() < 0.05 && (s0.values()[1] - 0.2).abs() < 0.05);
        assert_eq!(&s0.values()[2..4], &[-0.4, 0.1]);
        env.step(crate::Action::ALL[0]).expect("step");
        let s1 = GroundTruthState::of_env(&env);
        // the chaser took one 0.05 m axis step toward the robot (x is the larger gap)
        assert!((s1.values()[2] - (-0.35)).abs() < 1e-6, "{:?}", s1);
        assert!((s1.values()[4] - (s1.values()[0] - s1.values()[2])).abs() < 1e-6);
        assert!((s1.values()[5] - (s1.values()[1] - s1.values()[3])).abs() < 1e-6);
    }

    #[test]
    fn circling_object_is_the_centre_marker() {
        let env = Env::new(EnvConfig::new(Task::Circle), 9).expect("env");
        let s = GroundTruthState::of_env(&env);
        assert_eq!(&s.values()[2..4], &[0.0, 0.0]);
        assert_eq!(&s.values()[4..6], &s.values()[0..2]);
    }
}
