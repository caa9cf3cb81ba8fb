//! Hardware-abstraction traits for the helicopter rig: encoder counts in, motor volts out.
//!
//! This crate holds only traits and small `Copy` types, so that every backend (the simulated
//! rig, a Quanser/DAQ card, a serial bridge) and every consumer (the real-time engine, tools,
//! tests) agree on one vocabulary without pulling in each other's dependencies.
//!
//! Units are part of every name: encoder readings are raw quadrature counts (the consumer
//! converts them to radians with its own counts-per-revolution and sign), motor commands are
//! volts at the DAC (before the amplifier gain), IMU values are SI-ish as the board reports them.
//!
//! Errors carry no allocation ([`HalError`] is `Copy`, its detail a `&'static str`), so a
//! backend can fail inside a hard real-time loop without touching the heap.
//!
//! The crate is `#![no_std]`; the default `alloc` feature adds the `Box<R>` forwarding impls.

#![no_std]
#![deny(unsafe_code)]

#[cfg(feature = "alloc")]
extern crate alloc;

use core::fmt;

/// What went wrong, coarsely: what a supervisor needs to decide between retry, hold and stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The link to the hardware is gone (device unplugged, card not answering). Usually fatal
    /// for the run: the supervisor should stop the motors and end.
    LinkLost,
    /// A value was delivered but is older than the backend's freshness limit.
    Stale,
    /// A value is outside what the hardware can represent or what makes physical sense
    /// (a non-finite command, a state that became non-finite in a simulator).
    OutOfRange,
    /// An operating-system or bus I/O error.
    Io,
    /// The backend did not answer within its read or write timeout.
    Timeout,
    /// The device answered with something that does not parse (framing, checksum, length).
    Protocol,
    /// The hardware's own watchdog stopped the motors: it was not fed in time (the host
    /// stalled, or the link dropped commands).
    WatchdogTripped,
    /// The device reports a fault of its own and has stopped the motors (an I/O board's fault
    /// flag, a card's error state).
    DeviceFault,
    /// The encoder interface reports an error (a quadrature error, a counter that cannot be
    /// read): the angles cannot be trusted.
    EncoderFault,
    /// Anything else; see [`HalError::detail`].
    Other,
}

impl ErrorKind {
    /// A short lower-case name, stable for logs: `"link lost"`, `"stale"`, ...
    pub const fn as_str(self) -> &'static str {
        match self {
            ErrorKind::LinkLost => "link lost",
            ErrorKind::Stale => "stale",
            ErrorKind::OutOfRange => "out of range",
            ErrorKind::Io => "i/o",
            ErrorKind::Timeout => "timeout",
            ErrorKind::Protocol => "protocol",
            ErrorKind::WatchdogTripped => "watchdog tripped",
            ErrorKind::DeviceFault => "device fault",
            ErrorKind::EncoderFault => "encoder fault",
            ErrorKind::Other => "other",
        }
    }
}

impl ErrorKind {
    /// Every kind, in the order of their codes (1..).
    pub const ALL: [ErrorKind; 10] = [
        ErrorKind::LinkLost,
        ErrorKind::Stale,
        ErrorKind::OutOfRange,
        ErrorKind::Io,
        ErrorKind::Timeout,
        ErrorKind::Protocol,
        ErrorKind::WatchdogTripped,
        ErrorKind::DeviceFault,
        ErrorKind::EncoderFault,
        ErrorKind::Other,
    ];

    /// A stable code for logs, 1..=10 (0 is left for "no error").
    pub fn code(self) -> u8 {
        Self::ALL
            .iter()
            .position(|k| *k == self)
            .map_or(0, |i| i as u8 + 1)
    }

    /// The kind of a [`ErrorKind::code`]; `None` for 0 or an unknown code.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code).checked_sub(1)?).copied()
    }
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A HAL failure: a kind and a static description. `Copy`, never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HalError {
    /// The category, for decisions.
    pub kind: ErrorKind,
    /// A human-readable detail for logs, e.g. `"motor command is not finite"`.
    pub detail: &'static str,
}

impl HalError {
    /// An error of `kind` with `detail`.
    pub const fn new(kind: ErrorKind, detail: &'static str) -> Self {
        Self { kind, detail }
    }
}

impl fmt::Display for HalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.detail.is_empty() {
            write!(f, "hal error: {}", self.kind)
        } else {
            write!(f, "hal error ({}): {}", self.kind, self.detail)
        }
    }
}

impl core::error::Error for HalError {}

