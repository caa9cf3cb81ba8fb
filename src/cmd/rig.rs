//! Opening the rig a config names: the simulated one, or the serial I/O board (a real one, or
//! `heli emulate-rig` on a pseudo-terminal).

use std::time::{Duration, Instant};

use heli_config::Config;
use heli_hal::{HalError, LinkStats, MotorCommand, Rig, RigSample};
use heli_hal_imu::{ImuPort, ImuSettings, ImuStats};
use heli_hal_serial::{SerialRig, SerialSettings};
use serialport::TTYPort;

use crate::{EXIT_RIG_FAULT, Failure};

/// The real rig: the I/O board on its serial port, and the lab's IMU on its own when `[imu]
/// device` names one. The IMU is polled (non-blocking) in every read; an IMU that goes away
/// is dropped (the estimator falls back to the encoders) rather than ending the flight.
#[derive(Debug)]
pub struct BoardRig {
    board: SerialRig<TTYPort>,
    imu: Option<ImuPort<TTYPort>>,
    origin: Instant,
    imu_lost: Option<HalError>,
}

impl BoardRig {
    /// The IMU's counters, if there is one.
    pub fn imu_stats(&self) -> Option<ImuStats> {
        self.imu.as_ref().map(ImuPort::stats)
    }

    /// Why the IMU was dropped, if it was.
    pub fn imu_lost(&self) -> Option<HalError> {
        self.imu_lost
    }
}

impl Rig for BoardRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        let mut sample = self.board.read()?;
        if let Some(imu) = self.imu.as_mut() {
            let now_ns = u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX);
            match imu.poll(now_ns) {
                Ok(s) => sample.imu = s,
                Err(e) => {
                    self.imu_lost = Some(e);
                    self.imu = None;
                }
            }
        }
        Ok(sample)
    }

    fn write_motors(&mut self, cmd: MotorCommand) -> Result<(), HalError> {
        self.board.write_motors(cmd)
    }

    fn stop_motors(&mut self) -> Result<(), HalError> {
        self.board.stop_motors()
    }

    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        self.board.set_armed(armed)
    }

    fn link_stats(&self) -> Option<LinkStats> {
        self.board.link_stats()
    }
}

/// The host-side link settings from `[rig]`.
pub fn serial_settings(config: &Config) -> SerialSettings {
    let r = &config.file.rig;
    SerialSettings {
        stale_after_ticks: r.stale_after_ticks,
        watchdog_ms: r.watchdog_ms,
        handshake_timeout: Duration::from_millis(u64::from(r.handshake_timeout_ms)),
        sample_period_us: r.sample_period_us,
        error_window_frames: r.error_window_frames,
        ..SerialSettings::default()
    }
}

/// The device to open: `--port` over `[rig] device`.
pub fn device<'a>(config: &'a Config, port: Option<&'a str>) -> &'a str {
    port.unwrap_or(&config.file.rig.device)
}

/// Opens the I/O board and waits for its first sample. While the device is missing or does
/// not answer (the rig is disarmed: nothing moves), it retries every 200 ms for up to
/// `[rig] connect_timeout_s`, saying once what it waits for.
///
/// # Errors
/// Exit 3 (a rig fault) when the board did not answer in time, naming the device and why.
pub fn connect_serial(config: &Config, port: Option<&str>) -> Result<BoardRig, Failure> {
    let path = device(config, port);
    let baud = config.file.rig.baud;
    let settings = serial_settings(config);
    let deadline = Instant::now() + Duration::from_secs_f64(config.file.rig.connect_timeout_s);
    let mut said = false;
    loop {
        let attempt = SerialRig::open(path, baud, settings).and_then(|mut rig| {
            rig.wait_for_sample(settings.handshake_timeout)?;
            Ok(rig)
        });
        match attempt {
            Ok(board) => {
                let firmware = board.firmware();
                let end = firmware
                    .iter()
                    .position(|&b| b == 0)
                    .unwrap_or(firmware.len());
                tracing::info!(
                    device = path,
                    baud,
                    firmware = %String::from_utf8_lossy(&firmware[..end]),
                    "I/O board connected"
                );
                let imu = match &config.file.imu.device {
                    Some(device) => Some(
                        ImuPort::open(
                            device,
                            config.file.imu.baud,
                            ImuSettings {
                                request_hz: config.file.imu.request_hz,
                                ..ImuSettings::default()
                            },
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
                return Ok(BoardRig {
                    board,
                    imu,
                    origin: Instant::now(),
                    imu_lost: None,
                });
            }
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
                        "{path}: the I/O board did not answer: {e} (check the cable and \
                         [rig] device/baud in {}; `heli emulate-rig --pty` plays a board)",
                        config.source
                    ),
                    exit_code: EXIT_RIG_FAULT,
                });
            }
        }
    }
}
