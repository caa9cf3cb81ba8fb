//! Choosing and opening the rig a config names, in one place: the simulated one, the serial
//! I/O board (a real one, or `heli emulate-rig` on a pseudo-terminal) with the lab's IMU, or
//! the lab's Quanser Q8-USB through the HIL library (or the stand-in library and `heli
//! emulate-rig --quanser-card`). A new backend is a new [`BackendRig`] variant and a new arm
//! of [`open`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::time::{Duration, Instant};

use heli_config::{Config, RigBackend};
use heli_hal::{ErrorKind, HalError, LinkStats, MotorVolts, Rig, RigSample};
use heli_hal_imu::{ImuPort, ImuStats};
use heli_hal_quanser::{OpenError, QuanserRig};
use heli_hal_serial::{SerialRig, SerialSettings};
use heli_hal_sim::{SimRig, Start};
use serialport::TTYPort;

use crate::{EXIT_CONFIG, EXIT_RIG_FAULT, Failure, Preflight, settings};

/// The board on its serial port.
type Board = SerialRig<TTYPort>;

/// Where and how to open the board.
#[derive(Debug, Clone)]
struct Target {
    path: String,
    baud: u32,
    settings: SerialSettings,
}

impl Target {
    /// One attempt: open, handshake, first sample.
    fn open(&self) -> Result<Board, HalError> {
        let mut board = SerialRig::open(&self.path, self.baud, self.settings)?;
        board.wait_for_sample(self.settings.handshake_timeout)?;
        Ok(board)
    }

    /// One attempt at giving the lost `board` a new port ([`SerialRig::reconnect`], which
    /// keeps its counters and refuses while armed), then its first sample.
    fn reconnect(&self, board: &mut Board) -> Result<(), HalError> {
        let port = heli_hal_serial::open_port(
            &self.path,
            self.baud,
            "serial device not found",
            "cannot open the serial port",
        )?;
        board.reconnect(port)?;
        board.wait_for_sample(self.settings.handshake_timeout)
    }
}

/// Reconnects a board lost while disarmed, off the control thread: the lost board goes to
/// this thread (which retries [`Target::reconnect`] every 200 ms), and comes back connected
/// through a bounded channel. Neither side allocates or blocks on the control thread.
#[derive(Debug)]
struct Reconnector {
    lost: SyncSender<Board>,
    found: Receiver<Board>,
    stop: Arc<AtomicBool>,
}

impl Reconnector {
    fn start(target: Target) -> std::io::Result<Self> {
        let (lost, lost_rx) = sync_channel::<Board>(1);
        let (found_tx, found) = sync_channel::<Board>(1);
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("heli-reconnect".into())
            .spawn(move || {
                for mut board in lost_rx {
                    tracing::warn!(
                        device = target.path,
                        "I/O board lost while disarmed: reconnecting (the rig stays disarmed)"
                    );
                    loop {
                        if stopped.load(Ordering::Relaxed) {
                            return;
                        }
                        match target.reconnect(&mut board) {
                            Ok(()) => {
                                tracing::info!(device = target.path, "I/O board reconnected");
                                if found_tx.send(board).is_err() {
                                    return;
                                }
                                break;
                            }
                            Err(_) => std::thread::sleep(Duration::from_millis(200)),
                        }
                    }
                }
            })?;
        Ok(Self { lost, found, stop })
    }
}

