//! `heli run`: the daemon, built from a preflighted configuration: the rig `[rig] backend`
//! names, the joystick `[joystick] device` names, the flight, the log, the real-time setup.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use heli_runtime::clock::MonotonicClock;
use heli_runtime::daemon::{
    self, DaemonError, DaemonReport, DaemonSettings, DaemonSpec, LogOpener,
};
use heli_runtime::realtime::RealtimeReport;
use heli_runtime::signals::StopSignals;
use heli_telemetry::LogWriter;

use crate::report::RunSummary;
use crate::rig::{self, BackendRig, Purpose};
use crate::{Failure, Preflight, joystick, settings};

/// How the daemon runs besides the configuration.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunOptions<'a> {
    /// The run's length, landing included, s (`None`: until a signal).
    pub duration_s: Option<f64>,
    /// Where the log goes, if anywhere.
    pub log: Option<PathBuf>,
    /// `--port`: the serial device over `[rig] device`.
    pub port: Option<&'a str>,
    /// Test hook: the logger thread stalls this long at the start.
    pub stall_logger: Option<Duration>,
    /// `--live [ADDR]`: serve the live view (on this address, else `[live] address`),
    /// whatever `[live] enabled` says.
    pub live: Option<Option<std::net::SocketAddr>>,
}

/// A daemon's run: its report and the summary `--json` prints.
#[derive(Debug)]
pub struct Flown {
    /// What the threads reported.
    pub report: DaemonReport,
    /// The summary.
    pub summary: RunSummary,
}

/// Opens the rig and the joystick (disarmed: nothing moves), then flies until the flight
/// ends: a landing after a signal or at the end of `duration_s`, or a fault.
///
/// # Errors
/// Exit 2 for `--port` without the serial backend; exit 3 when the board, the IMU or the
/// joystick cannot be opened; exit 4 when the log cannot be created or a thread fails.
pub fn fly(preflight: &Preflight, options: &RunOptions<'_>) -> Result<Flown, Failure> {
    let config = &preflight.config;
    // Signals count from here: a stop while waiting for the board ends the run with nothing
    // moved; in flight, the first lands and the second cuts.
    let signals = StopSignals::install()
        .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
    // The live view listens before anything moves: an address in use is refused here.
    let (live, live_url) = start_live(config, options.live)?.unzip();
    let rig = rig::open(preflight, options.port, Purpose::Flight, &signals.counter())?;
    // The joystick flies when [joystick] names a device; else the scenario gives the
    // references. Its reader stops when this goes out of scope, after the flight.
    let joystick = joystick::start(config)?;
    let in_flight = rig.starts_in_flight();
    let flight = preflight.flight(options.duration_s, in_flight);
    let info = preflight.run_info("run", options.duration_s, in_flight);
    let opener: Option<LogOpener<std::fs::File>> = options.log.clone().map(|path| {
        let config = config.clone();
        Box::new(move |rt: &RealtimeReport| {
            if let Some(dir) = path.parent()
                && !dir.as_os_str().is_empty()
            {
                std::fs::create_dir_all(dir)?;
            }
            let mut info = info;
            info.realtime = Some(rt.status());
            LogWriter::create(&path, &info, &config)
        }) as LogOpener<std::fs::File>
    });
    let r = &config.file.realtime;
    let report = daemon::run(DaemonSpec {
        rig,
        flight,
        clock: Arc::new(MonotonicClock),
        joystick: joystick.as_ref().map(|j| Arc::clone(&j.slot)),
        stop_requests: Some(signals.counter()),
        advance_rig: Box::new(|rig: &mut BackendRig, dt_s: f64| rig.advance(dt_s)),
        log: opener,
        tap: live.map(|mut view| {
            Box::new(move |entry: &heli_telemetry::Entry| view.publish(entry))
                as heli_runtime::daemon::TelemetryTap
        }),
        settings: DaemonSettings {
            realtime: settings::realtime_settings(config),
            ring_capacity: r.ring_capacity,
            status_hz: r.status_hz,
            stall_logger: options.stall_logger,
            notify_systemd: true,
        },
    })
    .map_err(|e| match e {
        DaemonError::Log(e) => Failure::internal(format!(
            "{}: cannot create the log: {e}",
            options
                .log
                .as_deref()
                .map_or_else(|| "?".into(), |p| p.display().to_string())
        )),
        other => Failure::internal(other.to_string()),
    })?;
    drop(joystick);
    let mut summary = RunSummary::of(&report, preflight, options.log.clone());
    summary.live = live_url;
    Ok(Flown { report, summary })
}

/// The live view `[live]` and `--live` ask for, started, with its URL; `None` when neither
/// does.
///
/// # Errors
/// Exit 2: the address cannot be listened on (nothing has moved).
fn start_live(
    config: &heli_config::Config,
    arg: Option<Option<std::net::SocketAddr>>,
) -> Result<Option<(heli_live::LiveView, String)>, Failure> {
    let live = &config.file.live;
    let configured = || {
        live.address.parse().map_err(|_| {
            Failure::config(&heli_config::ConfigErrors(vec![config.error(
                "live.address",
                format!("is not an address and port: {:?}", live.address),
            )]))
        })
    };
    let address = match arg {
        Some(Some(address)) => address,
        Some(None) => configured()?,
        None if live.enabled => configured()?,
        None => return Ok(None),
    };
    let view = heli_live::LiveView::start(&heli_live::LiveSettings {
        address,
        rate_hz: live.rate_hz,
    })
    .map_err(|e| {
        Failure::usage(format!(
            "{e} (give another --live address or [live] address)"
        ))
    })?;
    let url = format!("ws://{}:{}", address.ip(), view.port());
    tracing::info!(
        url = %url,
        "live view: open it in Foxglove (Open connection, Foxglove WebSocket)"
    );
    Ok(Some((view, url)))
}
