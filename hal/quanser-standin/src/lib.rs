//! A stand-in for Quanser's HIL library (`libhil.so`): the C functions a controller calls,
//! with the same C types, forwarding each call over a Unix stream socket to an emulated
//! Q8-USB (`heli emulate-rig --quanser-card PATH`, [`heli_quanser_wire`] on the wire), as the
//! real library talks to the card over USB.
//!
//! - `hil_open(card_type, card_identifier, &card)`: `card_identifier` is the socket's path.
//! - Errors are negative `t_error` codes of [`heli_quanser_wire::codes`]; their text comes
//!   from `msg_get_error_messageA`, exported here too (the real one lives in
//!   `libquanser_common.so`).
//! - Immediate calls wait at most about 200 ms for the card ([`IMMEDIATE_TIMEOUT`]); a task
//!   read at most 1 s + `num_samples / frequency`. A timeout gives [`codes::TIMEOUT`]; a card
//!   that is gone [`codes::DEVICE_DISCONNECTED`].
//! - `hil_read_write` does encoder inputs and analog outputs; other non-empty groups give
//!   [`codes::NOT_SUPPORTED`].
//! - Built with the feature `without-watchdog-reload` the library lacks `hil_watchdog_reload`
//!   (crate `heli-hil-standin-partial`), to test a host's missing-symbol path.
//!
//! The per-period calls (`hil_read_write`, `hil_read_encoder`, `hil_write_analog`,
//! `hil_watchdog_reload`, `hil_task_read_encoder`) do not allocate: the frame buffers live in
//! the card handle, and the stream is reused. Nothing panics across the C boundary: every
//! pointer and length is checked, and the code uses no `unwrap` or unchecked indexing.
//!
//! This crate is an FFI shim, so it allows `unsafe`: it is confined to turning raw
//! arguments into references and slices at the top of each exported function, and to one
//! `send(2)` call (with `MSG_NOSIGNAL`, so a card that went away gives an error, not a
//! `SIGPIPE` that kills the host).

#![allow(unsafe_code)]
#![allow(non_camel_case_types)]

use std::ffi::{CStr, OsStr, c_char, c_int, c_uint};
use std::io;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::{Duration, Instant};

use heli_quanser_wire::{
    self as wire, Channels, MAX_CHANNELS, MAX_FRAME, MAX_REPLY_COUNTS, MAX_TEXT, Reply, Request,
    Text, codes, per_channel,
};

/// `t_error`: `>= 0` success, negative error code.
pub type t_error = c_int;
/// `t_int32`.
pub type t_int32 = c_int;
/// `t_uint32`.
pub type t_uint32 = c_uint;
/// `t_uint`.
pub type t_uint = c_uint;
/// `t_double`.
pub type t_double = f64;
/// `t_boolean`.
pub type t_boolean = c_char;
/// `t_clock` (a C enum).
pub type t_clock = c_int;
/// `t_encoder_quadrature_mode` (a C enum).
pub type t_encoder_quadrature_mode = c_int;
/// `t_card`: an opaque handle.
pub type t_card = *mut Card;
/// `t_task`: an opaque handle.
pub type t_task = *mut Task;

/// `HARDWARE_CLOCK_0`.
pub const HARDWARE_CLOCK_0: t_clock = 0;
/// `SYSTEM_CLOCK_1`.
pub const SYSTEM_CLOCK_1: t_clock = -1;
/// `ENCODER_QUADRATURE_4X`.
pub const ENCODER_QUADRATURE_4X: t_encoder_quadrature_mode = 4;
/// How long an immediate call waits for the card's reply.
pub const IMMEDIATE_TIMEOUT: Duration = Duration::from_millis(200);

/// An open card: the connection to the emulated card and its frame buffers.
#[derive(Debug)]
pub struct Card {
    stream: UnixStream,
    seq: u16,
    timeout: Duration,
    /// The stream is out of step (a bad frame came): every call fails.
    broken: bool,
    /// The card's live task, so that closing the card detaches it.
    task: *mut Task,
    tx: [u8; MAX_FRAME],
    rx: [u8; MAX_FRAME],
    reply: Reply,
}

/// An encoder reader task of a card.
#[derive(Debug)]
pub struct Task {
    /// Null once the card is closed.
    card: *mut Card,
    channels: usize,
    frequency_hz: f64,
}

