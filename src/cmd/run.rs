//! `heli run`: the daemon. With the simulated rig it flies in real time, so the whole daemon
//! runs without hardware.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use heli_config::RigBackend;
use heli_engine::ControlLoop;
use heli_engine::supervisor::Supervisor;
use heli_hal::Rig;
use heli_hal_sim::SimRig;
use heli_runtime::clock::MonotonicClock;
use heli_runtime::control::AdvanceRig;
use heli_runtime::daemon::{self, DaemonReport, DaemonSettings, DaemonSpec, LogOpener};
use heli_runtime::histogram::Percentiles;
use heli_runtime::realtime::RealtimeSettings;
use heli_telemetry::{FlightMetrics, LogWriter};
use serde::Serialize;

use crate::{EXIT_CONFIG, EXIT_RIG_FAULT, Failure};

/// The command's arguments.
#[derive(Debug)]
pub struct RunArgs<'a> {
    /// `--config`.
    pub config: Option<&'a Path>,
    /// `--duration`, s.
    pub duration_s: Option<f64>,
    /// `--log`.
    pub log: Option<&'a Path>,
    /// `--scenario`.
    pub scenario: Option<&'a str>,
    /// `--json`.
    pub json: bool,
    /// `--stall-logger-ms` (test hook).
    pub stall_logger_ms: Option<u64>,
    /// `--plot`.
    pub plot: Option<&'a Path>,
    /// `--port`: the serial device, over `[rig] device`.
    pub port: Option<&'a str>,
}

/// Latency percentiles per stage, us.
#[derive(Debug, Serialize)]
struct Stages {
    read: Percentiles,
    estimate: Percentiles,
    control: Percentiles,
    write: Percentiles,
    tick: Percentiles,
}

#[derive(Debug, Serialize)]
struct TransitionOut {
    time_s: f64,
    from: &'static str,
    to: &'static str,
    trigger: &'static str,
}

/// The JSON summary `heli run --json` prints: `heli sim`'s keys and the daemon's.
#[derive(Debug, Serialize)]
struct RunSummary {
    duration_s: f64,
    ticks: u64,
    wall_s: f64,
    speed: f64,
    #[serde(flatten)]
    metrics: FlightMetrics,
    mode: &'static str,
    estimator: &'static str,
    scenario: String,
    missed_periods: u64,
    dropped_records: u64,
    latency_us: Percentiles,
    compute_us: Stages,
    transitions: Vec<TransitionOut>,
    final_state: &'static str,
    exit_reason: &'static str,
    /// What the rig said, when its error ended the flight.
    fault_detail: Option<&'static str>,
    exit_code: u8,
    realtime: String,
    realtime_warnings: Vec<String>,
    /// The serial line's counters (the serial backend).
    link: Option<LinkOut>,
    log: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct LinkOut {
    samples: u64,
    crc_errors: u64,
    frame_errors: u64,
    lost_samples: u64,
    reconnects: u64,
    error_rate: f64,
}

/// A log name in `dir` with the UTC time of day: `heli-20261213-171500.cbor`.
pub fn timestamped_log(dir: &Path) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    dir.join(format!(
        "heli-{year:04}{month:02}{day:02}-{:02}{:02}{:02}.cbor",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    ))
}

