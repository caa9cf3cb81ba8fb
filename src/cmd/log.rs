//! `heli log`: read a flight log back: a summary, CSV, MATLAB and MCAP export, the report
//! figure.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

use clap::Subcommand;
use heli_telemetry::{Log, LogError};

use heli_flight::Failure;

/// What to do with a log.
#[derive(Debug, Subcommand)]
pub enum LogCommand {
    /// Print what a log says about its run: duration, missed periods, dropped records,
    /// state transitions and faults, timing percentiles, tracking of the references.
    Summary {
        /// The CBOR log (`heli sim --log` or `heli run`).
        file: PathBuf,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Write every tick record as CSV (one column per field, floats exact).
    Csv {
        /// The CBOR log.
        file: PathBuf,
        /// The CSV file to write (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write the events (transitions, faults, dropouts...) to this CSV file.
        #[arg(long)]
        events: Option<PathBuf>,
    },
    /// Write a MATLAB file (MAT version 4, as the lab's "To File" blocks write): one N x 1
    /// variable per signal, `t`, `p`, `p_ref`, `e_dot`, `e_dot_ref`, `lambda`, `V_f`, `V_b`,
    /// ... (`load('F.mat'); plot(t, p, t, p_ref)`).
    Mat {
        /// The CBOR log.
        file: PathBuf,
        /// The .mat file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write an MCAP file for Foxglove Studio or PlotJuggler: JSON messages with JSON Schemas
    /// on `/heli/measured`, `/heli/estimate`, `/heli/truth`, `/heli/reference`,
    /// `/heli/integrators`, `/heli/motors`, `/heli/supervisor`, `/heli/timing` (one per tick)
    /// and `/heli/events`, stamped with the loop time.
    Mcap {
        /// The CBOR log.
        file: PathBuf,
        /// The .mcap file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw the report figure: pitch, elevation rate, elevation, travel, motor voltages and
    /// the estimates, stacked on one time axis, with state and fault markers, as a PNG.
    Plot {
        /// The CBOR log.
        file: PathBuf,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// Width, pixels.
        #[arg(long, default_value_t = 1400, value_parser = clap::value_parser!(u32).range(400..=16384))]
        width: u32,
        /// Height, pixels.
        #[arg(long, default_value_t = 1800, value_parser = clap::value_parser!(u32).range(600..=16384))]
        height: u32,
    },
}

/// Runs `heli log ...`.
pub fn run(cmd: &LogCommand) -> Result<(), Failure> {
    match cmd {
        LogCommand::Summary { file, json } => {
            let summary = heli_logtools::summary(&read(file)?);
            if *json {
                let text = serde_json::to_string_pretty(&summary)
                    .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))?;
                super::print(&format!("{text}\n"))?;
            } else {
                super::print(&summary.to_text())?;
            }
            Ok(())
        }
        LogCommand::Csv { file, out, events } => {
            let log = read(file)?;
            match out {
                Some(path) => heli_logtools::write_csv(&log, create(path)?)
                    .map_err(|e| write_failure(path, &e))?,
                None => match heli_logtools::write_csv(&log, io::stdout().lock()) {
                    // `heli log csv x.cbor | head`: the reader had enough.
                    Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {}
                    r => r.map_err(|e| write_failure(Path::new("<stdout>"), &e))?,
                },
            }
            if let Some(path) = events {
                heli_logtools::write_events_csv(&log, create(path)?)
                    .map_err(|e| write_failure(path, &e))?;
            }
            Ok(())
        }
        LogCommand::Mat { file, out } => {
            let log = read(file)?;
            heli_logtools::write_mat(&log, create(out)?).map_err(|e| write_failure(out, &e))
        }
        LogCommand::Mcap { file, out } => {
            let log = read(file)?;
            heli_logtools::write_mcap(&log, create(out)?).map_err(|e| write_failure(out, &e))
        }
        LogCommand::Plot {
            file,
            out,
            width,
            height,
        } => {
            let log = read(file)?;
            heli_logtools::plot(&log, out, *width, *height)
                .map_err(|e| Failure::internal(format!("cannot draw the figure: {e}")))
        }
    }
}

/// Reads a whole log, naming the file in any error (exit 4).
pub(super) fn read(path: &Path) -> Result<Log, Failure> {
    heli_telemetry::read_log(path).map_err(|e| match e {
        LogError::Io(e) => {
            Failure::internal(format!("{}: cannot read the log: {e}", path.display()))
        }
        LogError::Format(m) => Failure::internal(format!(
            "{}: not a heli flight log (or a damaged one): {m}",
            path.display()
        )),
    })
}

pub(super) fn create(path: &Path) -> Result<File, Failure> {
    File::create(path)
        .map_err(|e| Failure::internal(format!("{}: cannot create the file: {e}", path.display())))
}

pub(super) fn write_failure(path: &Path, e: &io::Error) -> Failure {
    Failure::internal(format!("{}: cannot write: {e}", path.display()))
}
