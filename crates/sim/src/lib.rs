//! Lockstep closed-loop simulation: the engine's control period against the simulated rig,
//! on a virtual clock (no sleeping), as fast as the machine goes.
//!
//! Per tick at `t = k T`: the scenario gives the references, the engine reads the rig,
//! estimates, controls and writes the motors, the record gets the rig's true state and goes to
//! the log, then the rig integrates the plant over `T` with the new command held.

#![deny(unsafe_code)]

use std::io::Write;
use std::time::Instant;

use heli_config::{AxisName, Config, ConfigError, MotorName, SimFault, SimStart};
use heli_engine::{ControlLoop, Drive, NoClock};
use heli_gains::Gains;
use heli_hal_sim::{Axis, Fault, FaultKind, Motor, SimRig, SimSettings, Start};
use heli_model::{State, idx};
use heli_scenario::{Scenario, StartPose};
use heli_telemetry::{Entry, Event, EventKind, LogWriter, flags};
use serde::Serialize;

pub use heli_telemetry::{StepMetrics, Tracking, tracking};

/// The simulated rig's settings from `[sim]` and `[encoders]` (the simulated encoders are the
/// ones the config says the rig has), with the start pose the scenario asks for.
pub fn sim_settings(config: &Config, scenario: &Scenario) -> SimSettings {
    let s = &config.file.sim;
    let e = &config.file.encoders;
    let start = match scenario.start {
        Some(StartPose::Hover) => Start::Hover,
        Some(StartPose::Rest) => Start::Rest,
        None => match s.start {
            SimStart::Hover => Start::Hover,
            SimStart::Rest => Start::Rest,
        },
    };
    let axis = |a: AxisName| match a {
        AxisName::Travel => Axis::Travel,
        AxisName::Pitch => Axis::Pitch,
        AxisName::Elevation => Axis::Elevation,
    };
    let faults = s
        .faults
        .iter()
        .map(|f| match *f {
            SimFault::ThrustLoss {
                at_s,
                motor,
                factor,
            } => Fault {
                at_s,
                kind: FaultKind::ThrustLoss {
                    motor: match motor {
                        MotorName::Front => Motor::Front,
                        MotorName::Back => Motor::Back,
                    },
                    factor,
                },
            },
            SimFault::EncoderFreeze { at_s, axis: a } => Fault {
                at_s,
                kind: FaultKind::EncoderFreeze { axis: axis(a) },
            },
            SimFault::EncoderJump {
                at_s,
                axis: a,
                counts,
            } => Fault {
                at_s,
                kind: FaultKind::EncoderJump {
                    axis: axis(a),
                    counts,
                },
            },
        })
        .collect();
    SimSettings {
        ideal: s.ideal,
        start,
        seed: s.seed,
        substeps: s.substeps,
        counts_per_rev: [
            e.travel_counts_per_rev,
            e.pitch_counts_per_rev,
            e.elevation_counts_per_rev,
        ],
        count_sign: [e.travel_sign, e.pitch_sign, e.elevation_sign],
        rest_elevation_rad: s.rest_elevation_rad,
        rest_pitch_rad: 0.0,
        elevation_max_rad: s.elevation_max_rad,
        pitch_limit_rad: s.pitch_limit_rad,
        thrust_front: s.thrust_front,
        thrust_back: s.thrust_back,
        motor_time_constant_s: s.motor_time_constant_s,
        encoder_noise_counts: s.encoder_noise_counts,
        travel_damping_per_s: s.travel_damping_per_s,
        faults,
    }
}

/// The summary of a run (`heli sim --json` prints it).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Simulated time, s.
    pub duration_s: f64,
    /// Control periods run.
    pub ticks: u64,
    /// Wall-clock time of the loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speed: f64,
    /// Tracking of the pitch and the elevation rate (true state against the references used).
    pub tracking: TrackingSummary,
    /// Largest |pitch|, rad.
    pub max_abs_pitch: f64,
    /// Largest |elevation|, rad (a run from the table starts at about 0.5).
    pub max_abs_elevation: f64,
    /// Largest |elevation| after the first second the arm was within 0.05 rad of level, rad
    /// (NaN if it never got there).
    pub max_abs_elevation_after_level: f64,
    /// When the arm first came within 0.05 rad of level, s (NaN if never).
    pub level_at_s: f64,
    /// Largest |e(t) - e(0) - integral of e_dot_c|, rad: how far the elevation strays from
    /// where the commanded rates put it (a rate controller's drift).
    pub max_elevation_drift: f64,
    /// Fraction of ticks with a motor in saturation.
    pub saturated_fraction: f64,
    /// Fraction of ticks with a non-finite controller output (0 V sent).
    pub non_finite_fraction: f64,
    /// True state at the end `[p, p_dot, e, e_dot, lambda, lambda_dot]`.
    pub final_state: [f64; 6],
    /// Whether the state stayed finite and inside the mechanical range.
    pub diverged: bool,
    /// The controller.
    pub mode: &'static str,
    /// The estimator.
    pub estimator: &'static str,
    /// The scenario.
    pub scenario: String,
    /// The noise seed.
    pub seed: u64,
}

