//! The stand-in Q8-USB's wire: the requests the stand-in HIL library (`libhil_standin.so`)
//! sends to the emulated card (`heli emulate-rig --quanser-card PATH`) over a Unix stream
//! socket, the card's replies, and the stand-in's error codes.
//!
//! # Frames
//! Every frame is an 8-byte header and a payload, all little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 0..2 | [`MAGIC`] `b"QW"` |
//! | 2 | [`VERSION`] |
//! | 3 | operation ([`Op`]) |
//! | 4..6 | sequence number (the reply echoes the request's) |
//! | 6..8 | payload length, bytes (at most [`MAX_PAYLOAD`]) |
//!
//! A request's payload is its arguments ([`Request`]); a reply's payload is an `i32` result
//! (a `t_error`: `>= 0` success, negative one of [`codes`]), a `u16` count and that many `i32`
//! encoder counts ([`Reply`]). A peer that sends a wrong magic, version, operation or length
//! is rejected ([`WireError`]) before its payload is read.
//!
//! # Bounds and allocation
//! Channel lists hold at most [`MAX_CHANNELS`], text at most [`MAX_TEXT`] bytes, a reply at
//! most [`MAX_REPLY_COUNTS`] counts, so a frame fits in [`MAX_FRAME`] bytes. Encoding writes
//! into, and decoding reads from, caller-provided buffers: nothing allocates, and decoding
//! returns an error (never panics) on any bytes.

#![deny(unsafe_code)]

use std::io::{self, Read};

pub mod codes;

/// First two bytes of every frame.
pub const MAGIC: [u8; 2] = *b"QW";
/// Version of this wire; a peer with another is rejected.
pub const VERSION: u8 = 1;
/// Header length, bytes.
pub const HEADER_LEN: usize = 8;
/// Most channels in one list (the Q8-USB has 8 of each kind).
pub const MAX_CHANNELS: usize = 16;
/// Most bytes of text (card type, options).
pub const MAX_TEXT: usize = 255;
/// Most encoder counts in one reply (`num_samples x channels` of a task read).
pub const MAX_REPLY_COUNTS: usize = 1024;
/// Largest payload, bytes: the reply with [`MAX_REPLY_COUNTS`] counts.
pub const MAX_PAYLOAD: usize = 4 + 2 + 4 * MAX_REPLY_COUNTS;
/// Largest frame, bytes.
pub const MAX_FRAME: usize = HEADER_LEN + MAX_PAYLOAD;

/// Why bytes are not a valid frame (or a value does not fit one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// The first two bytes are not [`MAGIC`]: not our peer.
    BadMagic,
    /// Another [`VERSION`].
    BadVersion(u8),
    /// An unknown operation byte.
    BadOp(u8),
    /// The payload length is over [`MAX_PAYLOAD`] or does not match the operation.
    BadLength,
    /// Fewer bytes than the header says.
    Truncated,
    /// A list over [`MAX_CHANNELS`] / [`MAX_REPLY_COUNTS`], text over [`MAX_TEXT`], or lists
    /// of different lengths that must match.
    TooLong,
    /// Text that is not UTF-8.
    BadText,
    /// The caller's buffer is too small for the frame.
    BufferTooSmall,
}

impl std::fmt::Display for WireError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WireError::BadMagic => write!(f, "not a stand-in Q8-USB frame (bad magic)"),
            WireError::BadVersion(v) => write!(f, "wire version {v}, expected {VERSION}"),
            WireError::BadOp(o) => write!(f, "unknown operation {o}"),
            WireError::BadLength => write!(f, "bad payload length"),
            WireError::Truncated => write!(f, "truncated frame"),
            WireError::TooLong => write!(f, "list or text over its bound"),
            WireError::BadText => write!(f, "text is not UTF-8"),
            WireError::BufferTooSmall => write!(f, "buffer too small"),
        }
    }
}

impl std::error::Error for WireError {}

