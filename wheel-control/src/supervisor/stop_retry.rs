//! When to repeat a stop request to one node after a fault or e-stop latched.
//!
//! The first stop burst goes to every node at once. After that a node is asked again
//! only while it has not *shown* that it stopped: no heartbeat since the last request,
//! or its latest heartbeat is not IDLE. And not at a fixed rate: a node that takes half
//! a second per state change, asked every heartbeat period, would collect requests
//! faster than it works them off, and the next arming's `CLOSED_LOOP_CONTROL` request
//! would wait behind them until the arming timed out. So the interval starts at two
//! heartbeat periods (time to act and to report) and doubles up to a ceiling.

use crate::time::{Duration, Instant};

/// The repeat schedule of one node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StopRetry {
    requested_at: Option<Instant>,
    interval: Duration,
}

impl StopRetry {
    /// The first request went out at `now`; the next may follow `first` later.
    pub fn requested(&mut self, now: Instant, first: Duration) {
        self.requested_at = Some(now);
        self.interval = first;
    }

    /// Forgets the schedule (cleared, re-armed).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Whether the node must be asked again at `now`: it has not reported IDLE in a
    /// heartbeat received after the last request (`last_idle_heartbeat`: time of its
    /// latest heartbeat if that one said IDLE), and the interval has passed. When it is
    /// due, the caller sends and calls [`StopRetry::repeated`].
    pub fn due(&self, now: Instant, last_idle_heartbeat: Option<Instant>) -> bool {
        let Some(at) = self.requested_at else {
            return false;
        };
        let stopped = last_idle_heartbeat.is_some_and(|t| t > at);
        !stopped && now - at >= self.interval
    }

    /// A repeat went out at `now`: the interval doubles, up to `max`.
    pub fn repeated(&mut self, now: Instant, max: Duration) {
        self.requested_at = Some(now);
        self.interval = self.interval.saturating_mul(2).min(max);
    }

    /// When the last request went out.
    pub fn requested_at(&self) -> Option<Instant> {
        self.requested_at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(us: u64) -> Instant {
        Instant::from_micros(us)
    }
    fn ms(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }

    #[test]
    fn repeats_back_off_and_stop_once_idle_is_reported() {
        let mut r = StopRetry::default();
        assert!(!r.due(at(0), None), "nothing requested yet");
        r.requested(at(0), ms(200));
        assert!(!r.due(at(100_000), None));
        assert!(r.due(at(200_000), None), "no heartbeat at all: ask again");
        r.repeated(at(200_000), ms(1000));
        assert!(!r.due(at(500_000), None));
        assert!(r.due(at(600_000), None));
        r.repeated(at(600_000), ms(1000));
        r.repeated(at(1_400_000), ms(1000));
        assert!(!r.due(at(2_300_000), None), "capped at 1 s");
        assert!(r.due(at(2_400_000), None));
        // An IDLE heartbeat older than the last request says nothing; a newer one ends it.
        assert!(r.due(at(2_400_000), Some(at(1_000_000))));
        assert!(!r.due(at(2_400_000), Some(at(1_500_000))));
        r.reset();
        assert!(!r.due(at(9_000_000), None));
    }
}
