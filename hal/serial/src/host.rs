//! The host side: [`SerialRig`].

use std::fmt;
use std::time::{Duration, Instant};

use heli_hal::{EncoderCounts, ErrorKind, HalError, LinkStats, MotorVolts, Rig, RigSample};
use heli_protocol::{
    DecodeError, DefaultFrameDecoder, FIRMWARE_ID_LEN, FaultCode, MAX_FRAME_LEN, Message,
    PROTOCOL_VERSION, Sample, SetMotors, StatusFlags, encode,
};

use crate::{Link, is_no_data};

/// Size of the fixed receive buffer; [`SerialSettings::max_read_bytes`] is clamped to it.
const RX_BUF_LEN: usize = 1024;

/// Host-side settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SerialSettings {
    /// [`Rig::read`] fails with [`ErrorKind::Stale`] once this many consecutive reads brought
    /// no new `Sample` (0 counts as 1). Default 20.
    pub stale_after_ticks: u32,
    /// Board watchdog timeout sent in `Configure`, ms (0 means the board default, 50 ms).
    /// Default 50.
    pub watchdog_ms: u16,
    /// Most bytes drained from the link per [`Rig::read`] (clamped to 1..=1024). Default 1024.
    pub max_read_bytes: usize,
    /// How long the constructor waits for `HelloAck`. Default 500 ms.
    pub handshake_timeout: Duration,
    /// The board's sample period, µs, used to infer lost samples from `board_time_us` (the
    /// protocol has no sample counter: `Sample.seq` echoes the last `SetMotors`). 0 turns
    /// gap detection off. Default 1000.
    pub sample_period_us: u32,
    /// Frames the bad-frame rate ([`heli_hal::LinkStats::error_rate`]: CRC and framing errors
    /// against intact samples; lost samples are counted apart) is averaged over (an
    /// exponential average with this time constant, in frames; 0 counts as 1). Default 500.
    pub error_window_frames: u32,
}

impl Default for SerialSettings {
    fn default() -> Self {
        Self {
            stale_after_ticks: 20,
            watchdog_ms: 50,
            max_read_bytes: RX_BUF_LEN,
            handshake_timeout: Duration::from_millis(500),
            sample_period_us: 1000,
            error_window_frames: 500,
        }
    }
}

/// Link statistics, see [`SerialRig::stats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct SerialStats {
    /// Frames rejected for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames rejected for anything else (COBS, length, version, unknown type, overflow) and
    /// intact frames the host does not expect (host -> board types).
    pub frame_errors: u64,
    /// Samples inferred lost from gaps in `board_time_us` (see
    /// [`SerialSettings::sample_period_us`]).
    pub sequence_gaps: u64,
    /// `Sample` frames received.
    pub samples: u64,
    /// `Fault` frames received.
    pub faults: u64,
    /// Successful [`SerialRig::reconnect`]s.
    pub reconnects: u64,
}

/// What the received frames told us so far.
#[derive(Debug, Default)]
struct RxState {
    stats: SerialStats,
    /// Exponential average of bad frames and unexplained gaps (1) and good samples (0).
    error_rate: f64,
    /// Bad frames since the last intact sample (each may have been a sample).
    bad_since_sample: u64,
    newest: Option<Sample>,
    fresh: bool,
    last_fault: Option<FaultCode>,
    hello_ack: Option<(u8, [u8; FIRMWARE_ID_LEN])>,
}

impl RxState {
    /// Counts `n` frame outcomes (`bad` or good) into the error rate, `alpha = 1 / window`.
    fn outcome(&mut self, bad: bool, n: u64, alpha: f64) {
        let x = if bad { 1.0 } else { 0.0 };
        // n identical outcomes at once: (1 - alpha)^n of the old rate remains.
        let keep = (1.0 - alpha).powi(i32::try_from(n.min(1 << 20)).unwrap_or(i32::MAX));
        self.error_rate = x + (self.error_rate - x) * keep;
    }

