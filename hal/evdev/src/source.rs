//! Where the events come from: the real device ([`crate::DeviceSource`]) or, in tests, a
//! script.

use std::fmt;

/// The evdev event type, coarsely: only axes, buttons and frame ends matter here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// `EV_ABS`: an absolute axis moved; `value` is the raw axis position.
    Abs,
    /// `EV_KEY`: a key or button; `value` 0 released, 1 pressed, 2 auto-repeat.
    Key,
    /// `EV_SYN`: `code` [`SYN_REPORT`] ends a frame of simultaneous changes.
    Syn,
    /// Anything else (`EV_MSC`, `EV_REL`, ...): ignored.
    Other,
}

/// `EV_SYN` code that ends a frame.
pub const SYN_REPORT: u16 = 0;

/// One input event as read from the device, without its timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawEvent {
    /// The event type.
    pub kind: EventKind,
    /// The code within the type (`ABS_X`, `BTN_TRIGGER`, `SYN_REPORT`, ...).
    pub code: u16,
    /// The value (axis position, button state).
    pub value: i32,
}

impl RawEvent {
    /// An `EV_ABS` event: axis `code` at raw position `value`.
    pub const fn abs(code: u16, value: i32) -> Self {
        Self {
            kind: EventKind::Abs,
            code,
            value,
        }
    }

    /// An `EV_KEY` event: button `code` pressed or released.
    pub const fn key(code: u16, pressed: bool) -> Self {
        Self {
            kind: EventKind::Key,
            code,
            value: pressed as i32,
        }
    }

    /// The `SYN_REPORT` that ends a frame.
    pub const fn syn_report() -> Self {
        Self {
            kind: EventKind::Syn,
            code: SYN_REPORT,
            value: 0,
        }
    }
}

/// Why a source could not deliver events.
#[derive(Debug)]
#[non_exhaustive]
pub enum SourceError {
    /// The device is gone (`ENODEV`: unplugged, or its node vanished). Permanent.
    Gone,
    /// Any other I/O error; the device may still be there.
    Io(std::io::Error),
}

impl fmt::Display for SourceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceError::Gone => f.write_str("input device is gone"),
            SourceError::Io(e) => write!(f, "input device read failed: {e}"),
        }
    }
}

impl std::error::Error for SourceError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SourceError::Gone => None,
            SourceError::Io(e) => Some(e),
        }
    }
}

/// A non-blocking supply of input events with the axis ranges of its device.
pub trait EventSource {
    /// Appends every event available now to `out`, in order, without blocking; appends
    /// nothing when there is none.
    ///
    /// # Errors
    /// [`SourceError::Gone`] once the device is unplugged, [`SourceError::Io`] for other
    /// failures. Events appended before an error may be discarded by the caller.
    fn poll(&mut self, out: &mut Vec<RawEvent>) -> Result<(), SourceError>;

    /// `(minimum, maximum)` raw range of absolute axis `code` (the kernel's absinfo), or
    /// `None` if the device has no such axis.
    fn abs_range(&self, code: u16) -> Option<(i32, i32)>;
}

impl<S: EventSource + ?Sized> EventSource for &mut S {
    fn poll(&mut self, out: &mut Vec<RawEvent>) -> Result<(), SourceError> {
        (**self).poll(out)
    }
    fn abs_range(&self, code: u16) -> Option<(i32, i32)> {
        (**self).abs_range(code)
    }
}

impl<S: EventSource + ?Sized> EventSource for Box<S> {
    fn poll(&mut self, out: &mut Vec<RawEvent>) -> Result<(), SourceError> {
        (**self).poll(out)
    }
    fn abs_range(&self, code: u16) -> Option<(i32, i32)> {
        (**self).abs_range(code)
    }
}
