//! What `heli sim --json` and `heli run --json` print: one shape for what both have (the
//! flight's metrics, the estimator by its one name, how the supervisor ended it), each with
//! its own extras (the seed; the daemon's timing, line and real-time setup).

use std::path::PathBuf;

use heli_engine::FlightOutcome;
use heli_runtime::daemon::DaemonReport;
use heli_runtime::histogram::Percentiles;
use heli_telemetry::FlightMetrics;
use serde::Serialize;

use crate::{EXIT_RIG_FAULT, Preflight};

/// A supervisor state change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionOut {
    /// Loop time, s.
    pub time_s: f64,
    /// The state before.
    pub from: &'static str,
    /// The state after.
    pub to: &'static str,
    /// Why.
    pub trigger: &'static str,
}

/// How a flight ended, and the exit status that says so.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Ending {
    /// The supervisor's state changes.
    pub transitions: Vec<TransitionOut>,
    /// The supervisor's final state (`disarmed`, `fault`, ...).
    pub supervisor_state: &'static str,
    /// Why the flight ended (the supervisor's cause, or how the run was bounded).
    pub exit_reason: &'static str,
    /// What the rig said, when its error ended the flight.
    pub fault_detail: Option<&'static str>,
    /// The longest time the loop did not run (a wake-up's skipped periods), s.
    pub longest_stall_s: f64,
    /// 0, or 3 when a fault ended the flight (motors cut, or a failsafe landing) or the
    /// motors could not be stopped at the end.
    pub exit_code: u8,
}

impl Ending {
    /// The ending of `outcome`; `without_cause` names an ending the supervisor had no cause
    /// for (a simulation's "duration reached", the daemon's "stopped").
    pub fn of(outcome: &FlightOutcome, stop_failed: bool, without_cause: &'static str) -> Self {
        Self {
            transitions: outcome
                .transitions
                .iter()
                .map(|t| TransitionOut {
                    time_s: t.time_s,
                    from: t.transition.from.name(),
                    to: t.transition.to.name(),
                    trigger: t.transition.trigger.name(),
                })
                .collect(),
            supervisor_state: outcome.final_state.name(),
            exit_reason: outcome.cause.map_or(without_cause, |c| c.name()),
            fault_detail: outcome.fault_detail,
            longest_stall_s: outcome.longest_stall_s,
            exit_code: if outcome.is_fault() || stop_failed {
                EXIT_RIG_FAULT
            } else {
                0
            },
        }
    }
}

/// What `heli sim --json` and `heli run --json` both say of a flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightFigures {
    /// Loop time covered (periods run and skipped), s.
    pub duration_s: f64,
    /// Control periods run.
    pub ticks: u64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// Loop seconds per wall second.
    pub speed: f64,
    /// Tracking (of the true state where known, else the estimate), extremes, saturation,
    /// the final state.
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    /// The controller.
    pub mode: &'static str,
    /// The estimator, by its one name.
    pub estimator: &'static str,
    /// The scenario.
    pub scenario: String,
}

impl FlightFigures {
    fn new(
        duration_s: f64,
        ticks: u64,
        wall_s: f64,
        metrics: FlightMetrics,
        names: (&'static str, &'static str, String),
    ) -> Self {
        let (mode, estimator, scenario) = names;
        Self {
            duration_s,
            ticks,
            wall_s,
            speed: heli_sim::speed(duration_s, wall_s),
            metrics,
            mode,
            estimator,
            scenario,
        }
    }
}

/// `heli sim --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimSummary {
    /// The flight.
    #[serde(flatten)]
    pub flight: FlightFigures,
    /// The noise seed.
    pub seed: u64,
    /// How the supervisor ended the flight.
    #[serde(flatten)]
    pub ending: Ending,
}

