//! Serial I/O-board backend of the HAL.
//!
//! [`SerialRig`] is a [`heli_hal::Rig`] that speaks `heli-protocol` (COBS frames, CRC-16)
//! over any byte stream implementing [`Link`]: a serial port ([`SerialRig::open`]), a
//! pseudo-terminal, a Unix socket pair in tests. Its peer in tests and rehearsals is the
//! emulated board of `heli-emulators`; this crate knows nothing of the simulator.
//!
//! Nothing allocates per read or write after construction: all buffers are fixed arrays.
//! (With a real port, `serialport` itself builds an `io::Error` for every poll timeout; that is
//! outside this crate.)

#![deny(unsafe_code)]

mod host;

pub use host::{SerialRig, SerialSettings, SerialStats};

/// A bidirectional byte stream to the board (or, for an emulated board, to the host).
///
/// Reads should not block for long: a read that returns [`std::io::ErrorKind::WouldBlock`] or
/// [`std::io::ErrorKind::TimedOut`] means "no data now"; `Ok(0)` means end of stream (the
/// peer is gone). Implemented for every `Read + Write` type.
pub trait Link: std::io::Read + std::io::Write {}

impl<T: std::io::Read + std::io::Write + ?Sized> Link for T {}

/// Opens a serial port 8N1 without flow control at `baud`, with a zero timeout (a read with
/// no byte waiting returns at once with `TimedOut`: no data, not an error). `what` names the
/// device in the error details ("serial device not found", "IMU serial device not found").
///
/// # Errors
/// [`heli_hal::ErrorKind::LinkLost`] if the device does not exist,
/// [`heli_hal::ErrorKind::Io`] if another process holds it (`busy`) or it cannot be opened or
/// configured (`cannot_open`).
#[cfg(unix)]
pub fn open_port(
    path: &str,
    baud: u32,
    not_found: &'static str,
    cannot_open: &'static str,
) -> Result<serialport::TTYPort, heli_hal::HalError> {
    use heli_hal::{ErrorKind, HalError};
    // serialport reports a device locked by another process (EBUSY from TIOCEXCL, or its
    // flock) as `NoDevice`, like a missing one: tell them apart by whether the path is there.
    let exists = std::path::Path::new(path).exists();
    serialport::new(path, baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(std::time::Duration::ZERO)
        .open_native()
        .map_err(|e| match e.kind() {
            serialport::ErrorKind::NoDevice if exists => HalError::new(
                ErrorKind::Io,
                "serial device busy: another process holds it open",
            ),
            serialport::ErrorKind::NoDevice
            | serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => {
                HalError::new(ErrorKind::LinkLost, not_found)
            }
            _ => HalError::new(ErrorKind::Io, cannot_open),
        })
}

/// `true` for the I/O errors that only mean "no data (or no room) right now".
pub fn is_no_data(kind: std::io::ErrorKind) -> bool {
    matches!(
        kind,
        std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted
    )
}
