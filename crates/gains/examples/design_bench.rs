//! One gain design of a configuration file, for `scripts/bench-design.sh` (callgrind counts
//! the instructions of [`design_gains`] alone, through `--toggle-collect`).
//!
//! `design_bench <config.toml>`: loads the file, then designs once what a start designs: every
//! gain of [`heli_gains::design`] and the discrete estimator `[estimator] kind` names.

use std::hint::black_box;
use std::path::PathBuf;
use std::process::ExitCode;

use heli_config::{Config, EstimatorKind};

/// The design a start makes, the function callgrind counts (kept out of line so its symbol
/// is there to toggle on).
#[inline(never)]
fn design_gains(config: &Config) -> Result<(), String> {
    let gains = heli_gains::design(config).map_err(|e| e.to_string())?;
    let estimator = match config.file.estimator.kind {
        EstimatorKind::Derivative => Ok(()),
        EstimatorKind::Luenberger => heli_gains::luenberger_discrete(config, &gains)
            .map(black_box)
            .map(drop),
        EstimatorKind::Kalman if config.file.imu.use_in_estimator => {
            heli_gains::kalman_imu_discrete(config, &gains)
                .map(black_box)
                .map(drop)
        }
        // The extended filter designs nothing but the hover filter its check reports.
        EstimatorKind::Kalman | EstimatorKind::Ekf => heli_gains::kalman_discrete(config, &gains)
            .map(black_box)
            .map(drop),
    };
    black_box(gains);
    estimator.map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    let Some(path) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: design_bench <config.toml>");
        return ExitCode::from(2);
    };
    let config = match Config::load(&path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    match design_gains(black_box(&config)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}: {e}", path.display());
            ExitCode::FAILURE
        }
    }
}