fn io_code(e: &io::Error) -> t_error {
    match e.kind() {
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => codes::TIMEOUT,
        _ => codes::DEVICE_DISCONNECTED,
    }
}

#[cfg(target_os = "linux")]
fn send_all(s: &UnixStream, mut b: &[u8]) -> io::Result<()> {
    use std::os::fd::AsRawFd;
    const MSG_NOSIGNAL: c_int = 0x4000;
    unsafe extern "C" {
        fn send(fd: c_int, buf: *const std::ffi::c_void, len: usize, flags: c_int) -> isize;
    }
    while !b.is_empty() {
        // SAFETY: the descriptor is `s`'s open socket for the whole call, and `b` is a live
        // slice of `b.len()` readable bytes.
        let n = unsafe { send(s.as_raw_fd(), b.as_ptr().cast(), b.len(), MSG_NOSIGNAL) };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e);
        }
        let n = usize::try_from(n).unwrap_or(0);
        if n == 0 {
            return Err(io::ErrorKind::WriteZero.into());
        }
        b = b.get(n..).unwrap_or(&[]);
    }
    Ok(())
}

#[cfg(not(target_os = "linux"))]
fn send_all(mut s: &UnixStream, b: &[u8]) -> io::Result<()> {
    use std::io::Write;
    s.write_all(b)
}

impl Card {
    fn connect(card_type: &[u8], path: &[u8]) -> Result<Box<Card>, t_error> {
        let card_type = Text::from_bytes(card_type).map_err(|_| codes::INVALID_ARGUMENT)?;
        if path.is_empty() {
            return Err(codes::CARD_NOT_FOUND);
        }
        let stream = UnixStream::connect(Path::new(OsStr::from_bytes(path)))
            .map_err(|_| codes::CARD_NOT_FOUND)?;
        stream
            .set_read_timeout(Some(IMMEDIATE_TIMEOUT))
            .and_then(|()| stream.set_write_timeout(Some(IMMEDIATE_TIMEOUT)))
            .map_err(|_| codes::CARD_NOT_FOUND)?;
        let mut card = Box::new(Card {
            stream,
            seq: 0,
            timeout: IMMEDIATE_TIMEOUT,
            broken: false,
            task: std::ptr::null_mut(),
            tx: [0; MAX_FRAME],
            rx: [0; MAX_FRAME],
            reply: Reply::default(),
        });
        card.call(&Request::Open { card_type }, IMMEDIATE_TIMEOUT)?;
        Ok(card)
    }

    /// Sends `req` and waits up to `timeout` for its reply; a negative result is an `Err`.
    fn call(&mut self, req: &Request, timeout: Duration) -> Result<t_error, t_error> {
        if self.broken {
            return Err(codes::PROTOCOL_ERROR);
        }
        if timeout != self.timeout {
            self.stream
                .set_read_timeout(Some(timeout))
                .map_err(|e| io_code(&e))?;
            self.timeout = timeout;
        }
        self.seq = self.seq.wrapping_add(1);
        let n = wire::encode_request(self.seq, req, &mut self.tx)
            .map_err(|_| codes::INVALID_ARGUMENT)?;
        send_all(&self.stream, self.tx.get(..n).unwrap_or(&[])).map_err(|e| io_code(&e))?;
        let deadline = Instant::now() + timeout;
        loop {
            let len = match wire::read_frame(&mut self.stream, &mut self.rx) {
                Ok(Ok(len)) => len,
                Ok(Err(_)) => {
                    self.broken = true;
                    return Err(codes::PROTOCOL_ERROR);
                }
                Err(e) => return Err(io_code(&e)),
            };
            let frame = self.rx.get(..len).unwrap_or(&[]);
            match wire::decode_reply(frame, &mut self.reply) {
                // The late reply to a call that timed out: skip it.
                Ok((_, seq)) if seq != self.seq => {
                    if Instant::now() >= deadline {
                        return Err(codes::TIMEOUT);
                    }
                }
                Ok((op, _)) if op == req.op() => {
                    let r = self.reply.result;
                    return if r < 0 { Err(r) } else { Ok(r) };
                }
                Ok(_) | Err(_) => {
                    self.broken = true;
                    return Err(codes::PROTOCOL_ERROR);
                }
            }
        }
    }

