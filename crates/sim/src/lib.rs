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

use heli_scenario::{Scenario, StartPose};
use heli_telemetry::{Entry, Event, EventKind, LogWriter};
use serde::Serialize;

pub use heli_telemetry::{FlightMetrics, StepMetrics, Tracking, TrackingSummary, tracking};

/// The simulated IMU: `[imu] request_hz`, the `[emulator]` noise, a seed of its own derived
/// from `[sim] seed`.
pub fn sim_imu_settings(config: &Config) -> heli_hal_sim::SimImuSettings {
    let em = &config.file.emulator;
    heli_hal_sim::SimImuSettings {
        rate_hz: config.file.imu.request_hz,
        accel_noise_m_per_s2: em.imu_accel_noise_m_per_s2,
        gyro_noise_rad_per_s: em.imu_gyro_noise_rad_per_s,
        seed: config.file.sim.seed.wrapping_add(0x1A2B_3C4D),
    }
}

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
        rest_pitch_rad: s.rest_pitch_rad,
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
    /// Tracking, extremes, saturation, the final state.
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    /// The controller.
    pub mode: &'static str,
    /// The estimator.
    pub estimator: &'static str,
    /// The scenario.
    pub scenario: String,
    /// The noise seed.
    pub seed: u64,
}

/// What a run needs besides the configuration.
pub struct RunOptions<'a, W: Write> {
    /// The references.
    pub scenario: &'a Scenario,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Where the telemetry goes, if anywhere.
    pub log: Option<&'a mut LogWriter<W>>,
    /// Told the fraction done (0..1) every simulated second, for a progress bar.
    pub progress: Option<&'a mut dyn FnMut(f64)>,
}

impl<W: Write> std::fmt::Debug for RunOptions<'_, W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("scenario", &self.scenario.name)
            .field("duration_s", &self.duration_s)
            .field("log", &self.log.is_some())
            .field("progress", &self.progress.is_some())
            .finish()
    }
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
    let mut rig = SimRig::new(gains.plant, sim_settings(config, scenario));
    if config.file.imu.use_in_estimator {
        rig = rig.with_imu(sim_imu_settings(config));
    }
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
    let mut stats = heli_telemetry::FlightStats::with_capacity(n);
    let mut log = options.log;
    let mut options = RunOptions {
        log: None,
        ..options
    };
    let per_second = ((1.0 / dt).round() as u64).max(1);
    let started = Instant::now();
    for k in 0..ticks {
        let t = k as f64 * dt;
        let refs = options.scenario.references_at(t);
        let mut outcome = control.tick(&mut rig, &refs, t, Drive::Fly, &mut NoClock);
        let x = rig.state();
        outcome.record.truth.copy_from_slice(x.as_slice());
        stats.push(&outcome.record);
        if let Some(log) = log.as_deref_mut() {
            log.write(&Entry::Tick(outcome.record))
                .map_err(SimError::Log)?;
        }
        rig.advance(dt);
        if let Some(report) = options.progress.as_deref_mut()
            && (k + 1) % per_second == 0
        {
            report((k + 1) as f64 / ticks.max(1) as f64);
        }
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
    let duration_s = ticks as f64 * dt;
    let pitch_steps = config.file.control.mode != heli_config::ControlMode::PdTravel;
    let m = stats.finish(pitch_steps);
    Ok(Summary {
        duration_s,
        ticks,
        wall_s,
        speed: if wall_s > 0.0 {
            duration_s / wall_s
        } else {
            f64::INFINITY
        },
        metrics: m,
        mode: control.controller().mode().name(),
        estimator: estimator_name(config),
        scenario: options.scenario.name.clone(),
        seed: config.file.sim.seed,
    })
}

fn estimator_name(config: &Config) -> &'static str {
    config.file.estimator.kind.name()
}