impl Drop for Reconnector {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The real rig: the I/O board on its serial port, and the lab's IMU on its own when `[imu]
/// device` names one. The IMU is polled (non-blocking) in every read; an IMU that goes away
/// is dropped (the estimator falls back to the encoders) rather than ending the flight.
///
/// A board lost while disarmed is reconnected in the background (reads fail with `LinkLost`
/// meanwhile, which the supervisor waits out while disarmed for up to
/// `[rig] connect_timeout_s`); a board lost while armed stays lost.
#[derive(Debug)]
pub struct BoardRig {
    board: Option<Board>,
    reconnector: Reconnector,
    /// The counters while the board is away reconnecting.
    away: Option<LinkStats>,
    imu: LabImu,
}

/// The lab's IMU on its own serial port (`[imu] device`), beside any rig: polled (non-
/// blocking) in every read; one that goes away is dropped (the estimator falls back to the
/// encoders) rather than ending the flight.
#[derive(Debug)]
pub struct LabImu {
    port: Option<ImuPort<TTYPort>>,
    origin: Instant,
    lost: Option<HalError>,
}

impl LabImu {
    /// Opens `[imu] device`, if the config names one.
    ///
    /// # Errors
    /// Exit 3 when the device cannot be opened, naming it.
    pub fn open(config: &Config) -> Result<Self, Failure> {
        let port = match &config.file.imu.device {
            Some(device) => Some(
                ImuPort::open(
                    device,
                    config.file.imu.baud,
                    settings::imu_port_settings(config),
                )
                .map_err(|e| Failure {
                    message: format!(
                        "{device}: cannot open the IMU ([imu] device in {}): {e}",
                        config.source
                    ),
                    exit_code: EXIT_RIG_FAULT,
                })?,
            ),
            None => None,
        };
        Ok(Self {
            port,
            origin: Instant::now(),
            lost: None,
        })
    }

    /// Puts the IMU's newest reading (if any) into `sample`; drops an IMU that failed.
    fn poll_into(&mut self, sample: &mut RigSample) {
        if let Some(imu) = self.port.as_mut() {
            let now_ns = u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX);
            match imu.poll(now_ns) {
                Ok(s) => sample.imu = s,
                Err(e) => {
                    self.lost = Some(e);
                    self.port = None;
                }
            }
        }
    }

    /// The IMU's counters, if there is one.
    pub fn stats(&self) -> Option<ImuStats> {
        self.port.as_ref().map(ImuPort::stats)
    }

    /// Why the IMU was dropped, if it was.
    pub fn lost(&self) -> Option<HalError> {
        self.lost
    }
}

const RECONNECTING: HalError = HalError::new(
    ErrorKind::LinkLost,
    "I/O board lost while disarmed: reconnecting",
);

impl BoardRig {
    /// The IMU's counters, if there is one.
    pub fn imu_stats(&self) -> Option<ImuStats> {
        self.imu.stats()
    }

    /// Why the IMU was dropped, if it was.
    pub fn imu_lost(&self) -> Option<HalError> {
        self.imu.lost()
    }

    /// The board, if connected; a lost one (while disarmed) goes to the reconnector.
    fn board(&mut self) -> Result<&mut Board, HalError> {
        if self.board.is_none() {
            match self.reconnector.found.try_recv() {
                Ok(board) => self.board = Some(board),
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return Err(RECONNECTING),
            }
        }
        let lost_disarmed = self
            .board
            .as_ref()
            .is_some_and(|b| b.is_lost() && !b.is_armed());
        if lost_disarmed && let Some(lost) = self.board.take() {
            self.away = lost.link_stats();
            // The channel holds one board and the reconnector takes it at once; a full
            // channel would mean it is still busy, and this board is dropped here instead.
            let _ = self.reconnector.lost.try_send(lost);
            return Err(RECONNECTING);
        }
        self.board.as_mut().ok_or(RECONNECTING)
    }
}

impl Rig for BoardRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        let mut sample = self.board()?.read()?;
        self.imu.poll_into(&mut sample);
        Ok(sample)
    }

    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        self.board()?.write_motors(cmd)
    }

    fn stop_motors(&mut self) -> Result<(), HalError> {
        match self.board() {
            Ok(board) => board.stop_motors(),
            // Lost while disarmed: a disarmed board holds its motors at 0 V by itself.
            Err(_) => Ok(()),
        }
    }

    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        self.board()?.set_armed(armed)
    }

    fn link_stats(&self) -> Option<LinkStats> {
        self.board.as_ref().map_or(self.away, Rig::link_stats)
    }
}

