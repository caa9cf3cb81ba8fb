//! Time for the real-time loop: a monotonic clock with absolute-deadline sleeps, and a clock
//! the tests move by hand.

use std::sync::atomic::{AtomicU64, Ordering};

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// A monotonic time source with sleeps to absolute deadlines, in nanoseconds from an
/// arbitrary origin.
pub trait Clock: Send + Sync {
    /// Now, ns.
    fn now_ns(&self) -> u64;
    /// Sleeps until `deadline_ns` (returns at once if it has passed). Never a relative sleep:
    /// a loop that sleeps to `previous + period` does not drift.
    fn sleep_until_ns(&self, deadline_ns: u64);
}

impl<C: Clock + ?Sized> Clock for std::sync::Arc<C> {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        (**self).sleep_until_ns(deadline_ns);
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        (**self).sleep_until_ns(deadline_ns);
    }
}

/// `CLOCK_MONOTONIC`, sleeping with `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

fn to_ns(t: TimeSpec) -> u64 {
    let secs = u64::try_from(t.tv_sec()).unwrap_or(0);
    let nanos = u64::try_from(t.tv_nsec()).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        // CLOCK_MONOTONIC cannot fail on Linux with a valid clock id; 0 keeps the loop going
        // (it then runs late, which it measures and reports) rather than panicking.
        clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, to_ns)
    }

    fn sleep_until_ns(&self, deadline_ns: u64) {
        let secs = i64::try_from(deadline_ns / 1_000_000_000).unwrap_or(i64::MAX);
        let nanos = i64::try_from(deadline_ns % 1_000_000_000).unwrap_or(0);
        let request = TimeSpec::new(secs, nanos);
        // EINTR: a signal woke us early; sleep again to the same absolute deadline.
        while let Err(nix::errno::Errno::EINTR) = clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &request,
        ) {}
    }
}

/// A clock that only moves when told: `sleep_until_ns` jumps to the deadline plus a
/// configurable lateness, so timing code is tested without waiting.
#[derive(Debug, Default)]
pub struct ManualClock {
    now: AtomicU64,
    lateness: AtomicU64,
}

impl ManualClock {
    /// A clock at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now: AtomicU64::new(start_ns),
            lateness: AtomicU64::new(0),
        }
    }
    /// Moves the clock forward.
    pub fn advance_ns(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }
    /// Every sleep wakes this late from now on, ns.
    pub fn set_lateness_ns(&self, ns: u64) {
        self.lateness.store(ns, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::SeqCst)
    }
    fn sleep_until_ns(&self, deadline_ns: u64) {
        let wake = deadline_ns + self.lateness.load(Ordering::SeqCst);
        self.now.fetch_max(wake, Ordering::SeqCst);
    }
}