    fn on_frame(&mut self, frame: Result<Message, DecodeError>, period_us: u32, alpha: f64) {
        match frame {
            Ok(Message::Sample(s)) => {
                if let Some(prev) = self.newest
                    && period_us > 0
                {
                    let dt = u64::from(s.board_time_us.wrapping_sub(prev.board_time_us));
                    // A huge forward step is a backward one (reordering or a board reset).
                    if dt <= u64::from(u32::MAX / 2) {
                        let p = u64::from(period_us);
                        let periods = (dt + p / 2) / p;
                        let lost = periods.saturating_sub(1);
                        self.stats.sequence_gaps += lost;
                        // A gap the bad frames since the last sample do not explain is a
                        // line that loses frames: one bad outcome per gap (not per sample,
                        // so that one long stall of the board, which `Stale` catches, does
                        // not read as a noisy line).
                        if lost > self.bad_since_sample {
                            self.outcome(true, 1, alpha);
                        }
                    }
                }
                self.bad_since_sample = 0;
                self.outcome(false, 1, alpha);
                self.stats.samples += 1;
                self.newest = Some(s);
                self.fresh = true;
            }
            Ok(Message::Fault { code }) => {
                self.stats.faults += 1;
                self.last_fault = Some(code);
            }
            Ok(Message::HelloAck {
                protocol_version,
                firmware,
            }) => self.hello_ack = Some((protocol_version, firmware)),
            Ok(_) => {
                self.stats.frame_errors += 1;
                self.bad_since_sample += 1;
                self.outcome(true, 1, alpha);
            }
            Err(DecodeError::Crc) => {
                self.stats.crc_errors += 1;
                self.bad_since_sample += 1;
                self.outcome(true, 1, alpha);
            }
            Err(_) => {
                self.stats.frame_errors += 1;
                self.bad_since_sample += 1;
                self.outcome(true, 1, alpha);
            }
        }
    }
}

/// The rig behind the I/O board, over a serial [`Link`].
///
/// - Construction ([`SerialRig::new`], [`SerialRig::open`]) sends `Hello` and `Configure` and
///   waits up to [`SerialSettings::handshake_timeout`] for `HelloAck`; the board stays
///   disarmed until [`SerialRig::arm`].
/// - [`Rig::read`] drains the available bytes (up to [`SerialSettings::max_read_bytes`])
///   through the frame decoder and returns the newest sample's counts. Before the first
///   sample, and after [`SerialSettings::stale_after_ticks`] consecutive reads without a new
///   one, it fails with [`ErrorKind::Stale`].
/// - End of stream, an I/O error or a failed write (broken pipe, hang-up) is
///   [`ErrorKind::LinkLost`], and stays so: every later call fails the same way.
/// - [`Rig::write_motors`] sends one `SetMotors` with the next sequence number.
///
/// Every frame is sent with a leading `0x00`, so the board resynchronises after a frame cut
/// short by a write that would block. No allocation after construction.
pub struct SerialRig<L: Link> {
    link: L,
    settings: SerialSettings,
    decoder: DefaultFrameDecoder,
    rx_buf: [u8; RX_BUF_LEN],
    rx: RxState,
    tx_seq: u16,
    reads_without_sample: u32,
    lost: bool,
    armed: bool,
    /// `tx_seq` when the host armed: samples echoing a later `seq` show the board's state
    /// after this arming (older ones may still be in the pipe).
    armed_at_seq: u16,
    /// Board time of the sample the last successful read returned.
    returned_board_us: Option<u32>,
    firmware: [u8; FIRMWARE_ID_LEN],
}

impl<L: Link> fmt::Debug for SerialRig<L> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SerialRig")
            .field("settings", &self.settings)
            .field("stats", &self.rx.stats)
            .field("newest", &self.rx.newest)
            .field("tx_seq", &self.tx_seq)
            .field("lost", &self.lost)
            .field("armed", &self.armed)
            .finish_non_exhaustive()
    }
}

#[cfg(unix)]
impl SerialRig<serialport::TTYPort> {
    /// Opens the serial port at `path` (8N1, `baud`, zero read timeout: a read with no data
    /// returns at once) and performs the handshake as [`SerialRig::new`].
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] if the device does not exist, [`ErrorKind::Io`] if it cannot be
    /// opened or configured, else as [`SerialRig::new`].
    pub fn open(path: &str, baud: u32, settings: SerialSettings) -> Result<Self, HalError> {
        let port = crate::open_port(
            path,
            baud,
            "serial device not found",
            "cannot open the serial port",
        )?;
        Self::new(port, settings)
    }
}