/// Runs `heli run`.
pub fn run(args: &RunArgs<'_>) -> Result<(), Failure> {
    let config = super::load_config(args.config)?;
    let scenario = super::sim::load_scenario(args.scenario, &config)?;
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(Failure {
            message: format!("--duration must be a positive number of seconds, got {d}"),
            exit_code: EXIT_CONFIG,
        });
    }
    // Everything is designed and checked before a thread starts or a file is created.
    let gains = heli_gains::design(&config).map_err(|e| Failure::config(&e))?;
    let control = ControlLoop::new(&config, &gains)
        .map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
    let supervisor = Supervisor::new(heli_engine::supervisor_settings(&config, &gains));
    let backend = config.file.rig.backend;
    if args.port.is_some() && backend != RigBackend::Serial {
        return Err(Failure {
            message: format!(
                "{}: key `rig.backend`: --port needs backend = \"serial\", got \"{}\"",
                config.source,
                backend.name()
            ),
            exit_code: EXIT_CONFIG,
        });
    }

    let mut temp_log = None;
    let log_path = match (args.log, config.file.realtime.log_dir.as_deref()) {
        (Some(p), _) => Some(p.to_path_buf()),
        (None, Some(dir)) => Some(timestamped_log(Path::new(dir))),
        // A plot needs the log: without one it goes to a temporary file, removed afterwards.
        (None, None) if args.plot.is_some() => {
            let p = std::env::temp_dir().join(format!("heli-run-{}.cbor", std::process::id()));
            temp_log = Some(p.clone());
            Some(p)
        }
        (None, None) => None,
    };
    let info_config = config.clone();
    let opener: Option<LogOpener<std::fs::File>> = log_path.clone().map(|path| {
        Box::new(move |rt: &heli_runtime::realtime::RealtimeReport| {
            if let Some(dir) = path.parent()
                && !dir.as_os_str().is_empty()
            {
                std::fs::create_dir_all(dir)?;
            }
            let mut info = super::sim::run_info("run", &info_config);
            info.realtime = Some(rt.status());
            LogWriter::create(&path, &info, &info_config)
        }) as LogOpener<std::fs::File>
    });

    let r = &config.file.realtime;
    let settings = DaemonSettings {
        rate_hz: config.file.control_loop.rate_hz,
        realtime: RealtimeSettings {
            priority: r.priority,
            cpu: r.cpu,
            lock_memory: r.lock_memory,
            prefault_stack_bytes: r.prefault_stack_bytes,
            cpu_dma_latency_us: r.cpu_dma_latency_us,
        },
        ring_capacity: r.ring_capacity,
        status_hz: r.status_hz,
        duration_s: args.duration_s,
        handle_signals: true,
        stall_logger: args.stall_logger_ms.map(Duration::from_millis),
        notify_systemd: true,
    };
    let mode = control.controller().mode().name();
    let pitch_steps = config.file.control.mode != heli_config::ControlMode::PdTravel;
    // The joystick flies when [joystick] names a device; else the scenario gives the references.
    let joystick = super::joystick::start(&config)?;
    let parts = Parts {
        joystick: joystick.as_ref().map(|j| Arc::clone(&j.slot)),
        control,
        supervisor,
        scenario: scenario.clone(),
        joystick_scale: [config.file.joystick.x_scale, config.file.joystick.y_scale],
        log: opener,
        settings,
    };
    let report = match backend {
        RigBackend::Sim => {
            let mut rig = SimRig::new(gains.plant, heli_sim::sim_settings(&config, &scenario));
            if config.file.imu.use_in_estimator {
                rig = rig.with_imu(heli_sim::sim_imu_settings(&config));
            }
            fly(
                rig,
                Box::new(|rig: &mut SimRig, dt_s: f64| {
                    rig.advance(dt_s);
                    let x = rig.state();
                    let mut truth = [0.0; 6];
                    truth.copy_from_slice(x.as_slice());
                    Some(truth)
                }),
                parts,
            )
        }
        RigBackend::Serial => {
            // Disarmed until the supervisor arms: connecting moves nothing.
            let rig = super::rig::connect_serial(&config, args.port)?;
            fly(rig, Box::new(|_: &mut super::rig::BoardRig, _| None), parts)
        }
    }
    .map_err(|e| match e {
        daemon::DaemonError::Log(e) => Failure::internal(format!(
            "{}: cannot create the log: {e}",
            log_path.as_deref().unwrap_or(Path::new("?")).display()
        )),
        other => Failure::internal(other.to_string()),
    })?;
    if let (Some(plot), Some(log)) = (args.plot, &log_path)
        && report.logger.error.is_none()
    {
        let drawn = super::sim::plot_log(log, plot);
        if let Some(temp) = &temp_log {
            let _ = std::fs::remove_file(temp);
        }
        drawn?;
    }
    let log_path = if temp_log.is_some() { None } else { log_path };
    let summary = summarise(
        &report,
        &config,
        mode,
        pitch_steps,
        &scenario.name,
        log_path,
    );
    if args.json {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", to_text(&summary));
    }
    if let Some(e) = &report.logger.error {
        return Err(Failure::internal(format!(
            "the log could not be written: {e}"
        )));
    }
    match summary.exit_code {
        0 => Ok(()),
        code => Err(Failure {
            message: format!("heli run: {} (motors at 0 V)", summary.exit_reason),
            exit_code: code,
        }),
    }
}

/// What a daemon is built from, but the rig.
struct Parts {
    control: ControlLoop,
    supervisor: Supervisor,
    scenario: heli_scenario::Scenario,
    joystick: Option<Arc<heli_runtime::slot::JoystickSlot>>,
    joystick_scale: [f64; 2],
    log: Option<LogOpener<std::fs::File>>,
    settings: DaemonSettings,
}

