//! `heli check-config FILE`: everything `heli run` checks before anything moves (the one
//! preflight every command makes), without touching any hardware.

use std::path::Path;

use heli_flight::{Failure, settings};

/// Runs `heli check-config`.
pub fn run(path: &Path) -> Result<(), Failure> {
    let config = heli_config::Config::load(path).map_err(|e| Failure::config(&e))?;
    let p = heli_flight::preflight(&config, None)?;
    let measured: Vec<&str> = config
        .file
        .observer
        .measured
        .iter()
        .map(|a| a.name())
        .collect();
    // A config can be checked on a machine without the card: a missing HIL library is a
    // warning here (and exit 3 for `heli run`, before anything moves).
    if config.file.rig.backend == heli_config::RigBackend::Quanser {
        let library = config.file.quanser.library.as_deref().map(Path::new);
        match heli_hal_quanser::probe_library(library) {
            Ok(found) => tracing::info!(library = found, "Quanser HIL library found"),
            Err(e) => eprintln!(
                "{}: warning: key `quanser.library`: {e} (`heli run` would exit 3 on this machine)",
                path.display()
            ),
        }
    }
    let fastest = p.fastest_estimator_pole_rad_per_s;
    super::print(&format!(
        "{}: ok: {} with {} (y = [{}]), {} Hz loop, fastest estimator pole {fastest:.0} rad/s (|s| T = {:.3}), scenario {}\n",
        path.display(),
        p.mode_name(),
        p.estimator_name(),
        measured.join(", "),
        config.file.control_loop.rate_hz,
        fastest * settings::loop_period_s(&config),
        config.file.scenario.name
    ))
}
