//! The real device: an `evdev::Device` read non-blocking.

use std::io;
use std::path::{Path, PathBuf};

use evdev::{AbsoluteAxisCode, Device, EventType, KeyCode};
use heli_hal::{ErrorKind, HalError};

use crate::mapping::ABS_CODE_COUNT;
use crate::source::{EventKind, EventSource, RawEvent, SourceError};

/// Upper bound on kernel reads per [`EventSource::poll`], so that a device flooding events
/// cannot keep the reader in one call forever (the rest waits for the next poll).
const MAX_READS_PER_POLL: usize = 64;

/// An evdev device node (`/dev/input/eventN`) opened non-blocking.
///
/// The axis ranges are read once at open. The device's state at open (every axis position,
/// every pressed button) is delivered as the first [`EventSource::poll`]'s events, ended by a
/// `SYN_REPORT`, so the first sample shows where the stick is without waiting for it to move.
#[derive(Debug)]
pub struct DeviceSource {
    device: Device,
    path: PathBuf,
    ranges: [Option<(i32, i32)>; ABS_CODE_COUNT as usize],
    pending: Vec<RawEvent>,
}

fn open_error(e: &io::Error) -> HalError {
    match (e.kind(), e.raw_os_error()) {
        (io::ErrorKind::NotFound, _) => {
            HalError::new(ErrorKind::LinkLost, "joystick device node not found")
        }
        (_, Some(libc::ENODEV | libc::ENXIO)) => {
            HalError::new(ErrorKind::LinkLost, "joystick device not present")
        }
        (io::ErrorKind::PermissionDenied, _) => HalError::new(
            ErrorKind::Io,
            "permission denied opening the joystick (is the user in the input group?)",
        ),
        (_, Some(libc::ENOTTY | libc::EINVAL)) => {
            HalError::new(ErrorKind::Other, "not an evdev input device")
        }
        _ => HalError::new(ErrorKind::Io, "cannot open the joystick device"),
    }
}

fn read_error(path: &Path, e: io::Error) -> SourceError {
    // ENODEV is what the kernel returns once the device is unplugged; any other error with
    // the node gone from /dev is the same thing seen differently.
    if e.raw_os_error() == Some(libc::ENODEV) || !path.exists() {
        SourceError::Gone
    } else {
        SourceError::Io(e)
    }
}

impl DeviceSource {
    /// Opens the device node at `path` (read-write if allowed, else read-only) and puts it in
    /// non-blocking mode.
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] if there is no such node or device, [`ErrorKind::Io`] if
    /// access is denied or the kernel refuses, [`ErrorKind::Other`] if the path is not an
    /// evdev node.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, HalError> {
        let path = path.as_ref();
        let device = Device::open(path).map_err(|e| open_error(&e))?;
        device
            .set_nonblocking(true)
            .map_err(|_| HalError::new(ErrorKind::Io, "cannot make the joystick non-blocking"))?;

        let mut ranges = [None; ABS_CODE_COUNT as usize];
        let mut pending = Vec::new();
        if device.supported_events().contains(EventType::ABSOLUTE) {
            let infos = device.get_absinfo().map_err(|_| {
                HalError::new(ErrorKind::Io, "cannot read the joystick axis ranges")
            })?;
            for (code, info) in infos {
                if let Some(r) = ranges.get_mut(usize::from(code.0)) {
                    *r = Some((info.minimum(), info.maximum()));
                    pending.push(RawEvent::abs(code.0, info.value()));
                }
            }
        }
        if device.supported_keys().is_some() {
            let keys = device
                .get_key_state()
                .map_err(|_| HalError::new(ErrorKind::Io, "cannot read the joystick buttons"))?;
            pending.extend(keys.iter().map(|k| RawEvent::key(k.0, true)));
        }
        pending.push(RawEvent::syn_report());

        Ok(Self {
            device,
            path: path.to_owned(),
            ranges,
            pending,
        })
    }

    /// The device's name as the kernel reports it (e.g. `"Logitech Extreme 3D pro"`).
    pub fn name(&self) -> Option<&str> {
        self.device.name()
    }

    /// The node this was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `true` if the device reports button `code` (`EV_KEY`).
    pub fn has_button(&self, code: u16) -> bool {
        self.device
            .supported_keys()
            .is_some_and(|k| k.contains(KeyCode(code)))
    }
}

impl EventSource for DeviceSource {
    fn poll(&mut self, out: &mut Vec<RawEvent>) -> Result<(), SourceError> {
        out.append(&mut self.pending);
        for _ in 0..MAX_READS_PER_POLL {
            match self.device.fetch_events() {
                Ok(events) => {
                    let before = out.len();
                    out.extend(events.map(|ev| RawEvent {
                        kind: match ev.event_type() {
                            EventType::ABSOLUTE => EventKind::Abs,
                            EventType::KEY => EventKind::Key,
                            EventType::SYNCHRONIZATION => EventKind::Syn,
                            _ => EventKind::Other,
                        },
                        code: ev.code(),
                        value: ev.value(),
                    }));
                    if out.len() == before {
                        // A read that yielded nothing (a dropped block being resynced): try
                        // again at the next poll rather than spin here.
                        break;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(read_error(&self.path, e)),
            }
        }
        Ok(())
    }

    fn abs_range(&self, code: u16) -> Option<(i32, i32)> {
        self.ranges.get(usize::from(code)).copied().flatten()
    }
}

/// The evdev devices under `/dev/input` that have both `ABS_X` and `ABS_Y` (joysticks,
/// gamepads, but also touchpads and tablets), as `(node, name)`, sorted by node.
///
/// Nodes that cannot be opened (permissions) are left out silently, so an empty list may
/// mean "no access" as well as "no joystick".
pub fn find_joysticks() -> Vec<(PathBuf, String)> {
    let mut found: Vec<(PathBuf, String)> = evdev::enumerate()
        .filter(|(_, dev)| {
            dev.supported_absolute_axes().is_some_and(|axes| {
                axes.contains(AbsoluteAxisCode::ABS_X) && axes.contains(AbsoluteAxisCode::ABS_Y)
            })
        })
        .map(|(path, dev)| {
            let name = dev.name().unwrap_or("(unnamed)").to_owned();
            (path, name)
        })
        .collect();
    found.sort();
    found
}
