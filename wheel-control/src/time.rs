//! Time as types: an [`Instant`] on some clock and a [`Duration`] between two of them,
//! both whole microseconds, and the [`Clock`] that says what time it is.
//!
//! Why types rather than bare `u64` µs: the supervisor, the control loop and the
//! firmware's runner all take "now" from outside (time is injected, never read from a
//! global), and a bare integer let a duration be passed where a point in time was meant.
//! One µs resolution everywhere because that is what the bus carries (`Fw_Time_Sync`,
//! status timestamps) and what the firmware's clocks deliver.
//!
//! The epoch is the clock's own (firmware start for the monotonic clock, the simulator's
//! start in lockstep): instants from different clocks must not be compared.
//!
//! ```
//! use omnidrive_wheel_control::time::{Clock, Duration, Instant, ManualClock};
//!
//! let clock = ManualClock::new(Instant::from_millis(10));
//! let t0 = clock.now();
//! clock.advance(Duration::from_micros(2_500));
//! assert_eq!(clock.now() - t0, Duration::from_micros(2_500));
//! assert_eq!((t0 + Duration::from_millis(1)).total_micros(), 11_000);
//! // Earlier minus later saturates at zero rather than wrapping.
//! assert_eq!(t0.saturating_duration_since(clock.now()), Duration::ZERO);
//! ```

use core::cell::Cell;
use core::fmt;
use core::ops::{Add, AddAssign, Sub};

/// A point in time on one clock, µs since that clock's epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Instant {
    micros: u64,
}

/// A span of time, µs. Never negative: differences saturate (see
/// [`Instant::saturating_duration_since`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Duration {
    micros: u64,
}

impl Instant {
    /// The clock's epoch.
    pub const ZERO: Instant = Instant { micros: 0 };

    /// `micros` µs after the epoch.
    pub const fn from_micros(micros: u64) -> Self {
        Self { micros }
    }
    /// `millis` ms after the epoch.
    pub const fn from_millis(millis: u64) -> Self {
        Self {
            micros: millis * 1000,
        }
    }
    /// µs since the epoch (what goes on the bus).
    pub const fn total_micros(self) -> u64 {
        self.micros
    }
    /// `self − earlier`, or zero when `earlier` is later (a clock never runs backwards
    /// by design, but a caller's bookkeeping might).
    pub const fn saturating_duration_since(self, earlier: Instant) -> Duration {
        Duration {
            micros: self.micros.saturating_sub(earlier.micros),
        }
    }
    /// `self + d`, or `None` past the end of time (u64 µs, 584 942 years).
    pub const fn checked_add(self, d: Duration) -> Option<Instant> {
        match self.micros.checked_add(d.micros) {
            Some(micros) => Some(Instant { micros }),
            None => None,
        }
    }
    /// `self + d`, stopping at the end of time.
    pub const fn saturating_add(self, d: Duration) -> Instant {
        Instant {
            micros: self.micros.saturating_add(d.micros),
        }
    }
}

impl Duration {
    /// No time.
    pub const ZERO: Duration = Duration { micros: 0 };

    /// `micros` µs.
    pub const fn from_micros(micros: u64) -> Self {
        Self { micros }
    }
    /// `millis` ms.
    pub const fn from_millis(millis: u64) -> Self {
        Self {
            micros: millis * 1000,
        }
    }
    /// `secs` s.
    pub const fn from_secs(secs: u64) -> Self {
        Self {
            micros: secs * 1_000_000,
        }
    }
    /// Whole µs.
    pub const fn total_micros(self) -> u64 {
        self.micros
    }
    /// Seconds, for kinematics (which works in s).
    pub fn as_secs_f32(self) -> f32 {
        self.micros as f32 * 1e-6
    }
    /// `self × n`, stopping at the longest duration.
    pub const fn saturating_mul(self, n: u64) -> Duration {
        Duration {
            micros: self.micros.saturating_mul(n),
        }
    }
}

/// `later − earlier`, saturating at zero (see [`Instant::saturating_duration_since`]).
impl Sub for Instant {
    type Output = Duration;
    fn sub(self, earlier: Instant) -> Duration {
        self.saturating_duration_since(earlier)
    }
}

/// Saturates at the end of time rather than wrapping.
impl Add<Duration> for Instant {
    type Output = Instant;
    fn add(self, d: Duration) -> Instant {
        self.saturating_add(d)
    }
}