/// Raw quadrature encoder counts (x4 decoding), as the counter hardware reports them.
///
/// Counts are zero at power-up (the lab rig: the helicopter resting on the table) and are
/// signed; travel is continuous (slip ring) and winds past one revolution. Scale and sign are
/// the consumer's business: on the lab rig travel is `+2 pi / 8192` rad per count, pitch
/// `+2 pi / 4096`, elevation `-2 pi / 4096`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EncoderCounts {
    /// Travel encoder, counts.
    pub travel: i32,
    /// Pitch encoder, counts.
    pub pitch: i32,
    /// Elevation encoder, counts.
    pub elevation: i32,
}

/// One IMU reading (MPU-9250 via the Arduino bridge), in the sensor frame as delivered: the
/// consumer applies the axis remap to the helicopter frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Accelerometer x, y, z, m/s^2.
    pub accel_m_per_s2: [f32; 3],
    /// Gyroscope x, y, z, rad/s.
    pub gyro_rad_per_s: [f32; 3],
    /// Magnetometer x, y, z, microtesla.
    pub mag_ut: [f32; 3],
    /// Die temperature, degrees Celsius.
    pub temperature_c: f32,
    /// `true` if this sample arrived since the previous [`Rig::read`]; `false` if it is the
    /// last known sample repeated (the IMU runs slower than the control loop).
    pub fresh: bool,
}

/// Everything the rig measured at one read.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigSample {
    /// Encoder counts.
    pub counts: EncoderCounts,
    /// IMU reading, `None` if the backend has no IMU (or it never answered).
    pub imu: Option<ImuSample>,
    /// The rig's own time from the sample the previous read returned to this one, µs: 0 when
    /// no new sample came (the counts are the previous ones again), `None` when the backend
    /// does not know (the simulated rig, whose sample is always taken at the read). A serial
    /// board stamps its samples, so a consumer can tell a sample that is older than the time
    /// since its last read (after a stall) from a fresh one.
    pub board_elapsed_us: Option<u32>,
}

/// Voltages for both motors, in volts: what the controller mixes, what the plant is driven
/// with, what a rig is commanded (at the DAC, before the amplifier gain).
///
/// The HAL passes them on as given; saturation to the DAC range (the lab template: +-5 V) is
/// the engine's job, a backend may additionally clamp to what its hardware can output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorVolts {
    /// Front motor, V.
    pub front: f64,
    /// Back motor, V.
    pub back: f64,
}

impl MotorVolts {
    /// Both motors at 0 V.
    pub const ZERO: MotorVolts = MotorVolts {
        front: 0.0,
        back: 0.0,
    };

    /// Front and back, V.
    pub const fn new(front: f64, back: f64) -> Self {
        Self { front, back }
    }

    /// From the sum `V_s` and difference `V_d` (V): `V_f = (V_s + V_d)/2`, `V_b = (V_s - V_d)/2`.
    pub fn from_sum_diff(v_s: f64, v_d: f64) -> Self {
        Self {
            front: 0.5 * (v_s + v_d),
            back: 0.5 * (v_s - v_d),
        }
    }

    /// `V_s = V_f + V_b`, V.
    pub fn sum(self) -> f64 {
        self.front + self.back
    }

    /// `V_d = V_f - V_b`, V.
    pub fn diff(self) -> f64 {
        self.front - self.back
    }

    /// `true` if both voltages are finite (not NaN or infinite).
    pub fn is_finite(&self) -> bool {
        self.front.is_finite() && self.back.is_finite()
    }
}

/// The helicopter rig: read encoders (and the IMU), command the two motors.
///
/// Implementations must not block longer than their documented timeouts, so that a real-time
/// loop can call them every period. A failed call leaves the rig in a defined state: a failed
/// [`Rig::write_motors`] must not leave a half-applied command the backend does not report.
pub trait Rig {
    /// The latest sample; never blocks longer than the backend's read timeout.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if the hardware did not answer in time, [`ErrorKind::LinkLost`]
    /// if the device is gone, [`ErrorKind::Stale`] if only old data is available,
    /// [`ErrorKind::Protocol`]/[`ErrorKind::Io`] for transport failures,
    /// [`ErrorKind::OutOfRange`] if the reading is impossible.
    fn read(&mut self) -> Result<RigSample, HalError>;

    /// Commands both motors (volts at the DAC).
    ///
    /// # Errors
    /// [`ErrorKind::OutOfRange`] for a command the backend refuses (e.g. non-finite; a backend
    /// that refuses a command should put the motors to 0 V), or a transport error as for
    /// [`Rig::read`].
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError>;