impl SimSummary {
    /// The summary of a lockstep run.
    pub fn of(s: &heli_sim::Summary) -> Self {
        Self {
            flight: FlightFigures::new(
                s.duration_s,
                s.ticks,
                s.wall_s,
                s.metrics.clone(),
                (s.mode, s.estimator, s.scenario.clone()),
            ),
            seed: s.seed,
            ending: Ending::of(&s.outcome, false, "duration reached"),
        }
    }
}

/// Compute-time percentiles per stage of a tick, us.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stages {
    /// Reading the rig.
    pub read: Percentiles,
    /// Converting and estimating.
    pub estimate: Percentiles,
    /// Supervisor, controller and mixing.
    pub control: Percentiles,
    /// Writing the motors.
    pub write: Percentiles,
    /// The whole tick, wake to ring push.
    pub tick: Percentiles,
}

/// The serial line's counters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkOut {
    /// Intact samples.
    pub samples: u64,
    /// Checksum errors.
    pub crc_errors: u64,
    /// Other bad frames.
    pub frame_errors: u64,
    /// Samples the board's clock says never came.
    pub lost_samples: u64,
    /// Reconnections (while disarmed).
    pub reconnects: u64,
    /// Recent bad-frame rate, 0..1.
    pub error_rate: f64,
}

/// `heli run --json`: `heli sim`'s keys and the daemon's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// The flight.
    #[serde(flatten)]
    pub flight: FlightFigures,
    /// Periods skipped because the loop woke too late for them.
    pub missed_periods: u64,
    /// Records the ring had no room for.
    pub dropped_records: u64,
    /// Wake-up latency, us.
    pub latency_us: Percentiles,
    /// Compute time per stage, us.
    pub compute_us: Stages,
    /// How the supervisor ended the flight.
    #[serde(flatten)]
    pub ending: Ending,
    /// The real-time setup (`realtime: ok` or `realtime: degraded (...)`).
    pub realtime: String,
    /// Each refused real-time step with its fix.
    pub realtime_warnings: Vec<String>,
    /// The serial line's counters (the serial backend).
    pub link: Option<LinkOut>,
    /// The rig's own word on its last error (the Quanser card's error text).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig_detail: Option<String>,
    /// The log, if one was kept.
    pub log: Option<PathBuf>,
    /// The live view's address, when one was served.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<String>,
}

impl RunSummary {
    /// The summary of a daemon's run of `preflight`'s flight.
    pub fn of(report: &DaemonReport, preflight: &Preflight, log: Option<PathBuf>) -> Self {
        let c = &report.control;
        let dt = crate::settings::loop_period_s(&preflight.config);
        let pitch_steps = preflight.config.file.control.mode != heli_config::ControlMode::PdTravel;
        Self {
            flight: FlightFigures::new(
                (c.ticks + c.missed_periods) as f64 * dt,
                c.ticks,
                report.wall_s,
                report.logger.stats.finish(pitch_steps),
                (
                    preflight.mode_name(),
                    preflight.estimator_name(),
                    preflight.scenario.name.clone(),
                ),
            ),
            missed_periods: c.missed_periods,
            dropped_records: c.dropped_records,
            latency_us: c.wake_latency.percentiles(),
            compute_us: Stages {
                read: c.stages.read.percentiles(),
                estimate: c.stages.estimate.percentiles(),
                control: c.stages.control.percentiles(),
                write: c.stages.write.percentiles(),
                tick: c.stages.tick.percentiles(),
            },
            ending: Ending::of(&c.outcome, c.stop_failed, "stopped"),
            realtime: report.realtime.status(),
            realtime_warnings: report.realtime.warnings.clone(),
            link: c.link.map(|l| LinkOut {
                samples: l.samples,
                crc_errors: l.crc_errors,
                frame_errors: l.frame_errors,
                lost_samples: l.lost_samples,
                reconnects: l.reconnects,
                error_rate: l.error_rate,
            }),
            rig_detail: c.rig_detail.clone(),
            log,
            live: None,
        }
    }
}
