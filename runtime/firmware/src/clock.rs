//! Where the loop's time comes from.
//!
//! * **Monotonic** (robot, real-time soak): `CLOCK_MONOTONIC` via [`std::time::Instant`],
//!   in µs since the firmware started. Never jumps, never goes backwards.
//! * **Lockstep** (HIL tests, evaluation, replay): the simulator owns virtual time and
//!   sends a `Fw_Time_Sync` frame each control tick; the firmware ticks exactly once per
//!   sync frame at the time it carries, so runs are deterministic and repeatable bit for
//!   bit whatever the host load. [`LockstepClock`] only checks that virtual time moves
//!   forward; the main loop feeds it.

use std::time::Instant;

use thiserror::Error;

/// Time since start-up on the monotonic clock, µs.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    start: Instant,
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl MonotonicClock {
    /// Starts counting now.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
        }
    }
    /// µs since [`MonotonicClock::new`].
    pub fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
}

/// A sync frame that would move virtual time backwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error(
    "lockstep time went backwards from {previous_us} µs to {got_us} µs: the simulator restarted or two simulators share the bus"
)]
pub struct TimeWentBackwards {
    /// Last accepted time.
    pub previous_us: u64,
    /// Time received.
    pub got_us: u64,
}

/// Virtual time taken from the simulator's sync frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct LockstepClock {
    now_us: Option<u64>,
    ticks: u64,
}

impl LockstepClock {
    /// Accepts a sync at `t_us`; refuses one older than the last (equal is allowed: a
    /// repeated sync ticks again at the same time, dt = 0).
    pub fn sync(&mut self, t_us: u64) -> Result<u64, TimeWentBackwards> {
        if let Some(prev) = self.now_us
            && t_us < prev
        {
            return Err(TimeWentBackwards {
                previous_us: prev,
                got_us: t_us,
            });
        }
        self.now_us = Some(t_us);
        self.ticks += 1;
        Ok(t_us)
    }
    /// The last synced time (0 before the first sync).
    pub fn now_us(&self) -> u64 {
        self.now_us.unwrap_or(0)
    }
    /// Sync frames accepted.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_moves_forward_only() {
        let mut c = LockstepClock::default();
        assert_eq!(c.now_us(), 0);
        assert_eq!(c.sync(10_000), Ok(10_000));
        assert_eq!(c.sync(10_000), Ok(10_000));
        assert_eq!(
            c.sync(9_999),
            Err(TimeWentBackwards {
                previous_us: 10_000,
                got_us: 9_999
            })
        );
        assert_eq!(c.now_us(), 10_000);
        assert_eq!(c.ticks(), 2);
    }

    #[test]
    fn monotonic_is_monotonic() {
        let c = MonotonicClock::new();
        let a = c.now_us();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = c.now_us();
        assert!(b >= a + 2_000, "{a} {b}");
    }
}
