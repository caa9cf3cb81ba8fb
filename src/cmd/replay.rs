//! `heli replay`: a log's recorded inputs through the engine and supervisor again.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use heli_flight::Failure;
use heli_flight::replay::{self, Mode, Replayed};
use heli_telemetry::{Entry, Log, LogWriter};
use serde::Serialize;

/// `heli replay` arguments.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The CBOR log of a flight (`heli run` or `heli sim --log`; format version 3).
    pub log: PathBuf,
    /// Replay through this configuration instead of the log's own: a what-if, open loop
    /// (the measurements stay the logged flight's; the rig's response to the new commands
    /// is not known).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write the replayed flight's log here.
    #[arg(long = "log", value_name = "OUT")]
    pub log_out: Option<PathBuf>,
    /// Draw the logged estimates and commands against the replayed ones to this PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// What `heli replay --json` prints.
#[derive(Debug, Serialize)]
struct ReplaySummary {
    log: String,
    /// `check` (the log's own configuration) or `what-if`.
    mode: &'static str,
    /// The configuration replayed through (the log's, or the file given).
    config: String,
    logged_estimator: Option<String>,
    estimator: &'static str,
    controller: &'static str,
    ticks_logged: usize,
    ticks_replayed: usize,
    /// Check: every compared field and event came out as logged.
    identical: bool,
    compared_fields: u64,
    first_mismatch: Option<MismatchOut>,
    /// The replayed flight ended before the log did, at this tick.
    ended_early_at: Option<u64>,
    /// The log has no end event (its run was cut off).
    log_cut_off: bool,
    replayed_end: String,
    transitions: Vec<TransitionOut>,
    differences: Vec<replay::Difference>,
    wall_s: f64,
    /// Loop seconds replayed per wall second.
    speed: f64,
    open_loop: bool,
}

#[derive(Debug, Serialize)]
struct MismatchOut {
    tick: u64,
    time_s: f64,
    field: String,
    logged: String,
    replayed: String,
}

#[derive(Debug, Serialize)]
struct TransitionOut {
    time_s: f64,
    kind: String,
    detail: String,
}

/// Runs `heli replay`: exit 0 when the log is reproduced (or a what-if ran), 1 when a check
/// found a difference, 2 when the log cannot be replayed or the configuration is refused, 4
/// when a file cannot be read or written.
pub fn run(args: &ReplayArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let name = args.log.display().to_string();
    let log = heli_telemetry::read_log(&args.log).map_err(|e| Failure {
        message: format!("{name}: {e}"),
        exit_code: match e {
            heli_telemetry::LogError::Io(_) => heli_flight::EXIT_INTERNAL,
            _ => heli_flight::EXIT_CONFIG,
        },
    })?;
    let (what_if, config_name) = match &args.config {
        Some(path) => (
            Some(heli_flight::load_config(Some(path))?),
            path.display().to_string(),
        ),
        None => (None, format!("{name} (its own)")),
    };
    if let Some(out) = &args.log_out {
        heli_flight::check_log_path(out, args.config.as_deref())?;
        if same_file(out, &args.log) {
            return Err(Failure::usage(format!(
                "{}: is the log being replayed; give another --log",
                out.display()
            )));
        }
    }
    let prepared = replay::prepare(&log, &name, what_if)?;
    let (flight, preflight, mode) = (&prepared.flight, &prepared.preflight, prepared.mode);
    let replayed = prepared.replay(&log);
    let wall_s = started.elapsed().as_secs_f64();
    let mut later = Vec::new();
    if let Some(out) = &args.log_out
        && let Err(e) = write_log(out, preflight, flight, &replayed)
    {
        later.push(Failure::internal(format!(
            "{}: cannot write the log: {e}",
            out.display()
        )));
    }
    let what = format!(
        "replayed ({} with {}, {})",
        preflight.estimator_name(),
        preflight.mode_name(),
        config_name
    );
    if let Some(png) = &args.plot
        && let Err(e) = heli_logtools::plot_replay(&log, &replayed.ticks, &what, png, 1400, 1500)
    {
        later.push(Failure::internal(format!("cannot draw the plot: {e}")));
    }
    let summary = summarise(&log, &name, mode, config_name, preflight, &replayed, wall_s);
    let text = if args.json {
        serde_json::to_string_pretty(&summary)
            .map(|t| t + "\n")
            .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))?
    } else {
        to_text(&summary)
    };
    if let Err(f) = super::print(&text) {
        later.push(f);
    }
    let own = (mode == Mode::Check && !summary.identical).then(|| Failure {
        message: format!(
            "heli replay: {name} is not reproduced: {}",
            replayed
                .first_mismatch
                .as_ref()
                .map_or_else(String::new, ToString::to_string)
        ),
        exit_code: replay::EXIT_MISMATCH,
    });
    super::settle(own, later).map_or(Ok(()), Err)
}

fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

fn write_log(
    out: &Path,
    preflight: &heli_flight::Preflight,
    flight: &heli_telemetry::FlightInfo,
    replayed: &Replayed,
) -> std::io::Result<()> {
    let info = preflight.run_info("replay", flight.duration_s, flight.in_flight);
    let mut w = LogWriter::create(out, &info, &preflight.config)?;
    let mut events = replayed.events.iter().peekable();
    for t in &replayed.ticks {
        while let Some(e) = events.next_if(|e| e.tick <= t.tick) {
            w.write(&Entry::Event(*e))?;
        }
        w.write(&Entry::Tick(*t))?;
    }
    for e in events {
        w.write(&Entry::Event(*e))?;
    }
    w.write(&Entry::Event(replayed.flight.end_event("replay ended")))?;
    w.finish().map(drop)
}

fn summarise(
    log: &Log,
    name: &str,
    mode: Mode,
    config: String,
    preflight: &heli_flight::Preflight,
    replayed: &Replayed,
    wall_s: f64,
) -> ReplaySummary {
    let outcome = replayed.flight.outcome();
    let loop_s = replayed.ticks.len() as f64 * preflight.control.period_s();
    ReplaySummary {
        log: name.to_owned(),
        mode: match mode {
            Mode::Check => "check",
            Mode::WhatIf => "what-if",
        },
        config,
        logged_estimator: log.header.estimator.clone(),
        estimator: preflight.estimator_name(),
        controller: preflight.mode_name(),
        ticks_logged: log.ticks.len(),
        ticks_replayed: replayed.ticks.len(),
        identical: mode == Mode::Check && replayed.first_mismatch.is_none(),
        compared_fields: replayed.compared_fields,
        first_mismatch: replayed.first_mismatch.as_ref().map(|m| MismatchOut {
            tick: m.tick,
            time_s: m.time_s,
            field: m.field.clone(),
            logged: m.logged.clone(),
            replayed: m.replayed.clone(),
        }),
        ended_early_at: replayed.ended_early_at,
        log_cut_off: replayed.log_cut_off,
        replayed_end: outcome.exit_reason().to_owned(),
        transitions: replayed
            .events
            .iter()
            .map(|e| TransitionOut {
                time_s: e.time_s,
                kind: e.kind.name().to_owned(),
                detail: e.detail.to_owned(),
            })
            .collect(),
        differences: replay::differences(&log.ticks, &replayed.ticks),
        wall_s,
        speed: if wall_s > 0.0 {
            loop_s / wall_s
        } else {
            f64::INFINITY
        },
        open_loop: mode == Mode::WhatIf,
    }
}

fn to_text(s: &ReplaySummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "heli replay: {} through {}: {} with {}, {} of {} ticks in {:.3} s ({:.0}x real time)",
        s.log,
        s.config,
        s.controller,
        s.estimator,
        s.ticks_replayed,
        s.ticks_logged,
        s.wall_s,
        s.speed
    );
    if s.mode == "check" {
        match &s.first_mismatch {
            None => {
                let _ = writeln!(
                    out,
                    "  reproduced bit for bit: {} fields and events compared (estimates, references, integrators, commands, flags, states, transitions; not the stage timings)",
                    s.compared_fields
                );
            }
            Some(m) => {
                let _ = writeln!(
                    out,
                    "  NOT reproduced: first difference at tick {} ({:.3} s), {}: logged {}, replayed {}",
                    m.tick, m.time_s, m.field, m.logged, m.replayed
                );
            }
        }
    } else {
        let _ = writeln!(
            out,
            "  what-if, open loop: the measurements are the logged flight's ({} estimator); the rig's response to the replayed commands is not known",
            s.logged_estimator.as_deref().unwrap_or("?")
        );
        let _ = writeln!(out, "  replayed - logged:      rms        max");
        for d in &s.differences {
            let _ = writeln!(out, "    {:16} {:10.5} {:10.5}", d.signal, d.rms, d.max_abs);
        }
    }
    for t in &s.transitions {
        let _ = writeln!(out, "  {:8.3} s  {} {}", t.time_s, t.kind, t.detail);
    }
    if let Some(at) = s.ended_early_at {
        let _ = writeln!(
            out,
            "  the replayed flight ended at tick {at}, before the log ({})",
            s.replayed_end
        );
    }
    if s.log_cut_off {
        let _ = writeln!(
            out,
            "  the log has no end event: its run was cut off before it could write one"
        );
    }
    out
}