/// The device to open: `--port` over `[rig] device`.
fn device<'a>(config: &'a Config, port: Option<&'a str>) -> &'a str {
    port.unwrap_or(&config.file.rig.device)
}

/// Opens the I/O board and waits for its first sample. While the device is missing or does
/// not answer (the rig is disarmed: nothing moves), it retries every 200 ms for up to
/// `[rig] connect_timeout_s`, saying once what it waits for. Then opens `[imu] device`.
///
/// # Errors
/// Exit 3 (a rig fault) when the board did not answer in time or the IMU cannot be opened,
/// naming the device and why.
fn connect_serial(
    config: &Config,
    port: Option<&str>,
    stop: &AtomicU32,
) -> Result<BoardRig, Failure> {
    let target = Target {
        path: device(config, port).to_owned(),
        baud: config.file.rig.baud,
        settings: settings::serial_settings(config),
    };
    let path = target.path.as_str();
    let deadline = Instant::now() + Duration::from_secs_f64(config.file.rig.connect_timeout_s);
    let mut said = false;
    let board = loop {
        if stop.load(Ordering::Relaxed) > 0 {
            return Err(Failure::stopped(format!(
                "{path}: stopped while waiting for the I/O board; nothing moved"
            )));
        }
        match target.open() {
            Ok(board) => break board,
            Err(e) if Instant::now() < deadline => {
                if !said {
                    tracing::warn!(
                        device = path,
                        error = %e,
                        "waiting for the I/O board (disarmed; retrying for up to rig.connect_timeout_s)"
                    );
                    said = true;
                }
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => {
                return Err(Failure {
                    message: format!(
                        "{path}: the I/O board did not answer: {e}{} (check the cable and \
                         [rig] device/baud in {}; `heli emulate-rig --pty` plays a board)",
                        holders(path),
                        config.source
                    ),
                    exit_code: EXIT_RIG_FAULT,
                });
            }
        }
    };
    let firmware = board.firmware();
    let end = firmware
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(firmware.len());
    tracing::info!(
        device = path,
        baud = target.baud,
        firmware = %String::from_utf8_lossy(&firmware[..end]),
        "I/O board connected"
    );
    let imu = LabImu::open(config)?;
    let reconnector = Reconnector::start(target.clone())
        .map_err(|e| Failure::internal(format!("cannot start the reconnect thread: {e}")))?;
    Ok(BoardRig {
        board: Some(board),
        reconnector,
        away: None,
        imu,
    })
}

/// What the rig is opened for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// A flight (`heli run`): the simulated rig starts where the scenario says, with an IMU
    /// when the estimator uses one.
    Flight,
    /// Bring-up: the simulated rig rests on the table, with its IMU (so that `offsets` works
    /// against it too).
    Bringup,
}

/// The rig a config names, opened.
#[derive(Debug)]
pub enum BackendRig {
    /// The simulated rig, stepped in the caller's time.
    Sim(Box<SimRig>),
    /// The I/O board on its serial port, with the lab's IMU if `[imu] device` names one.
    Serial(Box<BoardRig>),
    /// The Q8-USB card through the HIL library, with the lab's IMU if `[imu] device` names
    /// one.
    Quanser(Box<CardRig>),
}

/// The Q8-USB card, and the lab's IMU on its own port.
#[derive(Debug)]
pub struct CardRig {
    card: QuanserRig,
    imu: LabImu,
}

impl Rig for CardRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        let mut sample = self.card.read()?;
        self.imu.poll_into(&mut sample);
        Ok(sample)
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        self.card.write_motors(cmd)
    }
    fn stop_motors(&mut self) -> Result<(), HalError> {
        self.card.stop_motors()
    }
    fn paces_loop(&self) -> bool {
        self.card.paces_loop()
    }
    fn wait_for_sample(&mut self) {
        self.card.wait_for_sample();
    }
    fn write_error_detail(&self, out: &mut dyn std::fmt::Write) -> std::fmt::Result {
        self.card.write_error_detail(out)
    }
}