impl<L: Link> SerialRig<L> {
    /// Takes over `link`: sends `Hello` and `Configure { watchdog_ms }`, then reads until the
    /// board's `HelloAck`, sleeping 1 ms whenever no data is available.
    ///
    /// # Errors
    /// [`ErrorKind::Protocol`] if the board speaks another protocol version (or answers the
    /// `Hello` with `Fault { VersionMismatch }`), [`ErrorKind::Timeout`] if no `HelloAck` came
    /// within the handshake timeout, [`ErrorKind::LinkLost`] if the link fails.
    pub fn new(link: L, settings: SerialSettings) -> Result<Self, HalError> {
        let mut rig = Self {
            link,
            settings,
            decoder: DefaultFrameDecoder::new(),
            rx_buf: [0; RX_BUF_LEN],
            rx: RxState::default(),
            tx_seq: 0,
            reads_without_sample: 0,
            lost: false,
            armed: false,
            armed_at_seq: 0,
            returned_board_us: None,
            firmware: [0; FIRMWARE_ID_LEN],
        };
        rig.handshake()?;
        Ok(rig)
    }

    /// Replaces a lost (or any) link with `link` and repeats the handshake, keeping the
    /// counters. Refused while armed: a link lost in flight is a fault, never papered over.
    ///
    /// # Errors
    /// [`ErrorKind::Other`] while armed; else as [`SerialRig::new`] (the rig stays lost).
    pub fn reconnect(&mut self, link: L) -> Result<(), HalError> {
        if self.armed {
            return Err(HalError::new(
                ErrorKind::Other,
                "refusing to reconnect while armed",
            ));
        }
        self.link = link;
        self.lost = false;
        self.decoder = DefaultFrameDecoder::new();
        let stats = self.rx.stats;
        self.rx = RxState {
            stats,
            ..RxState::default()
        };
        self.reads_without_sample = 0;
        match self.handshake() {
            Ok(()) => {
                self.rx.stats.reconnects += 1;
                Ok(())
            }
            Err(e) => {
                self.lost = true;
                Err(e)
            }
        }
    }

