//! The daemon: the control thread with its real-time setup, the logger thread draining the
//! telemetry ring into the CBOR log, the housekeeping thread (systemd notification, status),
//! and the signals' counter. `run` returns once the supervisor has ended the flight and the log
//! is flushed and closed.

use std::io::{IsTerminal, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use heli_engine::SupervisedLoop;
use heli_hal::Rig;
use heli_telemetry::{Entry, EventKind, FlightStats, LogWriter};

use crate::clock::Clock;
use crate::control::{AdvanceRig, ControlReport, ControlThread, LoopBuffers};
use crate::realtime::{RealtimeReport, RealtimeSettings, setup_current_thread};
use crate::slot::{JoystickSlot, StatusBoard};

/// How the daemon runs (the loop rate and the run's length are the flight's).
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonSettings {
    /// Real-time setup of the control thread.
    pub realtime: RealtimeSettings,
    /// Telemetry ring capacity, entries.
    pub ring_capacity: usize,
    /// Live status rate on a terminal, Hz.
    pub status_hz: f64,
    /// Test hook: the logger sleeps this long before draining anything.
    pub stall_logger: Option<Duration>,
    /// Talk to systemd (`NOTIFY_SOCKET`) when it is there.
    pub notify_systemd: bool,
}

/// Called by the logger thread with every entry it takes off the ring, after writing it to
/// the log (a live view's publisher). Never called by the control thread: a slow tap costs
/// the ring room (and, when it is full, records), never the loop a deadline.
pub type TelemetryTap = Box<dyn FnMut(&Entry) + Send>;

/// Opens the log given the real-time setup's report.
pub type LogOpener<W> = Box<dyn FnOnce(&RealtimeReport) -> std::io::Result<LogWriter<W>> + Send>;

/// What a daemon is built from.
pub struct DaemonSpec<R: Rig, C: Clock, W: Write> {
    /// The rig.
    pub rig: R,
    /// The flight: the engine's supervised loop with its references and duration.
    pub flight: SupervisedLoop,
    /// The clock.
    pub clock: Arc<C>,
    /// The joystick slot, when a reader thread feeds one.
    pub joystick: Option<Arc<JoystickSlot>>,
    /// Stop requests (the counter of [`crate::signals::StopSignals`]); `None`: nothing stops
    /// the run but its flight (tests that run several daemons in one process).
    pub stop_requests: Option<Arc<AtomicU32>>,
    /// The simulated backend's time step and truth (see [`ControlThread::advance_rig`]).
    pub advance_rig: AdvanceRig<R>,
    /// Opens the log, if one is written, once the real-time setup is known (its header says
    /// how it went).
    pub log: Option<LogOpener<W>>,
    /// Sees every entry on the logger thread (a live view), if any.
    pub tap: Option<TelemetryTap>,
    /// Settings.
    pub settings: DaemonSettings,
}

impl<R: Rig, C: Clock, W: Write> std::fmt::Debug for DaemonSpec<R, C, W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DaemonSpec")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

/// What the logger thread did.
#[derive(Debug)]
pub struct LoggerReport {
    /// Tick records received.
    pub ticks: u64,
    /// Events received.
    pub events: u64,
    /// Dropped records the markers announced.
    pub dropped_marked: u64,
    /// Flight statistics over every record received (bounded memory, however long the run).
    pub stats: FlightStats,
    /// The log could not be written or closed.
    pub error: Option<std::io::Error>,
}

/// The whole run.
#[derive(Debug)]
pub struct DaemonReport {
    /// The control thread's report.
    pub control: ControlReport,
    /// What the real-time setup achieved.
    pub realtime: RealtimeReport,
    /// The logger's report.
    pub logger: LoggerReport,
    /// Stop requests received.
    pub stop_requests: u32,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Why the daemon could not run at all.
#[derive(Debug)]
pub enum DaemonError {
    /// A thread could not be started.
    Spawn(std::io::Error),
    /// A thread panicked: a bug.
    Panicked(&'static str),
    /// The log could not be created (nothing moved).
    Log(std::io::Error),
}

impl std::fmt::Display for DaemonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DaemonError::Spawn(e) => write!(f, "cannot start a thread: {e}"),
            DaemonError::Panicked(which) => write!(f, "the {which} thread panicked"),
            DaemonError::Log(e) => write!(f, "cannot create the log: {e}"),
        }
    }
}

