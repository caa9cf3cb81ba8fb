//! Telemetry records and the CBOR flight-log format.
//!
//! # Format version 3
//! Version 3 is version 2's framing and header with wider tick records: the 37 columns of
//! version 2 are followed by what the step was told and what the rig said ([`TickInputs`]:
//! periods, the overrun streak, stop requests, the joystick, the board's sample time, the
//! IMU sample, rig errors, the line's error rate), so that `heli replay` can feed a flight
//! back through the engine. Versions 2 and 1 are still read (their records without inputs).
//!
//! # Format version 2
//! A log is a sequence of frames. Every frame is a 40-byte frame header, then its payload:
//!
//! | bytes  | field                                                                         |
//! |--------|-------------------------------------------------------------------------------|
//! | 0..8   | sync marker [`SYNC`]: `48 4c 4f 47 b1 0c e5 9a` (`HLOG`, then bytes no CBOR text holds) |
//! | 8      | kind: `H` (0x48) the header, `B` (0x42) a block of entries                     |
//! | 9      | ticks in the block (0 for the header)                                          |
//! | 10     | events in the block (0 for the header); ticks + events is 1..=[`BLOCK_ENTRIES`] (64) |
//! | 11     | reserved, 0                                                                    |
//! | 12..16 | payload length, bytes, u32 little-endian, at most [`MAX_PAYLOAD`] (1 MiB)      |
//! | 16..24 | ticks in all the blocks before this one, u64 LE (0 for the header)             |
//! | 24..32 | events in all the blocks before this one, u64 LE (0 for the header)            |
//! | 32..36 | CRC-32 of the payload, u32 LE                                                  |
//! | 36..40 | CRC-32 of bytes 0..36 of this frame header, u32 LE                             |
//!
//! CRC-32 is ISO-HDLC (zlib's and PNG's: reflected polynomial 0xedb88320, init and final xor
//! 0xffffffff). The frame header has its own CRC so that a length is trusted only once it
//! checks out.
//!
//! 1. The first frame is the header (`H`): its payload is one CBOR map (RFC 8949):
//!    `format = "heli-log"`, `version` (3; 2 in version 2), `program`, `source` (`"sim"` or `"run"`),
//!    `loop_rate_hz`, `estimator`, `realtime` (the daemon's), `columns` (the names of a tick
//!    record's fields, in order), `config` (the whole configuration used, every default
//!    filled in) and, from version 3, `flight` (what the run was asked besides the config:
//!    the scenario, the duration, whether it started in the air; see [`FlightInfo`]). [`LogWriter::new`] writes and flushes it before anything else.
//! 2. Then blocks (`B`), each the CBOR items of up to 64 entries in the order they were
//!    written: per control period a tick record (a CBOR array of numbers in `columns` order)
//!    and, interleaved, events (CBOR maps with `event`, `tick`, `time_s`, `detail`, `value`:
//!    state transitions, faults, dropped-record markers, scenario phases, the end of the run).
//!    A block closes after 64 entries and on [`LogWriter::flush`] and [`LogWriter::finish`].
//!
//! Reading ([`LogReader`], [`read_log`]): a damaged header (any check failing) is an error
//! that says so. Where no frame header that checks out starts where one should (a damaged
//! sync marker, length or any other field), the reader scans forward for the next [`SYNC`]
//! whose frame header checks out (a candidate that fails is skipped too); a block whose frame
//! header checks out but whose payload fails its CRC is skipped by its length; and the reader
//! goes on. Each skipped region
//! is reported ([`Damage`]: offset, bytes, the last good tick before and the first after,
//! and the records lost by the next good block's counts), so one damaged byte costs the one
//! block it is in. A file that ends inside its last block reads as [`Log::truncated`], every
//! complete block kept.
//!
//! # Version 1
//! The same CBOR header map, tick records and events one after the other with no framing or
//! checksum. It is still read, as before (no damage detection; a file cut off mid-record is
//! accepted and said so).
//!
//! In both, floats are written in the shortest CBOR width that holds them exactly, so values
//! round-trip bit for bit (NaN stays NaN). Nothing time-of-day or machine dependent is
//! written by the simulator, so one config and seed give a byte-identical file.

#![deny(unsafe_code)]

use std::io::{self, Write};
use std::path::Path;

use ciborium_ll::{Encoder, Header};
use serde::Serialize;

/// The `format` field of every header.
pub const FORMAT: &str = "heli-log";
/// The format version this crate writes (it reads this one and version 1).
pub const VERSION: u32 = 3;

/// Room for one block of the largest ticks, and for the next tick record past it.
const BLOCK_BYTES: usize = FRAME_LEN + (BLOCK_ENTRIES - 1) * encode::TICK_MAX + encode::TICK_ROOM;

/// Bits of [`TickRecord::flags`].
pub mod flags {
    /// A motor command was clipped by the saturation.
    pub const SATURATED: u32 = 1 << 0;
    /// The controller produced a non-finite value; the motors got 0 V.
    pub const NON_FINITE: u32 = 1 << 1;
    /// The rig read or write failed this tick.
    pub const HAL_ERROR: u32 = 1 << 2;
    /// The integrators were held (anti-windup) this tick.
    pub const INTEGRATORS_HELD: u32 = 1 << 3;
    /// The elevation reference came from the elevation-angle loop.
    pub const ELEVATION_HOLD: u32 = 1 << 4;
    /// The deadline of this tick was missed (real-time runs).
    pub const DEADLINE_MISSED: u32 = 1 << 5;
}