/// The operations, one per HIL function the stand-in forwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Op {
    /// `hil_open`.
    Open = 1,
    /// `hil_set_card_specific_options`.
    SetCardSpecificOptions = 2,
    /// `hil_set_analog_output_ranges`.
    SetAnalogOutputRanges = 3,
    /// `hil_set_encoder_quadrature_mode`.
    SetEncoderQuadratureMode = 4,
    /// `hil_set_encoder_counts`.
    SetEncoderCounts = 5,
    /// `hil_read_encoder`.
    ReadEncoder = 6,
    /// `hil_write_analog`.
    WriteAnalog = 7,
    /// `hil_read_write` (encoder inputs and analog outputs).
    ReadWrite = 8,
    /// `hil_watchdog_set_analog_expiration_state`.
    WatchdogSetAnalogExpirationState = 9,
    /// `hil_watchdog_start`.
    WatchdogStart = 10,
    /// `hil_watchdog_reload`.
    WatchdogReload = 11,
    /// `hil_watchdog_is_expired`.
    WatchdogIsExpired = 12,
    /// `hil_watchdog_clear`.
    WatchdogClear = 13,
    /// `hil_watchdog_stop`.
    WatchdogStop = 14,
    /// `hil_task_create_encoder_reader`.
    TaskCreateEncoderReader = 15,
    /// `hil_task_start`.
    TaskStart = 16,
    /// `hil_task_read_encoder`.
    TaskReadEncoder = 17,
    /// `hil_task_stop`.
    TaskStop = 18,
    /// `hil_task_delete`.
    TaskDelete = 19,
    /// `hil_close`.
    Close = 20,
}

impl Op {
    /// Every operation.
    pub const ALL: [Op; 20] = [
        Op::Open,
        Op::SetCardSpecificOptions,
        Op::SetAnalogOutputRanges,
        Op::SetEncoderQuadratureMode,
        Op::SetEncoderCounts,
        Op::ReadEncoder,
        Op::WriteAnalog,
        Op::ReadWrite,
        Op::WatchdogSetAnalogExpirationState,
        Op::WatchdogStart,
        Op::WatchdogReload,
        Op::WatchdogIsExpired,
        Op::WatchdogClear,
        Op::WatchdogStop,
        Op::TaskCreateEncoderReader,
        Op::TaskStart,
        Op::TaskReadEncoder,
        Op::TaskStop,
        Op::TaskDelete,
        Op::Close,
    ];

    /// The operation of a header byte.
    ///
    /// # Errors
    /// [`WireError::BadOp`] for an unknown byte.
    pub fn from_u8(b: u8) -> Result<Op, WireError> {
        Op::ALL
            .iter()
            .copied()
            .find(|op| *op as u8 == b)
            .ok_or(WireError::BadOp(b))
    }
}

/// Text of at most [`MAX_TEXT`] bytes of UTF-8, stored inline.
#[derive(Clone, Copy)]
pub struct Text {
    len: u8,
    bytes: [u8; MAX_TEXT],
}

impl Text {
    /// Empty text.
    pub const EMPTY: Text = Text {
        len: 0,
        bytes: [0; MAX_TEXT],
    };

    /// Text from bytes.
    ///
    /// # Errors
    /// [`WireError::TooLong`] over [`MAX_TEXT`] bytes, [`WireError::BadText`] if not UTF-8.
    pub fn from_bytes(b: &[u8]) -> Result<Text, WireError> {
        let len = u8::try_from(b.len()).map_err(|_| WireError::TooLong)?;
        std::str::from_utf8(b).map_err(|_| WireError::BadText)?;
        let mut t = Text::EMPTY;
        t.bytes[..b.len()].copy_from_slice(b);
        t.len = len;
        Ok(t)
    }

    /// Text from a string.
    ///
    /// # Errors
    /// [`WireError::TooLong`] over [`MAX_TEXT`] bytes.
    pub fn new(s: &str) -> Result<Text, WireError> {
        Text::from_bytes(s.as_bytes())
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        // Always UTF-8 by construction; "" would only hide a bug, never panic.
        std::str::from_utf8(self.as_bytes()).unwrap_or("")
    }

    /// The bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl Default for Text {
    fn default() -> Self {
        Text::EMPTY
    }
}

impl PartialEq for Text {
    fn eq(&self, other: &Self) -> bool {
        self.as_bytes() == other.as_bytes()
    }
}

impl std::fmt::Debug for Text {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(self.as_str(), f)
    }
}

/// A list of at most [`MAX_CHANNELS`] channel numbers, stored inline.
#[derive(Clone, Copy, Default)]
pub struct Channels {
    len: u8,
    ch: [u32; MAX_CHANNELS],
}

