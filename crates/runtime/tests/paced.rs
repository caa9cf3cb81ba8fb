//! A loop paced by the rig's own clock (a card's encoder task): no period is ever skipped,
//! yet a loop that falls behind the rig's samples is late, and the overrun streak lands it.

mod common;

use std::sync::Arc;

use heli_engine::supervisor::SupervisorState;
use heli_hal::{HalError, MotorVolts, Rig, RigSample};
use heli_hal_sim::SimRig;
use heli_runtime::clock::{Clock, ManualClock};
use heli_runtime::control::ControlThread;

/// The simulated rig behind a card clock: sample `k` is taken at `k` ms; the loop gets it at
/// once until `behind_from`, and from then on 2 ms after the one before (the loop spends two
/// periods per sample), so it falls a period further behind with every sample.
struct CardClocked {
    rig: SimRig,
    clock: Arc<ManualClock>,
    samples: u64,
    behind_from: u64,
}

impl Rig for CardClocked {
    fn read(&mut self) -> Result<RigSample, HalError> {
        self.rig.read()
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        self.rig.write_motors(cmd)
    }
    fn paces_loop(&self) -> bool {
        true
    }
    fn wait_for_sample(&mut self) {
        let due_ns = self.samples * 1_000_000;
        let arrival_ns = if self.samples < self.behind_from {
            due_ns
        } else {
            self.behind_from * 1_000_000 + (self.samples - self.behind_from) * 2_000_000
        };
        self.clock
            .advance_ns(arrival_ns.saturating_sub(self.clock.now_ns()));
        self.samples += 1;
    }
}

fn fly(behind_from: u64) -> heli_runtime::control::ControlReport {
    let clock = Arc::new(ManualClock::new(0));
    let parts = common::parts(20.0);
    let (ring, _consumer) = rtrb::RingBuffer::new(1 << 16);
    ControlThread::new(
        CardClocked {
            rig: parts.rig,
            clock: Arc::clone(&clock),
            samples: 0,
            behind_from,
        },
        parts.flight,
        clock,
        ring,
        Box::new(|r: &mut CardClocked, dt: f64| {
            r.rig.advance(dt);
            None
        }),
    )
    .run()
}

#[test]
fn a_loop_behind_the_cards_samples_lands_on_the_overrun_streak() {
    // On the card's time: every sample on time, the whole flight.
    let on_time = fly(u64::MAX);
    assert_eq!(on_time.missed_periods, 0);
    assert!(
        on_time.outcome.cause.is_none_or(|c| !c.is_fault()),
        "{:?}",
        on_time.outcome.transitions
    );
    assert!(on_time.wake_latency.quantile_ns(1.0) < 1_000_000);
    // Behind from 5 s: nothing is skipped (each sample is flown), but the streak of samples
    // a period or more late lands the rig, as the same streak of skipped periods would.
    let behind = fly(5000);
    assert_eq!(behind.missed_periods, 0);
    let landed = behind
        .outcome
        .transitions
        .iter()
        .find(|t| t.transition.to == SupervisorState::Landing)
        .unwrap_or_else(|| panic!("{:?}", behind.outcome.transitions));
    assert_eq!(landed.transition.trigger.name(), "overrun streak");
    assert!(
        (5.0..5.2).contains(&landed.time_s),
        "landed at {} s",
        landed.time_s
    );
}