/// Bits of [`TickInputs::flags`].
pub mod input_flags {
    /// The log could not be written (the step was told so).
    pub const LOG_FAILED: u32 = 1 << 0;
    /// A joystick was in use (its silence and sample follow).
    pub const JOYSTICK: u32 = 1 << 1;
    /// The joystick had given a sample (`joystick_x`, `joystick_y`, `joystick_buttons`).
    pub const JOYSTICK_SAMPLE: u32 = 1 << 2;
    /// The rig's sample carried an IMU reading.
    pub const IMU: u32 = 1 << 3;
    /// That IMU reading was new since the previous read.
    pub const IMU_FRESH: u32 = 1 << 4;
    /// The rig stamped its sample with its own clock (`board_elapsed_us`).
    pub const BOARD_TIME: u32 = 1 << 5;
}

/// What one supervised step was told and what the rig said to it: with the configuration,
/// everything that decides the step's outputs. Recorded from format version 3, fed back by
/// `heli replay`. Floats are kept as they were (the IMU's `f32`s widen exactly).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickInputs {
    /// Loop periods since the previous step (1 on schedule).
    pub periods: u32,
    /// Missed periods in a row, as the step was told.
    pub overrun_streak: u32,
    /// Stop requests (signals) so far.
    pub stop_requests: u32,
    /// [`input_flags`] bits.
    pub flags: u32,
    /// The joystick's shaped axes `[x, y]`, dimensionless (with [`input_flags::JOYSTICK_SAMPLE`]).
    pub joystick_xy: [f64; 2],
    /// The joystick's logical buttons.
    pub joystick_buttons: u32,
    /// Time since the joystick's sample (or since the start), s.
    pub joystick_silence_s: f64,
    /// The rig's own time since its previous sample, µs (with [`input_flags::BOARD_TIME`]).
    pub board_elapsed_us: u32,
    /// The IMU's accelerometer, m/s^2 (with [`input_flags::IMU`]).
    pub imu_accel_m_per_s2: [f32; 3],
    /// The IMU's gyroscope, rad/s.
    pub imu_gyro_rad_per_s: [f32; 3],
    /// The rig's read error, by its kind's code (0: the read succeeded).
    pub read_error: u8,
    /// The rig's motor-write error, by its kind's code (0: none, or not written).
    pub write_error: u8,
    /// The line's bad-frame rate the supervisor was given, 0..1 (0 for a rig without a line).
    pub link_error_rate: f64,
}

/// One control period, fixed-size and `Copy` so that it can cross a lock-free ring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Tick number from 0.
    pub tick: u64,
    /// Loop time at the tick's deadline, s.
    pub time_s: f64,
    /// Raw encoder counts `[travel, pitch, elevation]`.
    pub counts: [i32; 3],
    /// Measured angles `[p, e, lambda]` after conversion and offsets, rad.
    pub measured: [f64; 3],
    /// Estimated state `[p, p_dot, e, e_dot, lambda, lambda_dot]`, rad and rad/s.
    pub estimate: [f64; 6],
    /// True state where known (the simulated rig), NaN otherwise.
    pub truth: [f64; 6],
    /// References `[p_c (rad), e_dot_c (rad/s), e_c (rad, NaN if none), lambda_dot_c (rad/s)]`.
    pub reference: [f64; 4],
    /// Integrator states `[gamma, zeta]` (LQR-I) or `[elevation PID integral, 0]`.
    pub integrators: [f64; 2],
    /// Controller output `V_s`, V (before saturation).
    pub v_s: f64,
    /// Controller output `V_d`, V (before saturation).
    pub v_d: f64,
    /// Front motor command after saturation, V.
    pub v_f: f64,
    /// Back motor command after saturation, V.
    pub v_b: f64,
    /// [`flags`] bits.
    pub flags: u32,
    /// Supervisor state code (the runtime's; `heli sim` flies throughout).
    pub state: u8,
    /// `[wake-up latency, read, estimate, control, write]`, ns; 0 in lockstep simulation. In
    /// the daemon the read runs from the wake-up (for the simulated rig, its physics step
    /// included).
    pub timing_ns: [u32; 5],
    /// What the step was told and what the rig said (version 3; zeros in older logs).
    pub inputs: TickInputs,
}

impl Default for TickRecord {
    #[inline]
    fn default() -> Self {
        Self {
            tick: 0,
            time_s: 0.0,
            counts: [0; 3],
            measured: [0.0; 3],
            estimate: [0.0; 6],
            truth: [f64::NAN; 6],
            reference: [0.0, 0.0, f64::NAN, 0.0],
            integrators: [0.0; 2],
            v_s: 0.0,
            v_d: 0.0,
            v_f: 0.0,
            v_b: 0.0,
            flags: 0,
            state: 0,
            timing_ns: [0; 5],
            inputs: TickInputs::default(),
        }
    }
}

/// Names of a tick record's fields, in the order they are written.
pub const COLUMNS: [&str; 59] = [
    "tick",
    "time_s",
    "counts_travel",
    "counts_pitch",
    "counts_elevation",
    "p",
    "e",
    "lambda",
    "est_p",
    "est_p_dot",
    "est_e",
    "est_e_dot",
    "est_lambda",
    "est_lambda_dot",
    "true_p",
    "true_p_dot",
    "true_e",
    "true_e_dot",
    "true_lambda",
    "true_lambda_dot",
    "ref_p",
    "ref_e_dot",
    "ref_e",
    "ref_lambda_dot",
    "gamma",
    "zeta",
    "v_s",
    "v_d",
    "v_f",
    "v_b",
    "flags",
    "state",
    "wake_latency_ns",
    "read_ns",
    "estimate_ns",
    "control_ns",
    "write_ns",
    // Version 3: what the step was told and what the rig said (TickInputs).
    "periods",
    "overrun_streak",
    "stop_requests",
    "input_flags",
    "joystick_x",
    "joystick_y",
    "joystick_buttons",
    "joystick_silence_s",
    "board_elapsed_us",
    "imu_accel_x",
    "imu_accel_y",
    "imu_accel_z",
    "imu_gyro_x",
    "imu_gyro_y",
    "imu_gyro_z",
    "read_error",
    "write_error",
    "link_error_rate",
    // Reserved so the record keeps its width as fields are added; written as 0.
    "reserved_0",
    "reserved_1",
    "reserved_2",
    "reserved_3",
];

