//! Serial I/O-board backend of the HAL, and an emulated board driven by the simulated rig.
//!
//! - [`SerialRig`] is a [`heli_hal::Rig`] that speaks `heli-protocol` (COBS frames, CRC-16)
//!   over any byte stream implementing [`Link`]: a serial port ([`SerialRig::open`]), a
//!   pseudo-terminal, a Unix socket pair in tests.
//! - [`EmulatedBoard`] plays the I/O board on the other end of a [`Link`]: it answers the
//!   handshake, applies motor commands to a [`heli_hal_sim::SimRig`] under the protocol's
//!   [`heli_protocol::BoardWatchdog`], streams `Sample` frames and can inject line faults
//!   ([`BoardFaults`]).
//!
//! Neither side allocates per read or write after construction: all buffers are fixed arrays.
//! (With a real port, `serialport` itself builds an `io::Error` for every poll timeout; that is
//! outside this crate.)

#![deny(unsafe_code)]

mod board;
mod host;

pub use board::{BoardFaults, BoardStats, DEFAULT_SAMPLE_PERIOD_US, EmulatedBoard};
pub use host::{SerialRig, SerialSettings, SerialStats};

/// A bidirectional byte stream to the board (or, for [`EmulatedBoard`], to the host).
///
/// Reads should not block for long: a read that returns [`std::io::ErrorKind::WouldBlock`] or
/// [`std::io::ErrorKind::TimedOut`] means "no data now"; `Ok(0)` means end of stream (the
/// peer is gone). Implemented for every `Read + Write` type.
pub trait Link: std::io::Read + std::io::Write {}

impl<T: std::io::Read + std::io::Write + ?Sized> Link for T {}

/// `true` for the I/O errors that only mean "no data (or no room) right now".
pub(crate) fn is_no_data(kind: std::io::ErrorKind) -> bool {
    matches!(
        kind,
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}
