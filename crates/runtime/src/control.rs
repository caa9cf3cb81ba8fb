//! The control thread's loop: the ticker's absolute deadlines, missed-period accounting,
//! the engine's supervised step, telemetry into the ring, live status. Everything it needs
//! is built before the first tick; the loop itself allocates nothing.
//!
//! What a period does is the engine's ([`SupervisedLoop::step`], the same step `heli sim`
//! flies in lockstep); this thread keeps the time, gathers what the step is told (stop
//! requests, the joystick slot, missed deadlines in a row), records the timing and hands the
//! records to the logger.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use heli_engine::{
    FlightOutcome, JoystickInput, StageClock, StepInputs, StepOutcome, SupervisedLoop,
};
use heli_hal::Rig;
use heli_model::idx;
use heli_telemetry::{Entry, Event, EventKind};

use crate::clock::Clock;
use crate::histogram::Histogram;
use crate::slot::{JoystickSlot, StatusBoard};
use crate::ticker::{RigPacer, Ticker};

/// Per-stage compute-time histograms.
#[derive(Debug, Clone, Default)]
pub struct StageHistograms {
    /// Reading the rig.
    pub read: Histogram,
    /// Converting and estimating.
    pub estimate: Histogram,
    /// Supervisor, controller and mixing.
    pub control: Histogram,
    /// Writing the motors.
    pub write: Histogram,
    /// The whole tick, wake to ring push.
    pub tick: Histogram,
}

/// What the control thread hands back when it ends.
#[derive(Debug, Clone)]
pub struct ControlReport {
    /// Ticks run.
    pub ticks: u64,
    /// Periods skipped because the loop woke too late for them.
    pub missed_periods: u64,
    /// Records the ring had no room for.
    pub dropped_records: u64,
    /// Wake-up latency (actual wake minus deadline).
    pub wake_latency: Histogram,
    /// Compute time per stage.
    pub stages: StageHistograms,
    /// How the flight ended: transitions, final state, cause.
    pub outcome: FlightOutcome,
    /// The rig's `stop_motors` failed at the end.
    pub stop_failed: bool,
    /// The rig's line counters at the end (a backend with a line).
    pub link: Option<heli_hal::LinkStats>,
    /// What the rig said of its last error beyond the fault's detail (a card's error text).
    pub rig_detail: Option<String>,
    /// When the loop ended (wall clock; for tests that check it never waited).
    pub ended_at: std::time::Instant,
}

/// A monotonic clock as the engine's stage clock. The first reading a step asks for is the
/// wake-up's (the reading that ended the wait starts the read stage), so a tick reads the
/// clock once per stage boundary: at the wake-up, after the read, after estimating, after
/// control, after the write, and at the end of the push.
struct StageTimer<'a, C: Clock> {
    clock: &'a C,
    /// The reading the next `now_ns` gives instead of the clock's, once.
    wake_ns: Option<u64>,
}

impl<C: Clock> StageClock for StageTimer<'_, C> {
    fn now_ns(&mut self) -> u64 {
        match self.wake_ns.take() {
            Some(t) => t,
            None => self.clock.now_ns(),
        }
    }
}

/// The backend's hook before each tick reads the rig: advance simulated time by the seconds
/// since the previous tick, return the true state (at the read) if known.
pub type AdvanceRig<R> = Box<dyn FnMut(&mut R, f64) -> Option<[f64; 6]> + Send>;

/// The loop's statistics, allocated before the first tick so that the loop allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct LoopBuffers {
    wake_latency: Histogram,
    window_latency: Histogram,
    stages: StageHistograms,
}

/// Everything the loop runs with, built before the first tick.
pub struct ControlThread<R: Rig, C: Clock> {
    /// The rig.
    pub rig: R,
    /// The flight: the engine's supervised loop with its references and duration.
    pub flight: SupervisedLoop,
    /// The time source.
    pub clock: Arc<C>,
    /// Telemetry out.
    pub ring: rtrb::Producer<Entry>,
    /// Live status out.
    pub status: Arc<StatusBoard>,
    /// Stop requests (signals) in.
    pub stop_requests: Arc<AtomicU32>,
    /// Set by the logger when the log cannot be written.
    pub log_failed: Arc<AtomicBool>,
    /// Set when the thread is done (the logger drains and closes then).
    pub done: Arc<AtomicBool>,
    /// The joystick, when one is in use.
    pub joystick: Option<Arc<JoystickSlot>>,
    /// Called before each tick's read with the time since the previous tick (s); returns the
    /// true state where the backend knows it (the simulated rig).
    pub advance_rig: AdvanceRig<R>,
    /// Status window for the live latency p99, ticks.
    pub status_window_ticks: u64,
    /// Histograms.
    pub buffers: LoopBuffers,
}