impl BackendRig {
    /// Moves a simulated rig's time on by `dt_s` and returns its true state; a real rig's
    /// time moves by itself (`None`).
    pub fn advance(&mut self, dt_s: f64) -> Option<[f64; 6]> {
        match self {
            Self::Sim(rig) => {
                rig.advance(dt_s);
                let mut truth = [0.0; 6];
                truth.copy_from_slice(rig.state().as_slice());
                Some(truth)
            }
            Self::Serial(_) | Self::Quanser(_) => None,
        }
    }

    /// Whether the rig starts in the air (a simulated rig at the equilibrium): the
    /// supervisor then starts flying.
    pub fn starts_in_flight(&self) -> bool {
        matches!(self, Self::Sim(rig) if starts_in_flight(rig))
    }

    /// Whether the rig has an IMU.
    pub fn has_imu(&self) -> bool {
        match self {
            Self::Sim(rig) => rig.imu_settings().is_some(),
            Self::Serial(board) => board.imu_stats().is_some(),
            Self::Quanser(card) => card.imu.stats().is_some(),
        }
    }

    /// The serial IMU's counters and, if it was dropped, why (`None` for the simulated rig).
    pub fn imu_report(&self) -> Option<(Option<ImuStats>, Option<HalError>)> {
        match self {
            Self::Sim(_) => None,
            Self::Serial(board) => Some((board.imu_stats(), board.imu_lost())),
            Self::Quanser(card) => Some((card.imu.stats(), card.imu.lost())),
        }
    }

    fn rig(&mut self) -> &mut dyn Rig {
        match self {
            Self::Sim(rig) => rig.as_mut(),
            Self::Serial(board) => board.as_mut(),
            Self::Quanser(card) => card.as_mut(),
        }
    }
}

impl Rig for BackendRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        self.rig().read()
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        self.rig().write_motors(cmd)
    }
    fn stop_motors(&mut self) -> Result<(), HalError> {
        self.rig().stop_motors()
    }
    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        self.rig().set_armed(armed)
    }
    fn link_stats(&self) -> Option<LinkStats> {
        match self {
            Self::Sim(rig) => rig.link_stats(),
            Self::Serial(board) => board.link_stats(),
            Self::Quanser(card) => card.link_stats(),
        }
    }
    fn paces_loop(&self) -> bool {
        match self {
            Self::Quanser(card) => card.paces_loop(),
            _ => false,
        }
    }
    fn wait_for_sample(&mut self) {
        self.rig().wait_for_sample();
    }
    fn write_error_detail(&self, out: &mut dyn std::fmt::Write) -> std::fmt::Result {
        match self {
            Self::Quanser(card) => card.write_error_detail(out),
            _ => Ok(()),
        }
    }
}

impl Drop for BackendRig {
    /// Every way out, a panic's unwinding too: motors at 0 V, the board disarmed.
    fn drop(&mut self) {
        let _ = self.stop_motors();
    }
}

/// Opens the rig `[rig] backend` names (`port`: `--port`, the serial device over `[rig]
/// device`). Disarmed: opening moves nothing. A stop request (`stop`, a signal) while it waits
/// for the board ends the wait: exit 0, nothing moved.
///
/// # Errors
/// Exit 2 for `--port` with a backend that has no port; exit 3 when the board does not
/// answer or the IMU cannot be opened, naming the device.
pub fn open(
    preflight: &Preflight,
    port: Option<&str>,
    purpose: Purpose,
    stop: &AtomicU32,
) -> Result<BackendRig, Failure> {
    let config = &preflight.config;
    let backend = config.file.rig.backend;
    if port.is_some() && backend != RigBackend::Serial {
        return Err(Failure {
            message: format!(
                "{}: key `rig.backend`: --port needs backend = \"serial\", got \"{}\"",
                config.source,
                backend.name()
            ),
            exit_code: EXIT_CONFIG,
        });
    }
    Ok(match backend {
        RigBackend::Sim => BackendRig::Sim(Box::new(sim_rig(preflight, purpose))),
        RigBackend::Serial => BackendRig::Serial(Box::new(connect_serial(config, port, stop)?)),
        RigBackend::Quanser => BackendRig::Quanser(Box::new(CardRig {
            card: open_quanser(config)?,
            imu: LabImu::open(config)?,
        })),
    })
}

