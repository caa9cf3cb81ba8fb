//! The subcommands: arguments in, printing out; the flight itself is built by `heli-flight`.

pub mod bringup;
pub mod check;
pub mod design;
pub mod emulate;
pub mod latency;
pub mod log;
pub mod run;
pub mod sim;

use std::path::Path;

use heli_flight::Failure;

/// Draws a log's figure (the `heli log plot` figure) to a PNG.
pub fn plot_log(log: &Path, png: &Path) -> Result<(), Failure> {
    let read = heli_telemetry::read_log(log)
        .map_err(|e| Failure::internal(format!("{}: {e}", log.display())))?;
    heli_logtools::plot(&read, png, 1400, 1800)
        .map_err(|e| Failure::internal(format!("{}: cannot draw the plot: {e}", png.display())))
}

/// Draws the plot of a run that kept its log at `log` (removing the log afterwards when it
/// was a temporary one).
pub fn plot_and_clean(
    plot: Option<&Path>,
    log: Option<&Path>,
    temporary: bool,
) -> Result<(), Failure> {
    let (Some(plot), Some(log)) = (plot, log) else {
        return Ok(());
    };
    let drawn = plot_log(log, plot);
    if temporary {
        let _ = std::fs::remove_file(log);
    }
    drawn
}