/// Version 2's columns: the first 37 of version 3's, then 7 reserved zeros.
pub const COLUMNS_V2: [&str; 44] = {
    let reserved = [
        "reserved_0",
        "reserved_1",
        "reserved_2",
        "reserved_3",
        "reserved_4",
        "reserved_5",
        "reserved_6",
    ];
    let mut columns = [""; 44];
    let mut i = 0;
    while i < 44 {
        columns[i] = if i < fields::DATA_COLUMNS_V2 {
            COLUMNS[i]
        } else {
            reserved[i - fields::DATA_COLUMNS_V2]
        };
        i += 1;
    }
    columns
};

/// What an event records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// A supervisor state change; `detail` names the new state, `value` its code.
    Transition,
    /// A fault was detected; `detail` names it.
    Fault,
    /// Records were dropped because the ring was full; `value` is how many.
    Dropout,
    /// A scenario entered a phase; `detail` names it.
    Phase,
    /// The run ended; `detail` is the reason, `value` the longest stall of the loop, s.
    End,
}

impl EventKind {
    /// The name written in the log.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Transition => "transition",
            EventKind::Fault => "fault",
            EventKind::Dropout => "dropout",
            EventKind::Phase => "phase",
            EventKind::End => "end",
        }
    }
}

/// An event as written: fixed-size and `Copy` like a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// The tick it happened at.
    pub tick: u64,
    /// Loop time, s.
    pub time_s: f64,
    /// What happened.
    pub kind: EventKind,
    /// A static description (state name, fault name, reason).
    pub detail: &'static str,
    /// A number that goes with it (state code, dropped count), or 0.
    pub value: f64,
}

/// Anything that goes into the log after the header.
// Entries cross the real-time loop's lock-free ring by value: boxing the large variant would
// allocate on the tick path, which is what the fixed size is there to avoid.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Entry {
    /// A control period.
    Tick(TickRecord),
    /// An event.
    Event(Event),
}

/// Facts about the run that go in the header.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// `"sim"` (lockstep) or `"run"` (the real-time daemon).
    pub source: &'static str,
    /// Program name and version, e.g. `heli 0.1.0`.
    pub program: String,
    /// Control loop rate, Hz.
    pub loop_rate_hz: f64,
    /// The estimator that flies, by its one name (`derivative`, `luenberger`, `kalman`,
    /// `kalman-imu`).
    pub estimator: Option<String>,
    /// The daemon's real-time setup (`realtime: ok` or `realtime: degraded (...)`); `None`
    /// for lockstep simulation.
    pub realtime: Option<String>,
    /// What the run was asked besides the configuration (for `heli replay`).
    pub flight: Option<FlightInfo>,
}

/// What a run was asked besides its configuration, in the header (format version 3): with
/// the configuration and the records' inputs, a replay rebuilds the same flight.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct FlightInfo {
    /// The scenario's name (a built-in's, or the file it was read from).
    pub scenario_name: String,
    /// The scenario flown, as scenario-file TOML (a file need not be at hand to replay).
    pub scenario_toml: String,
    /// The run's length when bounded (it lands to be on the table then), s.
    pub duration_s: Option<f64>,
    /// The supervisor started in flight (a simulated rig at the equilibrium), not disarmed.
    pub in_flight: bool,
}

/// Writes a log. Entries are gathered into a block in memory and each block is written to
/// the underlying writer with one `write_all` when it closes: after [`BLOCK_ENTRIES`]
/// entries, on [`LogWriter::flush`] and on [`LogWriter::finish`]. The header is written and
/// flushed by [`LogWriter::new`]. A dropped writer writes its open block best-effort.
///
/// The block buffer is kept and reused, so writing allocates nothing in steady state. Tick
/// records are encoded straight into it.
#[derive(Debug)]
pub struct LogWriter<W: Write> {
    /// `None` only once [`LogWriter::finish`] has taken it.
    out: Option<W>,
    /// The blocks closed and not yet written (`start` bytes; none unless batched), then the
    /// open block: [`FRAME_LEN`] bytes for its frame header, then its entries, up to `len`;
    /// past them at least [`encode::TICK_ROOM`] bytes of room for the next tick record
    /// (initialised, so that a record is encoded in place).
    block: Vec<u8>,
    /// Where the open block's frame starts in `block`.
    start: usize,
    /// Bytes of `block` in use.
    len: usize,
    /// Closed blocks are written once they add up to this many bytes (0: each as it closes).
    batch_bytes: usize,
    /// One event's encoding, before it goes into the block.
    scratch: Vec<u8>,
    /// Ticks and events in the open block.
    ticks: u8,
    events: u8,
    /// Ticks and events in the blocks before it (written or not).
    ticks_before: u64,
    events_before: u64,
}

#[derive(Serialize)]
struct HeaderOut<'a, C: Serialize> {
    format: &'static str,
    version: u32,
    program: &'a str,
    source: &'a str,
    loop_rate_hz: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    estimator: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    realtime: Option<&'a str>,
    columns: &'a [&'a str],
    config: &'a C,
    #[serde(skip_serializing_if = "Option::is_none")]
    flight: Option<&'a FlightInfo>,
}

