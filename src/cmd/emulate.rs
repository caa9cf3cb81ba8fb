//! `heli emulate-rig`: plays the I/O board (the simulated rig of `[plant]` and `[sim]` behind
//! the board protocol, with its watchdog and the line faults of `[emulator]`) on a
//! pseudo-terminal or a serial port, so that `heli run` and `heli bringup` can be rehearsed
//! without the helicopter.
//!
//! It prints one line per event on stdout (the device, the host's arming, watchdog trips),
//! flushed at once, so that a script or a test can follow it.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use heli_hal_serial::{BoardFaults, EmulatedBoard};
use heli_protocol::WatchdogState;
use heli_runtime::clock::{Clock, MonotonicClock};
use heli_runtime::realtime::{RealtimeSettings, setup_current_thread};
use serialport::{SerialPort, TTYPort};

use crate::{EXIT_CONFIG, EXIT_INTERNAL, Failure};

/// The command's arguments.
#[derive(Debug)]
pub struct EmulateArgs<'a> {
    /// `--config`.
    pub config: Option<&'a Path>,
    /// `--pty`: a new pseudo-terminal pair (the default when no `--port` is given).
    pub pty: bool,
    /// `--link PATH`: a symbolic link to the pseudo-terminal.
    pub link: Option<&'a Path>,
    /// `--port PATH`: an existing serial port instead of a pseudo-terminal.
    pub port: Option<&'a str>,
    /// `--imu-link PATH`: also play the IMU on a second pseudo-terminal, linked here.
    pub imu_link: Option<&'a Path>,
    /// `--duration`, s (default: until a signal).
    pub duration_s: Option<f64>,
}

/// A symbolic link we made, removed again when dropped (if it still points where we made it).
struct OwnedLink {
    path: PathBuf,
    target: PathBuf,
}

impl OwnedLink {
    fn create(path: &Path, target: &str) -> Result<Self, Failure> {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => {
                std::fs::remove_file(path).map_err(|e| {
                    Failure::internal(format!("{}: cannot replace the link: {e}", path.display()))
                })?;
            }
            Ok(_) => {
                return Err(Failure {
                    message: format!(
                        "{}: exists and is not a symbolic link; refusing to replace it",
                        path.display()
                    ),
                    exit_code: EXIT_CONFIG,
                });
            }
            Err(_) => {}
        }
        std::os::unix::fs::symlink(target, path).map_err(|e| {
            Failure::internal(format!("{}: cannot create the link: {e}", path.display()))
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            target: PathBuf::from(target),
        })
    }
}