impl std::error::Error for DaemonError {}

/// A loop time as the journal's lines give it, s: rounded to the microsecond, so that a time
/// computed as a sum reads as the loop's (`6.497`, not `6.497000000000001`). The log keeps the
/// time itself.
fn journal_time_s(time_s: f64) -> f64 {
    (time_s * 1e6).round() / 1e6
}

fn logger<W: Write>(
    mut ring: rtrb::Consumer<Entry>,
    mut log: Option<LogWriter<W>>,
    mut tap: Option<TelemetryTap>,
    stall: Option<Duration>,
    failed: &AtomicBool,
) -> LoggerReport {
    if let Some(d) = stall {
        thread::sleep(d);
    }
    let mut report = LoggerReport {
        ticks: 0,
        events: 0,
        dropped_marked: 0,
        stats: FlightStats::new(),
        error: None,
    };
    // Missed deadlines: the first one loudly, then a count at most every 10 s.
    let mut missed_ticks = 0u64;
    let mut missed_reported = 0u64;
    let mut last_missed_report = Instant::now();
    loop {
        let mut drained = false;
        while let Ok(entry) = ring.pop() {
            drained = true;
            match &entry {
                Entry::Tick(t) => {
                    report.ticks += 1;
                    report.stats.push(t);
                    if t.flags & heli_telemetry::flags::DEADLINE_MISSED != 0 {
                        missed_ticks += 1;
                        if missed_ticks == 1 {
                            tracing::warn!(
                                time_s = journal_time_s(t.time_s),
                                late_us = f64::from(t.timing_ns[0]) / 1000.0,
                                "deadline missed: the control loop woke more than a period late and skipped to the next deadline"
                            );
                            missed_reported = 1;
                            last_missed_report = Instant::now();
                        } else if last_missed_report.elapsed() >= Duration::from_secs(10)
                            && missed_ticks > missed_reported
                        {
                            tracing::warn!(
                                late_wakeups = missed_ticks - missed_reported,
                                total = missed_ticks,
                                "more deadlines missed"
                            );
                            missed_reported = missed_ticks;
                            last_missed_report = Instant::now();
                        }
                    }
                }
                Entry::Event(e) => {
                    report.events += 1;
                    match e.kind {
                        EventKind::Transition => {
                            tracing::info!(
                                time_s = journal_time_s(e.time_s),
                                state = e.detail,
                                "state"
                            )
                        }
                        EventKind::Fault => tracing::error!(
                            time_s = journal_time_s(e.time_s),
                            cause = e.detail,
                            "fault: motors cut"
                        ),
                        EventKind::Dropout => {
                            report.dropped_marked += e.value as u64;
                            tracing::warn!(
                                time_s = journal_time_s(e.time_s),
                                dropped = e.value,
                                "telemetry records dropped"
                            );
                        }
                        EventKind::Phase => {
                            tracing::info!(
                                time_s = journal_time_s(e.time_s),
                                phase = e.detail,
                                "phase"
                            )
                        }
                        EventKind::End => {
                            tracing::info!(
                                time_s = journal_time_s(e.time_s),
                                reason = e.detail,
                                "run ended"
                            )
                        }
                    }
                }
            }
            if let Some(w) = log.as_mut()
                && report.error.is_none()
                && let Err(e) = w.write(&entry)
            {
                // Once, loudly, at once: the supervisor hears of it on the next tick.
                tracing::error!(
                    error = %e,
                    records = report.ticks,
                    "the log cannot be written: nothing more is recorded (supervisor.on_log_failure: land by default)"
                );
                failed.store(true, Ordering::Relaxed);
                report.error = Some(e);
            }
            if let Some(tap) = tap.as_mut() {
                tap(&entry);
            }
        }
        if !drained {
            if ring.is_abandoned() && ring.is_empty() {
                break;
            }
            thread::sleep(Duration::from_millis(2));
        }
    }
    if missed_ticks > missed_reported {
        tracing::warn!(
            late_wakeups = missed_ticks - missed_reported,
            total = missed_ticks,
            "more deadlines missed"
        );
    }
    if let Some(w) = log
        && let Err(e) = w.finish()
        && report.error.is_none()
    {
        report.error = Some(e);
    }
    report
}

