//! The one periodic loop of the program: a drift-free ticker on absolute deadlines.
//!
//! Every periodic loop (the control thread, the latency measurement, the emulated rig,
//! bring-up) waits on a [`Ticker`]: it sleeps to `start + k period` (never a relative
//! sleep), and when a wake-up comes a whole period or more late it skips to the deadline
//! still ahead and counts the periods it skipped, rather than running a burst of late ticks
//! to catch up. What the caller does with skipped periods is its own business (the control
//! loop steps the estimator and the simulated rig through them). With a
//! [`crate::clock::ManualClock`] the same loop runs without waiting, in tests.

use crate::clock::Clock;

/// One wake-up of a [`Ticker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Periods from the ticker's start to the deadline this wake-up serves (0 for the
    /// first).
    pub index: u64,
    /// That deadline, on the clock, ns.
    pub deadline_ns: u64,
    /// When the wait returned, on the clock, ns.
    pub wake_ns: u64,
    /// How late the wake-up came against the deadline slept to, ns.
    pub late_ns: u64,
    /// Periods skipped because the wake-up came that many whole periods late.
    pub skipped: u64,
    /// Periods since the previous wake-up's deadline: `1 + skipped` (1 for the first).
    pub periods: u64,
}

impl Wake {
    /// Loop time of the served deadline since the ticker's start, s.
    pub fn time_s(&self, period_ns: u64) -> f64 {
        (self.index * period_ns) as f64 * 1e-9
    }
}

/// A periodic ticker on absolute deadlines (see the module docs).
#[derive(Debug)]
pub struct Ticker<C: Clock> {
    clock: C,
    period_ns: u64,
    start_ns: u64,
    /// Periods from the start to the next deadline.
    next_index: u64,
}

impl<C: Clock> Ticker<C> {
    /// A ticker with `period_ns` (at least 1) whose first deadline is now: the first
    /// [`Ticker::wait`] returns at once.
    pub fn new(clock: C, period_ns: u64) -> Self {
        let start_ns = clock.now_ns();
        Self {
            clock,
            period_ns: period_ns.max(1),
            start_ns,
            next_index: 0,
        }
    }

    /// A ticker at `rate_hz` (the period rounded to whole nanoseconds, at least 1).
    pub fn at_rate_hz(clock: C, rate_hz: f64) -> Self {
        Self::new(clock, period_ns_of(rate_hz))
    }

    /// The period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// When the ticker started, on the clock, ns.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Seconds on the clock since the ticker started.
    pub fn elapsed_s(&self) -> f64 {
        self.clock.now_ns().saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// Sleeps to the next deadline and says how it went. A wake-up `n` whole periods late
    /// serves the deadline `n` periods on (the `n` before it are skipped, never run late).
    pub fn wait(&mut self) -> Wake {
        let first = self.next_index == 0;
        let deadline = self.deadline_of(self.next_index);
        self.clock.sleep_until_ns(deadline);
        let wake_ns = self.clock.now_ns();
        let late_ns = wake_ns.saturating_sub(deadline);
        let skipped = late_ns / self.period_ns;
        let index = self.next_index + skipped;
        self.next_index = index + 1;
        Wake {
            index,
            deadline_ns: self.deadline_of(index),
            wake_ns,
            late_ns,
            skipped,
            periods: if first { 1 } else { 1 + skipped },
        }
    }

    fn deadline_of(&self, index: u64) -> u64 {
        self.start_ns
            .saturating_add(index.saturating_mul(self.period_ns))
    }
}

/// The wake-ups of a loop paced by the rig's own hardware clock (a card's encoder task): the
/// loop does not sleep, it waits for the rig's next sample and this says how late on the
/// rig's grid that sample reached the loop.
///
/// The rig's grid on the loop's clock is not known exactly (two oscillators): it is estimated
/// as the earliest arrival seen, `min(arrival_k - k period)`, let rise by a thousandth of a
/// period per sample so that a card whose clock runs slower than the loop's (up to 1000 ppm)
/// is followed rather than read as ever later. A sample is never skipped (each is read once;
/// a loop that falls behind reads the card's buffer, and an overflowing buffer is the rig's
/// fault), so every wake-up serves one period.
#[derive(Debug, Clone)]
pub struct RigPacer {
    period_ns: u64,
    next_index: u64,
    /// The grid's origin on the loop's clock, ns (none before the first sample).
    origin_ns: Option<u64>,
}

impl RigPacer {
    /// A pacer for a rig sampling every `period_ns` (at least 1).
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            next_index: 0,
            origin_ns: None,
        }
    }

    /// The rig's next sample reached the loop at `now_ns`.
    pub fn wake(&mut self, now_ns: u64) -> Wake {
        let index = self.next_index;
        self.next_index += 1;
        let grid = index.saturating_mul(self.period_ns);
        let candidate = now_ns.saturating_sub(grid);
        let origin = match self.origin_ns {
            None => candidate,
            Some(o) => (o + self.period_ns / 1000).min(candidate),
        };
        self.origin_ns = Some(origin);
        let deadline_ns = origin.saturating_add(grid);
        Wake {
            index,
            deadline_ns,
            wake_ns: now_ns,
            late_ns: now_ns.saturating_sub(deadline_ns),
            skipped: 0,
            periods: 1,
        }
    }
}