impl Channels {
    /// The list.
    ///
    /// # Errors
    /// [`WireError::TooLong`] over [`MAX_CHANNELS`].
    pub fn new(ch: &[u32]) -> Result<Channels, WireError> {
        let mut c = Channels::default();
        c.ch.get_mut(..ch.len())
            .ok_or(WireError::TooLong)?
            .copy_from_slice(ch);
        c.len = ch.len() as u8;
        Ok(c)
    }

    /// The channels.
    pub fn as_slice(&self) -> &[u32] {
        &self.ch[..usize::from(self.len).min(MAX_CHANNELS)]
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.as_slice().len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl PartialEq for Channels {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl std::fmt::Debug for Channels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(self.as_slice(), f)
    }
}

/// Per-channel values for a [`Channels`] list: the first `channels.len()` entries count (the
/// rest are 0 after decoding).
pub type PerChannel<T> = [T; MAX_CHANNELS];

/// Copies `v` into a [`PerChannel`] array for `channels`.
///
/// # Errors
/// [`WireError::TooLong`] if `v` is not as long as `channels`.
pub fn per_channel<T: Copy + Default>(
    channels: &Channels,
    v: &[T],
) -> Result<PerChannel<T>, WireError> {
    if v.len() != channels.len() {
        return Err(WireError::TooLong);
    }
    let mut out = [T::default(); MAX_CHANNELS];
    out[..v.len()].copy_from_slice(v);
    Ok(out)
}

/// A request from the stand-in library to the card. Per-channel arrays hold one value per
/// entry of the request's channel list (the rest is ignored and encoded nowhere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Open the card as `card_type` (`"q8_usb"`).
    Open {
        /// Card type the host asked for.
        card_type: Text,
    },
    /// Card-specific options (e.g. `update_rate=normal`).
    SetCardSpecificOptions {
        /// The options.
        options: Text,
    },
    /// Analog output ranges, V.
    SetAnalogOutputRanges {
        /// Analog output channels.
        channels: Channels,
        /// Lower ends, V.
        min_v: PerChannel<f64>,
        /// Upper ends, V.
        max_v: PerChannel<f64>,
    },
    /// Encoder quadrature modes (`t_encoder_quadrature_mode`, 4 = 4X).
    SetEncoderQuadratureMode {
        /// Encoder channels.
        channels: Channels,
        /// Modes.
        modes: PerChannel<i32>,
    },
    /// Encoder counters set to values.
    SetEncoderCounts {
        /// Encoder channels.
        channels: Channels,
        /// New counts.
        counts: PerChannel<i32>,
    },
    /// Immediate encoder read; the reply carries one count per channel.
    ReadEncoder {
        /// Encoder channels.
        channels: Channels,
    },
    /// Immediate analog write, V.
    WriteAnalog {
        /// Analog output channels.
        channels: Channels,
        /// Volts.
        volts: PerChannel<f64>,
    },
    /// Read encoders then write analog outputs; the reply carries one count per encoder.
    ReadWrite {
        /// Encoder channels to read.
        encoders: Channels,
        /// Analog output channels to write.
        analog: Channels,
        /// Volts for `analog`.
        volts: PerChannel<f64>,
    },
    /// The analog outputs the card sets by itself when its watchdog expires, V.
    WatchdogSetAnalogExpirationState {
        /// Analog output channels.
        channels: Channels,
        /// Volts.
        volts: PerChannel<f64>,
    },
    /// Start the watchdog.
    WatchdogStart {
        /// Timeout, s.
        timeout_s: f64,
    },
    /// Reload the watchdog: result 1 in time, 0 already expired.
    WatchdogReload,
    /// Result 1 expired, 0 not.
    WatchdogIsExpired,
    /// Clear an expired watchdog (outputs accepted again).
    WatchdogClear,
    /// Stop the watchdog.
    WatchdogStop,
    /// Create the card's (one) encoder reader task.
    TaskCreateEncoderReader {
        /// Size of the card's sample FIFO, samples.
        samples_in_buffer: u32,
        /// Encoder channels of each sample.
        channels: Channels,
    },
    /// Start the task.
    TaskStart {
        /// `t_clock` (0 hardware clock 0, -1 system clock 1).
        clock: i32,
        /// Sampling frequency, Hz.
        frequency_hz: f64,
        /// Samples to take (`u32::MAX`: until stopped).
        num_samples: u32,
    },
    /// Wait for and take `num_samples` samples; the reply carries them sample-major.
    TaskReadEncoder {
        /// Samples wanted.
        num_samples: u32,
    },
    /// Stop the task.
    TaskStop,
    /// Delete the task.
    TaskDelete,
    /// Close the card (outputs are left as they are).
    Close,
}

