//! What one inference returns: logits, probabilities and the chosen action.

use crate::format::MAX_ACTIONS;

/// A source of uniform random numbers in `[0, 1)` for sampling actions (inject your RNG;
/// the runtime owns none, so runs stay reproducible).
pub trait UniformSource {
    /// Next draw in `[0, 1)`.
    fn next_unit(&mut self) -> f32;
}

/// The policy's decision for one frame. `Copy`, no borrow of the arena.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    logits: [f32; MAX_ACTIONS],
    probabilities: [f32; MAX_ACTIONS],
    len: usize,
    /// Index of the largest logit (first one on ties).
    pub action: usize,
}

impl Output {
    /// From finite logits (the caller checked finiteness and `1..=MAX_ACTIONS` length).
    pub(crate) fn from_logits(l: &[f32]) -> Self {
        let len = l.len().min(MAX_ACTIONS);
        let mut logits = [0.0; MAX_ACTIONS];
        logits[..len].copy_from_slice(&l[..len]);
        let mut probabilities = logits;
        crate::kernels::dense::softmax_in_place(&mut probabilities[..len]);
        let mut action = 0;
        for i in 1..len {
            if logits[i] > logits[action] {
                action = i;
            }
        }
        Output {
            logits,
            probabilities,
            len,
            action,
        }
    }

    /// Pre-softmax scores, one per action.
    pub fn logits(&self) -> &[f32] {
        &self.logits[..self.len]
    }

    /// Softmax of the logits (sums to 1).
    pub fn probabilities(&self) -> &[f32] {
        &self.probabilities[..self.len]
    }

    /// Samples an action from the probabilities with one uniform draw `u` in `[0, 1)`
    /// (values outside are clamped): inverse CDF, so the same `u` gives the same action.
    pub fn sample(&self, u: f32) -> usize {
        let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
        let mut cum = 0.0;
        let mut last_nonzero = self.action;
        for (i, &p) in self.probabilities().iter().enumerate() {
            cum += p;
            if p > 0.0 {
                last_nonzero = i;
                if u < cum {
                    return i;
                }
            }
        }
        last_nonzero
    }

    /// [`Output::sample`] with a draw from `rng`.
    pub fn sample_with(&self, rng: &mut impl UniformSource) -> usize {
        self.sample(rng.next_unit())
    }
}
