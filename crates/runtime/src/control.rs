//! The control thread's loop: absolute deadlines, missed-period accounting, the supervisor
//! wired to the engine, telemetry into the ring. Everything it needs is built before the
//! first tick; the loop itself allocates nothing.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use heli_control::{ElevationRef, References};
use heli_engine::supervisor::{Supervisor, SupervisorInputs, SupervisorState, Transition, Trigger};
use heli_engine::{ControlLoop, StageClock};
use heli_hal::Rig;
use heli_model::idx;
use heli_scenario::Scenario;
use heli_telemetry::{Entry, Event, EventKind, flags};

use crate::clock::Clock;
use crate::histogram::Histogram;
use crate::slot::{JoystickSlot, StatusBoard};

/// Most transitions a run keeps for its summary (a run has a handful).
pub const MAX_TRANSITIONS: usize = 64;

/// A state change with its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedTransition {
    /// Loop time, s.
    pub time_s: f64,
    /// The change.
    pub transition: Transition,
}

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
    /// State changes in order (at most [`MAX_TRANSITIONS`]).
    pub transitions: Vec<TimedTransition>,
    /// The final state.
    pub final_state: SupervisorState,
    /// The most severe reason the flight ended.
    pub cause: Option<Trigger>,
    /// The rig's `stop_motors` failed at the end.
    pub stop_failed: bool,
    /// What the rig said when its error ended the flight.
    pub fault_detail: Option<&'static str>,
    /// The rig's line counters at the end (a backend with a line).
    pub link: Option<heli_hal::LinkStats>,
    /// When the loop ended (wall clock; for tests that check it never waited).
    pub ended_at: std::time::Instant,
}

/// A monotonic clock as the engine's stage clock.
struct StageTimer<'a, C: Clock>(&'a C);

impl<C: Clock> StageClock for StageTimer<'_, C> {
    fn now_ns(&mut self) -> u64 {
        self.0.now_ns()
    }
}

/// The backend's hook before each tick reads the rig: advance simulated time by the seconds
/// since the previous tick, return the true state (at the read) if known.
pub type AdvanceRig<R> = Box<dyn FnMut(&mut R, f64) -> Option<[f64; 6]> + Send>;

/// The loop's statistics, allocated before the first tick so that the loop allocates nothing.
#[derive(Debug, Clone)]
pub struct LoopBuffers {
    wake_latency: Histogram,
    window_latency: Histogram,
    stages: StageHistograms,
    transitions: Vec<TimedTransition>,
}

impl Default for LoopBuffers {
    fn default() -> Self {
        Self {
            wake_latency: Histogram::new(),
            window_latency: Histogram::new(),
            stages: StageHistograms::default(),
            transitions: Vec::with_capacity(MAX_TRANSITIONS),
        }
    }
}

/// Everything the loop runs with, built before the first tick.
pub struct ControlThread<R: Rig, C: Clock> {
    /// The rig.
    pub rig: R,
    /// The engine.
    pub control: ControlLoop,
    /// The supervisor.
    pub supervisor: Supervisor,
    /// References when no joystick flies.
    pub scenario: Scenario,
    /// The time source.
    pub clock: Arc<C>,
    /// Telemetry out.
    pub ring: rtrb::Producer<Entry>,
    /// Live status out.
    pub status: Arc<StatusBoard>,
    /// Stop requests (signals) in.
    pub stop_requests: Arc<AtomicU32>,
    /// Set when the thread is done (the logger drains and closes then).
    pub done: Arc<AtomicBool>,
    /// The joystick, when one is in use.
    pub joystick: Option<Arc<JoystickSlot>>,
    /// How the joystick's shaped axes become references: `(x full scale, y full scale)`,
    /// with `x` the pitch (or travel-rate) reference and `y` the elevation rate.
    pub joystick_scale: [f64; 2],
    /// The run's length, s (`None`: until stopped).
    pub duration_s: Option<f64>,
    /// Called before each tick's read with the time since the previous tick (s); returns the
    /// true state where the backend knows it (the simulated rig).
    pub advance_rig: AdvanceRig<R>,
    /// Status window for the live latency p99, ticks.
    pub status_window_ticks: u64,
    /// Histograms and the transition list.
    pub buffers: LoopBuffers,
}