impl LogWriter<std::fs::File> {
    /// Creates (or truncates) a log file and writes its header.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create<C: Serialize>(path: &Path, info: &RunInfo, config: &C) -> io::Result<Self> {
        Self::new(std::fs::File::create(path)?, info, config)
    }
}

impl<W: Write> LogWriter<W> {
    /// Starts a log on any writer: writes its header frame and flushes it, so a writer that
    /// cannot take it (a full disk) fails here, before any flight.
    ///
    /// # Errors
    /// Writing or flushing fails, or the config cannot be encoded (or is larger than
    /// [`MAX_PAYLOAD`]).
    pub fn new<C: Serialize>(mut writer: W, info: &RunInfo, config: &C) -> io::Result<Self> {
        let header = HeaderOut {
            format: FORMAT,
            version: VERSION,
            program: &info.program,
            source: info.source,
            loop_rate_hz: info.loop_rate_hz,
            estimator: info.estimator.as_deref(),
            realtime: info.realtime.as_deref(),
            columns: &COLUMNS,
            config,
            flight: info.flight.as_ref(),
        };
        let mut bytes = vec![0u8; FRAME_LEN];
        ciborium::into_writer(&header, &mut bytes).map_err(|e| io::Error::other(e.to_string()))?;
        let len = bytes.len() - FRAME_LEN;
        if len > MAX_PAYLOAD {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "the log header is {len} bytes, more than the format allows ({MAX_PAYLOAD})"
                ),
            ));
        }
        let frame = block::Frame {
            kind: block::KIND_HEADER,
            ticks: 0,
            events: 0,
            len: len as u32,
            ticks_before: 0,
            events_before: 0,
            payload_crc: block::CRC32.checksum(&bytes[FRAME_LEN..]),
        };
        bytes[..FRAME_LEN].copy_from_slice(&frame.encode());
        writer.write_all(&bytes)?;
        writer.flush()?;
        Ok(Self {
            out: Some(writer),
            block: vec![0; BLOCK_BYTES],
            start: 0,
            len: FRAME_LEN,
            batch_bytes: 0,
            scratch: Vec::with_capacity(256),
            ticks: 0,
            events: 0,
            ticks_before: 0,
            events_before: 0,
        })
    }

    /// Holds closed blocks until they add up to `bytes` and writes them in one `write_all`
    /// (a run that is not real time, whose log is read when it ends: `heli sim`). The bytes
    /// are the same; [`LogWriter::flush`], [`LogWriter::finish`] and the drop write what is
    /// held. Unbatched (the default) every block is written as it closes, so that a crash loses
    /// at most the open block.
    #[must_use]
    pub fn batched(mut self, bytes: usize) -> Self {
        self.batch_bytes = bytes;
        let room = bytes + BLOCK_BYTES;
        if self.block.len() < room {
            // A new zeroed allocation, not `resize`: a large one comes from the system already
            // zero (a megabyte's `memset` was a million instructions at every `heli sim --log`).
            let mut grown = vec![0; room];
            grown[..self.len].copy_from_slice(&self.block[..self.len]);
            self.block = grown;
        }
        self
    }

    /// Appends one entry.
    ///
    /// # Errors
    /// Writing fails.
    pub fn write(&mut self, entry: &Entry) -> io::Result<()> {
        match entry {
            Entry::Tick(t) => self.write_tick(t),
            Entry::Event(e) => self.write_event(e),
        }
    }

    /// Appends a tick record.
    ///
    /// # Errors
    /// Writing a block fails.
    pub fn write_tick(&mut self, t: &TickRecord) -> io::Result<()> {
        let at = self.len;
        // Only after events larger than ticks can the room run short.
        if self.block.len() < at + encode::TICK_ROOM {
            self.block.resize(at + encode::TICK_ROOM, 0);
        }
        let room = (&mut self.block[at..at + encode::TICK_ROOM])
            .try_into()
            .expect("the room is TICK_ROOM bytes");
        let n = encode::tick(room, t);
        if at - (self.start + FRAME_LEN) + n > MAX_PAYLOAD {
            // The block closes without it, and it moves to the start of the next (past the
            // next block's frame: where the batch starts again, or after the closed block).
            self.close_block()?;
            let to = self.len;
            if self.block.len() < to + encode::TICK_ROOM {
                self.block.resize(to + encode::TICK_ROOM, 0);
            }
            self.block.copy_within(at..at + n, to);
        }
        self.len += n;
        self.ticks += 1;
        self.close_if_full()
    }

    /// Appends an event.
    ///
    /// # Errors
    /// Writing a block fails, or the event alone is larger than a block may be.
    pub fn write_event(&mut self, ev: &Event) -> io::Result<()> {
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        let encoded = encode_event(&mut scratch, ev);
        let r = encoded.and_then(|()| self.push_event(&scratch));
        self.scratch = scratch;
        r
    }

    /// Adds one encoded entry to the open block, closing it first if it would grow past
    /// [`MAX_PAYLOAD`] and after it when it holds [`BLOCK_ENTRIES`].
    fn push_event(&mut self, bytes: &[u8]) -> io::Result<()> {
        if bytes.len() > MAX_PAYLOAD {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("a log entry of {} bytes does not fit a block", bytes.len()),
            ));
        }
        if self.len - (self.start + FRAME_LEN) + bytes.len() > MAX_PAYLOAD {
            self.close_block()?;
        }
        let at = self.len;
        self.len += bytes.len();
        // Room for the next tick record past it.
        if self.block.len() < self.len + encode::TICK_ROOM {
            self.block.resize(self.len + encode::TICK_ROOM, 0);
        }
        self.block[at..self.len].copy_from_slice(bytes);
        self.events += 1;
        self.close_if_full()
    }

    /// Closes the block when it holds [`BLOCK_ENTRIES`].
    fn close_if_full(&mut self) -> io::Result<()> {
        if usize::from(self.ticks) + usize::from(self.events) >= BLOCK_ENTRIES {
            self.close_block()?;
        }
        Ok(())
    }

    /// Frames the open block and writes it in one `write_all` (batched: with the blocks
    /// held, once they add up to the batch); nothing if it is empty. The block is emptied and
    /// counted as written even if writing fails (the reader sees the entries missing by the
    /// next block's counts).
    fn close_block(&mut self) -> io::Result<()> {
        if self.ticks == 0 && self.events == 0 {
            return Ok(());
        }
        let start = self.start;
        let payload = &self.block[start + FRAME_LEN..self.len];
        let frame = block::Frame {
            kind: block::KIND_BLOCK,
            ticks: self.ticks,
            events: self.events,
            // At most MAX_PAYLOAD (push keeps it so).
            len: payload.len() as u32,
            ticks_before: self.ticks_before,
            events_before: self.events_before,
            payload_crc: block::CRC32.checksum(payload),
        };
        self.block[start..start + FRAME_LEN].copy_from_slice(&frame.encode());
        self.ticks_before += u64::from(self.ticks);
        self.events_before += u64::from(self.events);
        self.ticks = 0;
        self.events = 0;
        let end = self.len;
        if end < self.batch_bytes {
            // Held: the next block opens after it.
            self.start = end;
            self.len = end + FRAME_LEN;
            return Ok(());
        }
        self.start = 0;
        self.len = FRAME_LEN;
        match self.out.as_mut() {
            Some(out) => out.write_all(&self.block[..end]),
            None => Ok(()),
        }
    }

    /// Writes the closed blocks held (the open one is empty: after [`Self::close_block`]) in
    /// one `write_all`; the next block opens at the start. They are gone even if writing
    /// fails.
    fn write_held(&mut self) -> io::Result<()> {
        let end = self.start;
        self.start = 0;
        self.len = FRAME_LEN;
        match self.out.as_mut() {
            Some(out) if end > 0 => out.write_all(&self.block[..end]),
            _ => Ok(()),
        }
    }

    /// Closes the open block and flushes everything written so far to the underlying
    /// writer.
    ///
    /// # Errors
    /// Writing the block or the flush fails.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_block()?;
        self.write_held()?;
        match self.out.as_mut() {
            Some(out) => out.flush(),
            None => Ok(()),
        }
    }

    /// Closes the open block, flushes and returns the underlying writer.
    ///
    /// # Errors
    /// Writing the block or the flush fails.
    pub fn finish(mut self) -> io::Result<W> {
        self.close_block()?;
        self.write_held()?;
        let mut out = self
            .out
            .take()
            .ok_or_else(|| io::Error::other("the log was already finished"))?;
        out.flush()?;
        Ok(out)
    }
}

