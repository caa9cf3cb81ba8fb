//! The loop's timing on a manual clock: absolute deadlines, late wake-ups skipped and counted,
//! and a stalled logger that costs records, never time.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use heli_engine::supervisor::SupervisorState;
use heli_runtime::clock::{Clock, ManualClock};
use heli_runtime::daemon::{self, DaemonSettings, DaemonSpec};
use heli_runtime::realtime::RealtimeSettings;
use heli_telemetry::{Entry, EventKind, LogReader, LogWriter, ReadEntry, RunInfo};

#[test]
fn ticks_land_on_absolute_deadlines() {
    let clock = Arc::new(ManualClock::new(5_000_000));
    let (thread, mut consumer) = common::thread(2.0, 4096, Arc::clone(&clock));
    let report = thread.run();
    assert_eq!(report.missed_periods, 0);
    assert_eq!(
        report.wake_latency.quantile_ns(1.0),
        0,
        "the manual clock wakes exactly on time"
    );
    // 2 s at 1 kHz, ending idle at the deadline of the last period.
    assert!((1999..=2001).contains(&report.ticks), "{}", report.ticks);
    let mut times = Vec::new();
    while let Ok(e) = consumer.pop() {
        if let Entry::Tick(t) = e {
            times.push(t.time_s);
        }
    }
    // Loop times are the deadlines: k * 1 ms exactly, whatever the sleeps did.
    for (k, t) in times.iter().enumerate() {
        assert!((t - k as f64 * 1e-3).abs() < 1e-9, "tick {k} at {t}");
    }
}

#[test]
fn a_late_wake_skips_to_the_next_deadline_and_counts_the_missed_periods() {
    let clock = Arc::new(ManualClock::new(0));
    // Long enough to fly: a run too short for a landing never arms.
    let (thread, mut consumer) = common::thread(12.0, 16_384, Arc::clone(&clock));
    // From 0.5 s on (flying by then) every sleep wakes 2.5 periods late: each tick misses 2
    // periods and runs on the third.
    let late = Arc::clone(&clock);
    let thread = heli_runtime::control::ControlThread {
        advance_rig: Box::new({
            let mut inner = thread.advance_rig;
            move |rig, dt| {
                if late.now_ns() >= 500_000_000 {
                    late.set_lateness_ns(2_500_000);
                }
                inner(rig, dt)
            }
        }),
        ..thread
    };
    let report = thread.run();
    let late_ticks = report.ticks - 500;
    assert!(report.ticks > 1000, "{} ticks", report.ticks);
    let expected = 2 * late_ticks;
    assert!(
        report.missed_periods.abs_diff(expected) <= 2,
        "two missed per late tick, never a burst: {} vs {expected}",
        report.missed_periods
    );
    // The streak of overruns is a fault for the supervisor: it lands.
    assert!(
        report
            .outcome
            .transitions
            .iter()
            .any(|t| t.transition.to == SupervisorState::Landing),
        "{:?}",
        report.outcome.transitions
    );
    let mut flagged = 0;
    while let Ok(e) = consumer.pop() {
        if let Entry::Tick(t) = e
            && t.flags & heli_telemetry::flags::DEADLINE_MISSED != 0
        {
            flagged += 1;
        }
    }
    assert!(
        (flagged as u64).abs_diff(late_ticks) <= 2,
        "{flagged} flagged, {late_ticks} late"
    );
    // The landing on the overrun streak is a fault: the run ends early.
    assert!(
        report.outcome.cause.is_some_and(|c| c.is_fault()),
        "{:?}",
        report.outcome.cause
    );
}

#[test]
fn a_stalled_logger_costs_counted_records_and_no_control_time() {
    let stall = Duration::from_millis(1500);
    let run = |stall: Option<Duration>, ring_capacity: usize| {
        let spec = spec(Vec::new(), ring_capacity, 8.0, stall);
        let started = Instant::now();
        let report = daemon::run(spec).expect("runs");
        (report, started)
    };
    let (stalled, started) = run(Some(stall), 512);
    // The baseline: a ring that holds the whole run (on a manual clock the loop outruns any
    // logger).
    let (smooth, _) = run(None, 16_384);
    let c = &stalled.control;
    // The loop never waited for the logger: it was done long before the logger woke.
    assert!(
        c.ended_at.duration_since(started) < stall,
        "the loop waited for the logger"
    );
    // Its timing is the same as without the stall: same ticks, same (zero) lateness.
    assert_eq!(c.ticks, smooth.control.ticks);
    assert_eq!(c.missed_periods, 0);
    assert_eq!(
        c.wake_latency.quantile_ns(1.0),
        smooth.control.wake_latency.quantile_ns(1.0)
    );
    assert_eq!(smooth.control.dropped_records, 0);
    // What did not fit was counted and marked.
    assert!(c.dropped_records > 6000, "{} dropped", c.dropped_records);
    // Every record was either logged or counted (the count includes dropped events).
    assert!(stalled.logger.ticks < c.ticks && stalled.logger.ticks + c.dropped_records >= c.ticks);
    assert_eq!(
        stalled.logger.dropped_marked, c.dropped_records,
        "the markers account for every drop"
    );
}

