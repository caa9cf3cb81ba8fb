//! A cyclictest-style measurement with the control loop's own timer and thread setup: a
//! thread sleeps to absolute deadlines one interval apart and records how late it woke.

use std::sync::Arc;

use crate::clock::Clock;
use crate::histogram::Histogram;
use crate::realtime::{RealtimeReport, RealtimeSettings, setup_current_thread};
use crate::ticker::Ticker;

/// The measurement.
#[derive(Debug)]
pub struct LatencyReport {
    /// Wake-up latency (actual wake minus deadline).
    pub histogram: Histogram,
    /// Deadlines skipped because a wake-up was later than a whole interval.
    pub missed: u64,
    /// What the real-time setup achieved.
    pub realtime: RealtimeReport,
}

/// Measures for `duration_s` at `interval_ns` on a thread set up like the control thread.
///
/// # Errors
/// The thread could not be started or panicked.
pub fn measure<C: Clock + 'static>(
    clock: Arc<C>,
    settings: RealtimeSettings,
    duration_s: f64,
    interval_ns: u64,
) -> std::io::Result<LatencyReport> {
    let interval_ns = interval_ns.max(1);
    let samples = (duration_s * 1e9 / interval_ns as f64).round().max(1.0) as u64;
    std::thread::Builder::new()
        .name("heli-latency".into())
        .spawn(move || {
            let realtime = setup_current_thread(&settings);
            let mut histogram = Histogram::new();
            let mut missed = 0;
            // The control loop's own ticker: absolute deadlines, late wake-ups skip ahead.
            let mut ticker = Ticker::new(&*clock, interval_ns);
            // The first deadline is the start itself; the measurement is of the ones after.
            ticker.wait();
            loop {
                let wake = ticker.wait();
                histogram.record(wake.late_ns);
                missed += wake.skipped;
                if wake.index >= samples {
                    break;
                }
            }
            LatencyReport {
                histogram,
                missed,
                realtime,
            }
        })?
        .join()
        .map_err(|_| std::io::Error::other("the latency thread panicked"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;

    #[test]
    fn a_clock_that_wakes_late_is_measured_late() {
        let clock = Arc::new(ManualClock::new(0));
        clock.set_lateness_ns(30_000);
        let settings = RealtimeSettings {
            priority: 0,
            cpu: None,
            lock_memory: false,
            prefault_stack_bytes: 0,
            cpu_dma_latency_us: None,
        };
        let r = measure(clock, settings, 1.0, 1_000_000).unwrap();
        let p = r.histogram.percentiles();
        assert_eq!(r.missed, 0);
        assert!(
            (p.min - 30.0).abs() < 0.01 && (p.max - 30.0).abs() < 0.01,
            "{p:?}"
        );
        assert!((990..=1000).contains(&p.samples), "{p:?}");
    }
}
