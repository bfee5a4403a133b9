//! The time source of everything that looks at the wall clock (the loop's real-time pacing,
//! the pilot's measured stage durations, the recorder's wall-clock flush), passed in by the
//! caller so tests drive time without sleeping.
//!
//! Flight time is never read from a clock: it comes from the frames (capture and arrival
//! stamps) and the modelled compute time, which is what makes virtual flights reproducible.

use std::fmt;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A monotonic time source.
pub trait Clock: Send + Sync + fmt::Debug {
    /// Time since the clock's origin.
    fn now(&self) -> Duration;
    /// Waits for `duration` (a [`ManualClock`] advances by it instead).
    fn sleep(&self, duration: Duration);
}

/// The wall clock: [`Instant`] and [`std::thread::sleep`].
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    origin: Instant,
}

impl WallClock {
    /// A wall clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep(&self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

/// A clock that moves only when told: [`ManualClock::advance`], or by the duration of every
/// [`Clock::sleep`] called on it. For tests.
#[derive(Debug, Default)]
pub struct ManualClock {
    now: Mutex<Duration>,
    slept: Mutex<Duration>,
}

impl ManualClock {
    /// A manual clock at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward.
    pub fn advance(&self, by: Duration) {
        if let Ok(mut now) = self.now.lock() {
            *now += by;
        }
    }

    /// Total time asked for through [`Clock::sleep`].
    pub fn slept(&self) -> Duration {
        self.slept.lock().map(|s| *s).unwrap_or_default()
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        self.now.lock().map(|n| *n).unwrap_or_default()
    }

    fn sleep(&self, duration: Duration) {
        self.advance(duration);
        if let Ok(mut slept) = self.slept.lock() {
            *slept += duration;
        }
    }
}

/// The wall clock, shared.
pub fn wall() -> Arc<dyn Clock> {
    Arc::new(WallClock::new())
}

/// Nanoseconds since `since` on `clock`, saturating.
pub fn elapsed_ns(clock: &dyn Clock, since: Duration) -> u64 {
    clock
        .now()
        .saturating_sub(since)
        .as_nanos()
        .min(u128::from(u64::MAX)) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manual_clock_moves_only_when_told() {
        let clock = ManualClock::new();
        assert_eq!(clock.now(), Duration::ZERO);
        clock.sleep(Duration::from_millis(1500));
        clock.advance(Duration::from_millis(500));
        assert_eq!(clock.now(), Duration::from_secs(2));
        assert_eq!(clock.slept(), Duration::from_millis(1500));
        assert_eq!(elapsed_ns(&clock, Duration::from_secs(1)), 1_000_000_000);
        assert_eq!(elapsed_ns(&clock, Duration::from_secs(5)), 0);
    }

    #[test]
    fn the_wall_clock_is_monotonic() {
        let clock = WallClock::new();
        let a = clock.now();
        clock.sleep(Duration::from_millis(2));
        assert!(clock.now() >= a + Duration::from_millis(2));
    }
}
