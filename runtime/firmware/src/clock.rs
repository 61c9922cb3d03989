//! Where the loop's time comes from.
//!
//! * **Monotonic** (robot, real-time soak): `CLOCK_MONOTONIC` via [`std::time::Instant`],
//!   in µs since the firmware started. Never jumps, never goes backwards.
//! * **Lockstep** (HIL tests, evaluation, replay): the simulator owns virtual time and
//!   sends a `Fw_Time_Sync` frame each control tick; the firmware ticks exactly once per
//!   sync frame at the time it carries, so runs are deterministic and repeatable bit for
//!   bit whatever the host load. [`LockstepClock`] checks every sync against a
//!   [`LockstepGuard`]: time must move forward, by at most `max_sync_step`, and not stand
//!   still for `max_stalled_syncs` syncs; the main loop feeds it and also watches the
//!   wall-clock gap between syncs (`sync_timeout`), because a lockstep firmware whose
//!   simulator stopped would otherwise never tick again.

use std::time::Instant;

use omnidrive_wheel_control::time::{self, Clock};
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

impl Clock for MonotonicClock {
    fn now(&self) -> time::Instant {
        time::Instant::from_micros(self.now_us())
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

/// What a lockstep firmware accepts from its sync source (`[clock]` in the config).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LockstepGuard {
    /// Longest wall-clock gap between syncs before Fault(SyncLost), µs (`None`: never).
    pub sync_timeout_us: Option<u64>,
    /// Largest forward step of one sync, µs of virtual time.
    pub max_step_us: u64,
    /// Syncs in a row with the same time that are Fault(SyncStalled).
    pub max_stalled_syncs: u32,
}

impl Default for LockstepGuard {
    /// The config's defaults: 500 ms, 1 s, 3.
    fn default() -> Self {
        Self {
            sync_timeout_us: Some(500_000),
            max_step_us: 1_000_000,
            max_stalled_syncs: 3,
        }
    }
}

impl LockstepGuard {
    /// From `[clock]`.
    pub fn from_config(c: &crate::config::ClockConfig) -> Self {
        Self {
            sync_timeout_us: (c.sync_timeout_ms > 0).then(|| u64::from(c.sync_timeout_ms) * 1000),
            max_step_us: u64::from(c.max_sync_step_ms) * 1000,
            max_stalled_syncs: c.max_stalled_syncs.max(1),
        }
    }
}

/// Why a sync was not taken as the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SyncRefused {
    /// Older than the last sync: ignored (a restarted simulator, two on one bus).
    #[error(transparent)]
    Backwards(#[from] TimeWentBackwards),
    /// Too far ahead: a fault (timeouts would all expire at once, or never be checked).
    #[error("lockstep time jumped from {from_us} µs to {to_us} µs, more than clock.max_sync_step_ms")]
    Jump {
        /// Last accepted time.
        from_us: u64,
        /// Time received.
        to_us: u64,
    },
    /// The same time too many syncs in a row: a fault (nothing would ever time out).
    #[error("{repeats} lockstep syncs in a row at {at_us} µs: virtual time is not advancing")]
    Stalled {
        /// The repeated time.
        at_us: u64,
        /// Syncs that carried it.
        repeats: u32,
    },
}

/// Virtual time taken from the simulator's sync frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct LockstepClock {
    now_us: Option<u64>,
    ticks: u64,
    same: u32,
}

impl LockstepClock {
    /// Takes a sync at `t_us` if `guard` allows it. A sync at the time of the last one
    /// ticks again at that time (dt = 0) until `max_stalled_syncs` of them came in a row.
    pub fn sync(&mut self, t_us: u64, guard: &LockstepGuard) -> Result<u64, SyncRefused> {
        if let Some(prev) = self.now_us {
            if t_us < prev {
                return Err(TimeWentBackwards {
                    previous_us: prev,
                    got_us: t_us,
                }
                .into());
            }
            if t_us - prev > guard.max_step_us {
                return Err(SyncRefused::Jump {
                    from_us: prev,
                    to_us: t_us,
                });
            }
            if t_us == prev {
                self.same += 1;
                if self.same >= guard.max_stalled_syncs {
                    return Err(SyncRefused::Stalled {
                        at_us: t_us,
                        repeats: self.same,
                    });
                }
            } else {
                self.same = 1;
            }
        } else {
            self.same = 1;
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
        let g = LockstepGuard::default();
        let mut c = LockstepClock::default();
        assert_eq!(c.now_us(), 0);
        assert_eq!(c.sync(10_000, &g), Ok(10_000));
        assert_eq!(c.sync(10_000, &g), Ok(10_000));
        assert_eq!(
            c.sync(9_999, &g),
            Err(SyncRefused::Backwards(TimeWentBackwards {
                previous_us: 10_000,
                got_us: 9_999
            }))
        );
        assert_eq!(c.now_us(), 10_000);
        assert_eq!(c.ticks(), 2);
    }

    #[test]
    fn jumps_and_stalls_are_refused() {
        let g = LockstepGuard::default();
        let mut c = LockstepClock::default();
        // The first sync may carry any time (the simulator's clock need not start at 0).
        assert_eq!(c.sync(5_000_000_000, &g), Ok(5_000_000_000));
        assert_eq!(
            c.sync(5_001_000_001, &g),
            Err(SyncRefused::Jump {
                from_us: 5_000_000_000,
                to_us: 5_001_000_001
            })
        );
        assert_eq!(c.sync(5_001_000_000, &g), Ok(5_001_000_000), "exactly the bound is fine");
        assert_eq!(c.sync(5_001_000_000, &g), Ok(5_001_000_000));
        assert_eq!(
            c.sync(5_001_000_000, &g),
            Err(SyncRefused::Stalled {
                at_us: 5_001_000_000,
                repeats: 3
            })
        );
        assert_eq!(c.sync(5_001_010_000, &g), Ok(5_001_010_000), "advancing again resets the count");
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
