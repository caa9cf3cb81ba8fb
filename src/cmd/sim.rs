//! `heli sim`: the closed loop against the simulated rig on a virtual clock.

use std::fmt::Write as _;
use std::path::Path;

use heli_scenario::Scenario;
use heli_sim::{RunOptions, SimError, Summary};
use heli_telemetry::{LogWriter, RunInfo};

use crate::Failure;

/// The command's arguments.
#[derive(Debug)]
pub struct SimArgs<'a> {
    /// `--config`.
    pub config: Option<&'a Path>,
    /// `--duration`, s.
    pub duration_s: Option<f64>,
    /// `--scenario`.
    pub scenario: Option<&'a str>,
    /// `--log`.
    pub log: Option<&'a Path>,
    /// `--json`.
    pub json: bool,
    /// `--plot`.
    pub plot: Option<&'a Path>,
}

/// The scenario a command was asked for: `--scenario`, else the config's `[scenario] name`.
pub fn load_scenario(arg: Option<&str>, config: &heli_config::Config) -> Result<Scenario, Failure> {
    let name = arg.unwrap_or(&config.file.scenario.name);
    Scenario::load(name).map_err(|e| Failure {
        message: e.to_string(),
        exit_code: crate::EXIT_CONFIG,
    })
}

/// The header facts of a log written by this program.
pub fn run_info(source: &'static str, config: &heli_config::Config) -> RunInfo {
    RunInfo {
        source,
        program: format!("heli {}", env!("CARGO_PKG_VERSION")),
        loop_rate_hz: config.file.control_loop.rate_hz,
        realtime: None,
    }
}

/// Runs `heli sim`.
pub fn run(args: &SimArgs<'_>) -> Result<(), Failure> {
    let config = super::load_config(args.config)?;
    let scenario = load_scenario(args.scenario, &config)?;
    let duration_s = args.duration_s.unwrap_or(scenario.duration_s);
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(Failure {
            message: format!("--duration must be a positive number of seconds, got {duration_s}"),
            exit_code: crate::EXIT_CONFIG,
        });
    }
    // Refuse a config that cannot be flown before creating any file.
    let prepared = heli_sim::prepare(&config, &scenario).map_err(sim_failure)?;
    // A plot needs the log: without --log it goes to a temporary file, removed afterwards.
    let temp_log = (args.plot.is_some() && args.log.is_none())
        .then(|| std::env::temp_dir().join(format!("heli-sim-{}.cbor", std::process::id())));
    let log_path = args.log.map(Path::to_path_buf).or_else(|| temp_log.clone());
    let mut log = match &log_path {
        Some(path) => Some(
            LogWriter::create(path, &run_info("sim", &config), &config).map_err(|e| {
                Failure::internal(format!("{}: cannot create the log: {e}", path.display()))
            })?,
        ),
        None => None,
    };
    let mut bar = Progress::new(duration_s);
    let mut tick = |fraction: f64| bar.update(fraction);
    let summary = heli_sim::run_prepared(
        prepared,
        &config,
        RunOptions {
            scenario: &scenario,
            duration_s,
            log: log.as_mut(),
            progress: Some(&mut tick),
        },
    )
    .map_err(sim_failure)?;
    bar.finish();
    if let Some(log) = log {
        log.finish()
            .map_err(|e| Failure::internal(format!("cannot finish the log: {e}")))?;
    }
    if let (Some(plot), Some(log_path)) = (args.plot, &log_path) {
        let drawn = plot_log(log_path, plot);
        if let Some(temp) = &temp_log {
            let _ = std::fs::remove_file(temp);
        }
        drawn?;
    }
    if args.json {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", to_text(&summary));
    }
    Ok(())
}

fn sim_failure(e: SimError) -> Failure {
    match e {
        SimError::Config(_) => Failure {
            message: e.to_string(),
            exit_code: crate::EXIT_CONFIG,
        },
        SimError::Log(_) => Failure::internal(e.to_string()),
    }
}

/// The summary as text.
pub fn to_text(s: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "heli sim: {} with {}, scenario {}, {:.1} s simulated ({} ticks) in {:.3} s wall: {:.0}x real time",
        s.mode, s.estimator, s.scenario, s.duration_s, s.ticks, s.wall_s, s.speed
    );
    let _ = writeln!(out, "tracking (true state against the references used):");
    out.push_str(&s.metrics.tracking.pitch.to_text("pitch", "rad"));
    out.push_str(
        &s.metrics
            .tracking
            .elevation_rate
            .to_text("elevation rate", "rad/s"),
    );
    let _ = writeln!(
        out,
        "max |pitch| {:.3} rad, max |elevation| {:.3} rad ({:.3} rad once level), saturated {:.1} % of ticks",
        s.metrics.max_abs_pitch,
        s.metrics.max_abs_elevation,
        s.metrics.max_abs_elevation_after_level,
        100.0 * s.metrics.saturated_fraction
    );
    let _ = writeln!(
        out,
        "{}{}",
        s.metrics.final_state_text(),
        if s.metrics.diverged {
            "  (DIVERGED)"
        } else {
            ""
        }
    );
    out
}

/// Draws a log's figure (the `heli log plot` figure) to a PNG.
pub fn plot_log(log: &Path, png: &Path) -> Result<(), Failure> {
    let read = heli_telemetry::read_log(log)
        .map_err(|e| Failure::internal(format!("{}: {e}", log.display())))?;
    heli_logtools::plot(&read, png, 1400, 1800)
        .map_err(|e| Failure::internal(format!("{}: cannot draw the plot: {e}", png.display())))
}

/// A progress bar on stderr for runs that take longer than a second of wall time, only when
/// stderr is a terminal.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    started: std::time::Instant,
    duration_s: f64,
}

impl Progress {
    fn new(duration_s: f64) -> Self {
        Self {
            bar: None,
            started: std::time::Instant::now(),
            duration_s,
        }
    }

    fn update(&mut self, fraction: f64) {
        use std::io::IsTerminal;
        if self.bar.is_none()
            && self.started.elapsed().as_secs_f64() > 1.0
            && std::io::stderr().is_terminal()
        {
            let bar = indicatif::ProgressBar::new(1000);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{bar:40} {percent:>3}% of {msg} simulated, {eta} left",
            ) {
                bar.set_style(style);
            }
            bar.set_message(format!("{:.0} s", self.duration_s));
            self.bar = Some(bar);
        }
        if let Some(bar) = &self.bar {
            bar.set_position((fraction * 1000.0).round() as u64);
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}
