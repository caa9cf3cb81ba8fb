//! `heli run`: the daemon. With the simulated rig it flies in real time, so the whole daemon
//! runs without hardware.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use heli_flight::Failure;
use heli_flight::daemon::RunOptions;
use heli_flight::report::RunSummary;

/// `heli run`'s arguments.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The configuration file (default: configs/sim.toml, built in).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run this long, landing included, s (default: until a signal).
    #[arg(long = "duration")]
    duration_s: Option<f64>,
    /// Write the telemetry here (default: [realtime] log_dir with a timestamped name, or none).
    /// A name ending in .mcap also gets an MCAP file: the CBOR log then goes beside it as
    /// NAME.cbor, and NAME.mcap is exported from it when the run ends.
    #[arg(long)]
    log: Option<PathBuf>,
    /// References without a joystick: steps, report, hover or a scenario file.
    #[arg(long)]
    scenario: Option<String>,
    /// One JSON summary at exit instead of text.
    #[arg(long)]
    json: bool,
    /// Test hook: the logger thread stalls this long at the start.
    #[arg(long, hide = true)]
    stall_logger_ms: Option<u64>,
    /// Draw the flight's figure (as `heli log plot`) to this PNG at the end.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// The I/O board's serial device, over `[rig] device` (needs `backend = "serial"`).
    #[arg(long)]
    port: Option<String>,
    /// Serve the flight live over the Foxglove WebSocket protocol, on ADDR (default:
    /// `[live] address`, 127.0.0.1:8765); `[live] enabled = true` does the same.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    live: Option<String>,
}

/// Runs `heli run`.
pub fn run(args: &RunArgs) -> Result<(), Failure> {
    let config = heli_flight::load_config(args.config.as_deref())?;
    // Everything is designed and checked before a thread starts or a file is created.
    let preflight = heli_flight::preflight(&config, args.scenario.as_deref())?;
    let duration_s = heli_flight::positive_seconds("--duration", args.duration_s)?;
    let (log_arg, mcap) = super::split_mcap(args.log.as_deref());
    if let Some(log) = &log_arg {
        heli_flight::check_log_path(log, args.config.as_deref())?;
    }
    if let Some(mcap) = &mcap {
        super::check_mcap_path(mcap)?;
    }
    let (log, temporary) = heli_flight::log_path(
        log_arg.as_deref(),
        config.file.realtime.log_dir.as_deref(),
        args.plot.is_some(),
        "run",
    );
    let live = match args.live.as_deref() {
        None => None,
        Some("") => Some(None),
        Some(a) => Some(Some(a.parse().map_err(|_| {
            Failure::usage(format!(
                "--live {a:?}: not an address and port like 127.0.0.1:8765"
            ))
        })?)),
    };
    let flown = heli_flight::daemon::fly(
        &preflight,
        &RunOptions {
            duration_s,
            log: log.clone(),
            port: args.port.as_deref(),
            stall_logger: args.stall_logger_ms.map(Duration::from_millis),
            live,
        },
    )?;
    // What went wrong after the flight, in the order it happened; the exit status is the
    // most severe of these and the flight's own (a rig fault is never masked).
    let mut later = Vec::new();
    if let Some(e) = &flown.report.logger.error {
        later.push(Failure::internal(format!(
            "the log could not be written: {e}"
        )));
    } else {
        if let (Some(mcap), Some(cbor)) = (&mcap, &log)
            && let Err(f) = super::export_mcap(cbor, mcap)
        {
            later.push(f);
        }
        if let Err(f) = super::plot_and_clean(args.plot.as_deref(), log.as_deref(), temporary) {
            later.push(f);
        }
    }
    let mut summary = flown.summary;
    if temporary {
        summary.log = None;
    }
    super::conclude(
        "heli run",
        &mut summary,
        |s| &mut s.ending,
        to_text,
        args.json,
        later,
    )
}

fn to_text(s: &RunSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "heli run: {} with {}, scenario {}: {:.2} s, {} ticks, {} missed periods, {} records dropped; ended: {} ({})",
        s.flight.mode,
        s.flight.estimator,
        s.flight.scenario,
        s.flight.duration_s,
        s.flight.ticks,
        s.missed_periods,
        s.dropped_records,
        s.ending.exit_reason,
        s.ending.supervisor_state
    );
    let l = s.latency_us;
    let _ = writeln!(
        out,
        "wake-up latency: min {:.1} us, p50 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1}; longest stall {:.1} ms; tick compute p50 {:.1} us, p99.9 {:.1} us; {}",
        l.min,
        l.p50,
        l.p99,
        l.p999,
        l.max,
        1e3 * s.ending.longest_stall_s,
        s.compute_us.tick.p50,
        s.compute_us.tick.p999,
        s.realtime
    );
    for t in &s.ending.transitions {
        let _ = writeln!(
            out,
            "  {:8.3} s  {} -> {}  ({})",
            t.time_s, t.from, t.to, t.trigger
        );
    }
    let _ = writeln!(
        out,
        "max |pitch| {:.3} rad, max |elevation| {:.3} rad, saturated {:.1} % of ticks",
        s.flight.metrics.max_abs_pitch,
        s.flight.metrics.max_abs_elevation,
        100.0 * s.flight.metrics.saturated_fraction
    );
    if let Some(l) = &s.link {
        let _ = writeln!(
            out,
            "serial line: {} samples, {} CRC errors, {} frame errors, {} samples lost, error rate {:.3}",
            l.samples, l.crc_errors, l.frame_errors, l.lost_samples, l.error_rate
        );
    }
    if let Some(detail) = &s.rig_detail {
        let _ = writeln!(out, "rig: {detail}");
    }
    if let Some(log) = &s.log {
        let _ = writeln!(out, "log: {}", log.display());
    }
    out
}
