//! Linux evdev joystick backend of the HAL: a `/dev/input/eventN` device behind
//! [`heli_hal::Joystick`].
//!
//! # Mapping
//! An [`EvdevMapping`] names two absolute axes (`EV_ABS` codes, e.g. `ABS_X`, `ABS_RZ`) for
//! [`JoystickSample::x`]/[`JoystickSample::y`] and three buttons (`EV_KEY` codes, e.g.
//! `BTN_TRIGGER`) for the logical bits [`buttons::ARM`], [`buttons::LAND`] and
//! [`buttons::CUT`]. [`EvdevMapping::from_names`] parses the kernel's names (or plain codes)
//! from the config. A bit is set while its button's last value is non-zero (pressed or
//! auto-repeat); every other button of the device is ignored, so
//! [`JoystickSample::buttons`] only ever holds those three bits.
//!
//! # Normalisation
//! Each axis is mapped linearly from the device's absinfo range `[min, max]` onto `[-1, 1]`:
//! `min` to -1, `max` to +1, the midpoint `(min + max) / 2` to 0 (for `0..=255` the raw
//! rest value 128 gives +0.004: the dead zone of the consumer's shaping absorbs it). Values
//! outside the range are clamped; a degenerate range (`max <= min`) or an axis the device
//! does not have gives 0. No dead zone, gain or sign flip is applied here (that is the
//! reader's [`JoystickSample`] shaping). See [`normalise_axis`].
//!
//! # Samples
//! [`Joystick::read`] drains every pending event without blocking. It returns
//! `Ok(Some(sample))` if a frame ended (`SYN_REPORT`) or a mapped axis or button changed
//! since the last read, `Ok(None)` otherwise. Evdev only reports changes: a stick held still
//! produces no events at all, so a consumer that treats silence as loss should set a
//! [`EvdevJoystick::with_keepalive`] interval, which repeats the last sample when nothing
//! came for that long (the device is still known to be present: the read succeeded).
//! [`EvdevJoystick::open`] delivers the device's state at open as the first sample.
//!
//! # Unplug
//! An unplugged device makes the read fail with `ENODEV` (or fail after its node vanished);
//! [`Joystick::read`] then returns [`ErrorKind::LinkLost`] (`"joystick unplugged"`) and
//! keeps returning it without touching the device again: re-plugging needs a new
//! [`EvdevJoystick::open`] (the node may have a new number). Other read errors are
//! [`ErrorKind::Io`] and not sticky.
//!
//! Tests drive [`EvdevJoystick`] through the [`EventSource`] trait with scripted events;
//! [`DeviceSource`] is the real device.

mod device;
mod mapping;
mod source;

use std::time::{Duration, Instant};

use heli_hal::{ErrorKind, HalError, Joystick, JoystickSample, buttons};

pub use device::{DeviceSource, find_joysticks};
pub use mapping::{EvdevMapping, MappingError, MappingField};
pub use source::{EventKind, EventSource, RawEvent, SYN_REPORT, SourceError};

/// The error once the device is gone.
pub const UNPLUGGED: HalError = HalError::new(ErrorKind::LinkLost, "joystick unplugged");

/// Maps raw axis value `value` from `[min, max]` onto `[-1, 1]`: `min` to -1, `max` to 1, the
/// midpoint to 0, clamped outside; 0 if `max <= min`.
pub fn normalise_axis(value: i32, min: i32, max: i32) -> f64 {
    if max <= min {
        return 0.0;
    }
    let (v, lo, hi) = (f64::from(value), f64::from(min), f64::from(max));
    let centre = 0.5 * (lo + hi);
    let half_span = 0.5 * (hi - lo);
    ((v - centre) / half_span).clamp(-1.0, 1.0)
}

/// An evdev joystick: the latest axis positions and logical buttons of an [`EventSource`].
#[derive(Debug)]
pub struct EvdevJoystick<S: EventSource> {
    source: S,
    mapping: EvdevMapping,
    raw_x: Option<i32>,
    raw_y: Option<i32>,
    buttons: u32,
    keepalive: Option<Duration>,
    last_sample: Option<JoystickSample>,
    last_sent: Option<Instant>,
    events: Vec<RawEvent>,
    lost: bool,
}

