//! The seam between the control loop and whatever chooses actions: a compiled model
//! run by this crate's engine on the robot, or a scripted/oracle policy in tests and
//! HIL scenarios.

use omnidrive_wheel_control::motion::N_DISCRETE_ACTIONS;

/// One camera frame as the loop receives it: RGB8, row-major, no padding.
#[derive(Debug, Clone, Copy)]
pub struct CameraFrame<'a> {
    /// `width * height * 3` bytes.
    pub rgb: &'a [u8],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Producer's frame counter.
    pub sequence: u64,
    /// Capture time, µs.
    pub timestamp_us: u64,
}

impl CameraFrame<'_> {
    /// Whether `rgb` holds exactly `width * height * 3` bytes.
    pub fn is_consistent(&self) -> bool {
        (self.width as usize)
            .checked_mul(self.height as usize)
            .and_then(|n| n.checked_mul(3))
            .is_some_and(|n| n == self.rgb.len())
    }
}

/// What the policy chose for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// robotics-rl-srl action index (0 +x, 1 −x, 2 +y, 3 −y, 4 stop).
    pub action: u8,
    /// Probabilities of actions 0..=3 (softmax of the logits), for telemetry.
    pub probs: [f32; N_DISCRETE_ACTIONS],
    /// Time the decision took, µs (0 where the policy cannot measure it).
    pub inference_us: u32,
}

/// Chooses an action from a camera frame. Implementations must not allocate.
pub trait Policy {
    /// Why no decision could be made (frame does not fit the model, ...).
    type Error: core::fmt::Debug + Copy;
    /// Runs the policy on `frame`.
    fn decide(&mut self, frame: &CameraFrame<'_>) -> Result<Decision, Self::Error>;
}

impl<P: Policy + ?Sized> Policy for &mut P {
    type Error = P::Error;
    fn decide(&mut self, frame: &CameraFrame<'_>) -> Result<Decision, Self::Error> {
        (**self).decide(frame)
    }
}
