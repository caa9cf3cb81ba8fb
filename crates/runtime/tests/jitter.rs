//! The loop on a busy machine: wake-ups late by up to a few periods, often, never a stall.
//! Scheduling noise is not a fault of the rig: the flight must go on.

mod common;

use std::sync::Arc;

use heli_runtime::clock::{Clock, ManualClock};

/// xorshift64*: a fixed sequence of lateness, the same on every run.
struct Noise(u64);

impl Noise {
    fn next_unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn fly_with_jitter(
    seed: u64,
    late_fraction: f64,
    max_late_ns: f64,
) -> heli_runtime::control::ControlReport {
    let clock = Arc::new(ManualClock::new(0));
    let (thread, _consumer) = common::thread(60.0, 1 << 17, Arc::clone(&clock));
    let late = Arc::clone(&clock);
    let mut noise = Noise(seed);
    let thread = heli_runtime::control::ControlThread {
        advance_rig: Box::new({
            let mut inner = thread.advance_rig;
            move |rig, dt| {
                let ns = if late.now_ns() >= 500_000_000 && noise.next_unit() < late_fraction {
                    (noise.next_unit() * max_late_ns) as u64
                } else {
                    0
                };
                late.set_lateness_ns(ns);
                inner(rig, dt)
            }
        }),
        ..thread
    };
    thread.run()
}

#[test]
fn wake_ups_late_by_up_to_five_periods_fly_on() {
    // One tick in 20 late by up to 5 ms, one in 200 by up to 18 ms (under the 20 ms at which
    // a stall lands): about what the soak met on this project's busy VM.
    for (fraction, max_late_ns) in [(0.05, 5e6), (0.005, 18e6)] {
        for seed in 1..=3u64 {
            let report = fly_with_jitter(
                seed.wrapping_mul(0x9e37_79b9_7f4a_7c15),
                fraction,
                max_late_ns,
            );
            eprintln!(
                "{fraction} late by up to {max_late_ns} ns, seed {seed}: {} ticks, {} missed, cause {:?}",
                report.ticks, report.missed_periods, report.outcome.cause
            );
            assert!(report.missed_periods > 1000, "{}", report.missed_periods);
            assert!(
                report.outcome.cause.is_none_or(|c| !c.is_fault()),
                "seed {seed}: {:?} {:?}",
                report.outcome.cause,
                report.outcome.transitions
            );
        }
    }
}