    /// Copies the reply's counts into `out`, which must be exactly as long.
    fn counts_into(&self, out: &mut [i32]) -> Result<(), t_error> {
        let c = self.reply.counts();
        if c.len() != out.len() {
            return Err(codes::PROTOCOL_ERROR);
        }
        out.copy_from_slice(c);
        Ok(())
    }
}

fn flatten(r: Result<t_error, t_error>) -> t_error {
    r.unwrap_or_else(|e| e)
}

fn channels(c: &[u32]) -> Result<Channels, t_error> {
    Channels::new(c).map_err(|_| codes::INVALID_ARGUMENT)
}

fn values<T: Copy + Default>(c: &Channels, v: &[T]) -> Result<[T; MAX_CHANNELS], t_error> {
    per_channel(c, v).map_err(|_| codes::INVALID_ARGUMENT)
}

/// `n` elements at `p` (none if `n` is 0, whatever `p` is).
///
/// # Safety
/// If `n > 0` and `p` is non-null, `p` must point to `n` readable, initialised `T`s that
/// stay valid and unaliased by writers for `'a`.
unsafe fn slice<'a, T>(p: *const T, n: c_uint, max: usize) -> Result<&'a [T], t_error> {
    let n = n as usize;
    if n == 0 {
        return Ok(&[]);
    }
    if n > max || p.is_null() || !p.is_aligned() {
        return Err(codes::INVALID_ARGUMENT);
    }
    // SAFETY: non-null and aligned (checked), `n` readable elements (the caller's contract).
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

/// `n` writable elements at `p`.
///
/// # Safety
/// If `n > 0` and `p` is non-null, `p` must point to `n` writable `T`s that nothing else
/// accesses for `'a`.
unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, max: usize) -> Result<&'a mut [T], t_error> {
    if n == 0 {
        return Ok(&mut []);
    }
    if n > max || p.is_null() || !p.is_aligned() {
        return Err(codes::INVALID_ARGUMENT);
    }
    // SAFETY: non-null and aligned (checked), `n` writable elements (the caller's contract).
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// The card behind a handle.
///
/// # Safety
/// `card` is null or a handle from [`hil_open`] not yet closed, used by one thread at a time.
unsafe fn card_ref<'a>(card: t_card) -> Result<&'a mut Card, t_error> {
    if card.is_null() {
        return Err(codes::INVALID_ARGUMENT);
    }
    // SAFETY: a live handle from `hil_open` (the caller's contract), not shared meanwhile.
    Ok(unsafe { &mut *card })
}

/// The task behind a handle.
///
/// # Safety
/// `task` is null or a handle from [`hil_task_create_encoder_reader`] not yet deleted.
unsafe fn task_ref<'a>(task: t_task) -> Result<&'a mut Task, t_error> {
    if task.is_null() {
        return Err(codes::INVALID_ARGUMENT);
    }
    // SAFETY: a live handle from `hil_task_create_encoder_reader` (the caller's contract).
    Ok(unsafe { &mut *task })
}

/// The card of a live task.
///
/// # Safety
/// As [`task_ref`]; the task's card pointer is live or null (nulled by `hil_close`).
unsafe fn task_card<'a>(task: t_task) -> Result<(&'a mut Task, &'a mut Card), t_error> {
    // SAFETY: forwarded contract.
    let t = unsafe { task_ref(task) }?;
    if t.card.is_null() {
        return Err(codes::DEVICE_DISCONNECTED);
    }
    // SAFETY: the card is live: closing it nulls this pointer.
    let c = unsafe { &mut *t.card };
    Ok((t, c))
}

/// Connects to the emulated card whose socket is at the path `card_identifier` and opens it
/// as `card_type`; on success stores the handle in `*card` (null on failure).
///
/// # Safety
/// `card_type` and `card_identifier` are null or NUL-terminated strings; `card` is null or
/// writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_open(
    card_type: *const c_char,
    card_identifier: *const c_char,
    card: *mut t_card,
) -> t_error {
    if card_type.is_null() || card_identifier.is_null() || card.is_null() || !card.is_aligned() {
        return codes::INVALID_ARGUMENT;
    }
    // SAFETY: both non-null and NUL-terminated (the caller's contract).
    let (ty, id) = unsafe { (CStr::from_ptr(card_type), CStr::from_ptr(card_identifier)) };
    let (handle, r) = match Card::connect(ty.to_bytes(), id.to_bytes()) {
        Ok(c) => (Box::into_raw(c), 0),
        Err(e) => (std::ptr::null_mut(), e),
    };
    // SAFETY: non-null, aligned (checked) and writable (the caller's contract).
    unsafe { card.write(handle) };
    r
}