impl Drop for OwnedLink {
    fn drop(&mut self) {
        if std::fs::read_link(&self.path).is_ok_and(|t| t == self.target) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// One line on stdout, flushed (a reader follows the events as they happen).
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

/// A pseudo-terminal pair: the master for us, the slave's path for the host. The slave stays
/// open here too: a pty hangs up when its last slave closes, and the host may come and go.
fn pty() -> Result<(TTYPort, TTYPort, String), Failure> {
    let (mut master, slave) = TTYPort::pair()
        .map_err(|e| Failure::internal(format!("cannot create a pseudo-terminal: {e}")))?;
    master
        .set_timeout(std::time::Duration::ZERO)
        .map_err(|e| Failure::internal(format!("cannot configure the pseudo-terminal: {e}")))?;
    let name = slave
        .name()
        .ok_or_else(|| Failure::internal("the pseudo-terminal has no name".to_owned()))?;
    Ok((master, slave, name))
}

/// Runs `heli emulate-rig`.
pub fn run(args: &EmulateArgs<'_>) -> Result<(), Failure> {
    let config = super::load_config(args.config)?;
    if args.pty && args.port.is_some() {
        return Err(Failure {
            message: "--pty and --port exclude each other".to_owned(),
            exit_code: EXIT_CONFIG,
        });
    }
    if args.link.is_some() && args.port.is_some() {
        return Err(Failure {
            message: "--link makes a link to a pseudo-terminal; it does not go with --port"
                .to_owned(),
            exit_code: EXIT_CONFIG,
        });
    }
    let plant = config
        .plant()
        .map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
    let scenario = super::sim::load_scenario(None, &config)?;
    let sim = heli_hal_sim::SimRig::new(plant, heli_sim::sim_settings(&config, &scenario));
    let em = &config.file.emulator;
    let nonzero = |n: u32| (n > 0).then_some(n);
    let line_faults = BoardFaults {
        drop_every_n: nonzero(em.drop_every_n),
        corrupt_every_n: nonzero(em.corrupt_every_n),
        // Stalls and hang-ups count from the host's first frame, below.
        stall_after_s: None,
    };
    let mut board =
        EmulatedBoard::new(sim, BoardFaults::default()).with_sample_period_us(em.sample_period_us);
    let mut faults_on = false;

    // The line: a new pseudo-terminal, or a port that exists.
    let (mut line, _slave, device, _link) = match args.port {
        Some(port) => {
            let p = serialport::new(port, config.file.rig.baud)
                .timeout(std::time::Duration::ZERO)
                .open_native()
                .map_err(|e| Failure::internal(format!("{port}: cannot open: {e}")))?;
            (p, None, port.to_owned(), None)
        }
        None => {
            let (master, slave, name) = pty()?;
            let link = args.link.map(|l| OwnedLink::create(l, &name)).transpose()?;
            (master, Some(slave), name, link)
        }
    };
    let mut imu = match args.imu_link {
        Some(path) => {
            let (master, slave, name) = pty()?;
            let link = OwnedLink::create(path, &name)?;
            say(&format!(
                "heli emulate-rig: IMU on {name} (link {})",
                path.display()
            ));
            let emulator = heli_hal_imu::ImuEmulator::new(heli_hal_imu::EmulatorSettings {
                rate_hz: em.imu_rate_hz,
                accel_noise_m_per_s2: em.imu_accel_noise_m_per_s2,
                gyro_noise_rad_per_s: em.imu_gyro_noise_rad_per_s,
                seed: config.file.sim.seed.wrapping_add(0x1A2B_3C4D),
            });
            Some((emulator, master, slave, link))
        }
        None => None,
    };
    match args.link {
        Some(l) => say(&format!(
            "heli emulate-rig: I/O board on {device} (link {})",
            l.display()
        )),
        None => say(&format!("heli emulate-rig: I/O board on {device}")),
    }

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
    }
    // Best effort: the board's loop keeps time better at real-time priority; refusals are
    // fine (an emulator is not the rig).
    let rt = setup_current_thread(&RealtimeSettings {
        priority: config.file.realtime.priority.saturating_sub(5),
        cpu: None,
        lock_memory: false,
        prefault_stack_bytes: 0,
        cpu_dma_latency_us: None,
    });
    for w in &rt.warnings {
        tracing::debug!("{w}");
    }

    let clock = MonotonicClock;
    let period_ns = u64::from(em.sample_period_us.max(1)) * 1000;
    let t0 = clock.now_ns();
    let mut deadline = t0;
    let mut host_since_us: Option<u64> = None;
    let mut state = board.watchdog().state();
    let mut tripped_seen = None;
    let mut stalled = false;
    let end = loop {
        if stop.load(Ordering::Relaxed) {
            break "signal";
        }
        let now_us = (clock.now_ns() - t0) / 1000;
        if args.duration_s.is_some_and(|d| now_us as f64 * 1e-6 >= d) {
            break "duration";
        }
        let since_host_s = host_since_us.map(|t| (now_us - t) as f64 * 1e-6);
        if !faults_on && since_host_s.is_some_and(|s| s >= em.faults_after_s) {
            board.set_faults(line_faults);
            faults_on = true;
            if line_faults != BoardFaults::default() {
                say(&format!(
                    "line faults on at {:.3} s: drop every {}, corrupt every {}",
                    now_us as f64 * 1e-6,
                    em.drop_every_n,
                    em.corrupt_every_n
                ));
            }
        }
        if since_host_s
            .zip(em.hangup_after_s)
            .is_some_and(|(s, h)| s >= h)
        {
            break "hang-up (emulator.hangup_after_s)";
        }
        if since_host_s
            .zip(em.stall_after_s)
            .is_some_and(|(s, h)| s >= h)
        {
            if !stalled {
                say(&format!(
                    "stalled at {:.3} s (emulator.stall_after_s): no reads, writes or plant steps",
                    now_us as f64 * 1e-6
                ));
                stalled = true;
            }
        } else if let Err(e) = board.serve(&mut line, now_us) {
            return Err(Failure::internal(format!("{device}: the line failed: {e}")));
        }
        if host_since_us.is_none() && board.stats().frames_received > 0 {
            host_since_us = Some(now_us);
            say(&format!("host connected at {:.3} s", now_us as f64 * 1e-6));
        }
        let now_state = board.watchdog().state();
        if now_state != state {
            let t = now_us as f64 * 1e-6;
            match now_state {
                WatchdogState::Armed => say(&format!("armed at {t:.3} s")),
                WatchdogState::Disarmed => say(&format!("disarmed at {t:.3} s ({state:?} before)")),
                WatchdogState::Tripped => {}
            }
            state = now_state;
        }
        if let Some(tripped) = board.tripped_at_us()
            && tripped_seen != Some(tripped)
        {
            tripped_seen = Some(tripped);
            let since_ms = board
                .last_feed_us()
                .map_or(f64::NAN, |f| (tripped - f) as f64 / 1000.0);
            say(&format!(
                "watchdog tripped at {:.4} s: motors 0 V, {since_ms:.1} ms after the last motor command",
                tripped as f64 * 1e-6
            ));
        }
        if let Some((emulator, master, _, _)) = imu.as_mut()
            && !stalled
        {
            let state = board.sim().state();
            emulator
                .serve(master, now_us, &state)
                .map_err(|e| Failure::internal(format!("the IMU line failed: {e}")))?;
        }
        deadline += period_ns;
        let now = clock.now_ns();
        if deadline < now {
            // Late (the host machine stalled us): carry on from now, no burst.
            deadline = now;
        }
        clock.sleep_until_ns(deadline);
    };
    let s = board.stats();
    say(&format!(
        "heli emulate-rig: stopped ({end}) after {:.3} s: {} samples sent, {} dropped, {} corrupted, {} overrun; {} frames from the host, {} bad; {} watchdog faults",
        (clock.now_ns() - t0) as f64 * 1e-9,
        s.samples_sent,
        s.samples_dropped,
        s.samples_corrupted,
        s.frames_overrun,
        s.frames_received,
        s.frame_errors,
        s.faults_sent
    ));
    if let Some((emulator, ..)) = &imu {
        let s = emulator.stats();
        say(&format!(
            "heli emulate-rig: IMU: {} requests, {} replies, {} overrun",
            s.requests, s.replies, s.overruns
        ));
    }
    // A hang-up closes both ends of the line here; the host's next read fails.
    drop(line);
    if stop.load(Ordering::Relaxed) || args.duration_s.is_some() || end.starts_with("hang-up") {
        Ok(())
    } else {
        Err(Failure {
            message: "heli emulate-rig: stopped unexpectedly".to_owned(),
            exit_code: EXIT_INTERNAL,
        })
    }
}
