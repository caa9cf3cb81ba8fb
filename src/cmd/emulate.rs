//! `heli emulate-rig`: plays the I/O board (the simulated rig of `[plant]` and `[sim]` behind
//! the board protocol, with its watchdog and the line faults of `[emulator]`) on a
//! pseudo-terminal or a serial port, so that `heli run` and `heli bringup` can be rehearsed
//! without the helicopter.
//!
//! With `--quanser-card PATH` it plays the lab's Quanser Q8-USB instead, on a Unix socket at
//! PATH, for the stand-in HIL library (`[quanser] card_identifier = "PATH"`): the card keeps
//! running when its host dies, and its watchdog zeroes the motors.
//!
//! It prints one line per event on stdout (the device, the host's arming, watchdog trips),
//! flushed at once, so that a script or a test can follow it.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use heli_emulators::{CardEvent, EmulatorEvent};
use heli_flight::Failure;
use heli_flight::emulate::EmulateOptions;
use heli_runtime::signals::StopSignals;

/// `heli emulate-rig`'s arguments.
#[derive(Debug, clap::Args)]
pub struct EmulateArgs {
    /// The configuration: `[plant]` and `[sim]` are the emulated rig, `[emulator]` its faults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Create a pseudo-terminal pair and print its device (the default without --port).
    #[arg(long)]
    pty: bool,
    /// Make a symbolic link to the pseudo-terminal here (e.g. /tmp/heli-io).
    #[arg(long)]
    link: Option<PathBuf>,
    /// Serve an existing serial port instead (e.g. a USB-serial adapter looped to the lab PC).
    #[arg(long)]
    port: Option<String>,
    /// Also play the lab's IMU on a second pseudo-terminal, with a symbolic link here.
    #[arg(long)]
    imu_link: Option<PathBuf>,
    /// Play the lab's Quanser Q8-USB on a Unix socket here instead of the I/O board (the
    /// stand-in HIL library's `[quanser] card_identifier`).
    #[arg(long, conflicts_with_all = ["pty", "link", "port"])]
    quanser_card: Option<PathBuf>,
    /// Stop after this long, s (default: until SIGTERM or SIGINT).
    #[arg(long = "duration")]
    duration_s: Option<f64>,
}

/// One line on stdout, flushed (a reader follows the events as they happen).
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

fn device_line(what: &str, device: &str, link: Option<&Path>) -> String {
    match link {
        Some(l) => format!(
            "heli emulate-rig: {what} on {device} (link {})",
            l.display()
        ),
        None => format!("heli emulate-rig: {what} on {device}"),
    }
}

fn event_line(event: EmulatorEvent) -> String {
    match event {
        EmulatorEvent::HostConnected { at_s } => format!("host connected at {at_s:.3} s"),
        EmulatorEvent::LineFaultsOn { at_s, faults } => format!(
            "line faults on at {at_s:.3} s: drop every {}, corrupt every {}",
            faults.drop_every_n.unwrap_or(0),
            faults.corrupt_every_n.unwrap_or(0)
        ),
        EmulatorEvent::Armed { at_s } => format!("armed at {at_s:.3} s"),
        EmulatorEvent::Disarmed { at_s, before } => {
            format!("disarmed at {at_s:.3} s ({before:?} before)")
        }
        EmulatorEvent::WatchdogTripped {
            at_s,
            since_last_command_ms,
        } => format!(
            "watchdog tripped at {at_s:.4} s: motors 0 V, {since_last_command_ms:.1} ms after the last motor command"
        ),
        EmulatorEvent::Stalled { at_s } => format!(
            "stalled at {at_s:.3} s (emulator.stall_after_s): no reads, writes or plant steps"
        ),
    }
}