impl Request {
    /// The operation.
    pub fn op(&self) -> Op {
        match self {
            Request::Open { .. } => Op::Open,
            Request::SetCardSpecificOptions { .. } => Op::SetCardSpecificOptions,
            Request::SetAnalogOutputRanges { .. } => Op::SetAnalogOutputRanges,
            Request::SetEncoderQuadratureMode { .. } => Op::SetEncoderQuadratureMode,
            Request::SetEncoderCounts { .. } => Op::SetEncoderCounts,
            Request::ReadEncoder { .. } => Op::ReadEncoder,
            Request::WriteAnalog { .. } => Op::WriteAnalog,
            Request::ReadWrite { .. } => Op::ReadWrite,
            Request::WatchdogSetAnalogExpirationState { .. } => {
                Op::WatchdogSetAnalogExpirationState
            }
            Request::WatchdogStart { .. } => Op::WatchdogStart,
            Request::WatchdogReload => Op::WatchdogReload,
            Request::WatchdogIsExpired => Op::WatchdogIsExpired,
            Request::WatchdogClear => Op::WatchdogClear,
            Request::WatchdogStop => Op::WatchdogStop,
            Request::TaskCreateEncoderReader { .. } => Op::TaskCreateEncoderReader,
            Request::TaskStart { .. } => Op::TaskStart,
            Request::TaskReadEncoder { .. } => Op::TaskReadEncoder,
            Request::TaskStop => Op::TaskStop,
            Request::TaskDelete => Op::TaskDelete,
            Request::Close => Op::Close,
        }
    }
}

/// The card's reply: a `t_error` result and encoder counts (none for most operations).
#[derive(Clone, Copy)]
pub struct Reply {
    /// `>= 0` success (1/0 for the watchdog's reload and is-expired), negative one of
    /// [`codes`].
    pub result: i32,
    len: u16,
    counts: [i32; MAX_REPLY_COUNTS],
}

impl Reply {
    /// A reply with `result` and no counts.
    pub const fn new(result: i32) -> Reply {
        Reply {
            result,
            len: 0,
            counts: [0; MAX_REPLY_COUNTS],
        }
    }

    /// The counts.
    pub fn counts(&self) -> &[i32] {
        &self.counts[..usize::from(self.len).min(MAX_REPLY_COUNTS)]
    }

    /// Replaces the counts.
    ///
    /// # Errors
    /// [`WireError::TooLong`] over [`MAX_REPLY_COUNTS`] (the counts are then unchanged).
    pub fn set_counts(&mut self, c: &[i32]) -> Result<(), WireError> {
        self.counts
            .get_mut(..c.len())
            .ok_or(WireError::TooLong)?
            .copy_from_slice(c);
        self.len = c.len() as u16;
        Ok(())
    }

    /// Appends one count.
    ///
    /// # Errors
    /// [`WireError::TooLong`] when full.
    pub fn push(&mut self, c: i32) -> Result<(), WireError> {
        let slot = self
            .counts
            .get_mut(usize::from(self.len))
            .ok_or(WireError::TooLong)?;
        *slot = c;
        self.len += 1;
        Ok(())
    }

    /// Removes the counts.
    pub fn clear_counts(&mut self) {
        self.len = 0;
    }
}

impl Default for Reply {
    fn default() -> Self {
        Reply::new(0)
    }
}

impl PartialEq for Reply {
    fn eq(&self, other: &Self) -> bool {
        self.result == other.result && self.counts() == other.counts()
    }
}

impl std::fmt::Debug for Reply {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reply")
            .field("result", &self.result)
            .field("counts", &self.counts())
            .finish()
    }
}

/// A frame's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// The operation.
    pub op: Op,
    /// Sequence number.
    pub seq: u16,
    /// Payload length, bytes (at most [`MAX_PAYLOAD`]).
    pub payload_len: usize,
}

impl Header {
    /// Header plus payload, bytes.
    pub fn frame_len(&self) -> usize {
        HEADER_LEN + self.payload_len
    }
}