impl<W: Write> Drop for LogWriter<W> {
    /// Best-effort: the open block and a flush, errors ignored ([`LogWriter::finish`] reports
    /// them).
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = self.flush();
        }
    }
}

/// An event's CBOR map, as version 1 wrote it.
fn encode_event(out: &mut Vec<u8>, ev: &Event) -> io::Result<()> {
    let e = &mut Encoder::from(out);
    e.push(Header::Map(Some(5)))?;
    e.text("event", None)?;
    e.text(ev.kind.name(), None)?;
    e.text("tick", None)?;
    e.push(Header::Positive(ev.tick))?;
    e.text("time_s", None)?;
    e.push(Header::Float(ev.time_s))?;
    e.text("detail", None)?;
    e.text(ev.detail, None)?;
    e.text("value", None)?;
    e.push(Header::Float(ev.value))?;
    Ok(())
}

#[cfg(test)]
mod old_encoder {
    //! The tick encoder at commit 506ada2, before [`encode`] (each float narrowed to a single
    //! by a conversion, then tried as a half on the single's bits), kept as a reference.

    use super::*;

    /// A tick record's CBOR bytes: at most 9 bytes per item, the array's header and
    /// `COLUMNS.len()` items.
    pub(super) struct TickBuf {
        bytes: [u8; encode::TICK_MAX],
        len: usize,
    }

    impl TickBuf {
        pub(super) fn new() -> Self {
            Self {
                bytes: [0; encode::TICK_MAX],
                len: 0,
            }
        }

        pub(super) fn bytes(&self) -> &[u8] {
            &self.bytes[..self.len]
        }

        /// The record as a CBOR array in [`COLUMNS`] order: the layout of
        /// [`TickRecord::fields`], written field by field (no array of fields in between; the
        /// tests check the two agree byte for byte).
        pub(super) fn record(&mut self, t: &TickRecord) {
            self.header(4, COLUMNS.len() as u64);
            self.uint(t.tick);
            self.float(t.time_s);
            for c in t.counts {
                self.int(i64::from(c));
            }
            self.floats(&t.measured);
            self.floats(&t.estimate);
            self.floats(&t.truth);
            self.floats(&t.reference);
            self.floats(&t.integrators);
            self.floats(&[t.v_s, t.v_d, t.v_f, t.v_b]);
            self.uint(u64::from(t.flags));
            self.uint(u64::from(t.state));
            for ns in t.timing_ns {
                self.uint(u64::from(ns));
            }
            let n = &t.inputs;
            self.uint(u64::from(n.periods));
            self.uint(u64::from(n.overrun_streak));
            self.uint(u64::from(n.stop_requests));
            self.uint(u64::from(n.flags));
            self.floats(&n.joystick_xy);
            self.uint(u64::from(n.joystick_buttons));
            self.float(n.joystick_silence_s);
            self.uint(u64::from(n.board_elapsed_us));
            for v in n.imu_accel_m_per_s2.iter().chain(&n.imu_gyro_rad_per_s) {
                self.float(f64::from(*v));
            }
            self.uint(u64::from(n.read_error));
            self.uint(u64::from(n.write_error));
            self.float(n.link_error_rate);
            // The reserved columns: integer 0, one byte each.
            for _ in fields::DATA_COLUMNS..COLUMNS.len() {
                self.put1(0);
            }
        }