    /// Best effort: both motors to 0 V. The default writes [`MotorVolts::ZERO`].
    ///
    /// Called on every shutdown path, including after other errors; backends with a separate
    /// safe-stop mechanism (amplifier enable line, watchdog) should override it.
    ///
    /// # Errors
    /// As for [`Rig::write_motors`]; the caller can do little more than log it.
    fn stop_motors(&mut self) -> Result<(), HalError> {
        self.write_motors(MotorVolts::ZERO)
    }

    /// Tells the hardware whether motor commands may move the motors. A backend with its own
    /// arming (the serial I/O board, whose watchdog starts at arming) forwards it; the default
    /// does nothing. Called by the supervisor's loop on every change between disarmed (and
    /// fault) and armed (armed, flying, landing).
    ///
    /// # Errors
    /// A transport error as for [`Rig::write_motors`].
    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        let _ = armed;
        Ok(())
    }

    /// The line's counters and recent bad-frame rate; `None` for a backend without a line
    /// (the default). Cheap: called every tick.
    fn link_stats(&self) -> Option<LinkStats> {
        None
    }

    /// Whether the rig's own hardware clock paces the loop (a card's encoder task sampling
    /// at the loop rate): the loop then does not sleep to its own deadlines but waits in
    /// [`Rig::wait_for_sample`]. `false` (the default) for a rig read on the loop's clock.
    fn paces_loop(&self) -> bool {
        false
    }

    /// For a rig that [paces the loop](Rig::paces_loop): blocks until the rig's next sample
    /// is there (no longer than the backend's timeout), for the next [`Rig::read`] to
    /// return. A failure is reported by that read. The default does nothing.
    fn wait_for_sample(&mut self) {}

    /// Writes what the backend knows of its last error beyond [`HalError::detail`] (a
    /// card's own error text), for the end of a run; writes nothing by default. Not for the
    /// tick path: the caller may allocate.
    ///
    /// # Errors
    /// Only those of `out`.
    fn write_error_detail(&self, out: &mut dyn fmt::Write) -> fmt::Result {
        let _ = out;
        Ok(())
    }
}

/// What a backend with a line (the serial I/O board) saw on it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkStats {
    /// Samples received intact.
    pub samples: u64,
    /// Frames rejected for a checksum mismatch.
    pub crc_errors: u64,
    /// Frames rejected for anything else (framing, length, version, unexpected type).
    pub frame_errors: u64,
    /// Samples the board sent that never arrived (inferred from its clock).
    pub lost_samples: u64,
    /// Reconnections (only ever while disarmed).
    pub reconnects: u64,
    /// Bad frames (checksum, framing) and lost ones (a gap in the board's clock, once per
    /// gap) against intact samples over the backend's recent window, 0..1.
    pub error_rate: f64,
}

impl<R: Rig + ?Sized> Rig for &mut R {
    fn read(&mut self) -> Result<RigSample, HalError> {
        (**self).read()
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        (**self).write_motors(cmd)
    }
    fn stop_motors(&mut self) -> Result<(), HalError> {
        (**self).stop_motors()
    }
    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        (**self).set_armed(armed)
    }
    fn link_stats(&self) -> Option<LinkStats> {
        (**self).link_stats()
    }
    fn paces_loop(&self) -> bool {
        (**self).paces_loop()
    }
    fn wait_for_sample(&mut self) {
        (**self).wait_for_sample()
    }
    fn write_error_detail(&self, out: &mut dyn fmt::Write) -> fmt::Result {
        (**self).write_error_detail(out)
    }
}

#[cfg(feature = "alloc")]
impl<R: Rig + ?Sized> Rig for alloc::boxed::Box<R> {
    fn read(&mut self) -> Result<RigSample, HalError> {
        (**self).read()
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        (**self).write_motors(cmd)
    }
    fn stop_motors(&mut self) -> Result<(), HalError> {
        (**self).stop_motors()
    }
    fn set_armed(&mut self, armed: bool) -> Result<(), HalError> {
        (**self).set_armed(armed)
    }
    fn link_stats(&self) -> Option<LinkStats> {
        (**self).link_stats()
    }
    fn paces_loop(&self) -> bool {
        (**self).paces_loop()
    }
    fn wait_for_sample(&mut self) {
        (**self).wait_for_sample()
    }
    fn write_error_detail(&self, out: &mut dyn fmt::Write) -> fmt::Result {
        (**self).write_error_detail(out)
    }
}

/// One joystick reading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JoystickSample {
    /// X axis, dimensionless in [-1, 1] (raw: no dead zone or gain applied).
    pub x: f64,
    /// Y axis, dimensionless in [-1, 1] (raw: no sign flip applied).
    pub y: f64,
    /// Button bitmask, bit `i` set while button `i` is pressed (see [`buttons`] for the
    /// logical buttons the daemon acts on).
    pub buttons: u32,
}

