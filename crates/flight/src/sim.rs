//! `heli sim`: the daemon's flight in lockstep on a virtual clock, against the simulated rig.

use std::io::Write;

use heli_config::Config;
use heli_scenario::Scenario;
use heli_telemetry::LogWriter;

pub use heli_sim::{LOG_FILE_BATCH, Summary};

use crate::rig::{Purpose, sim_rig, starts_in_flight};
use crate::{Failure, Preflight, preflight_with};

/// How a simulation runs.
pub struct SimOptions<'a, W: Write> {
    /// Simulated time, s.
    pub duration_s: f64,
    /// Land so that the rig is on the table when the time is up, as `heli run --duration`
    /// does (else the flight runs to the end of the time).
    pub land_at_end: bool,
    /// Where the telemetry goes, if anywhere.
    pub log: Option<&'a mut LogWriter<W>>,
    /// Told the fraction done (0..1) every simulated second, for a progress bar.
    pub progress: Option<&'a mut dyn FnMut(f64)>,
}

impl<W: Write> std::fmt::Debug for SimOptions<'_, W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimOptions")
            .field("duration_s", &self.duration_s)
            .field("land_at_end", &self.land_at_end)
            .finish_non_exhaustive()
    }
}

impl<W: Write> SimOptions<'_, W> {
    /// `duration_s` of flight, no log, no landing at the end.
    pub fn for_duration(duration_s: f64) -> Self {
        Self {
            duration_s,
            land_at_end: false,
            log: None,
            progress: None,
        }
    }
}

/// Flies the preflighted flight against the simulated rig of `[plant]` and `[sim]`, in
/// lockstep: the supervised loop the daemon flies (arming, envelope, failsafes), with the
/// supervisor in flight from the start when the rig starts at the equilibrium.
///
/// # Errors
/// The log could not be written (exit 4).
pub fn simulate<W: Write + Send>(
    preflight: &Preflight,
    options: SimOptions<'_, W>,
) -> Result<Summary, Failure> {
    simulate_on(preflight, sim_rig(preflight, Purpose::Flight), options)
}

/// [`simulate`] against another simulated rig than the configuration's (a rig of the
/// robustness family, `heli sim --family N --rig K`).
///
/// # Errors
/// The log could not be written (exit 4).
pub fn simulate_on<W: Write + Send>(
    preflight: &Preflight,
    rig: heli_hal_sim::SimRig,
    options: SimOptions<'_, W>,
) -> Result<Summary, Failure> {
    let flight = preflight.flight(
        options.land_at_end.then_some(options.duration_s),
        starts_in_flight(&rig),
    );
    heli_sim::run(
        flight,
        rig,
        heli_sim::RunOptions {
            duration_s: options.duration_s,
            log: options.log,
            progress: options.progress,
        },
    )
    .map_err(|e| Failure::internal(format!("cannot write the log: {e}")))
}

/// [`simulate`] of a configuration and a scenario (tests, benchmarks, tools).
///
/// # Errors
/// The configuration is refused (exit 2), or the log could not be written (exit 4).
pub fn run<W: Write + Send>(
    config: &Config,
    scenario: &Scenario,
    options: SimOptions<'_, W>,
) -> Result<Summary, Failure> {
    simulate(&preflight_with(config, scenario.clone())?, options)
}

/// [`run`] with every tick logged in memory and read back: the summary and the log (tests,
/// tuning tools). The log's header is the one `heli sim` writes.
///
/// # Errors
/// The configuration is refused (exit 2); writing or reading the in-memory log failed.
pub fn run_logged(
    config: &Config,
    scenario: &Scenario,
    duration_s: f64,
) -> Result<(Summary, heli_telemetry::Log), Failure> {
    let preflight = preflight_with(config, scenario.clone())?;
    let in_flight = starts_in_flight(&sim_rig(&preflight, Purpose::Flight));
    let info = preflight.run_info("sim", Some(duration_s), in_flight);
    let mut log = LogWriter::new(Vec::new(), &info, &preflight.config)
        .map_err(|e| Failure::internal(format!("cannot start the log: {e}")))?;
    let summary = simulate(
        &preflight,
        SimOptions {
            log: Some(&mut log),
            ..SimOptions::for_duration(duration_s)
        },
    )?;
    let bytes = log
        .finish()
        .map_err(|e| Failure::internal(format!("cannot close the log: {e}")))?;
    let log = heli_telemetry::read_log_from(&bytes[..])
        .map_err(|e| Failure::internal(format!("cannot read the log back: {e}")))?;
    Ok((summary, log))
}