    /// Waits until the first `Sample` has arrived (a loop that starts before it would see a
    /// stale rig), sleeping 1 ms between polls.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if none came within `timeout`, [`ErrorKind::LinkLost`] if the
    /// link failed.
    pub fn wait_for_sample(&mut self, timeout: Duration) -> Result<(), HalError> {
        let deadline = Instant::now() + timeout;
        while self.rx.newest.is_none() {
            if self.poll_link()? == 0 {
                if Instant::now() >= deadline {
                    return Err(HalError::new(
                        ErrorKind::Timeout,
                        "the board sends no samples",
                    ));
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Ok(())
    }

    /// Whether the board was armed by this host ([`Rig::set_armed`]).
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    fn handshake(&mut self) -> Result<(), HalError> {
        let rig = self;
        let settings = rig.settings;
        let before = rig.rx.stats;
        rig.send(&Message::Hello {
            protocol_version: PROTOCOL_VERSION,
        })?;
        rig.send(&Message::Configure {
            watchdog_ms: settings.watchdog_ms,
        })?;
        let deadline = Instant::now() + settings.handshake_timeout;
        loop {
            let n = rig.poll_link()?;
            if let Some((version, firmware)) = rig.rx.hello_ack.take() {
                if version != PROTOCOL_VERSION {
                    return Err(HalError::new(
                        ErrorKind::Protocol,
                        "board speaks another protocol version",
                    ));
                }
                rig.firmware = firmware;
                break;
            }
            if rig.rx.last_fault == Some(FaultCode::VersionMismatch) {
                return Err(HalError::new(
                    ErrorKind::Protocol,
                    "board refused the protocol version",
                ));
            }
            if Instant::now() >= deadline {
                return Err(HalError::new(
                    ErrorKind::Timeout,
                    "no HelloAck from the board",
                ));
            }
            if n == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        // What the line held before the board answered is a backlog from before this host
        // (a board streams whether anyone listens): its gaps and garbage are not this link's
        // errors, and its newest sample is old. Count from the HelloAck on.
        rig.rx.stats = SerialStats {
            samples: rig.rx.stats.samples,
            faults: rig.rx.stats.faults,
            ..before
        };
        rig.rx.error_rate = 0.0;
        rig.rx.newest = None;
        rig.rx.fresh = false;
        rig.returned_board_us = None;
        Ok(())
    }

    /// Sends `Arm`: the board applies `SetMotors` from now on (motors 0 until the first one)
    /// and its watchdog starts.
    ///
    /// # Errors
    /// As for [`Rig::write_motors`].
    pub fn arm(&mut self) -> Result<(), HalError> {
        self.send(&Message::Arm)?;
        self.armed = true;
        self.armed_at_seq = self.tx_seq;
        Ok(())
    }

    /// Sends `Disarm`: motors 0, `SetMotors` ignored until the next [`SerialRig::arm`].
    ///
    /// # Errors
    /// As for [`Rig::write_motors`].
    pub fn disarm(&mut self) -> Result<(), HalError> {
        // Disarmed as far as the host is concerned even if the frame did not get out: the
        // board's watchdog stops the motors without commands.
        self.armed = false;
        self.send(&Message::Disarm)
    }

    /// Link statistics so far.
    pub fn stats(&self) -> SerialStats {
        self.rx.stats
    }

    /// The newest `Sample` received (with its echoed `seq`, board time and status).
    pub fn last_sample(&self) -> Option<Sample> {
        self.rx.newest
    }

    /// The status bits of the newest sample.
    pub fn last_status(&self) -> Option<StatusFlags> {
        self.rx.newest.map(|s| s.status)
    }

    /// The code of the newest `Fault` frame received.
    pub fn last_fault(&self) -> Option<FaultCode> {
        self.rx.last_fault
    }

    /// The board's firmware id from its `HelloAck` (ASCII, NUL padded).
    pub fn firmware(&self) -> [u8; FIRMWARE_ID_LEN] {
        self.firmware
    }

    /// `seq` of the last `SetMotors` sent (0 before the first).
    pub fn last_seq_sent(&self) -> u16 {
        self.tx_seq
    }

    /// Whether the link has been lost (every call now fails with [`ErrorKind::LinkLost`]).
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// The settings.
    pub fn settings(&self) -> &SerialSettings {
        &self.settings
    }

    /// The link, e.g. to change port settings.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    fn lose(&mut self, detail: &'static str) -> HalError {
        self.lost = true;
        HalError::new(ErrorKind::LinkLost, detail)
    }

    /// Reads what is available (at most `max_read_bytes`) and decodes it. Returns the bytes read.
    fn poll_link(&mut self) -> Result<usize, HalError> {
        if self.lost {
            return Err(HalError::new(ErrorKind::LinkLost, "link was lost"));
        }
        let budget = self.settings.max_read_bytes.clamp(1, RX_BUF_LEN);
        let period = self.settings.sample_period_us;
        let alpha = 1.0 / f64::from(self.settings.error_window_frames.max(1));
        let mut total = 0;
        while total < budget {
            let want = budget - total;
            match self.link.read(&mut self.rx_buf[..want]) {
                Ok(0) => return Err(self.lose("link closed (end of stream)")),
                Ok(n) => {
                    for &b in &self.rx_buf[..n] {
                        if let Some(frame) = self.decoder.push(b) {
                            self.rx.on_frame(frame, period, alpha);
                        }
                    }
                    total += n;
                }
                Err(e) if is_no_data(e.kind()) => break,
                Err(_) => return Err(self.lose("serial read failed")),
            }
        }
        Ok(total)
    }

    fn send(&mut self, msg: &Message) -> Result<(), HalError> {
        if self.lost {
            return Err(HalError::new(ErrorKind::LinkLost, "link was lost"));
        }
        let mut frame = [0u8; MAX_FRAME_LEN + 1];
        let n = encode(msg, &mut frame[1..])
            .map_err(|_| HalError::new(ErrorKind::Protocol, "frame does not fit its buffer"))?;
        match self.link.write_all(&frame[..=n]) {
            Ok(()) => Ok(()),
            Err(e) if is_no_data(e.kind()) => Err(HalError::new(
                ErrorKind::Timeout,
                "serial write would block; frame not (fully) sent",
            )),
            Err(_) => Err(self.lose("serial write failed (broken pipe or hang-up)")),
        }
    }
}

impl<L: Link> Rig for SerialRig<L> {
    /// The newest sample's encoder counts (`imu` is `None`: the IMU is a separate port), with
    /// the board time since the sample the previous read returned (0: no new sample).
    ///
    /// # Errors
    /// [`ErrorKind::Stale`] before the first sample and after `stale_after_ticks` reads
    /// without a new one; [`ErrorKind::LinkLost`] on end of stream or an I/O error.
    fn read(&mut self) -> Result<RigSample, HalError> {
        self.poll_link()?;
        if std::mem::take(&mut self.rx.fresh) {
            self.reads_without_sample = 0;
        } else {
            self.reads_without_sample = self.reads_without_sample.saturating_add(1);
        }
        let Some(s) = self.rx.newest else {
            return Err(HalError::new(ErrorKind::Stale, "no sample received yet"));
        };
        if self.reads_without_sample >= self.settings.stale_after_ticks.max(1) {
            return Err(HalError::new(
                ErrorKind::Stale,
                "no new sample for stale_after_ticks reads",
            ));
        }
        let since_arming = s.seq.wrapping_sub(self.armed_at_seq);
        if self.armed && (1..=u16::MAX / 2).contains(&since_arming) {
            if s.status.contains(StatusFlags::WATCHDOG_TRIPPED) {
                return Err(HalError::new(
                    ErrorKind::WatchdogTripped,
                    "the board's watchdog cut the motors",
                ));
            }
            if s.status.contains(StatusFlags::FAULT) {
                return Err(HalError::new(
                    ErrorKind::DeviceFault,
                    "the board reports a fault and cut the motors",
                ));
            }
        }
        if s.status.contains(StatusFlags::ENCODER_ERROR) {
            return Err(HalError::new(
                ErrorKind::EncoderFault,
                "the board reports an encoder error",
            ));
        }
        let board_elapsed_us = self
            .returned_board_us
            .map(|prev| s.board_time_us.wrapping_sub(prev));
        self.returned_board_us = Some(s.board_time_us);
        Ok(RigSample {
            counts: EncoderCounts {
                travel: s.travel,
                pitch: s.pitch,
                elevation: s.elevation,
            },
            imu: None,
            board_elapsed_us,
        })
    }

    /// Sends one `SetMotors` (volts rounded to mV, saturated at ±32.767 V) with the next `seq`
    /// (wrapping, skipping 0).
    ///
    /// # Errors
    /// [`ErrorKind::OutOfRange`] for a non-finite command (a 0 V command is sent instead),
    /// [`ErrorKind::Timeout`] if the write would block, [`ErrorKind::LinkLost`] if it failed.
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        let finite = cmd.is_finite();
        let cmd = if finite { cmd } else { MotorVolts::ZERO };
        let seq = match self.tx_seq.wrapping_add(1) {
            0 => 1,
            s => s,
        };
        self.send(&Message::SetMotors(SetMotors::from_volts(
            seq, cmd.front, cmd.back,
        )))?;
        self.tx_seq = seq;
        if finite {
            Ok(())
        } else {
            Err(HalError::new(
                ErrorKind::OutOfRange,
                "motor command is not finite; 0 V sent",
            ))
        }
    }

    /// Sends a 0 V `SetMotors` and then `Disarm` (the board holds 0 V until the next `Arm`).
    ///
    /// # Errors
    /// The first failure of the two writes.
    fn stop_motors(&mut self) -> Result<(), HalError> {
        let zero = self.write_motors(MotorVolts::ZERO);
        let disarm = self.disarm();
        zero.and(disarm)
    }

    /// `Arm` or `Disarm`.
    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        if armed { self.arm() } else { self.disarm() }
    }

    /// The counters, and the exponential average of bad frames (CRC and framing errors)
    /// against intact samples over [`SerialSettings::error_window_frames`]. Lost samples are
    /// counted apart: a late board is `Stale`, not a noisy line.
    fn link_stats(&self) -> Option<LinkStats> {
        let s = self.rx.stats;
        Some(LinkStats {
            samples: s.samples,
            crc_errors: s.crc_errors,
            frame_errors: s.frame_errors,
            lost_samples: s.sequence_gaps,
            reconnects: s.reconnects,
            error_rate: self.rx.error_rate,
        })
    }
}
