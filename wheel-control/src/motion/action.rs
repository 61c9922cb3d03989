//! What the policy (or the operator) asks for: robotics-rl-srl's actions and our commands.
//!
//! robotics-rl-srl (`omnirobot_manager_base.py`) moves the robot in the *ground* frame with the
//! robot "always facing North" (yaw 0, body front = ground +x): action 0 = forward = +x,
//! 1 = backward = −x, 2 = left = +y, 3 = right = −y, each by `STEP_DISTANCE` = 0.1 m;
//! 4 = STOP exists but is never sampled. The continuous variant moves by `(dx, dy)` with each
//! component in [−0.1, 0.1] m.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::kinematics::{BodyVelocity, GroundVelocity};

/// One discrete action moves the robot this far in the ground frame, m (`STEP_DISTANCE`).
pub const STEP_DISTANCE: f32 = 0.1;
/// Largest |dx| or |dy| of a continuous action, m (`ACTION_POSITIVE_HIGH`).
pub const MAX_CONTINUOUS_STEP: f32 = 0.1;
/// robotics-rl-srl's policy rate, Hz (`RL_CONTROL_FREQ`).
pub const RL_CONTROL_FREQ_HZ: f32 = 20.0;
/// Number of actions a policy samples from (STOP is not one of them).
pub const N_DISCRETE_ACTIONS: usize = 4;

/// robotics-rl-srl's discrete actions, with their original indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum DiscreteAction {
    /// 0, "forward": +x in the ground frame.
    PlusX = 0,
    /// 1, "backward": −x in the ground frame.
    MinusX = 1,
    /// 2, "left": +y in the ground frame.
    PlusY = 2,
    /// 3, "right": −y in the ground frame.
    MinusY = 3,
    /// 4, STOP: stay where you are.
    Stop = 4,
}

impl DiscreteAction {
    /// All five, in index order.
    pub const ALL: [Self; 5] = [
        Self::PlusX,
        Self::MinusX,
        Self::PlusY,
        Self::MinusY,
        Self::Stop,
    ];

    /// From the policy's action index (0..=4).
    pub fn from_index(index: u8) -> Result<Self, UnknownAction> {
        Self::ALL
            .get(usize::from(index))
            .copied()
            .ok_or(UnknownAction(index))
    }
    /// The robotics-rl-srl index.
    pub fn index(self) -> u8 {
        self as u8
    }
    /// Unit direction in the ground frame (`(0, 0)` for STOP).
    pub fn ground_direction(self) -> (f32, f32) {
        match self {
            Self::PlusX => (1.0, 0.0),
            Self::MinusX => (-1.0, 0.0),
            Self::PlusY => (0.0, 1.0),
            Self::MinusY => (0.0, -1.0),
            Self::Stop => (0.0, 0.0),
        }
    }
    /// The ground-frame displacement of one step, m.
    pub fn ground_displacement(self) -> (f32, f32) {
        let (x, y) = self.ground_direction();
        (x * STEP_DISTANCE, y * STEP_DISTANCE)
    }
    /// Velocity-mode equivalent: drive in this action's ground direction at `speed` m/s.
    pub fn ground_velocity(self, speed: f32) -> GroundVelocity {
        let (x, y) = self.ground_direction();
        GroundVelocity::new(x * speed, y * speed, 0.0)
    }
}

impl TryFrom<u8> for DiscreteAction {
    type Error = UnknownAction;
    fn try_from(index: u8) -> Result<Self, UnknownAction> {
        Self::from_index(index)
    }
}

/// An action index outside 0..=4.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownAction(pub u8);

impl fmt::Display for UnknownAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "action index {} is unknown: robotics-rl-srl actions are 0 (+x), 1 (-x), 2 (+y), \
             3 (-y) and 4 (stop)",
            self.0
        )
    }
}

#[cfg(feature = "std")]
impl std::error::Error for UnknownAction {}

/// A command for the [`crate::motion::MotionController`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum MotionCommand {
    /// Step mode: move one `STEP_DISTANCE` in the action's ground direction (STOP = hold the
    /// current step target, reported done once settled).
    Step(DiscreteAction),
    /// Step mode, continuous variant: move by `(dx, dy)` m in the ground frame,
    /// each component in [−[`MAX_CONTINUOUS_STEP`], +[`MAX_CONTINUOUS_STEP`]].
    StepBy {
        /// Ground x displacement, m.
        dx: f32,
        /// Ground y displacement, m.
        dy: f32,
    },
    /// Velocity mode, ground frame (rotated into the body frame every tick by the yaw). With
    /// `omega == 0` and `hold_heading` the controller holds `heading_rad` (north) itself.
    VelocityGround(GroundVelocity),
    /// Velocity mode, body frame (teleop "drive forward", no heading hold).
    VelocityBody(BodyVelocity),
    /// Ramp down to zero and stay idle.
    Stop,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_and_directions() {
        for (i, a) in DiscreteAction::ALL.iter().enumerate() {
            assert_eq!(DiscreteAction::from_index(i as u8), Ok(*a));
            assert_eq!(a.index(), i as u8);
        }
        assert_eq!(DiscreteAction::from_index(5), Err(UnknownAction(5)));
        assert_eq!(DiscreteAction::try_from(255u8), Err(UnknownAction(255)));
        assert_eq!(DiscreteAction::PlusX.ground_displacement(), (0.1, 0.0));
        assert_eq!(DiscreteAction::MinusX.ground_displacement(), (-0.1, 0.0));
        assert_eq!(DiscreteAction::PlusY.ground_displacement(), (0.0, 0.1));
        assert_eq!(DiscreteAction::MinusY.ground_displacement(), (0.0, -0.1));
        assert_eq!(DiscreteAction::Stop.ground_displacement(), (0.0, 0.0));
        assert_eq!(
            DiscreteAction::PlusY.ground_velocity(0.25),
            GroundVelocity::new(0.0, 0.25, 0.0)
        );
    }
}
