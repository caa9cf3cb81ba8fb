//! Lockstep closed-loop simulation: the daemon's supervised period against the simulated rig,
//! on a virtual clock (no sleeping), as fast as the machine goes.
//!
//! Per tick at `t = k T`: the rig integrates the plant over the period with the last command
//! held (from the second tick on), the engine's [`SupervisedLoop::step`] reads it, supervises,
//! estimates, controls and writes the motors exactly as the daemon does, the record gets the
//! rig's true state and goes to the log. A run lasts its duration, or less when the supervisor
//! ends it (a fault, or a landing the flight was told to make).
//!
//! With a log, the entries cross a lock-free ring ([`LOG_RING`] entries) to a second thread
//! that encodes and writes them and keeps the flight's statistics, so the flight, the log's
//! encoding and I/O and the statistics overlap (the statistics see the same records in the
//! same order on either thread: the same figures). The simulation is not real time and a log
//! must be complete: a full ring makes the flight wait for the writer, it never drops an
//! entry. The writer takes the entries in the order they
//! were pushed, so the log is the same bytes as one written on the flight's thread.
//!
//! Everything is built before the first tick (the assembly crate makes the flight and the rig
//! from a configuration); nothing here reads a configuration.

#![deny(unsafe_code)]

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use heli_control::Mode;
use heli_engine::{FlightOutcome, NoClock, StepInputs, StepOutcome, SupervisedLoop};
use heli_hal_sim::SimRig;
use heli_telemetry::{BLOCK_ENTRIES, Entry, FlightStats, LogWriter};

pub use heli_telemetry::{FlightMetrics, StepMetrics, Tracking, TrackingSummary, tracking};

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Simulated time, s.
    pub duration_s: f64,
    /// Control periods run.
    pub ticks: u64,
    /// Wall-clock time of the loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speed: f64,
    /// Tracking, extremes, saturation, the final state.
    pub metrics: FlightMetrics,
    /// The controller.
    pub mode: &'static str,
    /// The estimator.
    pub estimator: &'static str,
    /// The scenario.
    pub scenario: String,
    /// The noise seed.
    pub seed: u64,
    /// How the flight ended: the supervisor's transitions, final state and cause.
    pub outcome: FlightOutcome,
}

/// Loop (or simulated) seconds per wall-clock second; infinite when no wall time passed.
pub fn speed(duration_s: f64, wall_s: f64) -> f64 {
    if wall_s > 0.0 {
        duration_s / wall_s
    } else {
        f64::INFINITY
    }
}

/// What a run needs besides the flight and the rig.
pub struct RunOptions<'a, W: Write> {
    /// Simulated time, s (the run ends sooner if the supervisor ends it).
    pub duration_s: f64,
    /// Where the telemetry goes, if anywhere.
    pub log: Option<&'a mut LogWriter<W>>,
    /// Told the fraction done (0..1) every simulated second, for a progress bar.
    pub progress: Option<&'a mut dyn FnMut(f64)>,
}

impl<W: Write> std::fmt::Debug for RunOptions<'_, W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("duration_s", &self.duration_s)
            .field("log", &self.log.is_some())
            .field("progress", &self.progress.is_some())
            .finish()
    }
}

/// Entries the ring between the flight and the log's writer holds.
pub const LOG_RING: usize = 4096;

/// The batch a lockstep flight's log file is written in, bytes ([`LogWriter::batched`]): a
/// block closes every 64 ticks, 17 kB, a write call each (940 for a minute of flight) where
/// a megabyte's batch makes 16.
pub const LOG_FILE_BATCH: usize = 1 << 20;

/// Entries the log's writer takes off the ring at a time (a block's worth).
pub const LOG_CHUNK: usize = BLOCK_ENTRIES;

/// Entries the flight pushes between two wake-ups of the writer (16 chunks; a quarter of
/// the ring, so the writer drains while the flight fills). A wake-up of a parked thread is
/// a system call: one per chunk was 940 of them for a minute of flight, about 60 now.
pub const LOG_WAKE: usize = 16 * LOG_CHUNK;
const _: () = assert!(
    LOG_RING.is_multiple_of(LOG_WAKE) && LOG_WAKE.is_multiple_of(LOG_CHUNK) && LOG_WAKE < LOG_RING
);