impl EvdevJoystick<DeviceSource> {
    /// Opens the evdev node at `path` (e.g. `/dev/input/event5`, or a stable
    /// `/dev/input/by-id/...-event-joystick` link) non-blocking, with `mapping`.
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] if there is no such node or device, [`ErrorKind::Io`] if
    /// access is denied (the user needs read access, usually the `input` group),
    /// [`ErrorKind::Other`] if the path is not an evdev node or the device lacks one of the
    /// mapped axes or buttons (the detail says which).
    pub fn open(path: &str, mapping: EvdevMapping) -> Result<Self, HalError> {
        let source = DeviceSource::open(path)?;
        let missing = |detail| Err(HalError::new(ErrorKind::Other, detail));
        if source.abs_range(mapping.x_axis).is_none() {
            return missing("the joystick has no such x axis");
        }
        if source.abs_range(mapping.y_axis).is_none() {
            return missing("the joystick has no such y axis");
        }
        if !source.has_button(mapping.arm_button) {
            return missing("the joystick has no such arm button");
        }
        if !source.has_button(mapping.land_button) {
            return missing("the joystick has no such land button");
        }
        if !source.has_button(mapping.cut_button) {
            return missing("the joystick has no such cut button");
        }
        Ok(Self::new(source, mapping))
    }
}

impl<S: EventSource> EvdevJoystick<S> {
    /// A joystick reading `source` through `mapping`, without keepalive. Axes read 0 and
    /// buttons released until their first event.
    pub fn new(source: S, mapping: EvdevMapping) -> Self {
        Self {
            source,
            mapping,
            raw_x: None,
            raw_y: None,
            buttons: 0,
            keepalive: None,
            last_sample: None,
            last_sent: None,
            events: Vec::with_capacity(64),
            lost: false,
        }
    }

    /// Repeats the last sample from [`Joystick::read`] when no new one came for `interval`
    /// (`Duration::ZERO`: on every read), so a stick held still does not look silent. Only
    /// after a first sample, and never once the device is lost.
    #[must_use]
    pub fn with_keepalive(mut self, interval: Duration) -> Self {
        self.keepalive = Some(interval);
        self
    }

    /// The mapping in use.
    pub fn mapping(&self) -> &EvdevMapping {
        &self.mapping
    }

    /// The event source (for [`DeviceSource::name`] in logs).
    pub fn source(&self) -> &S {
        &self.source
    }

    /// `true` once the device is gone for good.
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    fn axis(&self, code: u16, raw: Option<i32>) -> f64 {
        match (raw, self.source.abs_range(code)) {
            (Some(v), Some((min, max))) => normalise_axis(v, min, max),
            _ => 0.0,
        }
    }

    /// Applies the events in `self.events`; `true` if a frame ended or mapped state changed.
    fn apply_events(&mut self) -> bool {
        let m = self.mapping;
        let mut report = false;
        for ev in &self.events {
            match ev.kind {
                EventKind::Abs => {
                    for (code, slot) in [(m.x_axis, &mut self.raw_x), (m.y_axis, &mut self.raw_y)] {
                        if ev.code == code && *slot != Some(ev.value) {
                            *slot = Some(ev.value);
                            report = true;
                        }
                    }
                }
                EventKind::Key => {
                    let pressed = ev.value != 0;
                    for (code, bit) in [
                        (m.arm_button, buttons::ARM),
                        (m.land_button, buttons::LAND),
                        (m.cut_button, buttons::CUT),
                    ] {
                        if ev.code == code && (self.buttons & bit != 0) != pressed {
                            self.buttons ^= bit;
                            report = true;
                        }
                    }
                }
                EventKind::Syn => report |= ev.code == SYN_REPORT,
                EventKind::Other => {}
            }
        }
        report
    }
}

impl<S: EventSource> Joystick for EvdevJoystick<S> {
    fn read(&mut self) -> Result<Option<JoystickSample>, HalError> {
        if self.lost {
            return Err(UNPLUGGED);
        }
        self.events.clear();
        match self.source.poll(&mut self.events) {
            Ok(()) => {}
            Err(SourceError::Gone) => {
                self.lost = true;
                return Err(UNPLUGGED);
            }
            Err(SourceError::Io(_)) => {
                return Err(HalError::new(ErrorKind::Io, "joystick read failed"));
            }
        }
        let now = Instant::now();
        if self.apply_events() {
            let sample = JoystickSample {
                x: self.axis(self.mapping.x_axis, self.raw_x),
                y: self.axis(self.mapping.y_axis, self.raw_y),
                buttons: self.buttons,
            };
            self.last_sample = Some(sample);
            self.last_sent = Some(now);
            return Ok(Some(sample));
        }
        if let (Some(interval), Some(sample), Some(sent)) =
            (self.keepalive, self.last_sample, self.last_sent)
            && now.duration_since(sent) >= interval
        {
            self.last_sent = Some(now);
            return Ok(Some(sample));
        }
        Ok(None)
    }
}

