//! `heli sim`: the daemon's supervised flight against the simulated rig on a virtual clock.

use std::fmt::Write as _;
use std::path::PathBuf;

use heli_flight::Failure;
use heli_flight::report::SimSummary;
use heli_flight::sim::SimOptions;
use heli_telemetry::LogWriter;

/// `heli sim`'s arguments.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// The configuration file (default: configs/sim.toml, built in).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulated time, s (default: the scenario's duration).
    #[arg(long = "duration")]
    duration_s: Option<f64>,
    /// A built-in scenario (steps, report, hover) or a scenario file (default: the
    /// config's `[scenario] name`).
    #[arg(long)]
    scenario: Option<String>,
    /// Write the telemetry of every tick to this CBOR log. A name ending in .mcap also gets
    /// an MCAP file: the CBOR log then goes beside it as NAME.cbor, and NAME.mcap is exported
    /// from it when the run ends.
    #[arg(long)]
    log: Option<PathBuf>,
    /// One JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Draw the flight's figure (as `heli log plot`) to this PNG at the end.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Land so that the rig is on the table when --duration is up, as `heli run` does.
    #[arg(long)]
    land: bool,
    /// The robustness check: fly the steps scenario on N rigs drawn within stated
    /// tolerances of the config's plant (the controller designed from the nominal), in
    /// parallel, and print each figure's median and worst. Exit 3 when a rig diverged or left
    /// the envelope. Not with --duration, --log, --plot or --land.
    #[arg(long, value_name = "N")]
    family: Option<usize>,
    /// The noise seed (over `[sim] seed`); with --family, the family's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// With --family: the workers (default: the machine's parallelism).
    #[arg(long, value_name = "J")]
    jobs: Option<usize>,
    /// With --family N: fly only rig K (0 to N-1) of the family, drawn as the whole family
    /// draws it, as `heli sim` flies (--log, --plot and --json as without --family): to look
    /// into a rig the family reported.
    #[arg(long, value_name = "K")]
    rig: Option<usize>,
}

/// Runs `heli sim`.
pub fn run(args: &SimArgs) -> Result<(), Failure> {
    let mut config = heli_flight::load_config(args.config.as_deref())?;
    if let Some(seed) = args.seed {
        config.file.sim.seed = seed;
    }
    let mut family_rig = None;
    match (args.family, args.rig) {
        (Some(rigs), None) => return family(args, &config, rigs),
        (None, Some(_)) => return Err(Failure::usage("--rig goes with --family")),
        (Some(rigs), Some(k)) => {
            if k >= rigs {
                return Err(Failure::usage(format!(
                    "--rig {k}: the family of --family {rigs} has rigs 0 to {}",
                    rigs.saturating_sub(1)
                )));
            }
            if args.jobs.is_some() {
                return Err(Failure::usage("--jobs goes with --family without --rig"));
            }
            family_rig = Some(k);
        }
        (None, None) => {}
    }
    if args.jobs.is_some() {
        return Err(Failure::usage("--jobs goes with --family"));
    }
    if family_rig.is_some() {
        steps_only(args)?;
    }
    // Refuse a config that cannot be flown before creating any file.
    let preflight = heli_flight::preflight(
        &config,
        if family_rig.is_some() {
            Some("steps")
        } else {
            args.scenario.as_deref()
        },
    )?;
    let drawn = family_rig
        .map(|k| heli_flight::family::draw_one(&preflight, k))
        .transpose()?;
    if let Some(rig) = &drawn {
        eprintln!("heli sim: rig {}: {}", rig.index, rig.to_text());
    }
    let duration_s = heli_flight::positive_seconds(
        "--duration",
        args.duration_s.or(Some(preflight.scenario.duration_s)),
    )?
    .unwrap_or(preflight.scenario.duration_s);
    let (log_arg, mcap) = super::split_mcap(args.log.as_deref());
    if let Some(log) = &log_arg {
        heli_flight::check_log_path(log, args.config.as_deref())?;
    }
    if let Some(mcap) = &mcap {
        super::check_mcap_path(mcap)?;
    }
    let (log_path, temporary) =
        heli_flight::log_path(log_arg.as_deref(), None, args.plot.is_some(), "sim");
    let mut log = match &log_path {
        Some(path) => Some(
            // Batched (`finish` writes what is held and reports any error); the header is
            // written at once, so a file that cannot take it fails before the flight.
            LogWriter::create(
                path,
                &preflight.run_info(
                    "sim",
                    args.land.then_some(duration_s),
                    heli_flight::rig::sim_starts_in_flight(&preflight),
                ),
                &config,
            )
            .map(|log| log.batched(heli_flight::sim::LOG_FILE_BATCH))
            .map_err(|e| {
                Failure::internal(format!("{}: cannot create the log: {e}", path.display()))
            })?,
        ),
        None => None,
    };
    let mut bar = Progress::new(duration_s);
    let mut tick = |fraction: f64| bar.update(fraction);
    let options = SimOptions {
        duration_s,
        land_at_end: args.land,
        log: log.as_mut(),
        progress: Some(&mut tick),
    };
    let summary = match &drawn {
        Some(rig) => heli_flight::sim::simulate_on(
            &preflight,
            heli_flight::family::simulated(&preflight, rig)?,
            options,
        )?,
        None => heli_flight::sim::simulate(&preflight, options)?,
    };
    bar.finish();
    let mut later = Vec::new();
    if let Some(Err(e)) = log.map(LogWriter::finish) {
        later.push(Failure::internal(format!("cannot finish the log: {e}")));
    } else {
        if let (Some(mcap), Some(cbor)) = (&mcap, &log_path)
            && let Err(f) = super::export_mcap(cbor, mcap)
        {
            later.push(f);
        }
        if let Err(f) = super::plot_and_clean(args.plot.as_deref(), log_path.as_deref(), temporary)
        {
            later.push(f);
        }
    }
    let mut summary = SimSummary::of(&summary);
    super::conclude(
        "heli sim",
        &mut summary,
        |s| &mut s.ending,
        to_text,
        args.json,
        later,
    )
}