/// Loads the HIL library and starts the card (0 V on the motors before its watchdog).
///
/// # Errors
/// Exit 3, before anything moved, naming the missing library or function (and how to
/// install it) or the call the card refused.
fn open_quanser(config: &Config) -> Result<QuanserRig, Failure> {
    let settings = settings::quanser_settings(config);
    let card = format!("{} \"{}\"", settings.card_type, settings.card_identifier);
    match QuanserRig::open(settings) {
        Ok(rig) => {
            tracing::info!(
                library = rig.library_path(),
                card,
                read_write = rig.has_read_write(),
                clock = config.file.quanser.clock.name(),
                "Q8-USB card open"
            );
            Ok(rig)
        }
        Err(e @ OpenError::Load(_)) => Err(Failure {
            message: format!("{}: [quanser]: {e}; nothing moved", config.source),
            exit_code: EXIT_RIG_FAULT,
        }),
        Err(e) => Err(Failure {
            message: format!(
                "{}: the Q8-USB card {card} did not start: {e} (is it plugged in, and is \
                 [quanser] card_type/card_identifier right? `heli emulate-rig --quanser-card` \
                 plays one for the stand-in library); nothing moved",
                config.source
            ),
            exit_code: EXIT_RIG_FAULT,
        }),
    }
}

/// The simulated rig of `[plant]` and `[sim]`, for `purpose` (whatever `[rig] backend` says:
/// `heli sim` always flies this one).
pub fn sim_rig(preflight: &Preflight, purpose: Purpose) -> SimRig {
    let config = &preflight.config;
    let start = match purpose {
        Purpose::Flight => preflight.scenario.start,
        Purpose::Bringup => Some(heli_scenario::StartPose::Rest),
    };
    sim_rig_of(
        preflight,
        purpose,
        preflight.gains.plant,
        settings::sim_settings(config, start),
    )
}

/// [`sim_rig`] with another true plant and other settings than the config's (`heli sim
/// --family`'s drawn rigs: the flight is still designed from the config's plant).
pub fn sim_rig_of(
    preflight: &Preflight,
    purpose: Purpose,
    plant: heli_model::Plant,
    sim: heli_hal_sim::SimSettings,
) -> SimRig {
    let config = &preflight.config;
    let rig = SimRig::new(plant, sim);
    if purpose == Purpose::Bringup || config.file.imu.use_in_estimator {
        rig.with_imu(settings::sim_imu_settings(config))
    } else {
        rig
    }
}

/// Whether a simulated rig starts in the air (at the equilibrium).
pub fn starts_in_flight(rig: &SimRig) -> bool {
    rig.settings().start == Start::Hover
}

/// Whether `heli sim` of `preflight` starts in the air: [`starts_in_flight`] of the rig
/// [`sim_rig`] would build, without building it.
pub fn sim_starts_in_flight(preflight: &Preflight) -> bool {
    settings::sim_settings(&preflight.config, preflight.scenario.start).start == Start::Hover
}

/// Which processes hold `device` open, where the OS tells (Linux: `/proc/PID/fd`), as
/// "; held open by PID 123 (name)" for a message, or "" when none is found.
pub fn holders(device: &str) -> String {
    let Ok(target) = std::fs::canonicalize(device) else {
        return String::new();
    };
    let mut found = Vec::new();
    let me = std::process::id();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == me {
            continue;
        }
        let holds = std::fs::read_dir(entry.path().join("fd"))
            .into_iter()
            .flatten()
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|t| t == target));
        if holds {
            let name = std::fs::read_to_string(entry.path().join("comm")).unwrap_or_default();
            found.push(format!("PID {pid} ({})", name.trim()));
        }
    }
    if found.is_empty() {
        String::new()
    } else {
        format!("; held open by {}", found.join(", "))
    }
}
