//! Tools for heli flight logs: a summary (text or JSON), CSV export and import, MATLAB and
//! MCAP (Foxglove, PlotJuggler) export, and the figure a student puts in the report.
//!
//! Everything works on a [`heli_telemetry::Log`] read by [`heli_telemetry::read_log`], from
//! `heli sim --log` and from the real-time daemon `heli run` alike. Fields a simulated log
//! leaves empty (events, stage times, flags) are handled: the summary omits or zeroes them.

#![deny(unsafe_code)]

/// The channels of the MCAP export and the live view (defined in `heli-telemetry`).
pub use heli_telemetry::channels;
mod csv;
mod mat;
mod mcap;
mod plot;
mod summary;

pub use self::mcap::{MCAP_METADATA_NAME, write_mcap};
pub use csv::{CsvError, EVENT_COLUMNS, read_csv, write_csv, write_events_csv};
pub use heli_telemetry::Percentiles;
pub use mat::{MAT_VARIABLES, MatError, MatVariable, read_mat, write_mat, write_mat_ticks};
pub use plot::{MAX_POINTS_PER_SERIES, PlotError, plot, plot_replay};
pub use summary::{DamageMark, FaultMark, LogSummary, StageTimes, TransitionMark, summary};