/// Tracking of the two references the lab's controllers follow.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingSummary {
    /// Pitch, rad.
    pub pitch: Tracking,
    /// Elevation rate, rad/s.
    pub elevation_rate: Tracking,
}

/// What a run needs besides the configuration.
#[derive(Debug)]
pub struct RunOptions<'a, W: Write> {
    /// The references.
    pub scenario: &'a Scenario,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Where the telemetry goes, if anywhere.
    pub log: Option<&'a mut LogWriter<W>>,
}

/// A run that could not be made.
#[derive(Debug)]
pub enum SimError {
    /// The configuration cannot be flown.
    Config(Vec<ConfigError>),
    /// The log could not be written.
    Log(std::io::Error),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Config(errors) => {
                for (i, e) in errors.iter().enumerate() {
                    if i > 0 {
                        writeln!(f)?;
                    }
                    write!(f, "{e}")?;
                }
                Ok(())
            }
            SimError::Log(e) => write!(f, "cannot write the log: {e}"),
        }
    }
}

impl std::error::Error for SimError {}

/// Everything a run is built from, designed and checked before the first tick.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The gains.
    pub gains: Gains,
    /// The loop.
    pub control: ControlLoop,
    /// The rig.
    pub rig: SimRig,
}

/// Designs the gains, builds the loop and the rig.
///
/// # Errors
/// Anything in the configuration that cannot be flown, naming the key.
pub fn prepare(config: &Config, scenario: &Scenario) -> Result<Prepared, SimError> {
    let gains = heli_gains::design(config).map_err(|e| SimError::Config(e.0))?;
    let control = ControlLoop::new(config, &gains).map_err(|e| SimError::Config(vec![e]))?;
    let rig = SimRig::new(gains.plant, sim_settings(config, scenario));
    Ok(Prepared {
        gains,
        control,
        rig,
    })
}

/// Runs the closed loop for `options.duration_s` simulated seconds.
///
/// # Errors
/// A configuration that cannot be flown (before anything runs) or a failing log.
pub fn run<W: Write>(config: &Config, options: RunOptions<'_, W>) -> Result<Summary, SimError> {
    let prepared = prepare(config, options.scenario)?;
    run_prepared(prepared, config, options)
}