/// Closes the card and frees the handle. The card keeps its outputs (write 0 V first); a
/// task not yet deleted is detached (its calls fail; delete it to free it).
///
/// # Safety
/// `card` is null or a live handle from [`hil_open`]; it is invalid afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_close(card: t_card) -> t_error {
    if card.is_null() {
        return codes::INVALID_ARGUMENT;
    }
    // SAFETY: a live handle from `hil_open`, given back to us to free.
    let mut c = unsafe { Box::from_raw(card) };
    if !c.task.is_null() {
        // SAFETY: `c.task` is the live task of this card (deleting it nulls this pointer).
        unsafe { (*c.task).card = std::ptr::null_mut() };
    }
    let r = c.call(&Request::Close, IMMEDIATE_TIMEOUT);
    drop(c);
    flatten(r)
}

/// Card-specific options (`options_size` bytes at `options`, up to a NUL).
///
/// # Safety
/// `card` as for [`hil_close`] (not consumed); `options` null or `options_size` readable
/// bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_set_card_specific_options(
    card: t_card,
    options: *const c_char,
    options_size: usize,
) -> t_error {
    let size = c_uint::try_from(options_size).unwrap_or(c_uint::MAX);
    // SAFETY: the caller's contract.
    let r = unsafe { card_ref(card) }.and_then(|c| {
        // SAFETY: `options_size` readable bytes (the caller's contract); `c_char` is a byte.
        let bytes = unsafe { slice(options.cast::<u8>(), size, 64 * 1024) }?;
        let text = bytes.split(|&b| b == 0).next().unwrap_or(&[]);
        if text.len() > MAX_TEXT {
            return Err(codes::INVALID_ARGUMENT);
        }
        let options = Text::from_bytes(text).map_err(|_| codes::INVALID_ARGUMENT)?;
        c.call(
            &Request::SetCardSpecificOptions { options },
            IMMEDIATE_TIMEOUT,
        )
    });
    flatten(r)
}

/// Analog output ranges, V.
///
/// # Safety
/// `card` a live handle; the arrays null or `num_channels` long.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_set_analog_output_ranges(
    card: t_card,
    analog_channels: *const t_uint32,
    num_channels: t_uint32,
    minimums: *const t_double,
    maximums: *const t_double,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(analog_channels, num_channels, MAX_CHANNELS),
            slice(minimums, num_channels, MAX_CHANNELS),
            slice(maximums, num_channels, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, lo, hi) = (args.0?, args.1?, args.2?, args.3?);
        let channels = channels(ch)?;
        let req = Request::SetAnalogOutputRanges {
            channels,
            min_v: values(&channels, lo)?,
            max_v: values(&channels, hi)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)
    })())
}

/// Encoder quadrature modes (only `ENCODER_QUADRATURE_4X`).
///
/// # Safety
/// `card` a live handle; the arrays null or `num_channels` long.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_set_encoder_quadrature_mode(
    card: t_card,
    encoder_channels: *const t_uint32,
    num_channels: t_uint32,
    modes: *const t_encoder_quadrature_mode,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(encoder_channels, num_channels, MAX_CHANNELS),
            slice(modes, num_channels, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, m) = (args.0?, args.1?, args.2?);
        let channels = channels(ch)?;
        let req = Request::SetEncoderQuadratureMode {
            channels,
            modes: values(&channels, m)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)
    })())
}

/// Sets encoder counters.
///
/// # Safety
/// `card` a live handle; the arrays null or `num_channels` long.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_set_encoder_counts(
    card: t_card,
    encoder_channels: *const t_uint32,
    num_channels: t_uint32,
    buffer: *const t_int32,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(encoder_channels, num_channels, MAX_CHANNELS),
            slice(buffer, num_channels, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, v) = (args.0?, args.1?, args.2?);
        let channels = channels(ch)?;
        let req = Request::SetEncoderCounts {
            channels,
            counts: values(&channels, v)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)
    })())
}

