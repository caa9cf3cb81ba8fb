//! Joystick axis shaping: dead zone, rescaling, per-axis gain and sign.

use crate::error::{SettingsError, finite, non_negative};

/// Shaping of one joystick axis, as in the lab's Simulink template: a dead zone of `+-0.1`
/// followed by a gain of `10/9`, so that full deflection still maps to `+-1`; then a per-axis
/// scale (to the reference's unit) and sign.
///
/// `shape(raw) = sign * scale * s(clamp(raw, -1, 1))` with
/// `s(r) = 0` for `|r| <= dead_zone`, else `signum(r) * (|r| - dead_zone) * gain`.
/// A non-finite raw value gives 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JoystickShaping {
    /// Half-width of the dead zone, in raw joystick units (`[0, 1)`); 0.1 in the lab.
    pub dead_zone: f64,
    /// Gain applied after the dead zone; `1 / (1 - dead_zone)` (10/9 in the lab) maps 1 to 1.
    pub gain: f64,
    /// Per-axis scale from shaped units to the unit of the reference this axis drives
    /// (rad for a pitch reference, rad/s for a rate reference, 1 for the feedforward mode).
    pub scale: f64,
    /// Flips the sign (the lab's init file has -1 on the y axis).
    pub invert: bool,
}

impl Default for JoystickShaping {
    /// Dead zone 0.1, gain 10/9, scale 1, not inverted.
    fn default() -> Self {
        Self {
            dead_zone: 0.1,
            gain: 10.0 / 9.0,
            scale: 1.0,
            invert: false,
        }
    }
}

impl JoystickShaping {
    /// The lab's dead zone and gain with a per-axis `scale` and sign.
    pub fn with_scale(scale: f64, invert: bool) -> Self {
        Self {
            scale,
            invert,
            ..Self::default()
        }
    }

    /// Checks that the fields are usable (finite, `0 <= dead_zone < 1`, `gain >= 0`).
    ///
    /// # Errors
    /// The first offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        non_negative("dead_zone", self.dead_zone)?;
        if self.dead_zone >= 1.0 {
            return Err(SettingsError::new("dead_zone", "must be < 1"));
        }
        non_negative("gain", self.gain)?;
        finite("scale", self.scale)
    }

    /// Shapes a raw axis value (nominally in `[-1, 1]`).
    pub fn shape(&self, raw: f64) -> f64 {
        if !raw.is_finite() {
            return 0.0;
        }
        let r = raw.clamp(-1.0, 1.0);
        let magnitude = r.abs();
        if magnitude <= self.dead_zone {
            return 0.0;
        }
        let shaped = r.signum() * (magnitude - self.dead_zone) * self.gain * self.scale;
        let out = if self.invert { -shaped } else { shaped };
        if out.is_finite() { out } else { 0.0 }
    }
}