/// Runs a loop and rig built by [`prepare`] (so a caller can refuse a bad config before it
/// creates any file, without designing twice).
///
/// # Errors
/// A failing log.
pub fn run_prepared<W: Write>(
    prepared: Prepared,
    config: &Config,
    options: RunOptions<'_, W>,
) -> Result<Summary, SimError> {
    let Prepared {
        mut control,
        mut rig,
        ..
    } = prepared;
    let dt = control.period_s();
    let ticks = (options.duration_s / dt).round().max(0.0) as u64;
    let n = usize::try_from(ticks).unwrap_or(usize::MAX);
    let mut series = Series::with_capacity(n);
    let mut log = options.log;
    let mut saturated = 0u64;
    let mut non_finite = 0u64;
    let mut diverged = false;
    let started = Instant::now();
    for k in 0..ticks {
        let t = k as f64 * dt;
        let refs = options.scenario.references_at(t);
        let mut outcome = control.tick(&mut rig, &refs, t, Drive::Fly, &mut NoClock);
        let x = rig.state();
        outcome.record.truth.copy_from_slice(x.as_slice());
        if outcome.record.flags & flags::SATURATED != 0 {
            saturated += 1;
        }
        if outcome.record.flags & flags::NON_FINITE != 0 {
            non_finite += 1;
        }
        if !x.iter().all(|v| v.is_finite()) {
            diverged = true;
        }
        series.push(t, &outcome.record.reference, &x);
        if let Some(log) = log.as_deref_mut() {
            log.write(&Entry::Tick(outcome.record))
                .map_err(SimError::Log)?;
        }
        rig.advance(dt);
    }
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(log) = log {
        log.write(&Entry::Event(Event {
            tick: ticks,
            time_s: ticks as f64 * dt,
            kind: EventKind::End,
            detail: "duration reached",
            value: 0.0,
        }))
        .map_err(SimError::Log)?;
        log.flush().map_err(SimError::Log)?;
    }
    let final_state = rig.state();
    let duration_s = ticks as f64 * dt;
    Ok(Summary {
        duration_s,
        ticks,
        wall_s,
        speed: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            f64::INFINITY
        },
        tracking: TrackingSummary {
            // In pd-travel the pitch reference is the travel loop's output, not a script.
            pitch: tracking(
                &series.t,
                &series.ref_p,
                &series.p,
                if config.file.control.mode == heli_config::ControlMode::PdTravel {
                    f64::INFINITY
                } else {
                    0.01
                },
            ),
            elevation_rate: tracking(&series.t, &series.ref_e_dot, &series.e_dot, 0.01),
        },
        max_abs_pitch: series.p.iter().fold(0.0, |m, v| m.max(v.abs())),
        max_abs_elevation: series.e.iter().fold(0.0, |m, v| m.max(v.abs())),
        max_abs_elevation_after_level: series.max_abs_elevation_after_level(),
        level_at_s: series.level_at_s(),
        max_elevation_drift: series.max_elevation_drift(dt),
        saturated_fraction: ratio(saturated, ticks),
        non_finite_fraction: ratio(non_finite, ticks),
        final_state: state_array(&final_state),
        diverged: diverged || final_state[idx::E].abs() > 1.5,
        mode: control.controller().mode().name(),
        estimator: estimator_name(config),
        scenario: options.scenario.name.clone(),
        seed: config.file.sim.seed,
    })
}

fn estimator_name(config: &Config) -> &'static str {
    config.file.estimator.kind.name()
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

fn state_array(x: &State) -> [f64; 6] {
    let mut a = [0.0; 6];
    a.copy_from_slice(x.as_slice());
    a
}

/// The time series the summary is computed from.
#[derive(Debug, Default)]
struct Series {
    t: Vec<f64>,
    ref_p: Vec<f64>,
    ref_e_dot: Vec<f64>,
    p: Vec<f64>,
    e: Vec<f64>,
    e_dot: Vec<f64>,
}

impl Series {
    fn with_capacity(n: usize) -> Self {
        Self {
            t: Vec::with_capacity(n),
            ref_p: Vec::with_capacity(n),
            ref_e_dot: Vec::with_capacity(n),
            p: Vec::with_capacity(n),
            e: Vec::with_capacity(n),
            e_dot: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, t: f64, reference: &[f64; 4], x: &State) {
        self.t.push(t);
        self.ref_p.push(reference[0]);
        self.ref_e_dot.push(reference[1]);
        self.p.push(x[idx::P]);
        self.e.push(x[idx::E]);
        self.e_dot.push(x[idx::E_DOT]);
    }

    fn max_elevation_drift(&self, dt: f64) -> f64 {
        let Some(&e0) = self.e.first() else {
            return 0.0;
        };
        let mut commanded = e0;
        let mut worst = 0.0f64;
        for (e, r) in self.e.iter().zip(&self.ref_e_dot) {
            worst = worst.max((e - commanded).abs());
            if r.is_finite() {
                commanded += r * dt;
            }
        }
        worst
    }

    fn level_index(&self) -> Option<usize> {
        self.e.iter().position(|e| e.abs() < 0.05)
    }

    fn level_at_s(&self) -> f64 {
        self.level_index().map_or(f64::NAN, |i| self.t[i])
    }

    fn max_abs_elevation_after_level(&self) -> f64 {
        match self.level_index() {
            Some(i) => {
                let from = self.t[i] + 1.0;
                self.t
                    .iter()
                    .zip(&self.e)
                    .filter(|(t, _)| **t >= from)
                    .fold(0.0, |m, (_, e)| m.max(e.abs()))
            }
            None => f64::NAN,
        }
    }
}
