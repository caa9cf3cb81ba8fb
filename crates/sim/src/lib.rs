//! Lockstep closed-loop simulation: the daemon's supervised period against the simulated rig,
//! on a virtual clock (no sleeping), as fast as the machine goes.
//!
//! Per tick at `t = k T`: the rig integrates the plant over the period with the last command
//! held (from the second tick on), the engine's [`SupervisedLoop::step`] reads it, supervises,
//! estimates, controls and writes the motors exactly as the daemon does, the record gets the
//! rig's true state and goes to the log. A run lasts its duration, or less when the supervisor
//! ends it (a fault, or a landing the flight was told to make).
//!
//! Everything is built before the first tick (the assembly crate makes the flight and the rig
//! from a configuration); nothing here reads a configuration.

#![deny(unsafe_code)]

use std::io::Write;
use std::time::Instant;

use heli_control::Mode;
use heli_engine::{FlightOutcome, NoClock, StepInputs, SupervisedLoop};
use heli_hal_sim::SimRig;
use heli_telemetry::{Entry, FlightStats, LogWriter};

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

/// Flies `flight` against `rig` for `options.duration_s` simulated seconds (or until the
/// supervisor ends the run) and writes every tick, every state change and the end to the log.
///
/// # Errors
/// The log could not be written.
pub fn run<W: Write>(
    mut flight: SupervisedLoop,
    mut rig: SimRig,
    options: RunOptions<'_, W>,
) -> std::io::Result<Summary> {
    let dt = flight.period_s();
    let ticks = (options.duration_s / dt).round().max(0.0) as u64;
    // Streamed: memory does not grow with the duration (the log goes to disk).
    let mut stats = FlightStats::new();
    let RunOptions {
        duration_s: _,
        mut log,
        mut progress,
    } = options;
    let per_second = ((1.0 / dt).round() as u64).max(1);
    let scenario = flight.references().scenario.name.clone();
    let started = Instant::now();
    let mut run = 0;
    while run < ticks {
        if run > 0 {
            rig.advance(dt);
        }
        let mut truth = [0.0; 6];
        truth.copy_from_slice(rig.state().as_slice());
        let outcome = flight.step(
            &mut rig,
            &StepInputs {
                periods: 1,
                truth: Some(truth),
                ..StepInputs::default()
            },
            &mut NoClock,
        );
        stats.push(&outcome.record);
        if let Some(log) = log.as_deref_mut() {
            if let Some(event) = outcome.event {
                log.write(&Entry::Event(event))?;
            }
            log.write(&Entry::Tick(outcome.record))?;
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
    if let Some(log) = log {
        log.write(&Entry::Event(flight.end_event("duration reached")))?;
        log.flush()?;
    }
    let duration_s = run as f64 * dt;
    let pitch_steps = !matches!(flight.control().controller().mode(), Mode::PdTravel { .. });
    let metrics = stats.finish(pitch_steps);
    Ok(Summary {
        duration_s,
        ticks: run,
        wall_s,
        speed: speed(duration_s, wall_s),
        metrics,
        mode: flight.control().controller().mode().name(),
        estimator: flight.control().estimator().name(),
        scenario,
        seed: rig.settings().seed,
        outcome: flight.into_outcome(),
    })
}