// The runtime's reader thread takes the joystick by value: it must be `Send`.
const _: () = {
    const fn is_send<T: Send>() {}
    is_send::<EvdevJoystick<DeviceSource>>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{HashMap, VecDeque};

    const ABS_X: u16 = 0x00;
    const ABS_Y: u16 = 0x01;
    const ABS_RZ: u16 = 0x05;
    const BTN_TRIGGER: u16 = 0x120;
    const BTN_THUMB: u16 = 0x121;
    const BTN_THUMB2: u16 = 0x122;
    const BTN_TOP: u16 = 0x123;

    const MAPPING: EvdevMapping = EvdevMapping {
        x_axis: ABS_X,
        y_axis: ABS_Y,
        arm_button: BTN_TRIGGER,
        land_button: BTN_THUMB,
        cut_button: BTN_THUMB2,
    };

    /// Each poll delivers the next scripted batch (nothing once the script is done).
    #[derive(Debug, Default)]
    struct Script {
        batches: VecDeque<Result<Vec<RawEvent>, SourceError>>,
        ranges: HashMap<u16, (i32, i32)>,
        polls: usize,
    }

    impl Script {
        fn new(ranges: &[(u16, (i32, i32))]) -> Self {
            Self {
                ranges: ranges.iter().copied().collect(),
                ..Self::default()
            }
        }
        fn then(mut self, events: &[RawEvent]) -> Self {
            self.batches.push_back(Ok(events.to_vec()));
            self
        }
        fn then_err(mut self, e: SourceError) -> Self {
            self.batches.push_back(Err(e));
            self
        }
    }

    impl EventSource for Script {
        fn poll(&mut self, out: &mut Vec<RawEvent>) -> Result<(), SourceError> {
            self.polls += 1;
            match self.batches.pop_front() {
                Some(Ok(events)) => {
                    out.extend(events);
                    Ok(())
                }
                Some(Err(e)) => Err(e),
                None => Ok(()),
            }
        }
        fn abs_range(&self, code: u16) -> Option<(i32, i32)> {
            self.ranges.get(&code).copied()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn normalisation_of_common_ranges() {
        // 0..255 (cheap USB sticks): ends to -1/+1, midpoint 127.5 to 0.
        assert_eq!(normalise_axis(0, 0, 255), -1.0);
        assert_eq!(normalise_axis(255, 0, 255), 1.0);
        assert!(close(normalise_axis(128, 0, 255), 0.5 / 127.5));
        assert!(close(normalise_axis(64, 0, 255), (64.0 - 127.5) / 127.5));
        // -32768..32767 (gamepads).
        assert_eq!(normalise_axis(-32768, -32768, 32767), -1.0);
        assert_eq!(normalise_axis(32767, -32768, 32767), 1.0);
        assert!(normalise_axis(0, -32768, 32767).abs() < 1e-4);
        assert!(close(
            normalise_axis(16384, -32768, 32767),
            16384.5 / 32767.5
        ));
        // 0..1023 (flight sticks, 10 bit).
        assert_eq!(normalise_axis(0, 0, 1023), -1.0);
        assert_eq!(normalise_axis(1023, 0, 1023), 1.0);
        assert!(close(normalise_axis(767, 0, 1023), (767.0 - 511.5) / 511.5));
        // Symmetric range: the centre is exactly 0.
        assert_eq!(normalise_axis(0, -100, 100), 0.0);
        assert_eq!(normalise_axis(50, -100, 100), 0.5);
    }

    #[test]
    fn normalisation_clamps_and_handles_degenerate_ranges() {
        assert_eq!(normalise_axis(300, 0, 255), 1.0);
        assert_eq!(normalise_axis(-5, 0, 255), -1.0);
        assert_eq!(normalise_axis(i32::MAX, i32::MIN, i32::MAX), 1.0);
        assert_eq!(normalise_axis(i32::MIN, i32::MIN, i32::MAX), -1.0);
        assert_eq!(normalise_axis(7, 7, 7), 0.0);
        assert_eq!(normalise_axis(7, 10, 0), 0.0);
        assert_eq!(normalise_axis(i32::MAX, 0, 0), 0.0);
    }

    #[test]
    fn axes_are_normalised_from_the_source_ranges() {
        let s = Script::new(&[
            (ABS_X, (0, 255)),
            (ABS_Y, (-32768, 32767)),
            (ABS_RZ, (0, 0)),
        ])
        .then(&[
            RawEvent::abs(ABS_X, 255),
            RawEvent::abs(ABS_Y, -32768),
            RawEvent::syn_report(),
        ])
        .then(&[RawEvent::abs(ABS_X, 0), RawEvent::syn_report()])
        .then(&[RawEvent::abs(ABS_X, 1000), RawEvent::abs(ABS_Y, 32767)]);
        let mut j = EvdevJoystick::new(s, MAPPING);
        assert_eq!(
            j.read().unwrap(),
            Some(JoystickSample {
                x: 1.0,
                y: -1.0,
                buttons: 0
            })
        );
        // Only x moved: y keeps its value.
        assert_eq!(
            j.read().unwrap(),
            Some(JoystickSample {
                x: -1.0,
                y: -1.0,
                buttons: 0
            })
        );
        // Out of range clamps; a changed value reports even before its SYN_REPORT.
        assert_eq!(
            j.read().unwrap(),
            Some(JoystickSample {
                x: 1.0,
                y: 1.0,
                buttons: 0
            })
        );

        // A degenerate range (ABS_RZ: 0..0) and an axis the device lacks both read 0.
        let s = Script::new(&[(ABS_RZ, (0, 0))]).then(&[
            RawEvent::abs(ABS_RZ, 5),
            RawEvent::abs(ABS_Y, 5),
            RawEvent::syn_report(),
        ]);
        let mut j = EvdevJoystick::new(
            s,
            EvdevMapping {
                x_axis: ABS_RZ,
                ..MAPPING
            },
        );
        assert_eq!(j.read().unwrap(), Some(JoystickSample::default()));
    }

    #[test]
    fn buttons_map_to_logical_bits_and_others_are_ignored() {
        let s = Script::new(&[(ABS_X, (0, 255)), (ABS_Y, (0, 255))])
            .then(&[RawEvent::key(BTN_TRIGGER, true), RawEvent::syn_report()])
            .then(&[
                RawEvent::key(BTN_THUMB, true),
                RawEvent::key(BTN_TOP, true),
                RawEvent::syn_report(),
            ])
            .then(&[
                RawEvent::key(BTN_TRIGGER, false),
                RawEvent::key(BTN_THUMB2, true),
                RawEvent {
                    kind: EventKind::Other,
                    code: BTN_THUMB,
                    value: 0,
                },
                RawEvent::syn_report(),
            ])
            .then(&[
                RawEvent {
                    kind: EventKind::Key,
                    code: BTN_THUMB2,
                    value: 2,
                },
                RawEvent::syn_report(),
            ])
            .then(&[
                RawEvent::key(BTN_THUMB, false),
                RawEvent::key(BTN_THUMB2, false),
                RawEvent::syn_report(),
            ])
            // An unmapped button alone changes nothing mapped and ends no frame: no sample.
            .then(&[RawEvent::key(BTN_TOP, false)]);
        let mut j = EvdevJoystick::new(s, MAPPING);
        let mut bits = || j.read().unwrap().map(|s| s.buttons);
        assert_eq!(bits(), Some(buttons::ARM));
        assert_eq!(bits(), Some(buttons::ARM | buttons::LAND));
        // An EV_MSC with a button's code is not a button event.
        assert_eq!(bits(), Some(buttons::LAND | buttons::CUT));
        // Auto-repeat (value 2) counts as pressed.
        assert_eq!(bits(), Some(buttons::LAND | buttons::CUT));
        assert_eq!(bits(), Some(0));
        assert_eq!(bits(), None);
    }

    #[test]
    fn nothing_new_is_none() {
        let s = Script::new(&[(ABS_X, (0, 255)), (ABS_Y, (0, 255))])
            .then(&[])
            .then(&[RawEvent::abs(ABS_X, 0), RawEvent::syn_report()])
            .then(&[])
            // The same value again, without a frame end: nothing changed.
            .then(&[RawEvent::abs(ABS_X, 0)])
            // A frame end alone (another axis moved): a sample, unchanged.
            .then(&[RawEvent::abs(ABS_RZ, 17), RawEvent::syn_report()]);
        let mut j = EvdevJoystick::new(s, MAPPING);
        assert_eq!(j.read().unwrap(), None);
        let first = j.read().unwrap().expect("a sample");
        assert_eq!(first.x, -1.0);
        assert_eq!(j.read().unwrap(), None);
        assert_eq!(j.read().unwrap(), None);
        assert_eq!(j.read().unwrap(), Some(first));
        assert_eq!(j.read().unwrap(), None);
        assert_eq!(j.source().polls, 6);
    }

    #[test]
    fn keepalive_repeats_the_last_sample() {
        let s = Script::new(&[(ABS_X, (0, 255)), (ABS_Y, (0, 255))])
            .then(&[])
            .then(&[RawEvent::abs(ABS_Y, 255), RawEvent::syn_report()]);
        let mut j = EvdevJoystick::new(s, MAPPING).with_keepalive(Duration::ZERO);
        // Nothing known yet: nothing to repeat.
        assert_eq!(j.read().unwrap(), None);
        let s = j.read().unwrap().expect("a sample");
        assert_eq!(s.y, 1.0);
        assert_eq!(j.read().unwrap(), Some(s));
        assert_eq!(j.read().unwrap(), Some(s));

        // A long interval does not repeat right away.
        let src = Script::new(&[(ABS_X, (0, 255))]).then(&[RawEvent::abs(ABS_X, 255)]);
        let mut j = EvdevJoystick::new(src, MAPPING).with_keepalive(Duration::from_secs(3600));
        assert!(j.read().unwrap().is_some());
        assert_eq!(j.read().unwrap(), None);
    }

    #[test]
    fn unplug_is_link_lost_and_stays_lost() {
        let s = Script::new(&[(ABS_X, (0, 255)), (ABS_Y, (0, 255))])
            .then(&[RawEvent::abs(ABS_X, 0), RawEvent::syn_report()])
            .then_err(SourceError::Gone)
            // Were the source to recover, the joystick must not.
            .then(&[RawEvent::abs(ABS_X, 255), RawEvent::syn_report()]);
        let mut j = EvdevJoystick::new(s, MAPPING).with_keepalive(Duration::ZERO);
        assert!(j.read().unwrap().is_some());
        assert!(!j.is_lost());
        let e = j.read().unwrap_err();
        assert_eq!(e.kind, ErrorKind::LinkLost);
        assert_eq!(e.detail, "joystick unplugged");
        assert!(j.is_lost());
        for _ in 0..3 {
            assert_eq!(j.read().unwrap_err(), UNPLUGGED);
        }
        // The source is not polled again once lost.
        assert_eq!(j.source().polls, 2);
    }

    #[test]
    fn other_io_errors_are_io_and_not_sticky() {
        let s = Script::new(&[(ABS_X, (0, 255)), (ABS_Y, (0, 255))])
            .then_err(SourceError::Io(std::io::Error::other("bus hiccup")))
            .then(&[RawEvent::abs(ABS_X, 255), RawEvent::syn_report()]);
        let mut j = EvdevJoystick::new(s, MAPPING);
        assert_eq!(j.read().unwrap_err().kind, ErrorKind::Io);
        assert!(!j.is_lost());
        assert_eq!(j.read().unwrap().map(|s| s.x), Some(1.0));
    }

    #[test]
    fn open_reports_missing_and_non_evdev_paths() {
        let e = EvdevJoystick::open("/nonexistent/heli-evdev-test/event0", MAPPING).unwrap_err();
        assert_eq!(e.kind, ErrorKind::LinkLost, "{e}");
        assert_eq!(e.detail, "joystick device node not found");

        let path =
            std::env::temp_dir().join(format!("heli-evdev-not-a-device-{}", std::process::id()));
        std::fs::write(&path, b"not an input device").unwrap();
        let e = EvdevJoystick::open(path.to_str().unwrap(), MAPPING).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(e.kind, ErrorKind::Other, "{e}");
        assert_eq!(e.detail, "not an evdev input device");
    }
}