#[test]
fn the_log_marks_the_dropout_where_it_happened() {
    let (tx, rx) = std::sync::mpsc::channel();
    struct Sink(std::sync::mpsc::Sender<Vec<u8>>, Vec<u8>);
    impl std::io::Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.1.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl Drop for Sink {
        // The logger closes the log (drops the writer) when the run ends.
        fn drop(&mut self) {
            let _ = self.0.send(std::mem::take(&mut self.1));
        }
    }
    let spec = spec(
        Sink(tx, Vec::new()),
        256,
        3.0,
        Some(Duration::from_millis(300)),
    );
    let report = daemon::run(spec).expect("runs");
    let bytes = rx.try_iter().last().expect("the log was closed at the end");
    let mut reader = LogReader::new(&bytes[..]).expect("a log");
    let mut dropouts = Vec::new();
    let mut end = false;
    while let Some(e) = reader.next_entry().expect("valid") {
        if let ReadEntry::Event(e) = e {
            if e.kind == EventKind::Dropout.name() {
                dropouts.push(e.value as u64);
            }
            end |= e.kind == EventKind::End.name();
        }
    }
    assert!(end, "the end marker made it in");
    assert!(!dropouts.is_empty());
    assert_eq!(dropouts.iter().sum::<u64>(), report.control.dropped_records);
}

#[test]
fn a_joystick_that_goes_quiet_makes_the_rig_hold_then_land() {
    use heli_engine::supervisor::Trigger;
    use heli_hal::JoystickSample;
    let clock = Arc::new(ManualClock::new(0));
    let (mut thread, mut consumer) = common::thread(20.0, 32_768, Arc::clone(&clock));
    let slot = Arc::new(heli_runtime::slot::JoystickSlot::default());
    // One sample at the start (stick half right: pitch reference 0.25 rad), then silence.
    slot.publish(
        JoystickSample {
            x: 0.5,
            y: 0.0,
            buttons: 0,
        },
        0,
    );
    thread.joystick = Some(Arc::clone(&slot));
    let report = thread.run();
    let landing = report
        .outcome
        .transitions
        .iter()
        .find(|t| t.transition.to == SupervisorState::Landing)
        .expect("landed");
    assert_eq!(landing.transition.trigger, Trigger::JoystickLost);
    assert!(
        (landing.time_s - 3.0).abs() < 0.01,
        "after joystick_land_after_s: {}",
        landing.time_s
    );
    let mut refs = Vec::new();
    while let Ok(e) = consumer.pop() {
        if let Entry::Tick(t) = e {
            refs.push((t.time_s, t.reference[0]));
        }
    }
    let at = |s: f64| refs.iter().find(|(t, _)| *t >= s).unwrap().1;
    assert!(
        (at(0.3) - 0.25).abs() < 1e-9,
        "the joystick's reference while fresh: {}",
        at(0.3)
    );
    assert_eq!(at(1.0), 0.0, "held (references to zero) once quiet");
}

/// A daemon on the simulated rig with a manual clock, no real-time setup and no signals.
fn spec<W: std::io::Write + Send + 'static>(
    writer: W,
    ring_capacity: usize,
    duration_s: f64,
    stall_logger: Option<Duration>,
) -> DaemonSpec<heli_hal_sim::SimRig, ManualClock, W> {
    let p = common::parts(duration_s);
    let info = RunInfo {
        source: "run",
        program: "test".into(),
        loop_rate_hz: 1000.0,
        estimator: None,
        realtime: None,
        flight: None,
    };
    let config = common::config();
    let opener: daemon::LogOpener<W> = Box::new(move |_| LogWriter::new(writer, &info, &config));
    DaemonSpec {
        rig: p.rig,
        flight: p.flight,
        clock: Arc::new(ManualClock::new(0)),
        joystick: None,
        stop_requests: None,
        advance_rig: common::advance_rig(),
        log: Some(opener),
        tap: None,
        settings: DaemonSettings {
            realtime: RealtimeSettings {
                priority: 0,
                cpu: None,
                lock_memory: false,
                prefault_stack_bytes: 0,
                cpu_dma_latency_us: None,
            },
            ring_capacity,
            status_hz: 5.0,
            stall_logger,
            notify_systemd: false,
        },
    }
}