fn fly<R: Rig + Send + 'static>(
    rig: R,
    advance_rig: AdvanceRig<R>,
    parts: Parts,
) -> Result<DaemonReport, daemon::DaemonError> {
    daemon::run(DaemonSpec {
        rig,
        control: parts.control,
        supervisor: parts.supervisor,
        scenario: parts.scenario,
        clock: Arc::new(MonotonicClock),
        joystick: parts.joystick,
        joystick_scale: parts.joystick_scale,
        advance_rig,
        log: parts.log,
        settings: parts.settings,
    })
}

fn summarise(
    report: &DaemonReport,
    config: &heli_config::Config,
    mode: &'static str,
    pitch_steps: bool,
    scenario: &str,
    log: Option<PathBuf>,
) -> RunSummary {
    let c = &report.control;
    let dt = 1.0 / config.file.control_loop.rate_hz;
    let duration_s = (c.ticks + c.missed_periods) as f64 * dt;
    let fault = c.cause.is_some_and(|t| t.is_fault()) || c.stop_failed;
    let exit_code = if fault { EXIT_RIG_FAULT } else { 0 };
    RunSummary {
        duration_s,
        ticks: c.ticks,
        wall_s: report.wall_s,
        speed: if report.wall_s > 0.0 {
            duration_s / report.wall_s
        } else {
            0.0
        },
        metrics: report.logger.stats.finish(pitch_steps),
        mode,
        estimator: if config.file.imu.use_in_estimator {
            "kalman-imu"
        } else {
            config.file.estimator.kind.name()
        },
        scenario: scenario.to_owned(),
        missed_periods: c.missed_periods,
        dropped_records: c.dropped_records,
        latency_us: c.wake_latency.percentiles(),
        compute_us: Stages {
            read: c.stages.read.percentiles(),
            estimate: c.stages.estimate.percentiles(),
            control: c.stages.control.percentiles(),
            write: c.stages.write.percentiles(),
            tick: c.stages.tick.percentiles(),
        },
        transitions: c
            .transitions
            .iter()
            .map(|t| TransitionOut {
                time_s: t.time_s,
                from: t.transition.from.name(),
                to: t.transition.to.name(),
                trigger: t.transition.trigger.name(),
            })
            .collect(),
        final_state: c.final_state.name(),
        exit_reason: c
            .cause
            .map_or("stopped", heli_engine::supervisor::Trigger::name),
        fault_detail: c.fault_detail,
        exit_code,
        realtime: report.realtime.status(),
        realtime_warnings: report.realtime.warnings.clone(),
        link: c.link.map(|l| LinkOut {
            samples: l.samples,
            crc_errors: l.crc_errors,
            frame_errors: l.frame_errors,
            lost_samples: l.lost_samples,
            reconnects: l.reconnects,
            error_rate: l.error_rate,
        }),
        log,
    }
}

fn to_text(s: &RunSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "heli run: {} with {}, scenario {}: {:.2} s, {} ticks, {} missed periods, {} records dropped; ended: {} ({})",
        s.mode,
        s.estimator,
        s.scenario,
        s.duration_s,
        s.ticks,
        s.missed_periods,
        s.dropped_records,
        s.exit_reason,
        s.final_state
    );
    let l = s.latency_us;
    let _ = writeln!(
        out,
        "wake-up latency: min {:.1} us, p50 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1}; tick compute p50 {:.1} us, p99.9 {:.1} us; {}",
        l.min,
        l.p50,
        l.p99,
        l.p999,
        l.max,
        s.compute_us.tick.p50,
        s.compute_us.tick.p999,
        s.realtime
    );
    for t in &s.transitions {
        let _ = writeln!(
            out,
            "  {:8.3} s  {} -> {}  ({})",
            t.time_s, t.from, t.to, t.trigger
        );
    }
    let _ = writeln!(
        out,
        "max |pitch| {:.3} rad, max |elevation| {:.3} rad, saturated {:.1} % of ticks",
        s.metrics.max_abs_pitch,
        s.metrics.max_abs_elevation,
        100.0 * s.metrics.saturated_fraction
    );
    if let Some(l) = &s.link {
        let _ = writeln!(
            out,
            "serial line: {} samples, {} CRC errors, {} frame errors, {} samples lost, error rate {:.3}",
            l.samples, l.crc_errors, l.frame_errors, l.lost_samples, l.error_rate
        );
    }
    if let Some(log) = &s.log {
        let _ = writeln!(out, "log: {}", log.display());
    }
    out
}
