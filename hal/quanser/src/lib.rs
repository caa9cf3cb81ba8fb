//! Quanser Q8-USB backend of the HAL: the lab's DAQ card (encoders in, the two motor voltages
//! out to the amplifier) through Quanser's HIL library, `libhil.so`, loaded at run time so
//! that the program builds and runs everywhere, with or without the Quanser SDK.
//!
//! [`QuanserRig::open`] starts the card as the lab's model does: card-specific options, the
//! analog output ranges, 0 V on the motors, the watchdog's expiration state 0 V on the motor
//! channels, quadrature 4X and counts 0 on the encoders, then the watchdog. Every tick is one
//! combined read-encoders-write-voltages call (`hil_read_write`; read then write where the
//! library lacks it) and a watchdog reload: [`Rig::write_motors`] writes this tick's voltages
//! and reads the encoders for the next tick's [`Rig::read`] (a sample then a period old less
//! the tick's compute time; one older than a period and a half, after a stall, is read again). With `clock = card` the card's
//! encoder task samples at the loop rate and paces the loop ([`Rig::paces_loop`]).
//!
//! Every exit path (drop, a panic's unwinding) writes 0 V, stops the watchdog and closes the
//! card. `unsafe` is confined to the `ffi` module; nothing on the tick path allocates.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use heli_hal::{EncoderCounts, ErrorKind, HalError, MotorVolts, Rig, RigSample};

mod ffi;

pub use ffi::{Card, HilLibrary, HilResult, LIBRARY_NAMES, LoadError, SDK_LIB_DIR};

/// What clocks the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CardClock {
    /// The daemon's own clock; immediate reads and writes.
    #[default]
    Host,
    /// The card's hardware clock: an encoder reader task at the loop rate.
    Card,
}

/// How to open and drive the card. The lab's values (card `q8_usb` "0", options
/// `update_rate=normal`, watchdog 0.1 s, channels 0-2 and 0-1) are `[quanser]`'s defaults in
/// `heli-config`, their one place.
#[derive(Debug, Clone, PartialEq)]
pub struct QuanserSettings {
    /// The library's path; `None` searches [`LIBRARY_NAMES`] (loader path, then
    /// [`SDK_LIB_DIR`]).
    pub library: Option<PathBuf>,
    /// `hil_open`'s card type, e.g. `"q8_usb"`.
    pub card_type: String,
    /// `hil_open`'s card identifier, e.g. `"0"`.
    pub card_identifier: String,
    /// Card-specific options, e.g. `"update_rate=normal"` (empty: none set).
    pub card_options: String,
    /// The card's watchdog timeout, s.
    pub watchdog_s: f64,
    /// What clocks the loop.
    pub clock: CardClock,
    /// The loop's rate, Hz (the encoder task's rate with [`CardClock::Card`]).
    pub rate_hz: f64,
    /// Encoder channels of travel, pitch, elevation.
    pub encoder_channels: [u32; 3],
    /// Analog output channels of the front and back motors.
    pub analog_channels: [u32; 2],
    /// The analog outputs' range, V.
    pub analog_range_v: [f64; 2],
    /// Samples the encoder task buffers.
    pub task_buffer_samples: u32,
}

/// Why the card could not be started: the message says what is missing and what to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OpenError {
    /// The library or one of its functions is missing.
    Load(LoadError),
    /// A start-up call failed: which, the Quanser error code and its text where known.
    Card {
        /// The step, e.g. `"hil_open(q8_usb, 0)"`.
        step: String,
        /// The negative error code.
        code: i32,
        /// The library's text for it, if it has the message function.
        text: Option<String>,
    },
}