impl<R: Rig, C: Clock> std::fmt::Debug for ControlThread<R, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlThread")
            .field("duration_s", &self.duration_s)
            .finish_non_exhaustive()
    }
}

fn push_entry(
    ring: &mut rtrb::Producer<Entry>,
    entry: Entry,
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
    if ring.push(entry).is_err() {
        *dropped += 1;
        *pending += 1;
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
    /// Runs the loop until the supervisor says the run is over. Call on the thread that has
    /// had its real-time setup.
    pub fn run(self, rate_hz: f64) -> ControlReport {
        let ControlThread {
            mut rig,
            mut control,
            mut supervisor,
            scenario,
            clock,
            mut ring,
            status,
            stop_requests,
            done,
            joystick,
            joystick_scale,
            duration_s,
            mut advance_rig,
            status_window_ticks,
            buffers,
        } = self;
        let period_ns = (1e9 / rate_hz).round().max(1.0) as u64;
        let dt_s = period_ns as f64 * 1e-9;
        let mut timer = StageTimer(&*clock);
        let LoopBuffers {
            mut wake_latency,
            mut window_latency,
            mut stages,
            mut transitions,
        } = buffers;
        let (mut dropped, mut pending, mut missed, mut streak) = (0u64, 0u64, 0u64, 0u32);
        let mut applied_v_s = 0.0;
        let mut non_finite = false;
        let start_ns = clock.now_ns();
        let mut deadline = start_ns;
        let mut ticks = 0u64;
        let mut rig_armed = false;
        let mut fault_detail = None;
        loop {
            clock.sleep_until_ns(deadline);
            let wake = clock.now_ns();
            let latency = wake.saturating_sub(deadline);
            // Never a burst of late ticks: skip to the deadline still ahead, count the rest.
            let late_periods = latency / period_ns;
            if late_periods > 0 {
                missed += late_periods;
                streak += 1;
                deadline += late_periods * period_ns;
            } else {
                streak = 0;
            }
            let time_s = (deadline - start_ns) as f64 * 1e-9;
            let periods = u32::try_from(1 + late_periods).unwrap_or(u32::MAX);
            // A simulated rig moves on to now first: it has been moving for every period since
            // the last tick, the skipped ones too.
            let elapsed_s = if ticks == 0 {
                0.0
            } else {
                f64::from(periods) * dt_s
            };
            let truth = (advance_rig)(&mut rig, elapsed_s);
            let sensed = control.sense_over(&mut rig, &mut timer, periods);

            let joystick = joystick.as_ref().map(|slot| slot.latest());
            let joystick_silence_s = joystick.map(|latest| match latest {
                Some((_, at)) => wake.saturating_sub(at) as f64 * 1e-9,
                None => time_s,
            });
            let decision = supervisor.step(&SupervisorInputs {
                time_s,
                elapsed_s: (1 + late_periods) as f64 * dt_s,
                measured: sensed.measured,
                estimate: sensed.estimate,
                hal_error: sensed.hal_error.map(|e| e.kind),
                non_finite,
                applied_v_s,
                overrun_streak: streak,
                stop_requests: stop_requests.load(Ordering::Relaxed),
                joystick_silence_s,
                buttons: joystick.flatten().map_or(0, |(j, _)| j.buttons),
                link_error_rate: rig.link_stats().map_or(0.0, |l| l.error_rate),
                remaining_s: duration_s.map(|d| d - time_s),
            });
            let armed = matches!(
                decision.state,
                SupervisorState::Armed | SupervisorState::Flying | SupervisorState::Landing
            );
            if armed != rig_armed {
                // The board's own arming (and its watchdog) follows the supervisor. A refusal
                // shows as the next read's error; nothing to do here.
                let _ = rig.set_armed(armed);
                rig_armed = armed;
            }
            if let Some(transition) = decision.transition {
                if transitions.len() < MAX_TRANSITIONS {
                    transitions.push(TimedTransition { time_s, transition });
                }
                let kind = if transition.to == SupervisorState::Fault {
                    EventKind::Fault
                } else {
                    EventKind::Transition
                };
                let detail = if kind == EventKind::Fault {
                    // A rig error says what the backend saw ("the board's watchdog cut the
                    // motors"), not only that there was one.
                    match (transition.trigger, sensed.hal_error) {
                        (Trigger::HalError | Trigger::LinkLost | Trigger::StaleSample, Some(e)) => {
                            fault_detail = Some(e.detail);
                            e.detail
                        }
                        (t, _) => t.name(),
                    }
                } else {
                    transition.to.name()
                };
                push_entry(
                    &mut ring,
                    Entry::Event(Event {
                        tick: ticks,
                        time_s,
                        kind,
                        detail,
                        value: f64::from(transition.to.code()),
                    }),
                    &mut dropped,
                    &mut pending,
                    time_s,
                    ticks,
                );
            }
            let refs = decision
                .references
                .unwrap_or_else(|| match joystick.flatten() {
                    Some((j, _)) => References {
                        pitch_rad: j.x * joystick_scale[0],
                        travel_rate_rad_per_s: j.x * joystick_scale[0],
                        elevation: ElevationRef::Rate(j.y * joystick_scale[1]),
                        joystick_xy: [j.x, j.y],
                    },
                    None => scenario.references_at(time_s),
                });
            let mut outcome =
                control.act(&mut rig, &sensed, &refs, time_s, decision.drive, &mut timer);
            applied_v_s = outcome.record.v_f + outcome.record.v_b;
            non_finite = outcome.output.non_finite;
            outcome.record.state = decision.state.code();
            outcome.record.timing_ns[0] = u32::try_from(latency).unwrap_or(u32::MAX);
            if late_periods > 0 {
                outcome.record.flags |= flags::DEADLINE_MISSED;
            }
            if let Some(truth) = truth {
                outcome.record.truth = truth;
            }
            let t = outcome.record.timing_ns;
            wake_latency.record(latency);
            window_latency.record(latency);
            stages.read.record(u64::from(t[1]));
            stages.estimate.record(u64::from(t[2]));
            stages.control.record(u64::from(t[3]));
            stages.write.record(u64::from(t[4]));
            stages.tick.record(clock.now_ns().saturating_sub(wake));
            let x = outcome.record.estimate;
            push_entry(
                &mut ring,
                Entry::Tick(outcome.record),
                &mut dropped,
                &mut pending,
                time_s,
                ticks,
            );
            ticks += 1;
            status.publish_tick(
                decision.state.code(),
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
            if supervisor.finished() {
                // A bounded run that landed early idles (motors at 0) to its end, so that it
                // lasts what was asked; a fault ends it now.
                let fault = supervisor.cause().is_none_or(Trigger::is_fault);
                let time_up = self
                    .duration_s
                    .is_none_or(|d| time_s + dt_s >= d - 0.5 * dt_s);
                if fault || time_up {
                    break;
                }
            }
            deadline += period_ns;
        }
        let ended_at = std::time::Instant::now();
        let stop_failed = rig.stop_motors().is_err();
        let link = rig.link_stats();
        let end_s = (deadline - start_ns) as f64 * 1e-9;
        let end = Entry::Event(Event {
            tick: ticks,
            time_s: end_s,
            kind: EventKind::End,
            detail: supervisor.cause().map_or("stopped", Trigger::name),
            value: 0.0,
        });
        // The ring may be full: wait for the logger rather than lose the last dropout marker
        // and the end marker (the loop is over; nothing is late any more).
        if pending > 0 {
            let marker = Entry::Event(Event {
                tick: ticks,
                time_s: end_s,
                kind: EventKind::Dropout,
                detail: "telemetry ring full: records dropped",
                value: pending as f64,
            });
            push_waiting(&mut ring, marker);
        }
        push_waiting(&mut ring, end);
        done.store(true, Ordering::Release);
        ControlReport {
            ticks,
            missed_periods: missed,
            dropped_records: dropped,
            wake_latency,
            stages,
            transitions,
            final_state: supervisor.state(),
            cause: supervisor.cause(),
            stop_failed,
            fault_detail,
            link,
            ended_at,
        }
    }
}
