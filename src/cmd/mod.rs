//! The subcommands.

pub mod bringup;
pub mod check;
pub mod design;
pub mod emulate;
pub mod joystick;
pub mod latency;
pub mod log;
pub mod rig;
pub mod run;
pub mod sim;

use std::path::Path;

use heli_config::Config;

use crate::Failure;

/// The program's default configuration: `configs/sim.toml`, built into the binary so that
/// an installed `heli` has it too.
pub const DEFAULT_CONFIG: &str = include_str!("../../configs/sim.toml");

/// How messages name the built-in default configuration.
pub const DEFAULT_CONFIG_NAME: &str = "configs/sim.toml (built in)";

/// Loads the configuration a command was given, or the program's default.
pub fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        Some(path) => Config::load(path).map_err(|e| Failure::config(&e)),
        None => Config::parse(DEFAULT_CONFIG, DEFAULT_CONFIG_NAME).map_err(|e| Failure::config(&e)),
    }
}
