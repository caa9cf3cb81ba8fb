//! The subcommands.

pub mod design;
pub mod sim;

use std::path::Path;

use heli_config::Config;

use crate::Failure;

/// Loads the configuration a command was given, or the built-in defaults.
pub fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        Some(path) => Config::load(path).map_err(|e| Failure::config(&e)),
        None => Ok(Config::builtin()),
    }
}