        fn put1(&mut self, b: u8) {
            self.bytes[self.len] = b;
            self.len += 1;
        }

        fn put(&mut self, b: &[u8]) {
            self.bytes[self.len..self.len + b.len()].copy_from_slice(b);
            self.len += b.len();
        }

        /// A major type with its argument, in the shortest form (RFC 8949 section 3).
        fn header(&mut self, major: u8, v: u64) {
            let m = major << 5;
            if v < 24 {
                self.put1(m | v as u8);
            } else if let Ok(v) = u8::try_from(v) {
                self.put(&[m | 24, v]);
            } else if let Ok(v) = u16::try_from(v) {
                let [a, b] = v.to_be_bytes();
                self.put(&[m | 25, a, b]);
            } else if let Ok(v) = u32::try_from(v) {
                let [a, b, c, d] = v.to_be_bytes();
                self.put(&[m | 26, a, b, c, d]);
            } else {
                self.put1(m | 27);
                self.put(&v.to_be_bytes());
            }
        }

        fn uint(&mut self, v: u64) {
            self.header(0, v);
        }

        fn int(&mut self, v: i64) {
            if v >= 0 {
                self.header(0, v as u64);
            } else {
                // -1 - v, without overflow for i64::MIN.
                self.header(1, !(v as u64));
            }
        }

        fn floats(&mut self, v: &[f64]) {
            for &x in v {
                self.float(x);
            }
        }

        /// The shortest of half, single and double precision that holds `v` bit for bit (as
        /// ciborium writes floats), so the reader gets back exactly what was written. Decided on
        /// the bits alone: a value that is not exactly a single is not exactly a half either, and
        /// a single is a half when its exponent is in the half's range and the mantissa bits the
        /// half lacks are zero.
        pub(super) fn float(&mut self, v: f64) {
            let s = v as f32;
            if f64::from(s).to_bits() != v.to_bits() {
                self.put1(0xfb);
                self.put(&v.to_be_bytes());
            } else if let Some(h) = f16_bits(s) {
                let [a, b] = h.to_be_bytes();
                self.put(&[0xf9, a, b]);
            } else {
                let [a, b, c, d] = s.to_bits().to_be_bytes();
                self.put(&[0xfa, a, b, c, d]);
            }
        }
    }

    /// The half-precision bits of `s` if it is exactly a half (NaN: a quiet one whose payload
    /// fits the half's 10 mantissa bits, as a conversion through `half` gives back bit for bit).
    fn f16_bits(s: f32) -> Option<u16> {
        let bits = s.to_bits();
        let sign = ((bits >> 16) & 0x8000) as u16;
        let exp = ((bits >> 23) & 0xff) as i32;
        let man = bits & 0x007f_ffff;
        match exp {
            // Zero (a single's subnormals are far below the half's smallest, 2^-24).
            0 => (man == 0).then_some(sign),
            // Infinities and NaNs: the top 10 mantissa bits, the quiet bit set.
            0xff => (man & 0x1fff == 0 && (man == 0 || man & 0x0040_0000 != 0))
                .then_some(sign | 0x7c00 | (man >> 13) as u16),
            _ => {
                let e = exp - 127;
                if (-14..=15).contains(&e) {
                    // A normal half: 10 mantissa bits.
                    (man & 0x1fff == 0)
                        .then(|| sign | (((e + 15) as u16) << 10) | (man >> 13) as u16)
                } else if (-24..-14).contains(&e) {
                    // A subnormal half, a multiple of 2^-24: the significand (with its leading
                    // one) shifted right by -1 - e loses no bits.
                    let sig = man | 0x0080_0000;
                    let shift = (-1 - e) as u32;
                    (sig & ((1 << shift) - 1) == 0).then(|| sign | (sig >> shift) as u16)
                } else {
                    None
                }
            }
        }
    }
}

#[cfg(test)]
mod encoder_tests {
    //! The encoder against the one before it (every value through `half`, the record through
    //! [`TickRecord::fields`]), kept here as the reference: the log format does not change.

    use super::*;

    /// The encoder before: the record through `fields()`, every float tried as a half with
    /// `half` first.
    fn reference(t: &TickRecord) -> Vec<u8> {
        fn header(out: &mut Vec<u8>, major: u8, v: u64) {
            let m = major << 5;
            if v < 24 {
                out.push(m | v as u8);
            } else if let Ok(v) = u8::try_from(v) {
                out.extend_from_slice(&[m | 24, v]);
            } else if let Ok(v) = u16::try_from(v) {
                out.push(m | 25);
                out.extend_from_slice(&v.to_be_bytes());
            } else if let Ok(v) = u32::try_from(v) {
                out.push(m | 26);
                out.extend_from_slice(&v.to_be_bytes());
            } else {
                out.push(m | 27);
                out.extend_from_slice(&v.to_be_bytes());
            }
        }
        let mut out = Vec::new();
        header(&mut out, 4, COLUMNS.len() as u64);
        for field in t.fields() {
            match field {
                FieldValue::Int(v) => {
                    if v >= 0 {
                        header(&mut out, 0, u64::try_from(v).unwrap_or(u64::MAX));
                    } else {
                        header(&mut out, 1, u64::try_from(-(v + 1)).unwrap_or(u64::MAX));
                    }
                }
                FieldValue::Float(v) => {
                    let h = half::f16::from_f64(v);
                    if f64::from(h).to_bits() == v.to_bits() {
                        out.push(0xf9);
                        out.extend_from_slice(&h.to_be_bytes());
                        continue;
                    }
                    let s = v as f32;
                    if f64::from(s).to_bits() == v.to_bits() {
                        out.push(0xfa);
                        out.extend_from_slice(&s.to_be_bytes());
                    } else {
                        out.push(0xfb);
                        out.extend_from_slice(&v.to_be_bytes());
                    }
                }
            }
        }
        out
    }