impl std::fmt::Display for OpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OpenError::Load(e) => e.fmt(f),
            OpenError::Card { step, code, text } => {
                write!(f, "{step} failed with Quanser error {code}")?;
                if let Some(t) = text {
                    write!(f, " ({t})")?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for OpenError {}

/// Probes for the library the settings name (or the SDK's default names) without opening a
/// card: `heli check-config` says whether this machine can fly the config.
///
/// # Errors
/// As [`HilLibrary::load`].
pub fn probe_library(library: Option<&Path>) -> Result<String, LoadError> {
    HilLibrary::load(library).map(|l| l.path().to_owned())
}

/// Length of the buffer the card's error text is kept in.
const ERROR_TEXT_BYTES: usize = 256;

/// The card's last error, kept without allocating.
#[derive(Debug, Clone, Copy)]
struct LastError {
    code: i32,
    text: [u8; ERROR_TEXT_BYTES],
    text_len: usize,
}

/// The lab's rig on a Q8-USB.
#[derive(Debug)]
pub struct QuanserRig {
    card: Card,
    settings: QuanserSettings,
    /// Counts read with the last write (or the last task sample), for the next read, and
    /// when they were read.
    prefetched: Option<([i32; 3], Instant)>,
    /// A prefetched sample older than this is read again (the loop stalled since): a period
    /// and a half.
    max_prefetch_age: Duration,
    /// An error the last write or wait met while getting the next sample.
    pending: Option<HalError>,
    last_error: Option<LastError>,
    paced: bool,
    /// The encoder task was restarted when the loop began (card clock): what it buffered
    /// between the open and the loop's first wait is not read as if it were fresh.
    task_restarted: bool,
    /// Stopped and zeroed already (the watchdog is off).
    shut: bool,
}

const READ_FAILED: HalError = HalError::new(
    ErrorKind::LinkLost,
    "Q8-USB: reading the encoders failed (the card's text is in the log's end line)",
);
const WRITE_FAILED: HalError = HalError::new(
    ErrorKind::LinkLost,
    "Q8-USB: writing the motor voltages failed (the card's text is in the log's end line)",
);
const WATCHDOG_EXPIRED: HalError = HalError::new(
    ErrorKind::WatchdogTripped,
    "Q8-USB: the card's watchdog had expired (the motors were at 0 V)",
);
const RELOAD_FAILED: HalError = HalError::new(
    ErrorKind::LinkLost,
    "Q8-USB: reloading the card's watchdog failed",
);
const TASK_FAILED: HalError = HalError::new(
    ErrorKind::LinkLost,
    "Q8-USB: reading the card's encoder task failed (a loop too far behind overflows its buffer)",
);
const NOT_FINITE: HalError = HalError::new(
    ErrorKind::OutOfRange,
    "motor command is not finite: motors set to 0 V",
);

impl QuanserRig {
    /// Loads the library, opens the card and starts it as the lab's model does (see the crate
    /// docs). Nothing moves: the motors are written 0 V before the watchdog starts.
    ///
    /// # Errors
    /// [`OpenError::Load`] for a missing library or function, [`OpenError::Card`] for a
    /// start-up call that failed (the card is closed again).
    pub fn open(settings: QuanserSettings) -> Result<Self, OpenError> {
        let lib = HilLibrary::load(settings.library.as_deref()).map_err(OpenError::Load)?;
        if settings.clock == CardClock::Card
            && let Some(symbol) = lib.missing_task_function()
        {
            return Err(OpenError::Load(LoadError::MissingSymbol {
                library: lib.path().to_owned(),
                symbol,
            }));
        }
        let fail = |lib: &HilLibrary, step: String, code: i32| {
            let mut buf = [0u8; ERROR_TEXT_BYTES];
            OpenError::Card {
                step,
                code,
                text: lib.error_message(code, &mut buf).map(str::to_owned),
            }
        };
        let mut card =
            Card::open(&lib, &settings.card_type, &settings.card_identifier).map_err(|code| {
                fail(
                    &lib,
                    format!(
                        "hil_open(\"{}\", \"{}\")",
                        settings.card_type, settings.card_identifier
                    ),
                    code,
                )
            })?;
        let enc = settings.encoder_channels;
        let ao = settings.analog_channels;
        let [lo, hi] = settings.analog_range_v;
        macro_rules! step {
            ($name:expr, $call:expr) => {
                if let Err(code) = $call {
                    return Err(fail(&lib, $name.to_owned(), code));
                }
            };
        }
        if !settings.card_options.is_empty() {
            step!(
                format!(
                    "hil_set_card_specific_options(\"{}\")",
                    settings.card_options
                ),
                card.set_card_specific_options(&settings.card_options)
            );
        }
        // A watchdog left expired by a daemon that was killed blocks the outputs: clear it
        // (the motors are at 0 V then, and stay so until the first write below).
        if card.watchdog_is_expired() == Ok(1) {
            step!("hil_watchdog_clear", card.watchdog_clear());
        }
        step!(
            "hil_set_analog_output_ranges",
            card.set_analog_output_ranges(&ao, lo, hi)
        );
        step!(
            "hil_write_analog (0 V)",
            card.write_analog(&ao, &[0.0, 0.0])
        );
        step!(
            "hil_watchdog_set_analog_expiration_state (0 V)",
            card.watchdog_set_analog_expiration_state(&ao, &[0.0, 0.0])
        );
        step!(
            "hil_set_encoder_quadrature_mode (4X)",
            card.set_encoder_quadrature_4x(&enc)
        );
        step!(
            "hil_set_encoder_counts (0)",
            card.set_encoder_counts(&enc, &[0, 0, 0])
        );
        if settings.clock == CardClock::Card
            && let Err(e) =
                card.start_encoder_task(&enc, settings.task_buffer_samples, settings.rate_hz)
        {
            return Err(fail(
                &lib,
                format!(
                    "starting the encoder task at {} Hz on the card's clock",
                    settings.rate_hz
                ),
                e.unwrap_or(-1),
            ));
        }
        step!(
            format!("hil_watchdog_start({} s)", settings.watchdog_s),
            card.watchdog_start(settings.watchdog_s)
        );
        let paced = settings.clock == CardClock::Card;
        let max_prefetch_age = Duration::from_secs_f64(1.5 / settings.rate_hz.max(1.0));
        Ok(Self {
            card,
            settings,
            prefetched: None,
            max_prefetch_age,
            pending: None,
            last_error: None,
            paced,
            task_restarted: false,
            shut: false,
        })
    }

    /// The library's path.
    pub fn library_path(&self) -> &str {
        self.card.library().path()
    }

    /// Whether the library has the combined `hil_read_write` (else each tick reads, then
    /// writes).
    pub fn has_read_write(&self) -> bool {
        self.card.library().has_read_write()
    }

    /// The settings the card was opened with.
    pub fn settings(&self) -> &QuanserSettings {
        &self.settings
    }

    /// The card's last error: its code and the library's text for it (where the library has
    /// the message function).
    pub fn last_error(&self) -> Option<(i32, Option<&str>)> {
        self.last_error.as_ref().map(|e| {
            let text = std::str::from_utf8(&e.text[..e.text_len])
                .ok()
                .filter(|t| !t.is_empty());
            (e.code, text)
        })
    }

    /// Keeps `code` and its text, without allocating.
    fn remember(&mut self, code: i32) {
        let mut e = LastError {
            code,
            text: [0; ERROR_TEXT_BYTES],
            text_len: 0,
        };
        e.text_len = self
            .card
            .library()
            .error_message(code, &mut e.text)
            .map_or(0, str::len);
        self.last_error = Some(e);
    }

    fn counts_of(raw: [i32; 3]) -> RigSample {
        RigSample {
            counts: EncoderCounts {
                travel: raw[0],
                pitch: raw[1],
                elevation: raw[2],
            },
            imu: None,
            board_elapsed_us: None,
        }
    }

    /// Writes `cmd`, reading the encoders for the next read in the same call, and reloads the
    /// watchdog.
    fn write_and_prefetch(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        let volts = [cmd.front, cmd.back];
        let mut counts = [0i32; 3];
        let enc = self.settings.encoder_channels;
        let ao = self.settings.analog_channels;
        let r = if self.paced {
            self.card.write_analog(&ao, &volts)
        } else {
            self.card.read_write(&enc, &mut counts, &ao, &volts)
        };
        if let Err(code) = r {
            self.remember(code);
            self.prefetched = None;
            // An expired watchdog blocks the outputs: say so rather than "write failed".
            return Err(if self.card.watchdog_is_expired() == Ok(1) {
                WATCHDOG_EXPIRED
            } else {
                WRITE_FAILED
            });
        }
        if !self.paced {
            self.prefetched = Some((counts, Instant::now()));
        }
        match self.card.watchdog_reload() {
            Ok(0) => Err(WATCHDOG_EXPIRED),
            Ok(_) => Ok(()),
            Err(code) => {
                self.remember(code);
                Err(RELOAD_FAILED)
            }
        }
    }

    /// 0 V, the encoder task and the watchdog stopped; idempotent.
    fn shut_down(&mut self) -> Result<(), HalError> {
        let ao = self.settings.analog_channels;
        let r = self.card.write_analog(&ao, &[0.0, 0.0]);
        if !self.shut {
            self.card.stop_task();
            let _ = self.card.watchdog_stop();
            self.shut = true;
        }
        r.map(|_| ()).map_err(|code| {
            self.remember(code);
            WRITE_FAILED
        })
    }
}

impl Rig for QuanserRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        // The sample the last write read, unless the loop stalled since (a card-clocked
        // sample is the one the loop woke on, whatever its age).
        if let Some((raw, at)) = self.prefetched.take()
            && (self.paced || at.elapsed() <= self.max_prefetch_age)
        {
            return Ok(Self::counts_of(raw));
        }
        let mut counts = [0i32; 3];
        let r = if self.paced {
            self.card.read_task_sample(&mut counts)
        } else {
            let enc = self.settings.encoder_channels;
            self.card.read_encoder(&enc, &mut counts)
        };
        match r {
            // A loop that only reads (bring-up's encoder steps) is alive too: feed the
            // watchdog (the motors stay where the last write put them, 0 V before any).
            Ok(_) if self.card.watchdog_reload().is_err() => Err(RELOAD_FAILED),
            Ok(_) => Ok(Self::counts_of(counts)),
            Err(code) => {
                self.remember(code);
                Err(if self.paced { TASK_FAILED } else { READ_FAILED })
            }
        }
    }

    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        if !cmd.is_finite() {
            let _ = self.write_and_prefetch(MotorVolts::ZERO);
            return Err(NOT_FINITE);
        }
        let [lo, hi] = self.settings.analog_range_v;
        let clamped = MotorVolts::new(cmd.front.clamp(lo, hi), cmd.back.clamp(lo, hi));
        self.write_and_prefetch(clamped)
    }

    fn stop_motors(&mut self) -> Result<(), HalError> {
        let ao = self.settings.analog_channels;
        match self.card.write_analog(&ao, &[0.0, 0.0]) {
            Ok(_) => {
                // Keep the watchdog fed while the loop still runs (disarmed, landing).
                let _ = self.card.watchdog_reload();
                Ok(())
            }
            Err(code) => {
                self.remember(code);
                Err(WRITE_FAILED)
            }
        }
    }

    fn paces_loop(&self) -> bool {
        self.paced
    }

    fn write_error_detail(&self, out: &mut dyn std::fmt::Write) -> std::fmt::Result {
        match self.last_error() {
            Some((code, Some(text))) => write!(out, "Quanser error {code}: {text}"),
            Some((code, None)) => write!(out, "Quanser error {code}"),
            None => Ok(()),
        }
    }

    fn wait_for_sample(&mut self) {
        if !self.paced || self.pending.is_some() {
            return;
        }
        if !self.task_restarted {
            // The loop begins: the samples the task took since the open (while the daemon
            // started its threads and its log) are stale; start it again, empty.
            self.task_restarted = true;
            let enc = self.settings.encoder_channels;
            let (buffer, rate) = (self.settings.task_buffer_samples, self.settings.rate_hz);
            if let Err(code) = self.card.start_encoder_task(&enc, buffer, rate) {
                self.remember(code.unwrap_or(-1));
                self.pending = Some(TASK_FAILED);
                return;
            }
        }
        let mut counts = [0i32; 3];
        match self.card.read_task_sample(&mut counts) {
            Ok(_) => self.prefetched = Some((counts, Instant::now())),
            Err(code) => {
                self.remember(code);
                self.pending = Some(TASK_FAILED);
            }
        }
    }
}

impl Drop for QuanserRig {
    /// Every way out: 0 V, the watchdog stopped, the card closed (by [`Card`]'s drop).
    fn drop(&mut self) {
        let _ = self.shut_down();
    }
}