/// Logical joystick buttons in [`JoystickSample::buttons`]: a backend maps the device's own
/// buttons (from the config) onto these bits.
pub mod buttons {
    /// Arm the rig (when it does not arm by itself).
    pub const ARM: u32 = 1 << 0;
    /// Land.
    pub const LAND: u32 = 1 << 1;
    /// Emergency: cut the motors now.
    pub const CUT: u32 = 1 << 2;
}

/// A joystick (the lab: polled at 100 Hz).
pub trait Joystick {
    /// The newest sample, if one arrived since the last call; never blocks longer than the
    /// backend's read timeout.
    ///
    /// Returns `Ok(None)` when there is no new sample (the consumer keeps the previous one).
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] if the device is gone, or a transport error.
    fn read(&mut self) -> Result<Option<JoystickSample>, HalError>;
}

impl<J: Joystick + ?Sized> Joystick for &mut J {
    fn read(&mut self) -> Result<Option<JoystickSample>, HalError> {
        (**self).read()
    }
}

#[cfg(feature = "alloc")]
impl<J: Joystick + ?Sized> Joystick for alloc::boxed::Box<J> {
    fn read(&mut self) -> Result<Option<JoystickSample>, HalError> {
        (**self).read()
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::{boxed::Box, string::ToString};

    #[derive(Debug, Default)]
    struct Recorder {
        last: Option<MotorVolts>,
        reads: u32,
    }

    impl Rig for Recorder {
        fn read(&mut self) -> Result<RigSample, HalError> {
            self.reads += 1;
            Ok(RigSample {
                counts: EncoderCounts {
                    travel: self.reads as i32,
                    ..EncoderCounts::default()
                },
                imu: None,
                board_elapsed_us: None,
            })
        }
        fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
            self.last = Some(cmd);
            Ok(())
        }
    }

    fn drive<R: Rig>(mut rig: R) -> RigSample {
        rig.write_motors(MotorVolts::new(1.0, 2.0)).unwrap();
        rig.stop_motors().unwrap();
        rig.read().unwrap()
    }

    #[test]
    fn default_stop_writes_zero_through_forwarding_impls() {
        let mut r = Recorder::default();
        assert_eq!(drive(&mut r).counts.travel, 1);
        assert_eq!(r.last, Some(MotorVolts::ZERO));

        let mut boxed: Box<dyn Rig> = Box::new(Recorder::default());
        assert_eq!(drive(&mut boxed).counts.travel, 1);
        assert_eq!(drive(boxed).counts.travel, 2);
    }

    #[test]
    fn error_codes_round_trip_and_are_distinct() {
        for (i, k) in ErrorKind::ALL.iter().enumerate() {
            assert_eq!(usize::from(k.code()), i + 1);
            assert_eq!(ErrorKind::from_code(k.code()), Some(*k));
        }
        assert_eq!(ErrorKind::from_code(0), None);
        assert_eq!(ErrorKind::from_code(11), None);
    }

    #[test]
    fn error_display_has_kind_and_detail() {
        let e = HalError::new(ErrorKind::OutOfRange, "motor command is not finite");
        assert_eq!(
            e.to_string(),
            "hal error (out of range): motor command is not finite"
        );
        assert_eq!(
            HalError::new(ErrorKind::Timeout, "").to_string(),
            "hal error: timeout"
        );
        let _: &dyn core::error::Error = &e;
    }

    #[test]
    fn motor_command_helpers() {
        assert_eq!(MotorVolts::ZERO, MotorVolts::default());
        assert!(MotorVolts::new(1.0, -1.0).is_finite());
        assert!(!MotorVolts::new(f64::NAN, 0.0).is_finite());
        assert!(!MotorVolts::new(0.0, f64::INFINITY).is_finite());
    }

    struct OneShot(Option<JoystickSample>);
    impl Joystick for OneShot {
        fn read(&mut self) -> Result<Option<JoystickSample>, HalError> {
            Ok(self.0.take())
        }
    }

    #[test]
    fn joystick_forwarding() {
        let s = JoystickSample {
            x: 0.5,
            y: -1.0,
            buttons: 0b10,
        };
        let mut j: Box<dyn Joystick> = Box::new(OneShot(Some(s)));
        fn poll<J: Joystick>(mut j: J) -> Option<JoystickSample> {
            j.read().unwrap()
        }
        assert_eq!(poll(&mut j), Some(s));
        assert_eq!(j.read().unwrap(), None);
    }
}
