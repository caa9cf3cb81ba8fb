//! The assembly: the one place that builds a flight from a configuration.
//!
//! - [`preflight`]: every check a command makes before anything moves, the same for `heli
//!   check-config`, `run`, `sim`, `bringup` and `emulate-rig`; what it returns ([`Preflight`])
//!   holds the design and the engine's loop, built.
//! - [`settings`]: every conversion from the configuration to a domain crate's settings, each
//!   default in one place.
//! - [`rig`]: choosing and opening the rig backend (the simulated rig, the serial board with
//!   the lab's IMU); [`joystick`]: the evdev joystick's reader.
//! - [`sim`], [`daemon`], [`emulate`]: a flight in lockstep, the daemon in real time, the
//!   emulated rig; [`report`]: their summaries as `--json` prints them.
//! - [`family`]: `heli sim --family N`, the lockstep flight on N rigs drawn within stated
//!   tolerances of the config's plant, in parallel.
//!
//! The domain crates (engine, sim, runtime, HAL backends, bring-up, emulators) take settings,
//! never a configuration; the binary parses arguments, prints, asks, and writes results back
//! into configs.

#![deny(unsafe_code)]

pub mod daemon;
pub mod emulate;
pub mod family;
pub mod joystick;
mod preflight;
pub mod replay;
pub mod report;
pub mod rig;
pub mod settings;
pub mod sim;

use std::path::{Path, PathBuf};

use heli_config::{Config, ConfigErrors};

pub use preflight::{MAX_POLE_TIMES_PERIOD, Preflight, preflight, preflight_with};

/// Exit status of a configuration or design error: nothing moved.
pub const EXIT_CONFIG: u8 = 2;
/// Exit status of a rig fault: a failsafe ended the flight, motors at 0 V.
pub const EXIT_RIG_FAULT: u8 = 3;
/// Exit status of an internal error (a bug or an I/O failure outside the rig).
pub const EXIT_INTERNAL: u8 = 4;

/// Why a command did not succeed: what to print and the exit status.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// Printed on stderr, one problem per line.
    pub message: String,
    /// The documented exit status.
    pub exit_code: u8,
}

impl Failure {
    /// A configuration or design problem (exit 2).
    pub fn config(errors: &ConfigErrors) -> Self {
        Self {
            message: errors.to_string(),
            exit_code: EXIT_CONFIG,
        }
    }

    /// A problem with the command's arguments (exit 2: nothing moved).
    pub fn usage(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            exit_code: EXIT_CONFIG,
        }
    }

    /// A rig fault (exit 3).
    pub fn rig(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            exit_code: EXIT_RIG_FAULT,
        }
    }

    /// A stop request (a signal) before anything moved: not a failure of the program, exit 0
    /// with what it says printed.
    pub fn stopped(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            exit_code: 0,
        }
    }

    /// An internal error (exit 4).
    pub fn internal(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            exit_code: EXIT_INTERNAL,
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Failure {}

/// The program's default configuration: `configs/sim.toml`, built into the binary so that
/// an installed `heli` has it too.
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/sim.toml");

/// How messages name the built-in default configuration.
pub const DEFAULT_CONFIG_NAME: &str = "configs/sim.toml (built in)";

/// Loads the configuration a command was given, or the program's default.
///
/// # Errors
/// Exit 2 with every problem of the file, each naming the key.
pub fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        Some(path) => Config::load(path).map_err(|e| Failure::config(&e)),
        None => Config::parse(DEFAULT_CONFIG, DEFAULT_CONFIG_NAME).map_err(|e| Failure::config(&e)),
    }
}

/// The longest run a `--duration` (or a scenario) may ask for, s: about eleven and a half
/// days. A service that runs for longer runs without one (until it is stopped).
pub const MAX_DURATION_S: f64 = 1e6;

/// A seconds argument (`--duration`): positive, finite, at most [`MAX_DURATION_S`].
///
/// # Errors
/// Exit 2 naming the argument.
pub fn positive_seconds(name: &str, value: Option<f64>) -> Result<Option<f64>, Failure> {
    match value {
        Some(d) if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S) => Err(Failure::usage(
            format!("{name} must be a positive number of seconds up to {MAX_DURATION_S}, got {d}"),
        )),
        v => Ok(v),
    }
}

/// Refuses a `--log` path that would destroy something: the configuration file itself, or
/// an existing file that is not a heli log (a heli log is replaced: a new run, the same name).
///
/// # Errors
/// Exit 2, naming the path.
pub fn check_log_path(log: &Path, config: Option<&Path>) -> Result<(), Failure> {
    use std::os::unix::fs::MetadataExt;
    let Ok(meta) = std::fs::metadata(log) else {
        return Ok(());
    };
    let same = |other: &Path| {
        std::fs::metadata(other).is_ok_and(|m| m.dev() == meta.dev() && m.ino() == meta.ino())
    };
    if config.is_some_and(same) {
        return Err(Failure::usage(format!(
            "{}: is the configuration file; refusing to write the log over it (give another --log)",
            log.display()
        )));
    }
    let is_log = meta.is_file()
        && std::fs::File::open(log)
            .map(std::io::BufReader::new)
            .is_ok_and(|r| heli_telemetry::LogReader::new(r).is_ok());
    if meta.len() > 0 && !is_log {
        return Err(Failure::usage(format!(
            "{}: exists and is not a heli log; refusing to replace it (give another --log)",
            log.display()
        )));
    }
    Ok(())
}

/// A log name in `dir` with the UTC time of day: `heli-20261213-171500.cbor`.
pub fn timestamped_log(dir: &Path) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    dir.join(format!(
        "heli-{year:04}{month:02}{day:02}-{:02}{:02}{:02}.cbor",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    ))
}

/// Where a run's log goes: `--log`, else a timestamped file in `[realtime] log_dir` (for the
/// daemon), else, when a plot needs one, a temporary file (the second value: `true`, remove it
/// afterwards), else nowhere.
pub fn log_path(
    arg: Option<&Path>,
    log_dir: Option<&str>,
    for_plot: bool,
    source: &str,
) -> (Option<PathBuf>, bool) {
    match (arg, log_dir) {
        (Some(p), _) => (Some(p.to_path_buf()), false),
        (None, Some(dir)) => (Some(timestamped_log(Path::new(dir))), false),
        (None, None) if for_plot => (
            Some(std::env::temp_dir().join(format!("heli-{source}-{}.cbor", std::process::id()))),
            true,
        ),
        (None, None) => (None, false),
    }
}