/// The period of `rate_hz`, rounded to whole nanoseconds, at least 1 ns.
pub fn period_ns_of(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round().max(1.0) as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use std::sync::Arc;

    #[test]
    fn on_time_wake_ups_serve_every_deadline() {
        let clock = Arc::new(ManualClock::new(5_000));
        let mut t = Ticker::new(Arc::clone(&clock), 1_000);
        for k in 0..5 {
            let w = t.wait();
            assert_eq!((w.index, w.skipped, w.periods, w.late_ns), (k, 0, 1, 0));
            assert_eq!(w.deadline_ns, 5_000 + k * 1_000);
            assert_eq!(clock.now_ns(), w.deadline_ns);
        }
    }

    #[test]
    fn a_late_wake_up_skips_to_the_deadline_ahead_and_counts_what_it_skipped() {
        let clock = Arc::new(ManualClock::new(0));
        let mut t = Ticker::new(Arc::clone(&clock), 1_000);
        assert_eq!(t.wait().index, 0);
        // Stalled 3.5 periods past the deadline of index 1.
        clock.advance_ns(4_500);
        let w = t.wait();
        assert_eq!((w.index, w.skipped, w.periods, w.late_ns), (4, 3, 4, 3_500));
        assert_eq!(w.deadline_ns, 4_000);
        // Back on schedule: the next deadline is the one after it, not a burst.
        let w = t.wait();
        assert_eq!((w.index, w.skipped, w.periods), (5, 0, 1));
        assert_eq!(clock.now_ns(), 5_000);
    }

    #[test]
    fn a_rig_paced_loop_measures_lateness_on_the_rigs_grid_and_follows_a_slow_card() {
        let mut p = RigPacer::new(1_000_000);
        // Samples on a 1 ms grid from 5 ms, the third one reaching the loop 300 us late: its
        // lateness less the 1 us the grid estimate may rise per sample.
        assert_eq!(p.wake(5_000_000).late_ns, 0);
        assert_eq!(p.wake(6_000_000).late_ns, 0);
        let w = p.wake(7_300_000);
        assert_eq!(
            (w.index, w.late_ns, w.skipped, w.periods),
            (2, 299_000, 0, 1)
        );
        // A stall of 20 ms: the buffered samples come back to back, ever less late.
        let late: Vec<u64> = (3..8)
            .map(|k| p.wake(28_000_000 + k * 10).late_ns)
            .collect();
        assert!(late.windows(2).all(|w| w[1] < w[0]), "{late:?}");
        // A card 500 ppm slow: after 10 s its samples are 5 ms behind the loop's grid, and
        // the pacer has followed it (lateness stays well under a period).
        let mut p = RigPacer::new(1_000_000);
        let mut worst = 0;
        for k in 0..10_000u64 {
            worst = worst.max(p.wake(k * 1_000_500).late_ns);
        }
        assert!(worst < 100_000, "{worst}");
    }

    #[test]
    fn lateness_under_a_period_is_measured_and_skips_nothing() {
        let clock = Arc::new(ManualClock::new(0));
        clock.set_lateness_ns(300);
        let mut t = Ticker::new(Arc::clone(&clock), 1_000);
        t.wait();
        let w = t.wait();
        assert_eq!((w.index, w.late_ns, w.skipped), (1, 300, 0));
        assert!((w.time_s(t.period_ns()) - 1e-6).abs() < 1e-18);
        assert_eq!(period_ns_of(1000.0), 1_000_000);
        assert_eq!(period_ns_of(3.0), 333_333_333);
    }
}