/// Immediate encoder read into `buffer`.
///
/// # Safety
/// `card` a live handle; `encoder_channels` null or `num_channels` long; `buffer` null or
/// `num_channels` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_read_encoder(
    card: t_card,
    encoder_channels: *const t_uint32,
    num_channels: t_uint32,
    buffer: *mut t_int32,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(encoder_channels, num_channels, MAX_CHANNELS),
            slice_mut(buffer, num_channels as usize, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, out) = (args.0?, args.1?, args.2?);
        let req = Request::ReadEncoder {
            channels: channels(ch)?,
        };
        let r = c.call(&req, IMMEDIATE_TIMEOUT)?;
        c.counts_into(out)?;
        Ok(r)
    })())
}

/// Immediate analog write, V.
///
/// # Safety
/// `card` a live handle; the arrays null or `num_channels` long.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_write_analog(
    card: t_card,
    analog_channels: *const t_uint32,
    num_channels: t_uint32,
    buffer: *const t_double,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(analog_channels, num_channels, MAX_CHANNELS),
            slice(buffer, num_channels, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, v) = (args.0?, args.1?, args.2?);
        let channels = channels(ch)?;
        let req = Request::WriteAnalog {
            channels,
            volts: values(&channels, v)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)
    })())
}

/// Reads the encoder inputs, then writes the analog outputs, in one exchange with the card.
/// The eight groups are analog in, encoder in, digital in, other in, analog out, PWM out,
/// digital out, other out, each a channel list and its length (`NULL, 0` when unused), then
/// the eight buffers in the same order. Only encoder in and analog out are supported: any
/// other non-empty group gives [`codes::NOT_SUPPORTED`].
///
/// # Safety
/// `card` a live handle; every channel list and buffer null or as long as its group's count
/// (input buffers writable).
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn hil_read_write(
    card: t_card,
    analog_input_channels: *const t_uint32,
    num_analog_input_channels: t_uint32,
    encoder_input_channels: *const t_uint32,
    num_encoder_input_channels: t_uint32,
    digital_input_channels: *const t_uint32,
    num_digital_input_channels: t_uint32,
    other_input_channels: *const t_uint32,
    num_other_input_channels: t_uint32,
    analog_output_channels: *const t_uint32,
    num_analog_output_channels: t_uint32,
    pwm_output_channels: *const t_uint32,
    num_pwm_output_channels: t_uint32,
    digital_output_channels: *const t_uint32,
    num_digital_output_channels: t_uint32,
    other_output_channels: *const t_uint32,
    num_other_output_channels: t_uint32,
    analog_input_buffer: *mut t_double,
    encoder_input_buffer: *mut t_int32,
    digital_input_buffer: *mut t_boolean,
    other_input_buffer: *mut t_double,
    analog_output_buffer: *const t_double,
    pwm_output_buffer: *const t_double,
    digital_output_buffer: *const t_boolean,
    other_output_buffer: *const t_double,
) -> t_error {
    // The unsupported groups' lists and buffers are never read.
    let _ = (
        analog_input_channels,
        digital_input_channels,
        other_input_channels,
        pwm_output_channels,
        digital_output_channels,
        other_output_channels,
        analog_input_buffer,
        digital_input_buffer,
        other_input_buffer,
        pwm_output_buffer,
        digital_output_buffer,
        other_output_buffer,
    );
    let unsupported = [
        num_analog_input_channels,
        num_digital_input_channels,
        num_other_input_channels,
        num_pwm_output_channels,
        num_digital_output_channels,
        num_other_output_channels,
    ];
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(
                encoder_input_channels,
                num_encoder_input_channels,
                MAX_CHANNELS,
            ),
            slice_mut(
                encoder_input_buffer,
                num_encoder_input_channels as usize,
                MAX_CHANNELS,
            ),
            slice(
                analog_output_channels,
                num_analog_output_channels,
                MAX_CHANNELS,
            ),
            slice(
                analog_output_buffer,
                num_analog_output_channels,
                MAX_CHANNELS,
            ),
        )
    };
    flatten((|| {
        let (c, enc, out, ao, volts) = (args.0?, args.1?, args.2?, args.3?, args.4?);
        if unsupported.iter().any(|&n| n != 0) {
            return Err(codes::NOT_SUPPORTED);
        }
        let analog = channels(ao)?;
        let req = Request::ReadWrite {
            encoders: channels(enc)?,
            analog,
            volts: values(&analog, volts)?,
        };
        let r = c.call(&req, IMMEDIATE_TIMEOUT)?;
        c.counts_into(out)?;
        Ok(r)
    })())
}