/// `heli sim --family N`: the family's summary; exit 3 when a rig diverged or left the
/// envelope.
fn family(args: &SimArgs, config: &heli_config::Config, rigs: usize) -> Result<(), Failure> {
    let not_with = [
        ("--duration", args.duration_s.is_some()),
        ("--log", args.log.is_some()),
        ("--plot", args.plot.is_some()),
        ("--land", args.land),
    ];
    if let Some((flag, _)) = not_with.iter().find(|(_, given)| *given) {
        return Err(Failure::usage(format!(
            "--family flies the whole steps scenario on every rig, without a log: {flag} does not go with it"
        )));
    }
    if rigs == 0 {
        return Err(Failure::usage("--family must be at least 1 rig, got 0"));
    }
    steps_only(args)?;
    let preflight = heli_flight::preflight(config, Some("steps"))?;
    let summary = heli_flight::family::fly_family(
        &preflight,
        &heli_flight::family::FamilyOptions {
            rigs,
            seed: config.file.sim.seed,
            jobs: args.jobs.unwrap_or_else(heli_flight::family::default_jobs),
            tolerances: heli_flight::family::Tolerances::STATED,
        },
    )?;
    let text = if args.json {
        serde_json::to_string_pretty(&summary)
            .map(|t| t + "\n")
            .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))?
    } else {
        summary.to_text()
    };
    super::print(&text)?;
    if summary.exit_code == 0 {
        Ok(())
    } else {
        Err(Failure::rig(format!(
            "heli sim --family: {} of {rigs} rigs diverged or left the envelope (diverged {:?}, left the envelope {:?})",
            summary.rigs.each.iter().filter(|r| r.failed()).count(),
            summary.diverged,
            summary.left_envelope
        )))
    }
}

/// A family flies the steps scenario: refuses `--scenario` naming another.
fn steps_only(args: &SimArgs) -> Result<(), Failure> {
    match args.scenario.as_deref() {
        Some(scenario) if scenario != "steps" => Err(Failure::usage(format!(
            "--family flies the steps scenario, got --scenario {scenario}"
        ))),
        _ => Ok(()),
    }
}

/// The summary as text.
fn to_text(s: &SimSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "heli sim: {} with {}, scenario {}, {:.1} s simulated ({} ticks) in {:.3} s wall: {:.0}x real time",
        s.flight.mode,
        s.flight.estimator,
        s.flight.scenario,
        s.flight.duration_s,
        s.flight.ticks,
        s.flight.wall_s,
        s.flight.speed
    );
    for t in &s.ending.transitions {
        let _ = writeln!(
            out,
            "  {:8.3} s  {} -> {}  ({})",
            t.time_s, t.from, t.to, t.trigger
        );
    }
    let _ = writeln!(out, "tracking (true state against the references used):");
    out.push_str(&s.flight.metrics.tracking.pitch.to_text("pitch", "rad"));
    out.push_str(
        &s.flight
            .metrics
            .tracking
            .elevation_rate
            .to_text("elevation rate", "rad/s"),
    );
    let _ = writeln!(
        out,
        "max |pitch| {:.3} rad, max |elevation| {:.3} rad ({:.3} rad once level), saturated {:.1} % of ticks",
        s.flight.metrics.max_abs_pitch,
        s.flight.metrics.max_abs_elevation,
        s.flight.metrics.max_abs_elevation_after_level,
        100.0 * s.flight.metrics.saturated_fraction
    );
    let _ = writeln!(
        out,
        "{}{}",
        s.flight.metrics.final_state_text(),
        if s.flight.metrics.diverged {
            "  (DIVERGED)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        out,
        "ended: {} ({})",
        s.ending.exit_reason, s.ending.supervisor_state
    );
    out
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
