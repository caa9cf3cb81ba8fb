//! `heli emulate-rig`: the rig of `[plant]` and `[sim]` played behind the I/O board's protocol
//! (and the IMU's), with the `[emulator]` faults, on pseudo-terminals or a serial port; or
//! behind an emulated Quanser Q8-USB on a Unix socket, for the stand-in HIL library.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU32;

use heli_emulators::{
    BoardStats, CardEnd, CardEvent, CardStats, EmulatedBoard, EmulatedCard, EmulatedRig,
    EmulatorEnd, EmulatorEvent, EmulatorStats, ImuEmulator, LinkError, OwnedLink, Pty,
};
use heli_runtime::clock::MonotonicClock;
use heli_runtime::realtime::{RealtimeSettings, setup_current_thread};
use heli_runtime::ticker::Ticker;
use serialport::TTYPort;

use crate::{Failure, Preflight, settings};

/// Where the emulated rig presents itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct EmulateOptions<'a> {
    /// A new pseudo-terminal pair for the board (the default without `port`).
    pub pty: bool,
    /// A symbolic link to the board's pseudo-terminal.
    pub link: Option<&'a Path>,
    /// An existing serial port for the board instead.
    pub port: Option<&'a str>,
    /// Also play the IMU, on a second pseudo-terminal linked here.
    pub imu_link: Option<&'a Path>,
}

/// A line the emulator serves.
#[derive(Debug)]
struct Line {
    port: TTYPort,
    /// The host's end of a pseudo-terminal, held open (a pty hangs up when its last slave
    /// closes).
    _slave: Option<TTYPort>,
    device: String,
    link: Option<OwnedLink>,
}

/// The emulated rig with its lines, ready to serve.
#[derive(Debug)]
pub struct Session {
    rig: EmulatedRig,
    board: Line,
    imu: Option<Line>,
    priority: u8,
}

fn link_failure(e: LinkError) -> Failure {
    match e {
        LinkError::NotALink(_) => Failure::usage(e.to_string()),
        LinkError::Io(..) => Failure::internal(e.to_string()),
    }
}

fn pty_line(link: Option<&Path>) -> Result<Line, Failure> {
    let pty = Pty::new().map_err(|e| Failure::internal(e.to_string()))?;
    let link = link
        .map(|l| OwnedLink::create(l, &pty.name))
        .transpose()
        .map_err(link_failure)?;
    Ok(Line {
        port: pty.master,
        _slave: Some(pty.slave),
        device: pty.name,
        link,
    })
}

/// Real-time priority for an emulator's thread where the machine allows it (an emulator is
/// not the rig: refusals are fine, said at debug level).
fn emulator_realtime(priority: u8) {
    let rt = setup_current_thread(&RealtimeSettings {
        priority,
        cpu: None,
        lock_memory: false,
        prefault_stack_bytes: 0,
        cpu_dma_latency_us: None,
    });
    for w in &rt.warnings {
        tracing::debug!("{w}");
    }
}

/// Builds the emulated rig and opens its lines.
///
/// # Errors
/// Exit 2 for options that exclude each other or a link that would replace a file; exit 4
/// when a line cannot be opened.
pub fn open(preflight: &Preflight, options: &EmulateOptions<'_>) -> Result<Session, Failure> {
    let config = &preflight.config;
    if options.pty && options.port.is_some() {
        return Err(Failure::usage("--pty and --port exclude each other"));
    }
    if options.link.is_some() && options.port.is_some() {
        return Err(Failure::usage(
            "--link makes a link to a pseudo-terminal; it does not go with --port",
        ));
    }
    let em = &config.file.emulator;
    // The plant behind the board (the IMU emulator reads its state: it needs no IMU of its
    // own).
    let plant = heli_hal_sim::SimRig::new(
        preflight.gains.plant,
        settings::sim_settings(config, preflight.scenario.start),
    );
    let board = EmulatedBoard::new(plant, heli_emulators::BoardFaults::default())
        .with_sample_period_us(em.sample_period_us);
    let imu_line = options.imu_link.map(|l| pty_line(Some(l))).transpose()?;
    let imu = imu_line
        .as_ref()
        .map(|_| ImuEmulator::new(settings::imu_emulator_settings(config)));
    let board_line = match options.port {
        Some(port) => Line {
            port: serialport::new(port, config.file.rig.baud)
                .timeout(std::time::Duration::ZERO)
                .open_native()
                .map_err(|e| Failure::internal(format!("{port}: cannot open: {e}")))?,
            _slave: None,
            device: port.to_owned(),
            link: None,
        },
        None => pty_line(options.link)?,
    };
    Ok(Session {
        rig: EmulatedRig::new(board, imu, settings::emulated_rig_settings(config)),
        board: board_line,
        imu: imu_line,
        priority: config.file.realtime.priority.saturating_sub(5),
    })
}

impl Session {
    /// The board's device, and the link to it if one was made.
    pub fn board_device(&self) -> (&str, Option<&Path>) {
        (
            &self.board.device,
            self.board.link.as_ref().map(OwnedLink::path),
        )
    }