impl AddAssign<Duration> for Instant {
    fn add_assign(&mut self, d: Duration) {
        *self = *self + d;
    }
}

/// Saturates at the epoch.
impl Sub<Duration> for Instant {
    type Output = Instant;
    fn sub(self, d: Duration) -> Instant {
        Instant {
            micros: self.micros.saturating_sub(d.micros),
        }
    }
}

/// Saturates at the longest duration.
impl Add for Duration {
    type Output = Duration;
    fn add(self, o: Duration) -> Duration {
        Duration {
            micros: self.micros.saturating_add(o.micros),
        }
    }
}

/// Saturates at zero.
impl Sub for Duration {
    type Output = Duration;
    fn sub(self, o: Duration) -> Duration {
        Duration {
            micros: self.micros.saturating_sub(o.micros),
        }
    }
}

impl fmt::Display for Instant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} µs", self.micros)
    }
}

impl fmt::Display for Duration {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} µs", self.micros)
    }
}

/// Where "now" comes from: the robot's monotonic clock, the simulator's lockstep time,
/// or a test's [`ManualClock`]. Read through `&self` so that a loop can hand the same
/// clock to everything it calls in one iteration.
pub trait Clock {
    /// The current time on this clock.
    fn now(&self) -> Instant;
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> Instant {
        (**self).now()
    }
}

/// An `Instant` is a clock stopped at that instant: lockstep time within one tick (virtual
/// time does not move while the firmware works on it, so work timed on it takes 0 µs and
/// runs stay repeatable bit for bit), and tests.
impl Clock for Instant {
    fn now(&self) -> Instant {
        *self
    }
}

/// A clock that moves only when told to: tests, examples, and lockstep code whose time
/// comes from messages. `Cell` inside, so it can be shared by reference while the owner
/// advances it.
#[derive(Debug, Default)]
pub struct ManualClock {
    now: Cell<Instant>,
}

impl ManualClock {
    /// Starts at `t`.
    pub const fn new(t: Instant) -> Self {
        Self { now: Cell::new(t) }
    }
    /// Moves to `t` (any direction: a test may want to see a clock go backwards).
    pub fn set(&self, t: Instant) {
        self.now.set(t);
    }
    /// Moves forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.now.set(self.now.get() + d);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Instant {
        self.now.get()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn add_then_sub_round_trips(t in 0u64..u64::MAX / 2, d in 0u64..u64::MAX / 2) {
            let (t, d) = (Instant::from_micros(t), Duration::from_micros(d));
            prop_assert_eq!((t + d) - t, d);
            prop_assert_eq!((t + d) - d, t);
            prop_assert!(t + d >= t);
        }

        #[test]
        fn differences_never_wrap(a: u64, b: u64) {
            let (a, b) = (Instant::from_micros(a), Instant::from_micros(b));
            let d = a - b;
            prop_assert_eq!(d.total_micros(), a.total_micros().saturating_sub(b.total_micros()));
            prop_assert!(d == Duration::ZERO || a > b);
        }
    }

    #[test]
    fn ends_of_time_saturate() {
        let end = Instant::from_micros(u64::MAX);
        assert_eq!(end + Duration::from_secs(1), end);
        assert_eq!(end.checked_add(Duration::from_micros(1)), None);
        assert_eq!(Instant::ZERO - Duration::from_secs(1), Instant::ZERO);
        assert_eq!(Duration::from_millis(3).saturating_mul(u64::MAX).total_micros(), u64::MAX);
        assert_eq!(Duration::from_millis(1) - Duration::from_millis(2), Duration::ZERO);
    }

    #[test]
    fn manual_clock_moves_when_told() {
        let c = ManualClock::new(Instant::from_micros(5));
        let r: &dyn Clock = &c;
        assert_eq!(r.now(), Instant::from_micros(5));
        c.advance(Duration::from_micros(10));
        assert_eq!(r.now(), Instant::from_micros(15));
        c.set(Instant::from_micros(1));
        assert_eq!((&c).now(), Instant::from_micros(1));
        assert_eq!(Duration::from_millis(250).as_secs_f32(), 0.25);
        let stopped = Instant::from_micros(7);
        assert_eq!((&stopped as &dyn Clock).now(), stopped);
    }
}
