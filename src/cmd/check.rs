//! `heli check-config FILE`: everything `heli run` checks before anything moves, without
//! touching any hardware: parsing and ranges, the designs (controllability, observability,
//! pole placement), the estimator at the loop rate, the scenario.

use std::path::Path;

use heli_config::{Config, ConfigError, ControlMode, EstimatorKind};

use crate::Failure;

/// The loop must be this much faster than the fastest pole it runs: `|s| T` at most this.
/// Discretised exactly the observer still works beyond it, but a pole within a few periods
/// of the loop amplifies every late wake-up and every quantisation step.
pub const MAX_POLE_TIMES_PERIOD: f64 = 0.5;

/// Runs `heli check-config`.
pub fn run(path: &Path) -> Result<(), Failure> {
    let name = path.display().to_string();
    let config = Config::load(path).map_err(|e| Failure::config(&e))?;
    let mut problems: Vec<ConfigError> = Vec::new();
    let gains = match heli_gains::design(&config) {
        Ok(g) => Some(g),
        Err(e) => {
            problems.extend(e.0);
            None
        }
    };
    let period_s = heli_gains::loop_period_s(&config);
    let rate = config.file.control_loop.rate_hz;
    let mut fastest_estimator = 0.0f64;
    if let Some(gains) = &gains {
        if let Err(e) = heli_engine::ControlLoop::new(&config, gains) {
            problems.push(e);
        }
        match config.file.estimator.kind {
            EstimatorKind::Luenberger => {
                fastest_estimator = gains
                    .observer
                    .poles
                    .iter()
                    .map(|p| p.norm())
                    .fold(0.0, f64::max);
                if fastest_estimator * period_s > MAX_POLE_TIMES_PERIOD {
                    problems.push(config.error(
                        "observer.poles",
                        format!(
                            "the fastest observer pole ({fastest_estimator:.0} rad/s) is too fast for the {rate} Hz loop: |s| T = {:.2}, at most {MAX_POLE_TIMES_PERIOD} (raise loop.rate_hz to at least {:.0} Hz or slow the pole)",
                            fastest_estimator * period_s,
                            fastest_estimator / MAX_POLE_TIMES_PERIOD
                        ),
                    ));
                }
            }
            EstimatorKind::Derivative => {
                fastest_estimator = config.file.estimator.derivative_cutoff_rad_per_s
            }
            EstimatorKind::Kalman => {
                // The discrete filter's error poles as continuous rates: |ln z| / T.
                let rate = |z: &nalgebra::Complex<f64>| {
                    nalgebra::Complex::new(z.norm().ln(), z.arg()).norm() / period_s
                };
                match heli_gains::kalman_discrete(&config, gains) {
                    Ok(k) => fastest_estimator = k.poles_z.iter().map(rate).fold(0.0, f64::max),
                    Err(e) => problems.push(e),
                }
                if config.file.imu.use_in_estimator {
                    match heli_gains::kalman_imu_discrete(&config, gains) {
                        Ok(k) => {
                            fastest_estimator = k
                                .poles_z_imu
                                .iter()
                                .map(rate)
                                .fold(fastest_estimator, f64::max);
                        }
                        Err(e) => problems.push(e),
                    }
                }
            }
        }
        let controller_poles: Vec<f64> = match config.file.control.mode {
            ControlMode::Lqr => gains.lqr.poles.iter().map(|p| p.norm()).collect(),
            ControlMode::LqrI => gains.lqr_i.poles.iter().map(|p| p.norm()).collect(),
            ControlMode::Pd | ControlMode::PdTravel => {
                gains.pd.poles.iter().map(|p| p.norm()).collect()
            }
            ControlMode::Feedforward => Vec::new(),
        };
        let fastest = controller_poles.iter().copied().fold(0.0, f64::max);
        if fastest * period_s > MAX_POLE_TIMES_PERIOD {
            problems.push(config.error(
                "loop.rate_hz",
                format!("the controller's fastest closed-loop pole ({fastest:.0} rad/s) is too fast for the {rate} Hz loop"),
            ));
        }
    }
    if let Err(e) = super::joystick::mapping(&config) {
        problems.push(e);
    }
    if let Err(e) = heli_scenario::Scenario::load(&config.file.scenario.name) {
        problems.push(config.error("scenario.name", e.to_string()));
    }
    if !problems.is_empty() {
        return Err(Failure::config(&heli_config::ConfigErrors(problems)));
    }
    let measured: Vec<&str> = config
        .file
        .observer
        .measured
        .iter()
        .map(|a| a.name())
        .collect();
    println!(
        "{name}: ok: {} with {} (y = [{}]), {rate} Hz loop, fastest estimator pole {fastest_estimator:.0} rad/s (|s| T = {:.3}), scenario {}",
        config.file.control.mode.name(),
        config.file.estimator.kind.name(),
        measured.join(", "),
        fastest_estimator * period_s,
        config.file.scenario.name
    );
    Ok(())
}