    /// The IMU's device and link, if the IMU is played.
    pub fn imu_device(&self) -> Option<(&str, Option<&Path>)> {
        self.imu
            .as_ref()
            .map(|l| (l.device.as_str(), l.link.as_ref().map(OwnedLink::path)))
    }

    /// The board's counters.
    pub fn board_stats(&self) -> BoardStats {
        self.rig.board_stats()
    }

    /// The IMU's counters.
    pub fn imu_stats(&self) -> Option<EmulatorStats> {
        self.rig.imu_stats()
    }

    /// Serves the host until `stop` is set, `duration_s` has passed or the board hangs up,
    /// at the board's sample period on the program's ticker, at real-time priority where the
    /// machine allows it (an emulator is not the rig: refusals are fine).
    ///
    /// # Errors
    /// Exit 4 when a line fails.
    pub fn run(
        &mut self,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(EmulatorEvent),
    ) -> Result<EmulatorEnd, Failure> {
        emulator_realtime(self.priority);
        let period_ns = u64::from(self.rig.board().sample_period_us()) * 1000;
        let mut ticker = Ticker::new(MonotonicClock, period_ns);
        let device = self.board.device.clone();
        self.rig
            .run(
                &mut self.board.port,
                self.imu.as_mut().map(|l| &mut l.port),
                &mut ticker,
                duration_s,
                stop,
                on_event,
            )
            .map_err(|e| Failure::internal(format!("{device}: {e}")))
    }
}

/// The emulated Q8-USB on its socket, ready to serve, and the lab's IMU on a
/// pseudo-terminal if asked for.
#[derive(Debug)]
pub struct CardSession {
    card: EmulatedCard,
    socket: PathBuf,
    imu: Option<(ImuEmulator, Line)>,
    priority: u8,
}

/// Builds the rig of `[plant]` and `[sim]` behind an emulated Q8-USB wired as `[quanser]`
/// says, to be served on a Unix socket at `socket` (the stand-in HIL library's
/// `card_identifier`); with `imu_link`, the lab's IMU (on its own serial line, as beside the
/// real card) on a pseudo-terminal linked there, from the same plant.
///
/// # Errors
/// Exit 2 for a link that would replace a file; exit 4 when the pseudo-terminal cannot be
/// made.
pub fn open_card(
    preflight: &Preflight,
    socket: &Path,
    imu_link: Option<&Path>,
) -> Result<CardSession, Failure> {
    let config = &preflight.config;
    let plant = heli_hal_sim::SimRig::new(
        preflight.gains.plant,
        settings::sim_settings(config, preflight.scenario.start),
    );
    let imu = match imu_link {
        Some(link) => Some((
            ImuEmulator::new(settings::imu_emulator_settings(config)),
            pty_line(Some(link))?,
        )),
        None => None,
    };
    Ok(CardSession {
        card: EmulatedCard::new(plant, settings::card_settings(config)),
        socket: socket.to_path_buf(),
        imu,
        priority: config.file.realtime.priority.saturating_sub(5),
    })
}

impl CardSession {
    /// The socket the card is served on.
    pub fn socket(&self) -> &Path {
        &self.socket
    }

    /// The card's counters.
    pub fn stats(&self) -> CardStats {
        self.card.stats()
    }

    /// The IMU's device and link, if the IMU is played.
    pub fn imu_device(&self) -> Option<(&str, Option<&Path>)> {
        self.imu
            .as_ref()
            .map(|(_, l)| (l.device.as_str(), l.link.as_ref().map(OwnedLink::path)))
    }

    /// The IMU's counters.
    pub fn imu_stats(&self) -> Option<EmulatorStats> {
        self.imu.as_ref().map(|(e, _)| e.stats())
    }

    /// Serves hosts one after another until `stop` is set or `duration_s` has passed, the
    /// plant advancing in real time whether or not a host is connected (a killed host leaves
    /// the card running, and its watchdog acts), at real-time priority where the machine
    /// allows it.
    ///
    /// # Errors
    /// Exit 2 when the socket's path holds something else; exit 4 when it cannot be bound.
    pub fn run(
        &mut self,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(CardEvent),
    ) -> Result<CardEnd, Failure> {
        emulator_realtime(self.priority);
        let path = self.socket.display().to_string();
        let mut imu = self.imu.as_mut();
        let mut on_step = |now_us: u64, state: &heli_model::State| {
            // An IMU line whose host went away is not the card's business: it stops playing.
            if let Some((emulator, line)) = imu.as_mut()
                && emulator.serve(&mut line.port, now_us, state).is_err()
            {
                imu = None;
            }
        };
        self.card
            .serve_with(&self.socket, duration_s, stop, on_event, &mut on_step)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists | std::io::ErrorKind::AddrInUse => {
                    Failure::usage(format!("--quanser-card {path}: {e}"))
                }
                _ => Failure::internal(format!("--quanser-card {path}: {e}")),
            })
    }
}
