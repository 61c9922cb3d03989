//! The seam between the control loop and whatever chooses actions: a compiled model
//! run by this crate's engine on the robot, or a scripted/oracle policy in tests and
//! HIL scenarios.

use omnidrive_wheel_control::motion::N_DISCRETE_ACTIONS;
use omnidrive_wheel_control::time::Clock;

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
    /// Time the decision took on the clock it was given, µs (0 on a stopped clock:
    /// lockstep, tests).
    pub inference_us: u32,
}

/// Chooses an action from a camera frame. Implementations must not allocate.
pub trait Policy {
    /// Why no decision could be made (frame does not fit the model, ...).
    type Error: core::fmt::Debug + Copy;
    /// Runs the policy on `frame`, timing itself on `clock` (the control loop's: the
    /// monotonic clock on the robot, a stopped one in lockstep, so that a decision's
    /// time is never the one non-deterministic byte of a replayed run).
    fn decide(&mut self, clock: &dyn Clock, frame: &CameraFrame<'_>) -> Result<Decision, Self::Error>;
}

impl<P: Policy + ?Sized> Policy for &mut P {
    type Error = P::Error;
    fn decide(&mut self, clock: &dyn Clock, frame: &CameraFrame<'_>) -> Result<Decision, Self::Error> {
        (**self).decide(clock, frame)
    }
}

/// Runs `model` on `frame` in `arena` (preprocessing as the blob says, then the graph)
/// and turns its output into a [`Decision`] (argmax action, probabilities of actions
/// 0..=3, `inference_us` measured on `clock`). The one mapping from engine output to
/// decision, shared by [`ArenaPolicy`] and the firmware's policy.
pub fn model_decision(
    model: &crate::Model<'_>,
    arena: &mut [f32],
    clock: &dyn Clock,
    frame: &CameraFrame<'_>,
) -> Result<Decision, crate::RunError> {
    let t0 = clock.now();
    let f = crate::Image::rgb8(frame.rgb, frame.width as usize, frame.height as usize);
    let out = model.infer(&f, arena)?;
    let mut probs = [0.0f32; N_DISCRETE_ACTIONS];
    for (p, q) in probs.iter_mut().zip(out.probabilities()) {
        *p = *q;
    }
    Ok(Decision {
        action: out.action.min(u8::MAX as usize) as u8,
        probs,
        inference_us: (clock.now() - t0).total_micros().min(u32::MAX as u64) as u32,
    })
}

/// A loaded model and a caller-owned arena as a [`Policy`] (no_std, no allocation): what
/// a microcontroller build or an in-process simulator hands to the control loop.
#[derive(Debug)]
pub struct ArenaPolicy<'m, 'a> {
    model: crate::Model<'m>,
    arena: &'a mut [f32],
}

impl<'m, 'a> ArenaPolicy<'m, 'a> {
    /// Refuses an arena smaller than [`crate::Model::required_arena_len`].
    pub fn new(model: crate::Model<'m>, arena: &'a mut [f32]) -> Result<Self, crate::RunError> {
        let needed = model.required_arena_len();
        if arena.len() < needed {
            return Err(crate::RunError::ArenaTooSmall {
                needed,
                got: arena.len(),
            });
        }
        Ok(Self { model, arena })
    }
    /// The model.
    pub fn model(&self) -> &crate::Model<'m> {
        &self.model
    }
}

impl Policy for ArenaPolicy<'_, '_> {
    type Error = crate::RunError;
    fn decide(&mut self, clock: &dyn Clock, frame: &CameraFrame<'_>) -> Result<Decision, crate::RunError> {
        model_decision(&self.model, self.arena, clock, frame)
    }
}