    /// The encoder, into room whose every byte is `fill` before (what lies past a record
    /// must not matter).
    fn encode_over(t: &TickRecord, fill: u8) -> Vec<u8> {
        let mut room = [fill; encode::TICK_ROOM];
        let n = encode::tick(&mut room, t);
        room[..n].to_vec()
    }

    fn encode(t: &TickRecord) -> Vec<u8> {
        let bytes = encode_over(t, 0);
        assert_eq!(bytes, encode_over(t, 0xff));
        bytes
    }

    /// The encoder at 506ada2.
    fn old(t: &TickRecord) -> Vec<u8> {
        let mut buf = old_encoder::TickBuf::new();
        buf.record(t);
        buf.bytes().to_vec()
    }

    /// Floats of every kind the encoder tells apart, and their neighbours.
    fn floats() -> Vec<f64> {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.5,
            0.1,
            1.0 / 3.0,
            65504.0,
            65505.0,
            65520.0,
            -65504.0,
            1e5,
            3.4e38,
            f64::from(f32::MAX),
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            6.103_515_625e-5,           // 2^-14, the smallest normal half
            5.960_464_477_539_063e-8,   // 2^-24, the smallest subnormal half
            2.980_232_238_769_531_5e-8, // 2^-25
            8.940_696_716_308_594e-8,   // 3 * 2^-25
            1.788_139_343_261_718_8e-7, // 3 * 2^-24
            f64::from(f32::MIN_POSITIVE),
            f64::from(f32::from_bits(1)),
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::from_bits(0x7ff8_0000_0000_0001),
            f64::from_bits(0x7ff0_0000_0000_0001),
            f64::from_bits(0x7ff4_0000_0000_0000),
            f64::from_bits(0x7ffc_0000_0000_0000),
            f64::from_bits(0x7ff8_0400_0000_0000),
            f64::from_bits(0x7ff8_0200_0000_0000),
            f64::from_bits(0x7ff8_0000_2000_0000),
            f64::from_bits(0xfff8_0000_1000_0000),
            f64::from(f32::NAN),
            f64::from(f32::from_bits(0x7fc0_2000)),
            f64::from(f32::from_bits(0x7fc0_1000)),
            f64::from(f32::from_bits(0x7f80_2000)),
            f64::from(1.0f32 + f32::EPSILON),
            1.000_976_562_5,  // 1 + 2^-10
            1.000_488_281_25, // 1 + 2^-11
            2048.0,
            2049.0,
            4097.0,
        ];
        // Every half, and each one's neighbours as singles and as doubles.
        for h in 0..=u16::MAX {
            let x = f64::from(half::f16::from_bits(h));
            v.push(x);
            let s = x as f32;
            if s.is_finite() {
                v.push(f64::from(f32::from_bits(s.to_bits().wrapping_add(1))));
                v.push(f64::from(f32::from_bits(s.to_bits().wrapping_sub(1))));
                v.push(f64::from_bits(x.to_bits().wrapping_add(1)));
            }
        }
        // And a spread of doubles from a fixed generator.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            v.push(f64::from_bits(state));
            v.push(f64::from(f32::from_bits(state as u32)));
        }
        v.extend(narrow_candidates(200_000));
        v
    }

    /// Doubles that may be singles or halves (uniform random bits almost never are): a
    /// random sign, an exponent near one of the narrow formats' edges (or anywhere, or the
    /// special ones) and a random mantissa with a random number of trailing zeros.
    fn narrow_candidates(n: usize) -> Vec<f64> {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        (0..n)
            .map(|_| {
                let r = next();
                let exp = match r % 10 {
                    0 => 1023 - 14 + (r >> 8) % 30,  // the half's normals and just past
                    1 => 1023 - 26 + (r >> 8) % 14,  // the half's subnormals
                    2 => 1023 - 151 + (r >> 8) % 28, // the single's subnormals
                    3 => 1023 + 125 + (r >> 8) % 6,  // the single's largest
                    4 => [0, 0x7ff][((r >> 8) & 1) as usize],
                    5 => 1023 - 30 + (r >> 8) % 60,
                    _ => (r >> 8) % 0x800,
                };
                let zeros = next() % 54;
                let man = if zeros == 53 {
                    0
                } else {
                    (next() & ((1 << 52) - 1)) >> zeros << zeros
                };
                f64::from_bits((r & (1 << 63)) | exp << 52 | man)
            })
            .collect()
    }

    #[test]
    fn the_bytes_are_the_reference_encoders() {
        let values = floats();
        let ints = [
            0i64,
            1,
            23,
            24,
            255,
            256,
            65535,
            65536,
            -1,
            -24,
            -25,
            -256,
            -257,
            -65537,
            i64::from(i32::MAX),
            i64::from(i32::MIN),
        ];
        let mut records = 0;
        for (k, chunk) in values.chunks(19).enumerate() {
            let f = |i: usize| chunk[i % chunk.len()];
            let n = |i: usize| ints[(k + i) % ints.len()];
            let t = TickRecord {
                tick: [0, 23, 24, 1 << 20, u64::MAX, u64::from(u32::MAX) + 1][k % 6],
                time_s: f(0),
                counts: [n(0) as i32, n(1) as i32, n(2) as i32],
                measured: [f(1), f(2), f(3)],
                estimate: [f(4), f(5), f(6), f(7), f(8), f(9)],
                truth: [f(10), f(11), f(12), f(13), f(14), f(15)],
                reference: [f(16), f(17), f(18), f(0)],
                integrators: [f(1), f(2)],
                v_s: f(3),
                v_d: f(4),
                v_f: f(5),
                v_b: f(6),
                flags: n(3).unsigned_abs() as u32,
                state: (k % 256) as u8,
                timing_ns: [0, 23, 24, 65536, u32::MAX].map(|x| x.wrapping_add(k as u32)),
                inputs: TickInputs {
                    periods: n(4).unsigned_abs() as u32,
                    overrun_streak: k as u32,
                    stop_requests: n(5).unsigned_abs() as u32,
                    flags: (k as u32) & 0x3f,
                    joystick_xy: [f(7), f(8)],
                    joystick_buttons: n(6).unsigned_abs() as u32,
                    joystick_silence_s: f(9),
                    board_elapsed_us: n(7).unsigned_abs() as u32,
                    imu_accel_m_per_s2: [f(10) as f32, f(11) as f32, f(12) as f32],
                    imu_gyro_rad_per_s: [f(13) as f32, f(14) as f32, f(15) as f32],
                    read_error: k as u8,
                    write_error: (k * 7) as u8,
                    link_error_rate: f(16),
                },
            };
            let bytes = encode(&t);
            assert_eq!(bytes, reference(&t), "record {k}: {t:?}");
            assert_eq!(bytes, old(&t), "record {k}: {t:?}");
            assert!(bytes.len() <= encode::TICK_MAX);
            records += 1;
        }
        assert!(records > 10_000, "{records} records");
        let t = TickRecord::default();
        assert_eq!(encode(&t), reference(&t));
        assert_eq!(encode(&t), old(&t));
    }

    #[test]
    fn the_longest_record_is_tick_max() {
        let t = TickRecord {
            tick: u64::MAX,
            time_s: 0.1,
            counts: [i32::MIN; 3],
            measured: [0.1; 3],
            estimate: [0.1; 6],
            truth: [0.1; 6],
            reference: [0.1; 4],
            integrators: [0.1; 2],
            v_s: 0.1,
            v_d: 0.1,
            v_f: 0.1,
            v_b: 0.1,
            flags: u32::MAX,
            state: u8::MAX,
            timing_ns: [u32::MAX; 5],
            inputs: TickInputs {
                periods: u32::MAX,
                overrun_streak: u32::MAX,
                stop_requests: u32::MAX,
                flags: u32::MAX,
                joystick_xy: [0.1; 2],
                joystick_buttons: u32::MAX,
                joystick_silence_s: 0.1,
                board_elapsed_us: u32::MAX,
                imu_accel_m_per_s2: [0.1; 3],
                imu_gyro_rad_per_s: [0.1; 3],
                read_error: u8::MAX,
                write_error: u8::MAX,
                link_error_rate: 0.1,
            },
        };
        let bytes = encode(&t);
        assert_eq!(bytes, old(&t));
        // 30 doubles, 6 singles, the tick's 9 bytes, 15 integers of 5 and 3 of 2, 4 zeros.
        assert_eq!(bytes.len(), 2 + 30 * 9 + 6 * 5 + 9 + 15 * 5 + 3 * 2 + 4);
        assert!(bytes.len() <= encode::TICK_MAX);
    }

    #[test]
    fn every_float_is_written_in_the_shortest_width_that_holds_it() {
        // The float encoding alone, value by value (a record mixes up where a mismatch is).
        let mut classes = [0usize; 3];
        for v in floats() {
            let ours = encode::float_bytes(v);
            classes[usize::from(ours[0] - 0xf9)] += 1;
            // The encoder at 506ada2.
            let mut buf = old_encoder::TickBuf::new();
            buf.float(v);
            assert_eq!(ours, buf.bytes(), "{v:e} ({:#018x})", v.to_bits());
            // ciborium's (as the events' floats are written).
            let mut theirs = Vec::new();
            ciborium_ll::Encoder::from(&mut theirs)
                .push(Header::Float(v))
                .unwrap();
            assert_eq!(ours, theirs, "{v:e} ({:#018x})", v.to_bits());
            // The rule itself: the shortest width that gives the bits back.
            let h = half::f16::from_f64(v);
            let expected: Vec<u8> = if f64::from(h).to_bits() == v.to_bits() {
                [&[0xf9][..], &h.to_be_bytes()].concat()
            } else if f64::from(v as f32).to_bits() == v.to_bits() {
                [&[0xfa][..], &(v as f32).to_be_bytes()].concat()
            } else {
                [&[0xfb][..], &v.to_be_bytes()].concat()
            };
            assert_eq!(ours, expected, "{v:e} ({:#018x})", v.to_bits());
        }
        // Every width many times over (halves, singles, doubles).
        assert!(classes.iter().all(|&n| n > 50_000), "{classes:?}");
    }
}

pub mod block;
pub mod channels;
mod encode;
mod fields;
pub mod noise;
mod read;
pub mod stats;
pub mod tracking;

pub use block::{BLOCK_ENTRIES, FRAME_LEN, MAX_PAYLOAD, SYNC};
pub use fields::{DATA_COLUMNS, DATA_COLUMNS_V2, FieldValue};
pub use noise::{MotorNoise, motor_noise};
pub use read::{
    Damage, EventRecord, Log, LogError, LogHeader, LogReader, ReadEntry, TickMark, read_log,
    read_log_from,
};
pub use stats::{FlightMetrics, FlightStats, Percentiles, TrackingSummary};
pub use tracking::{StepMetrics, Tracking, TrackingAccumulator, tracking};