impl<R: Rig, C: Clock> ControlThread<R, C> {
    /// A loop with its own status board, stop, log-failure and done flags, no joystick, a
    /// 200-tick status window (benchmarks, tests, tools; the daemon shares its flags with its
    /// other threads and sets its own window).
    pub fn new(
        rig: R,
        flight: SupervisedLoop,
        clock: Arc<C>,
        ring: rtrb::Producer<Entry>,
        advance_rig: AdvanceRig<R>,
    ) -> Self {
        Self {
            rig,
            flight,
            clock,
            ring,
            status: Arc::new(StatusBoard::default()),
            stop_requests: Arc::new(AtomicU32::new(0)),
            log_failed: Arc::new(AtomicBool::new(false)),
            done: Arc::new(AtomicBool::new(false)),
            joystick: None,
            advance_rig,
            status_window_ticks: 200,
            buffers: LoopBuffers::default(),
        }
    }
}

impl<R: Rig, C: Clock> std::fmt::Debug for ControlThread<R, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlThread")
            .field("duration_s", &self.flight.duration_s())
            .finish_non_exhaustive()
    }
}

// Inlined: the entry is then moved once, from the record straight into the ring's slot (a
// call by value copied it to the stack first, 64 instructions a tick).
#[inline(always)]
fn push_entry(
    ring: &mut rtrb::Producer<Entry>,
    entry: impl FnMut() -> Entry,
    dropped: &mut u64,
    pending: &mut u64,
    time_s: f64,
    tick: u64,
) {
    if *pending > 0 && ring.slots() >= 2 {
        let marker = Entry::Event(Event {
            tick,
            time_s,
            kind: EventKind::Dropout,
            detail: "telemetry ring full: records dropped",
            value: *pending as f64,
        });
        if ring.push(marker).is_ok() {
            *pending = 0;
        }
    }
    // Written in place through a one-slot chunk: `push` took the entry by value, one more
    // copy of the record (64 instructions a tick).
    match ring.write_chunk_uninit(1) {
        Ok(slot) => {
            slot.fill_from_iter(std::iter::repeat_with(entry));
        }
        Err(_) => {
            *dropped += 1;
            *pending += 1;
        }
    }
}