/// The analog outputs the card sets by itself when its watchdog expires, V.
///
/// # Safety
/// `card` a live handle; the arrays null or `num_channels` long.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_set_analog_expiration_state(
    card: t_card,
    analog_channels: *const t_uint,
    num_channels: t_uint,
    buffer: *const t_double,
) -> t_error {
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(analog_channels, num_channels, MAX_CHANNELS),
            slice(buffer, num_channels, MAX_CHANNELS),
        )
    };
    flatten((|| {
        let (c, ch, v) = (args.0?, args.1?, args.2?);
        let channels = channels(ch)?;
        let req = Request::WatchdogSetAnalogExpirationState {
            channels,
            volts: values(&channels, v)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)
    })())
}

/// Sends a request without arguments.
///
/// # Safety
/// `card` null or a live handle.
unsafe fn simple(card: t_card, req: Request) -> t_error {
    // SAFETY: forwarded contract.
    flatten(unsafe { card_ref(card) }.and_then(|c| c.call(&req, IMMEDIATE_TIMEOUT)))
}

/// Starts the watchdog with `timeout` s.
///
/// # Safety
/// `card` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_start(card: t_card, timeout: t_double) -> t_error {
    // SAFETY: forwarded contract.
    unsafe { simple(card, Request::WatchdogStart { timeout_s: timeout }) }
}

/// Reloads the watchdog: 1 in time, 0 if it had already expired.
///
/// # Safety
/// `card` null or a live handle.
#[cfg(not(feature = "without-watchdog-reload"))]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_reload(card: t_card) -> t_error {
    // SAFETY: forwarded contract.
    unsafe { simple(card, Request::WatchdogReload) }
}

/// 1 if the watchdog expired, 0 if not.
///
/// # Safety
/// `card` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_is_expired(card: t_card) -> t_error {
    // SAFETY: forwarded contract.
    unsafe { simple(card, Request::WatchdogIsExpired) }
}

/// Clears an expired watchdog (the outputs hold their expiration states; the watchdog is
/// stopped until started again).
///
/// # Safety
/// `card` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_clear(card: t_card) -> t_error {
    // SAFETY: forwarded contract.
    unsafe { simple(card, Request::WatchdogClear) }
}

/// Stops the watchdog.
///
/// # Safety
/// `card` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_watchdog_stop(card: t_card) -> t_error {
    // SAFETY: forwarded contract.
    unsafe { simple(card, Request::WatchdogStop) }
}

/// Creates the card's encoder reader task (one per card) with a FIFO of
/// `samples_in_buffer` samples; stores the handle in `*task` (null on failure).
///
/// # Safety
/// `card` a live handle; `encoder_channels` null or `num_channels` long; `task` null or
/// writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_create_encoder_reader(
    card: t_card,
    samples_in_buffer: t_uint32,
    encoder_channels: *const t_uint32,
    num_channels: t_uint32,
    task: *mut t_task,
) -> t_error {
    if task.is_null() || !task.is_aligned() {
        return codes::INVALID_ARGUMENT;
    }
    // SAFETY: the caller's contract (see `# Safety`).
    let args = unsafe {
        (
            card_ref(card),
            slice(encoder_channels, num_channels, MAX_CHANNELS),
        )
    };
    let made = (|| {
        let (c, ch) = (args.0?, args.1?);
        if ch.is_empty() {
            return Err(codes::INVALID_ARGUMENT);
        }
        let req = Request::TaskCreateEncoderReader {
            samples_in_buffer,
            channels: channels(ch)?,
        };
        c.call(&req, IMMEDIATE_TIMEOUT)?;
        let t = Box::into_raw(Box::new(Task {
            card: std::ptr::from_mut(c),
            channels: ch.len(),
            frequency_hz: 0.0,
        }));
        c.task = t;
        Ok(t)
    })();
    let (handle, r) = match made {
        Ok(t) => (t, 0),
        Err(e) => (std::ptr::null_mut(), e),
    };
    // SAFETY: non-null, aligned (checked) and writable (the caller's contract).
    unsafe { task.write(handle) };
    r
}