fn housekeeping(
    status: Arc<StatusBoard>,
    done: Arc<AtomicBool>,
    status_hz: f64,
    notify: bool,
    realtime: String,
) {
    let terminal = std::io::stderr().is_terminal();
    let watchdog = if notify {
        sd_notify::watchdog_enabled()
    } else {
        None
    };
    let mut ready_sent = false;
    let mut last_beat = 0;
    let mut last_watchdog = Instant::now();
    let mut last_status = Instant::now();
    let mut last_line = Instant::now();
    let line_every = Duration::from_secs_f64(1.0 / status_hz.clamp(0.1, 50.0));
    while !done.load(Ordering::Acquire) {
        thread::sleep(Duration::from_millis(20));
        let s = status.read();
        let state = state_name(s.state);
        if notify && !ready_sent && s.ticks > 0 {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
            ready_sent = true;
        }
        if let Some(interval) = watchdog
            && last_watchdog.elapsed() >= interval / 2
        {
            // Only while the control thread's heartbeat advances: a stuck loop is restarted.
            if s.ticks > last_beat {
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            }
            last_beat = s.ticks;
            last_watchdog = Instant::now();
        }
        let text = format!(
            "{state}  p {:+.3} rad  e {:+.3} rad  travel rate {:+.3} rad/s  latency p99 {:.0} us  missed {}  drops {}  {realtime}",
            s.p, s.e, s.travel_rate, s.latency_p99_us, s.missed, s.dropped
        );
        if notify && last_status.elapsed() >= Duration::from_secs(1) {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&text)]);
            last_status = Instant::now();
        }
        if terminal && last_line.elapsed() >= line_every {
            // Best effort: a closed terminal (SIGHUP) loses the line, not the thread.
            let _ = write!(std::io::stderr(), "\r\x1b[2K{text}");
            last_line = Instant::now();
        } else if !terminal && last_line.elapsed() >= Duration::from_secs(10) {
            // 0.1 mrad, 0.1 mrad/s and 0.1 us: what a reader of the journal needs, not an f64's
            // seventeen digits.
            tracing::info!(
                state,
                p = %format_args!("{:.4}", s.p),
                e = %format_args!("{:.4}", s.e),
                travel_rate = %format_args!("{:.4}", s.travel_rate),
                latency_p99_us = %format_args!("{:.1}", s.latency_p99_us),
                missed = s.missed,
                drops = s.dropped,
                "status"
            );
            last_line = Instant::now();
        }
    }
    if terminal {
        let _ = writeln!(std::io::stderr());
    }
    if notify {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
    }
}

/// The name of a supervisor state code (the log's channels' names, which
/// `heli-engine`'s tests check against its states).
pub fn state_name(code: u8) -> &'static str {
    heli_telemetry::channels::state_name(code)
}