/// Pushes after the loop has ended, waiting up to 2 s for the logger to make room.
fn push_waiting(ring: &mut rtrb::Producer<Entry>, entry: Entry) {
    let mut entry = entry;
    for _ in 0..1000 {
        match ring.push(entry) {
            Ok(()) => return,
            Err(rtrb::PushError::Full(e)) => {
                entry = e;
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
        }
    }
}

impl<R: Rig, C: Clock> ControlThread<R, C> {
    /// Runs the loop until the flight says the run is over. Call on the thread that has had
    /// its real-time setup.
    pub fn run(self) -> ControlReport {
        let ControlThread {
            mut rig,
            mut flight,
            clock,
            mut ring,
            status,
            stop_requests,
            log_failed,
            done,
            joystick,
            mut advance_rig,
            status_window_ticks,
            buffers,
        } = self;
        // The simulated rig moves by the engine's own period, as in lockstep simulation.
        let dt_s = flight.period_s();
        let period_ns = (dt_s * 1e9).round().max(1.0) as u64;
        let mut ticker = Ticker::new(&*clock, period_ns);
        // A rig on its own hardware clock (a card's encoder task) paces the loop instead.
        let paced = rig.paces_loop();
        let mut pacer = RigPacer::new(period_ns);
        let mut timer = StageTimer {
            clock: &*clock,
            wake_ns: None,
        };
        let LoopBuffers {
            mut wake_latency,
            mut window_latency,
            mut stages,
        } = buffers;
        let (mut dropped, mut pending, mut missed, mut streak) = (0u64, 0u64, 0u64, 0u32);
        let mut ticks = 0u64;
        // One outcome for every tick: the step fills it in place.
        let mut outcome = StepOutcome::default();
        loop {
            let wake = if paced {
                rig.wait_for_sample();
                pacer.wake(clock.now_ns())
            } else {
                ticker.wait()
            };
            // Consecutive late wake-ups, counted in the periods they skipped: one long stall
            // weighs as much as many short ones.
            if wake.skipped > 0 {
                missed += wake.skipped;
                streak = streak.saturating_add(u32::try_from(wake.skipped).unwrap_or(u32::MAX));
            } else if paced && wake.late_ns >= period_ns {
                // On the card's clock nothing is skipped (the card buffers its samples), but
                // a loop a period or more behind them is as late: the same streak lands it.
                streak = streak.saturating_add(1);
            } else {
                streak = 0;
            }
            // A simulated rig moves on to now first: it has been moving for every period since
            // the last tick, the skipped ones too.
            let elapsed_s = if ticks == 0 {
                0.0
            } else {
                wake.periods as f64 * dt_s
            };
            let truth = (advance_rig)(&mut rig, elapsed_s);
            let time_s = flight.time_s();
            let joystick = joystick.as_ref().map(|slot| {
                let latest = slot.latest();
                JoystickInput {
                    sample: latest.map(|(s, _)| s),
                    silence_s: match latest {
                        Some((_, at)) => wake.wake_ns.saturating_sub(at) as f64 * 1e-9,
                        None => time_s,
                    },
                }
            });
            // The read stage starts at the wake-up (for a simulated rig it includes moving the
            // rig on to now, as reading a real one includes its transfer).
            timer.wake_ns = Some(wake.wake_ns);
            flight.step_into(
                &mut rig,
                &StepInputs {
                    periods: u32::try_from(wake.periods).unwrap_or(u32::MAX),
                    overrun_streak: streak,
                    log_failed: log_failed.load(Ordering::Relaxed),
                    stop_requests: stop_requests.load(Ordering::Relaxed),
                    joystick,
                    truth,
                },
                &mut timer,
                &mut outcome,
            );
            let time_s = outcome.record.time_s;
            if let Some(event) = outcome.event {
                push_entry(
                    &mut ring,
                    || Entry::Event(event),
                    &mut dropped,
                    &mut pending,
                    time_s,
                    ticks,
                );
            }
            let latency = wake.late_ns;
            outcome.record.timing_ns[0] = u32::try_from(latency).unwrap_or(u32::MAX);
            let t = outcome.record.timing_ns;
            wake_latency.record(latency);
            window_latency.record(latency);
            stages.read.record(u64::from(t[1]));
            stages.estimate.record(u64::from(t[2]));
            stages.control.record(u64::from(t[3]));
            stages.write.record(u64::from(t[4]));
            let x = outcome.record.estimate;
            push_entry(
                &mut ring,
                || Entry::Tick(outcome.record),
                &mut dropped,
                &mut pending,
                time_s,
                ticks,
            );
            // The whole tick ends with its record in the ring.
            stages
                .tick
                .record(clock.now_ns().saturating_sub(wake.wake_ns));
            ticks += 1;
            status.publish_tick(
                outcome.state.code(),
                x[idx::P],
                x[idx::E],
                x[idx::LAMBDA_DOT],
                dropped,
                missed,
            );
            if ticks.is_multiple_of(status_window_ticks.max(1)) {
                status.publish_latency(window_latency.quantile_ns(0.99) as f64 / 1000.0);
                window_latency.clear();
            }
            if outcome.done {
                break;
            }
        }
        let ended_at = std::time::Instant::now();
        let stop_failed = rig.stop_motors().is_err();
        let link = rig.link_stats();
        let mut rig_detail = String::new();
        let _ = rig.write_error_detail(&mut rig_detail);
        let rig_detail = (!rig_detail.is_empty()).then_some(rig_detail);
        let end = flight.end_event("stopped");
        // The ring may be full: wait for the logger rather than lose the last dropout marker
        // and the end marker (the loop is over; nothing is late any more).
        if pending > 0 {
            let marker = Entry::Event(Event {
                tick: end.tick,
                time_s: end.time_s,
                kind: EventKind::Dropout,
                detail: "telemetry ring full: records dropped",
                value: pending as f64,
            });
            push_waiting(&mut ring, marker);
        }
        push_waiting(&mut ring, Entry::Event(end));
        done.store(true, Ordering::Release);
        ControlReport {
            ticks,
            missed_periods: missed,
            dropped_records: dropped,
            wake_latency,
            stages,
            outcome: flight.into_outcome(),
            stop_failed,
            link,
            rig_detail,
            ended_at,
        }
    }
}