/// Starts the task on `clock` (`HARDWARE_CLOCK_0` or `SYSTEM_CLOCK_1`) at `frequency` Hz
/// (at most the card's step rate) for `num_samples` samples (`u32::MAX`: until stopped).
///
/// # Safety
/// `task` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_start(
    task: t_task,
    clock: t_clock,
    frequency: t_double,
    num_samples: t_uint32,
) -> t_error {
    // SAFETY: forwarded contract.
    let r = unsafe { task_card(task) }.and_then(|(t, c)| {
        let req = Request::TaskStart {
            clock,
            frequency_hz: frequency,
            num_samples,
        };
        let r = c.call(&req, IMMEDIATE_TIMEOUT)?;
        t.frequency_hz = frequency;
        Ok(r)
    });
    flatten(r)
}

/// Blocks until `num_samples` samples are there and copies them (sample-major, one count
/// per task channel) into `buffer`; returns the number of samples. Waits at most
/// 1 s + `num_samples / frequency`.
///
/// # Safety
/// `task` null or a live handle; `buffer` null or `num_samples x channels` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_read_encoder(
    task: t_task,
    num_samples: t_uint32,
    buffer: *mut t_int32,
) -> t_error {
    // SAFETY: forwarded contract.
    let tc = unsafe { task_card(task) };
    let values = tc.as_ref().map_or(0, |(t, _)| {
        (num_samples as usize).saturating_mul(t.channels)
    });
    // SAFETY: `values` writable elements (the caller's contract).
    let out = unsafe { slice_mut(buffer, values, MAX_REPLY_COUNTS) };
    flatten((|| {
        let ((t, c), out) = (tc?, out?);
        if num_samples == 0 || out.is_empty() {
            return Err(codes::INVALID_ARGUMENT);
        }
        if t.frequency_hz.is_nan() || t.frequency_hz <= 0.0 {
            return Err(codes::TASK_NOT_STARTED);
        }
        let timeout = 1.0 + f64::from(num_samples) / t.frequency_hz;
        let timeout = Duration::try_from_secs_f64(timeout).unwrap_or(Duration::from_secs(3600));
        let r = c.call(&Request::TaskReadEncoder { num_samples }, timeout)?;
        c.counts_into(out)?;
        Ok(r)
    })())
}

/// Stops the task.
///
/// # Safety
/// `task` null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_stop(task: t_task) -> t_error {
    // SAFETY: forwarded contract.
    let r = unsafe { task_card(task) }.and_then(|(t, c)| {
        let r = c.call(&Request::TaskStop, IMMEDIATE_TIMEOUT)?;
        t.frequency_hz = 0.0;
        Ok(r)
    });
    flatten(r)
}

/// Deletes the task and frees the handle (also after its card was closed).
///
/// # Safety
/// `task` null or a live handle; it is invalid afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hil_task_delete(task: t_task) -> t_error {
    if task.is_null() {
        return codes::INVALID_ARGUMENT;
    }
    // SAFETY: a live handle, given back to us to free.
    let t = unsafe { Box::from_raw(task) };
    if t.card.is_null() {
        return 0;
    }
    // SAFETY: the task's card is live (closing it would have nulled the pointer).
    let c = unsafe { &mut *t.card };
    c.task = std::ptr::null_mut();
    flatten(c.call(&Request::TaskDelete, IMMEDIATE_TIMEOUT))
}

/// Writes the text of `error_code` into `buffer` (`length` bytes with the NUL, truncated to
/// fit). `locale` is ignored (may be null).
///
/// # Safety
/// `buffer` null or `length` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn msg_get_error_messageA(
    locale: *const c_char,
    error_code: t_error,
    buffer: *mut c_char,
    length: usize,
) -> t_error {
    let _ = locale;
    // SAFETY: `length` writable bytes (the caller's contract).
    let out = unsafe { slice_mut(buffer.cast::<u8>(), length, usize::MAX) };
    flatten(out.and_then(|out| {
        let Some((nul, room)) = out.split_last_mut() else {
            return Err(codes::INVALID_ARGUMENT);
        };
        let text = codes::message(error_code).as_bytes();
        let n = text.len().min(room.len());
        let (dst, rest) = room.split_at_mut(n);
        dst.copy_from_slice(text.get(..n).unwrap_or(&[]));
        match rest.first_mut() {
            Some(b) => *b = 0,
            None => *nul = 0,
        }
        Ok(0)
    }))
}