/// Decodes and checks the header at the start of `b`.
///
/// # Errors
/// [`WireError::Truncated`] for fewer than [`HEADER_LEN`] bytes, else a wrong magic,
/// version, operation, or a length over [`MAX_PAYLOAD`].
pub fn decode_header(b: &[u8]) -> Result<Header, WireError> {
    let h = b.get(..HEADER_LEN).ok_or(WireError::Truncated)?;
    if h[0..2] != MAGIC {
        return Err(WireError::BadMagic);
    }
    if h[2] != VERSION {
        return Err(WireError::BadVersion(h[2]));
    }
    let op = Op::from_u8(h[3])?;
    let seq = u16::from_le_bytes([h[4], h[5]]);
    let payload_len = usize::from(u16::from_le_bytes([h[6], h[7]]));
    if payload_len > MAX_PAYLOAD {
        return Err(WireError::BadLength);
    }
    Ok(Header {
        op,
        seq,
        payload_len,
    })
}

struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) -> Result<(), WireError> {
        let end = self
            .pos
            .checked_add(b.len())
            .ok_or(WireError::BufferTooSmall)?;
        self.buf
            .get_mut(self.pos..end)
            .ok_or(WireError::BufferTooSmall)?
            .copy_from_slice(b);
        self.pos = end;
        Ok(())
    }
    fn u8(&mut self, v: u8) -> Result<(), WireError> {
        self.bytes(&[v])
    }
    fn u32(&mut self, v: u32) -> Result<(), WireError> {
        self.bytes(&v.to_le_bytes())
    }
    fn i32(&mut self, v: i32) -> Result<(), WireError> {
        self.bytes(&v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) -> Result<(), WireError> {
        self.bytes(&v.to_le_bytes())
    }
    fn text(&mut self, t: &Text) -> Result<(), WireError> {
        self.u8(t.len)?;
        self.bytes(t.as_bytes())
    }
    fn channels(&mut self, c: &Channels) -> Result<(), WireError> {
        self.u8(c.len() as u8)?;
        c.as_slice().iter().try_for_each(|&ch| self.u32(ch))
    }
    fn f64s(&mut self, c: &Channels, v: &PerChannel<f64>) -> Result<(), WireError> {
        v[..c.len()].iter().try_for_each(|&x| self.f64(x))
    }
    fn i32s(&mut self, c: &Channels, v: &PerChannel<i32>) -> Result<(), WireError> {
        v[..c.len()].iter().try_for_each(|&x| self.i32(x))
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn bytes(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end = self.pos.checked_add(n).ok_or(WireError::BadLength)?;
        let b = self.buf.get(self.pos..end).ok_or(WireError::BadLength)?;
        self.pos = end;
        Ok(b)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let mut a = [0; N];
        a.copy_from_slice(self.bytes(N)?);
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.array::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn i32(&mut self) -> Result<i32, WireError> {
        Ok(i32::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    fn text(&mut self) -> Result<Text, WireError> {
        let n = usize::from(self.u8()?);
        Text::from_bytes(self.bytes(n)?)
    }
    fn channels(&mut self) -> Result<Channels, WireError> {
        let n = usize::from(self.u8()?);
        if n > MAX_CHANNELS {
            return Err(WireError::TooLong);
        }
        let mut c = Channels {
            len: n as u8,
            ..Channels::default()
        };
        for slot in &mut c.ch[..n] {
            *slot = self.u32()?;
        }
        Ok(c)
    }
    fn f64s(&mut self, c: &Channels) -> Result<PerChannel<f64>, WireError> {
        let mut v = [0.0; MAX_CHANNELS];
        for slot in &mut v[..c.len()] {
            *slot = self.f64()?;
        }
        Ok(v)
    }
    fn i32s(&mut self, c: &Channels) -> Result<PerChannel<i32>, WireError> {
        let mut v = [0; MAX_CHANNELS];
        for slot in &mut v[..c.len()] {
            *slot = self.i32()?;
        }
        Ok(v)
    }
    fn finish(&self) -> Result<(), WireError> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(WireError::BadLength)
        }
    }
}

fn frame<F>(op: Op, seq: u16, buf: &mut [u8], body: F) -> Result<usize, WireError>
where
    F: FnOnce(&mut Writer<'_>) -> Result<(), WireError>,
{
    if buf.len() < HEADER_LEN {
        return Err(WireError::BufferTooSmall);
    }
    let mut w = Writer {
        buf,
        pos: HEADER_LEN,
    };
    body(&mut w)?;
    let len = w.pos;
    let payload = u16::try_from(len - HEADER_LEN).map_err(|_| WireError::TooLong)?;
    if usize::from(payload) > MAX_PAYLOAD {
        return Err(WireError::TooLong);
    }
    let s = seq.to_le_bytes();
    let p = payload.to_le_bytes();
    w.buf[..HEADER_LEN].copy_from_slice(&[
        MAGIC[0], MAGIC[1], VERSION, op as u8, s[0], s[1], p[0], p[1],
    ]);
    Ok(len)
}

/// Encodes `req` with sequence number `seq` into `buf`; returns the frame's length.
///
/// # Errors
/// [`WireError::BufferTooSmall`] if `buf` is shorter than the frame ([`MAX_FRAME`] always
/// suffices).
pub fn encode_request(seq: u16, req: &Request, buf: &mut [u8]) -> Result<usize, WireError> {
    frame(req.op(), seq, buf, |w| match req {
        Request::Open { card_type } => w.text(card_type),
        Request::SetCardSpecificOptions { options } => w.text(options),
        Request::SetAnalogOutputRanges {
            channels,
            min_v,
            max_v,
        } => {
            w.channels(channels)?;
            w.f64s(channels, min_v)?;
            w.f64s(channels, max_v)
        }
        Request::SetEncoderQuadratureMode { channels, modes } => {
            w.channels(channels)?;
            w.i32s(channels, modes)
        }
        Request::SetEncoderCounts { channels, counts } => {
            w.channels(channels)?;
            w.i32s(channels, counts)
        }
        Request::ReadEncoder { channels } => w.channels(channels),
        Request::WriteAnalog { channels, volts }
        | Request::WatchdogSetAnalogExpirationState { channels, volts } => {
            w.channels(channels)?;
            w.f64s(channels, volts)
        }
        Request::ReadWrite {
            encoders,
            analog,
            volts,
        } => {
            w.channels(encoders)?;
            w.channels(analog)?;
            w.f64s(analog, volts)
        }
        Request::WatchdogStart { timeout_s } => w.f64(*timeout_s),
        Request::TaskCreateEncoderReader {
            samples_in_buffer,
            channels,
        } => {
            w.u32(*samples_in_buffer)?;
            w.channels(channels)
        }
        Request::TaskStart {
            clock,
            frequency_hz,
            num_samples,
        } => {
            w.i32(*clock)?;
            w.f64(*frequency_hz)?;
            w.u32(*num_samples)
        }
        Request::TaskReadEncoder { num_samples } => w.u32(*num_samples),
        Request::WatchdogReload
        | Request::WatchdogIsExpired
        | Request::WatchdogClear
        | Request::WatchdogStop
        | Request::TaskStop
        | Request::TaskDelete
        | Request::Close => Ok(()),
    })
}

fn payload(frame: &[u8]) -> Result<(Header, &[u8]), WireError> {
    let h = decode_header(frame)?;
    let p = frame
        .get(HEADER_LEN..h.frame_len())
        .ok_or(WireError::Truncated)?;
    if frame.len() != h.frame_len() {
        return Err(WireError::BadLength);
    }
    Ok((h, p))
}

/// Decodes one whole request frame (header and exactly its payload); returns its sequence
/// number and the request.
///
/// # Errors
/// Any [`WireError`]: never panics.
pub fn decode_request(frame: &[u8]) -> Result<(u16, Request), WireError> {
    let (h, p) = payload(frame)?;
    let mut r = Reader { buf: p, pos: 0 };
    let req = match h.op {
        Op::Open => Request::Open {
            card_type: r.text()?,
        },
        Op::SetCardSpecificOptions => Request::SetCardSpecificOptions { options: r.text()? },
        Op::SetAnalogOutputRanges => {
            let channels = r.channels()?;
            let min_v = r.f64s(&channels)?;
            let max_v = r.f64s(&channels)?;
            Request::SetAnalogOutputRanges {
                channels,
                min_v,
                max_v,
            }
        }
        Op::SetEncoderQuadratureMode => {
            let channels = r.channels()?;
            let modes = r.i32s(&channels)?;
            Request::SetEncoderQuadratureMode { channels, modes }
        }
        Op::SetEncoderCounts => {
            let channels = r.channels()?;
            let counts = r.i32s(&channels)?;
            Request::SetEncoderCounts { channels, counts }
        }
        Op::ReadEncoder => Request::ReadEncoder {
            channels: r.channels()?,
        },
        Op::WriteAnalog => {
            let channels = r.channels()?;
            let volts = r.f64s(&channels)?;
            Request::WriteAnalog { channels, volts }
        }
        Op::WatchdogSetAnalogExpirationState => {
            let channels = r.channels()?;
            let volts = r.f64s(&channels)?;
            Request::WatchdogSetAnalogExpirationState { channels, volts }
        }
        Op::ReadWrite => {
            let encoders = r.channels()?;
            let analog = r.channels()?;
            let volts = r.f64s(&analog)?;
            Request::ReadWrite {
                encoders,
                analog,
                volts,
            }
        }
        Op::WatchdogStart => Request::WatchdogStart {
            timeout_s: r.f64()?,
        },
        Op::WatchdogReload => Request::WatchdogReload,
        Op::WatchdogIsExpired => Request::WatchdogIsExpired,
        Op::WatchdogClear => Request::WatchdogClear,
        Op::WatchdogStop => Request::WatchdogStop,
        Op::TaskCreateEncoderReader => {
            let samples_in_buffer = r.u32()?;
            let channels = r.channels()?;
            Request::TaskCreateEncoderReader {
                samples_in_buffer,
                channels,
            }
        }
        Op::TaskStart => Request::TaskStart {
            clock: r.i32()?,
            frequency_hz: r.f64()?,
            num_samples: r.u32()?,
        },
        Op::TaskReadEncoder => Request::TaskReadEncoder {
            num_samples: r.u32()?,
        },
        Op::TaskStop => Request::TaskStop,
        Op::TaskDelete => Request::TaskDelete,
        Op::Close => Request::Close,
    };
    r.finish()?;
    Ok((h.seq, req))
}

/// Encodes the reply to operation `op` with sequence number `seq` into `buf`; returns the
/// frame's length.
///
/// # Errors
/// [`WireError::BufferTooSmall`] if `buf` is shorter than the frame.
pub fn encode_reply(op: Op, seq: u16, reply: &Reply, buf: &mut [u8]) -> Result<usize, WireError> {
    frame(op, seq, buf, |w| {
        w.i32(reply.result)?;
        let c = reply.counts();
        w.bytes(&(c.len() as u16).to_le_bytes())?;
        c.iter().try_for_each(|&x| w.i32(x))
    })
}

/// Decodes one whole reply frame into `reply`; returns the operation and sequence number it
/// answers.
///
/// # Errors
/// Any [`WireError`] (then `reply` holds no meaningful values): never panics.
pub fn decode_reply(frame: &[u8], reply: &mut Reply) -> Result<(Op, u16), WireError> {
    let (h, p) = payload(frame)?;
    let mut r = Reader { buf: p, pos: 0 };
    reply.result = r.i32()?;
    let n = usize::from(r.u16()?);
    if n > MAX_REPLY_COUNTS {
        return Err(WireError::TooLong);
    }
    reply.clear_counts();
    for _ in 0..n {
        reply.push(r.i32()?)?;
    }
    r.finish()?;
    Ok((h.op, h.seq))
}

/// Reads one whole frame from `r` into `buf` (blocking, with whatever timeout `r` has);
/// returns its length. The header is checked before the payload is read, so a garbage peer
/// is rejected after at most [`HEADER_LEN`] bytes.
///
/// # Errors
/// The outer `io::Error` from `r` (`UnexpectedEof` when the peer closed, `WouldBlock` /
/// `TimedOut` on a timeout: the stream may then be mid-frame); the inner [`WireError`] for a
/// bad header. No allocation.
pub fn read_frame<R: Read + ?Sized>(
    r: &mut R,
    buf: &mut [u8; MAX_FRAME],
) -> io::Result<Result<usize, WireError>> {
    r.read_exact(&mut buf[..HEADER_LEN])?;
    let h = match decode_header(&buf[..HEADER_LEN]) {
        Ok(h) => h,
        Err(e) => return Ok(Err(e)),
    };
    r.read_exact(&mut buf[HEADER_LEN..h.frame_len()])?;
    Ok(Ok(h.frame_len()))
}

#[cfg(test)]
mod tests;