/// Flies `flight` against `rig` for `options.duration_s` simulated seconds (or until the
/// supervisor ends the run) and writes every tick, every state change and the end to the log
/// (on a second thread, see the crate docs).
///
/// # Errors
/// The log could not be written.
pub fn run<W: Write + Send>(
    flight: SupervisedLoop,
    rig: SimRig,
    options: RunOptions<'_, W>,
) -> std::io::Result<Summary> {
    let RunOptions {
        duration_s,
        log,
        progress,
    } = options;
    let Some(log) = log else {
        let mut stats = FlightStats::new();
        let summary = fly(
            flight,
            rig,
            duration_s,
            progress,
            &mut NoLog,
            Some(&mut stats),
        );
        return Ok(summary(&stats));
    };
    let (producer, consumer) = rtrb::RingBuffer::new(LOG_RING);
    let failed = AtomicBool::new(false);
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let writer = scope.spawn(|| write_log(log, consumer, &failed, &done));
        let mut sink = RingSink {
            ring: producer,
            failed: &failed,
            writer: writer.thread().clone(),
            since_wake: 0,
        };
        // The statistics are kept by the writer, from the records it takes off the ring.
        let flown = fly(flight, rig, duration_s, progress, &mut sink, None);
        done.store(true, Ordering::Release);
        writer.thread().unpark();
        // The writer's error first: a flight cut short by it says why.
        let stats = writer.join().expect("the log's writer does not panic")?;
        Ok(flown(&stats))
    })
}

/// Where a flight's entries go.
trait Sink {
    /// Takes the entry `entry` makes (called once, where the entry goes: a tick's record is
    /// built in its slot, not moved there). `false`: the log failed, the flight ends.
    fn push(&mut self, entry: impl FnMut() -> Entry) -> bool;
    /// Whether the entries are wanted at all.
    fn wanted(&self) -> bool;
}

/// No log.
struct NoLog;

impl Sink for NoLog {
    fn push(&mut self, _: impl FnMut() -> Entry) -> bool {
        true
    }
    fn wanted(&self) -> bool {
        false
    }
}

/// The ring to the log's writer: waits while it is full.
///
/// The writer sleeps until the flight wakes it: after every [`LOG_WAKE`]-th entry (the only
/// wake-up but a full ring's and the end's), so how often it wakes does not depend on the
/// scheduling; woken, it takes every whole chunk ([`LOG_CHUNK`] entries) there is. This is
/// the lockstep simulation's sink only; the daemon's real-time thread has its own ring and
/// logger.
struct RingSink<'a> {
    ring: rtrb::Producer<Entry>,
    failed: &'a AtomicBool,
    writer: std::thread::Thread,
    /// Entries pushed, modulo [`LOG_WAKE`].
    since_wake: usize,
}

impl Sink for RingSink<'_> {
    fn push(&mut self, entry: impl FnMut() -> Entry) -> bool {
        let mut entry = entry;
        loop {
            if self.failed.load(Ordering::Relaxed) {
                return false;
            }
            if let Ok(mut slot) = self.ring.write_chunk_uninit(1) {
                // Written into the slot itself: `push` by value and `fill_from_iter` each
                // copied the record to the stack first (64 instructions a tick).
                slot.as_mut_slices().0[0].write(entry());
                // SAFETY: the chunk is the one slot asked for (so the first slice holds it),
                // and it was initialised on the line above.
                #[allow(unsafe_code)]
                unsafe {
                    slot.commit(1);
                }
                self.pushed();
                return true;
            }
            // The ring is full: wake the writer (it may be parked with whole chunks there)
            // and wait for it to make room.
            self.writer.unpark();
            std::thread::yield_now();
        }
    }
    fn wanted(&self) -> bool {
        true
    }
}

impl RingSink<'_> {
    /// Counts a pushed entry; wakes the writer after every [`LOG_WAKE`]-th.
    #[inline(always)]
    fn pushed(&mut self) {
        self.since_wake += 1;
        if self.since_wake == LOG_WAKE {
            // Whole chunks are there: the writer may be parked.
            self.since_wake = 0;
            self.writer.unpark();
        }
    }
}