/// Runs the daemon until the supervisor ends the flight.
///
/// # Errors
/// A thread could not be started, or one panicked (the log is still closed by its thread when
/// the ring's producer goes away).
pub fn run<R, C, W>(spec: DaemonSpec<R, C, W>) -> Result<DaemonReport, DaemonError>
where
    R: Rig + Send + 'static,
    C: Clock + 'static,
    W: Write + Send + 'static,
{
    let started = Instant::now();
    let settings = spec.settings.clone();
    let (producer, consumer) = rtrb::RingBuffer::<Entry>::new(settings.ring_capacity);
    let status = Arc::new(StatusBoard::default());
    let done = Arc::new(AtomicBool::new(false));
    let stop_requests = spec
        .stop_requests
        .unwrap_or_else(|| Arc::new(AtomicU32::new(0)));
    let log_failed = Arc::new(AtomicBool::new(false));

    let rate_hz = 1.0 / spec.flight.period_s();
    let control_thread = ControlThread {
        rig: spec.rig,
        flight: spec.flight,
        clock: spec.clock,
        ring: producer,
        status: Arc::clone(&status),
        stop_requests: Arc::clone(&stop_requests),
        log_failed: Arc::clone(&log_failed),
        done: Arc::clone(&done),
        joystick: spec.joystick,
        advance_rig: spec.advance_rig,
        status_window_ticks: (rate_hz / settings.status_hz.max(0.1)).round().max(1.0) as u64,
        buffers: LoopBuffers::default(),
    };
    let rt = settings.realtime;
    let (report_tx, report_rx) = std::sync::mpsc::channel::<RealtimeReport>();
    let (go_tx, go_rx) = std::sync::mpsc::channel::<bool>();
    let control = thread::Builder::new()
        .name("heli-control".into())
        .stack_size(rt.prefault_stack_bytes.max(64 * 1024) * 2)
        .spawn(move || {
            let report = setup_current_thread(&rt);
            for w in &report.warnings {
                // Before the loop starts: the one place the control thread may log.
                tracing::warn!("{w}");
            }
            let _ = report_tx.send(report.clone());
            // Wait for the log to be open; a refusal (or a vanished main thread) means no run.
            if go_rx.recv() != Ok(true) {
                return None;
            }
            Some((control_thread.run(), report))
        })
        .map_err(DaemonError::Spawn)?;
    let realtime_report = report_rx.recv().unwrap_or_default();
    let keeper = {
        let status = Arc::clone(&status);
        let done = Arc::clone(&done);
        let hz = settings.status_hz;
        let notify = settings.notify_systemd;
        let realtime_status = realtime_report.status();
        thread::Builder::new()
            .name("heli-housekeeping".into())
            .spawn(move || housekeeping(status, done, hz, notify, realtime_status))
            .map_err(DaemonError::Spawn)?
    };
    let log = match spec.log {
        Some(open) => match open(&realtime_report) {
            Ok(w) => Some(w),
            Err(e) => {
                let _ = go_tx.send(false);
                let _ = control.join();
                done.store(true, Ordering::Release);
                let _ = keeper.join();
                return Err(DaemonError::Log(e));
            }
        },
        None => None,
    };
    let stall = settings.stall_logger;
    let failed = Arc::clone(&log_failed);
    let tap = spec.tap;
    let logger_thread = thread::Builder::new()
        .name("heli-logger".into())
        .spawn(move || logger(consumer, log, tap, stall, &failed))
        .map_err(DaemonError::Spawn)?;
    let _ = go_tx.send(true);

    let joined = control.join();
    // Whatever happened, let the other threads finish: the logger drains and closes the log
    // once the producer (dropped with the control thread) is gone.
    done.store(true, Ordering::Release);
    let logger_report = logger_thread
        .join()
        .map_err(|_| DaemonError::Panicked("logger"))?;
    let _ = keeper.join();
    let (control_report, realtime) = joined
        .map_err(|_| DaemonError::Panicked("control"))?
        .ok_or(DaemonError::Panicked("control"))?;
    Ok(DaemonReport {
        control: control_report,
        realtime,
        logger: logger_report,
        stop_requests: stop_requests.load(Ordering::Relaxed),
        wall_s: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::journal_time_s;

    #[test]
    fn journal_times_read_as_the_loops_microseconds() {
        // The end event's time is the last tick's plus a period.
        let end = 6.496 + 0.001;
        assert_eq!(format!("{end}"), "6.497000000000001");
        assert_eq!(format!("{}", journal_time_s(end)), "6.497");
        assert_eq!(format!("{}", journal_time_s(0.1 + 0.2)), "0.3");
        // A 2 kHz loop's half millisecond is kept; NaN stays NaN.
        assert_eq!(format!("{}", journal_time_s(1.0005)), "1.0005");
        assert!(journal_time_s(f64::NAN).is_nan());
    }
}
