//! References and the elevation-angle hold.

use crate::error::{SettingsError, positive};

/// The elevation reference: a rate (what the joystick's y axis gives and what the LQR modes
/// control) or an angle (lift-off, landing, hold).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ElevationRef {
    /// Elevation rate reference `e_dot_c`, rad/s.
    Rate(f64),
    /// Elevation angle target, rad (0 is the arm horizontal).
    Angle(f64),
}

impl Default for ElevationRef {
    /// `Rate(0.0)`: hold the current elevation.
    fn default() -> Self {
        ElevationRef::Rate(0.0)
    }
}

/// The references for one tick. Which fields a mode reads:
///
/// | mode          | `pitch_rad` | `elevation` | `travel_rate_rad_per_s` | `joystick_xy` |
/// |---------------|:-----------:|:-----------:|:-----------------------:|:-------------:|
/// | `Feedforward` |             |             |                         | yes           |
/// | `Pd`          | yes         | yes         |                         |               |
/// | `PdTravel`    |             | yes         | yes                     |               |
/// | `Lqr`, `LqrI` | yes         | yes         |                         |               |
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct References {
    /// Pitch reference `p_c`, rad.
    pub pitch_rad: f64,
    /// Elevation reference (rate or angle).
    pub elevation: ElevationRef,
    /// Travel-rate reference `lambda_dot_c`, rad/s.
    pub travel_rate_rad_per_s: f64,
    /// The two shaped joystick axes `[x, y]` (dimensionless, after [`crate::JoystickShaping`]),
    /// read only by [`crate::Mode::Feedforward`]: `V_d = gain_d * x`, `V_s = V_s_star + gain_s * y`.
    pub joystick_xy: [f64; 2],
}

/// Configuration of [`ElevationHold`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElevationHoldConfig {
    /// Proportional gain from angle error to rate command, 1/s.
    pub gain_per_s: f64,
    /// Bound on the rate command, rad/s.
    pub max_rate_rad_per_s: f64,
    /// Slew limit on the rate command, rad/s^2 (`f64::INFINITY` disables it).
    pub max_accel_rad_per_s2: f64,
}

impl Default for ElevationHoldConfig {
    /// Gain 1.0 /s, max rate 0.3 rad/s, max acceleration 1.0 rad/s^2.
    fn default() -> Self {
        Self {
            gain_per_s: 1.0,
            max_rate_rad_per_s: 0.3,
            max_accel_rad_per_s2: 1.0,
        }
    }
}

impl ElevationHoldConfig {
    /// Checks the fields.
    ///
    /// # Errors
    /// A non-positive or non-finite gain or rate bound, or a non-positive (or NaN)
    /// acceleration bound (`+inf` is allowed).
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive("elevation_hold.gain_per_s", self.gain_per_s)?;
        positive("elevation_hold.max_rate_rad_per_s", self.max_rate_rad_per_s)?;
        if self.max_accel_rad_per_s2.is_nan() || self.max_accel_rad_per_s2 <= 0.0 {
            return Err(SettingsError::new(
                "elevation_hold.max_accel_rad_per_s2",
                "must be > 0 (infinity disables the slew limit)",
            ));
        }
        Ok(())
    }
}

/// Outer loop on the elevation angle, for the modes that control the elevation rate:
/// `e_dot_c = clamp(k (e_target - e), +-max_rate)`, then slew-limited to
/// `|delta e_dot_c| <= max_accel * dt_s` per tick.
///
/// The slew limiter's state is the last rate command; [`ElevationHold::set_rate_command`]
/// lets a controller keep it equal to a directly given rate so that switching from a rate to
/// an angle reference is bumpless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElevationHold {
    config: ElevationHoldConfig,
    max_step_rad_per_s: f64,
    rate_cmd_rad_per_s: f64,
}

impl ElevationHold {
    /// A hold running at the period `dt_s` (s), starting from a zero rate command.
    ///
    /// # Errors
    /// Invalid config or `dt_s` not finite and positive.
    pub fn new(config: ElevationHoldConfig, dt_s: f64) -> Result<Self, SettingsError> {
        config.validate()?;
        positive("dt_s", dt_s)?;
        Ok(Self {
            config,
            max_step_rad_per_s: config.max_accel_rad_per_s2 * dt_s,
            rate_cmd_rad_per_s: 0.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ElevationHoldConfig {
        &self.config
    }

    /// The last rate command, rad/s.
    pub fn rate_command(&self) -> f64 {
        self.rate_cmd_rad_per_s
    }

    /// Sets the slew limiter's state (rad/s); non-finite values are ignored.
    pub fn set_rate_command(&mut self, rate_rad_per_s: f64) {
        if rate_rad_per_s.is_finite() {
            self.rate_cmd_rad_per_s = rate_rad_per_s;
        }
    }

    /// Resets the rate command to 0.
    pub fn reset(&mut self) {
        self.rate_cmd_rad_per_s = 0.0;
    }

    /// The rate command (rad/s) this tick would give for the target and measured elevation
    /// (rad), without changing the state.
    pub fn command(&self, target_rad: f64, elevation_rad: f64) -> f64 {
        let max_rate = self.config.max_rate_rad_per_s;
        let desired =
            (self.config.gain_per_s * (target_rad - elevation_rad)).clamp(-max_rate, max_rate);
        let step = (desired - self.rate_cmd_rad_per_s)
            .clamp(-self.max_step_rad_per_s, self.max_step_rad_per_s);
        self.rate_cmd_rad_per_s + step
    }

    /// One tick: the rate command (rad/s), stored as the new slew-limiter state if finite.
    pub fn step(&mut self, target_rad: f64, elevation_rad: f64) -> f64 {
        let cmd = self.command(target_rad, elevation_rad);
        self.set_rate_command(cmd);
        cmd
    }
}