/// The log's writer: takes the entries off the ring in order until the flight is done and
/// the ring empty, writes them and adds every tick's record to the flight's statistics, then
/// flushes and returns the statistics. On an error it says so (the flight stops pushing) and
/// returns it.
fn write_log<W: Write>(
    log: &mut LogWriter<W>,
    mut ring: rtrb::Consumer<Entry>,
    failed: &AtomicBool,
    done: &AtomicBool,
) -> std::io::Result<FlightStats> {
    let mut stats = FlightStats::new();
    let r = drain(log, &mut ring, done, &mut stats);
    if r.is_err() {
        failed.store(true, Ordering::Relaxed);
    }
    r.map(|()| stats)
}

fn drain<W: Write>(
    log: &mut LogWriter<W>,
    ring: &mut rtrb::Consumer<Entry>,
    done: &AtomicBool,
    stats: &mut FlightStats,
) -> std::io::Result<()> {
    loop {
        // Read before looking at the ring: entries pushed before `done` are then all seen.
        let finished = done.load(Ordering::Acquire);
        // Whole chunks only while the flight goes on, then the rest. Read in place (no copy
        // out of the ring), a chunk at a time so that the flight gets the room back as the log
        // goes.
        loop {
            let available = ring.slots();
            let n = if available >= LOG_CHUNK {
                LOG_CHUNK
            } else if finished && available > 0 {
                available
            } else {
                break;
            };
            let chunk = ring
                .read_chunk(n)
                .expect("the ring holds the entries it counts");
            let (first, second) = chunk.as_slices();
            for entry in first.iter().chain(second) {
                if let Entry::Tick(record) = entry {
                    stats.push(record);
                }
                log.write(entry)?;
            }
            chunk.commit_all();
        }
        if finished {
            return log.flush();
        }
        // Until the flight completes a chunk or ends (either unparks; a spurious wake-up
        // only looks again).
        std::thread::park();
    }
}

/// The flight, its entries into `sink`; `stats`, when given, gets every tick's record
/// (without, the sink's consumer keeps them). Returns what makes the summary from the
/// statistics (`use<S>`: it borrows none of the arguments, so `stats` is free again).
fn fly<S: Sink>(
    mut flight: SupervisedLoop,
    mut rig: SimRig,
    duration_s: f64,
    mut progress: Option<&mut dyn FnMut(f64)>,
    sink: &mut S,
    mut stats: Option<&mut FlightStats>,
) -> impl FnOnce(&FlightStats) -> Summary + use<S> {
    let dt = flight.period_s();
    let ticks = (duration_s / dt).round().max(0.0) as u64;
    let per_second = ((1.0 / dt).round() as u64).max(1);
    let scenario = flight.references().scenario.name.clone();
    let logged = sink.wanted();
    let mut log_ok = true;
    let started = Instant::now();
    let mut run = 0;
    // One outcome for every tick: the step fills it in place.
    let mut outcome = StepOutcome::default();
    // The same inputs every tick but the true state, updated in place.
    let mut inputs = StepInputs {
        periods: 1,
        truth: Some([0.0; 6]),
        ..StepInputs::default()
    };
    while run < ticks {
        if run > 0 {
            rig.advance(dt);
        }
        if let Some(truth) = inputs.truth.as_mut() {
            truth.copy_from_slice(rig.state().as_slice());
        }
        flight.step_into(&mut rig, &inputs, &mut NoClock, &mut outcome);
        if let Some(stats) = stats.as_deref_mut() {
            stats.push(&outcome.record);
        }
        if logged {
            if let Some(event) = outcome.event {
                log_ok &= sink.push(|| Entry::Event(event));
            }
            log_ok &= sink.push(|| Entry::Tick(outcome.record));
            if !log_ok {
                break;
            }
        }
        run += 1;
        if let Some(report) = progress.as_deref_mut()
            && run % per_second == 0
        {
            report(run as f64 / ticks.max(1) as f64);
        }
        if outcome.done {
            break;
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    if logged && log_ok {
        let end = flight.end_event("duration reached");
        sink.push(|| Entry::Event(end));
    }
    let duration_s = run as f64 * dt;
    let pitch_steps = !matches!(flight.control().controller().mode(), Mode::PdTravel { .. });
    let mode = flight.control().controller().mode().name();
    let estimator = flight.control().estimator().name();
    let seed = rig.settings().seed;
    let outcome = flight.into_outcome();
    move |stats| Summary {
        duration_s,
        ticks: run,
        wall_s,
        speed: speed(duration_s, wall_s),
        metrics: stats.finish(pitch_steps),
        mode,
        estimator,
        scenario,
        seed,
        outcome,
    }
}
