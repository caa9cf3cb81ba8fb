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
    fly_with_jitter_and(seed, late_fraction, max_late_ns, None).0
}

/// The same, with a fault injected into the simulated rig.
fn fly_with_jitter_and(
    seed: u64,
    late_fraction: f64,
    max_late_ns: f64,
    fault: Option<heli_hal_sim::Fault>,
) -> (heli_runtime::control::ControlReport, f64) {
    let clock = Arc::new(ManualClock::new(0));
    let (mut thread, mut consumer) = common::thread(60.0, 1 << 17, Arc::clone(&clock));
    if let Some(fault) = fault {
        // Hovering for 15 s with its landing, as the daemon's fault test flies it
        // (tests/daemon.rs).
        let parts = common::parts_flying(15.0, heli_scenario::Scenario::hover());
        let mut settings = parts.rig.settings().clone();
        settings.faults.push(fault);
        thread.rig = heli_hal_sim::SimRig::new(*parts.rig.plant(), settings);
        thread.flight = parts.flight;
    }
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
    let report = thread.run();
    // The truth of every tick (the ring holds the whole flight): how far the pitch went.
    let mut worst_true_pitch = 0.0f64;
    while let Ok(e) = consumer.pop() {
        if let heli_telemetry::Entry::Tick(t) = e {
            worst_true_pitch = worst_true_pitch.max(t.truth[0].abs());
        }
    }
    (report, worst_true_pitch)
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

#[test]
fn a_frozen_pitch_encoder_is_cut_on_a_busy_machine_too() {
    // The check that catches a frozen pitch encoder must not be blinded by the late ticks it
    // forgives, nor stop when the run's time is up: CI's busy machine once landed a frozen
    // encoder uncut, the true pitch in its stop (the check ran only while flying, not while
    // landing). Without the landing's check seed 3 of the 18 ms case is never cut.
    for (fraction, max_late_ns) in [(0.0, 0.0), (0.05, 5e6), (0.005, 18e6), (0.2, 3.5e6)] {
        for seed in 1..=3u64 {
            let (report, worst_pitch) = fly_with_jitter_and(
                seed.wrapping_mul(0x9e37_79b9_7f4a_7c15),
                fraction,
                max_late_ns,
                Some(heli_hal_sim::Fault {
                    at_s: 4.0,
                    kind: heli_hal_sim::FaultKind::EncoderFreeze {
                        axis: heli_hal_sim::Axis::Pitch,
                    },
                }),
            );
            let cut_at = report
                .outcome
                .transitions
                .iter()
                .find(|t| t.transition.to == heli_engine::supervisor::SupervisorState::Fault)
                .map(|t| t.time_s);
            eprintln!(
                "frozen pitch encoder, {fraction} late by up to {max_late_ns} ns, seed {seed}: cut at {cut_at:?} (true pitch at most {worst_pitch:.3} rad), cause {:?}, {} missed",
                report.outcome.cause, report.missed_periods
            );
            assert_eq!(
                report.outcome.cause.map(|c| c.name()),
                Some("encoders implausible (pitch vs travel)"),
                "seed {seed}: {:?}",
                report.outcome.transitions
            );
            // Hovering, the frozen encoder's pitch drifts slowly; it runs away when the landing
            // changes V_s, and is cut then, well clear of the stops at 0.56 rad.
            assert!(cut_at.is_some_and(|t| t < 14.0), "cut at {cut_at:?}");
            assert!(
                worst_pitch < 0.35,
                "the true pitch reached {worst_pitch} rad"
            );
        }
    }
}