fn card_event_line(event: CardEvent) -> String {
    match event {
        CardEvent::HostConnected { at_s } => format!("host connected at {at_s:.3} s"),
        CardEvent::Opened { at_s, card_type } => {
            format!(
                "card opened at {at_s:.3} s (card type {})",
                card_type.as_str()
            )
        }
        CardEvent::OpenRefused { at_s } => {
            format!("open refused at {at_s:.3} s (emulator.card_refuses_open, or not a q8_usb)")
        }
        CardEvent::WatchdogStarted { at_s, timeout_s } => {
            format!("watchdog started at {at_s:.3} s: timeout {timeout_s} s")
        }
        CardEvent::WatchdogExpired {
            at_s,
            since_last_reload_ms,
        } => format!(
            "watchdog expired at {at_s:.4} s: motors 0 V, {since_last_reload_ms:.1} ms after the last reload"
        ),
        CardEvent::ReadsFailing { at_s } => format!(
            "reads failing from {at_s:.3} s (emulator.card_reads_fail_after_s): the cable is out"
        ),
        CardEvent::ProtocolError { at_s, error } => {
            format!("host dropped at {at_s:.3} s: not the stand-in's wire ({error})")
        }
        CardEvent::Closed { at_s, outputs_v } => format!(
            "card closed at {at_s:.3} s: outputs {:.3} V, {:.3} V",
            outputs_v[0], outputs_v[1]
        ),
        CardEvent::HostDisconnected { at_s, outputs_v } => format!(
            "host gone at {at_s:.3} s: outputs {:.3} V, {:.3} V (the card runs on; its watchdog acts)",
            outputs_v[0], outputs_v[1]
        ),
    }
}

/// `heli emulate-rig --quanser-card PATH`.
fn run_card(
    preflight: &heli_flight::Preflight,
    socket: &Path,
    duration_s: Option<f64>,
    imu_link: Option<&Path>,
) -> Result<(), Failure> {
    let mut session = heli_flight::emulate::open_card(preflight, socket, imu_link)?;
    if let Some((device, link)) = session.imu_device() {
        say(&device_line("IMU", device, link));
    }
    let signals = StopSignals::install()
        .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
    let stop = signals.counter();
    let started = std::time::Instant::now();
    say(&format!(
        "heli emulate-rig: Q8-USB on {} (the stand-in HIL library's [quanser] card_identifier)",
        session.socket().display()
    ));
    let end = session.run(duration_s, &stop, &mut |event| say(&card_event_line(event)))?;
    let s = session.stats();
    say(&format!(
        "heli emulate-rig: stopped ({}) after {:.3} s: {} hosts, {} opens, {} reads, {} writes ({} refused), {} reloads, {} watchdog expiries, {} task samples ({} overflows); outputs {:.3} V, {:.3} V",
        end.name(),
        started.elapsed().as_secs_f64(),
        s.hosts,
        s.opens,
        s.reads,
        s.writes,
        s.writes_refused,
        s.reloads,
        s.expiries,
        s.task_samples,
        s.task_overflows,
        s.outputs_v[0],
        s.outputs_v[1]
    ));
    if let Some(s) = session.imu_stats() {
        say(&format!(
            "heli emulate-rig: IMU: {} requests, {} replies, {} overrun",
            s.requests, s.replies, s.overruns
        ));
    }
    Ok(())
}

/// Runs `heli emulate-rig`.
pub fn run(args: &EmulateArgs) -> Result<(), Failure> {
    let config = heli_flight::load_config(args.config.as_deref())?;
    let preflight = heli_flight::preflight(&config, None)?;
    let duration_s = heli_flight::positive_seconds("--duration", args.duration_s)?;
    if let Some(socket) = &args.quanser_card {
        return run_card(&preflight, socket, duration_s, args.imu_link.as_deref());
    }
    let mut session = heli_flight::emulate::open(
        &preflight,
        &EmulateOptions {
            pty: args.pty,
            link: args.link.as_deref(),
            port: args.port.as_deref(),
            imu_link: args.imu_link.as_deref(),
        },
    )?;
    if let Some((device, link)) = session.imu_device() {
        say(&device_line("IMU", device, link));
    }
    let (device, link) = session.board_device();
    say(&device_line("I/O board", device, link));

    let signals = StopSignals::install()
        .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
    let stop = signals.counter();
    let started = std::time::Instant::now();
    let end = session.run(duration_s, &stop, &mut |event| say(&event_line(event)))?;
    let s = session.board_stats();
    say(&format!(
        "heli emulate-rig: stopped ({}) after {:.3} s: {} samples sent, {} dropped, {} corrupted, {} overrun; {} frames from the host, {} bad; {} watchdog faults",
        end.name(),
        started.elapsed().as_secs_f64(),
        s.samples_sent,
        s.samples_dropped,
        s.samples_corrupted,
        s.frames_overrun,
        s.frames_received,
        s.frame_errors,
        s.faults_sent
    ));
    if let Some(s) = session.imu_stats() {
        say(&format!(
            "heli emulate-rig: IMU: {} requests, {} replies, {} overrun",
            s.requests, s.replies, s.overruns
        ));
    }
    // A hang-up closes both ends of the line here; the host's next read fails.
    drop(session);
    Ok(())
}
