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

/// Bounds of [`ReferenceShaper`]: the largest share of the motor voltages each shaped
/// reference may use for its own acceleration, and what that buys through the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapingConfig {
    /// Pitch: the largest `V_d` of the feed-forward, V (`None`: pitch references unshaped).
    pub pitch_v_d_max_v: Option<f64>,
    /// Elevation rate: the largest `V_s_tilde` of the feed-forward, V (`None`: unshaped).
    pub elevation_v_s_max_v: Option<f64>,
    /// `K1`, rad/s^2 per V of `V_d`.
    pub k1: f64,
    /// `K2`, rad/s^2 per V of `V_s_tilde`.
    pub k2: f64,
    /// How far the feed-forward leads the trajectory the feedback follows, s: the motors'
    /// lag, so that the helicopter, which answers the feed-forward that much later, is where
    /// the feedback expects it (0: no lead; at most [`MAX_LEAD_TICKS`] periods).
    pub lead_s: f64,
}

/// The least fraction of a configured bound that [`ReferenceShaper::step_within`] lowers it
/// to: a rig with no headroom at all still gets (slow) steps.
pub const MIN_BOUND_FRACTION: f64 = 0.1;

/// The longest lead of [`ShapingConfig::lead_s`], in loop periods.
pub const MAX_LEAD_TICKS: usize = 128;

impl ShapingConfig {
    /// Checks the fields.
    ///
    /// # Errors
    /// A non-positive bound or model constant.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if let Some(v) = self.pitch_v_d_max_v {
            positive("shaping.pitch_v_d_max_v", v)?;
        }
        if let Some(v) = self.elevation_v_s_max_v {
            positive("shaping.elevation_v_s_max_v", v)?;
        }
        positive("k1", self.k1)?;
        positive("k2", self.k2)?;
        if !(self.lead_s.is_finite() && self.lead_s >= 0.0) {
            return Err(SettingsError::new(
                "shaping.feedforward_lead_s",
                "must be a finite number >= 0",
            ));
        }
        Ok(())
    }
}

/// One tick of shaped references: the trajectory the controller follows and the input that
/// makes the model follow it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Shaped {
    /// Pitch reference, rad.
    pub pitch_rad: f64,
    /// Its rate, rad/s.
    pub pitch_rate_rad_per_s: f64,
    /// Elevation-rate reference, rad/s.
    pub elevation_rate_rad_per_s: f64,
    /// Feed-forward `[V_s_tilde, V_d]`, V: `[e_ddot_ref / K2, p_ddot_ref / K1]`.
    pub feedforward_u: [f64; 2],
}

/// Turns steps of the pitch and elevation-rate references into the fastest trajectories the
/// model allows within [`ShapingConfig`]'s voltage bounds, with the matching feed-forward.
///
/// - Pitch (`p_ddot = K1 V_d`): the discrete time-optimal tracker of Han's tracking
///   differentiator (`fhan`), with `|p_ddot| <= K1 pitch_v_d_max_v`: a step becomes full
///   acceleration, then full braking, landing on the target without overshoot in the model,
///   and a moving target (the joystick) is followed the same way.
/// - Elevation rate (`e_ddot = K2 V_s_tilde`): a slew limit of `K2 elevation_v_s_max_v`.
///
/// An axis without a bound passes its reference through with no feed-forward. No allocation;
/// a non-finite reference leaves the state as it was (the controller's output is non-finite
/// then and its mixer writes 0 V).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceShaper {
    config: ShapingConfig,
    dt_s: f64,
    pitch_rad: f64,
    pitch_rate_rad_per_s: f64,
    elevation_rate_rad_per_s: f64,
    /// The lead in periods.
    lead_ticks: usize,
    /// The last `lead_ticks` trajectory points `[p, p_dot, e_dot]`, oldest at `next`.
    history: [[f64; 3]; MAX_LEAD_TICKS],
    next: usize,
    /// The pitch tracker's constants, from the bound and the period (`None`: unshaped).
    pitch: Option<Fhan>,
    /// The elevation-rate slew limit per period, `K2 elevation_v_s_max_v dt` (`None`:
    /// unshaped).
    elevation_max_step: Option<f64>,
    /// The configured bounds `[pitch_v_d_max_v, elevation_v_s_max_v]`, V (infinite where
    /// unshaped).
    bounds_v: [f64; 2],
}

/// `fhan`'s constants for a bound `r` and period `h`, computed once (as `fhan` computes
/// them, so the same bits).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fhan {
    h: f64,
    r: f64,
    /// `-r`.
    neg_r: f64,
    /// `r h`.
    d: f64,
    /// `h d`.
    d0: f64,
    /// `d d`.
    d_squared: f64,
    /// `8 r`.
    eight_r: f64,
}

impl Fhan {
    fn new(r: f64, h: f64) -> Self {
        let d = r * h;
        Self {
            h,
            r,
            neg_r: -r,
            d,
            d0: h * d,
            d_squared: d * d,
            eight_r: 8.0 * r,
        }
    }

    /// `fhan(x1, x2, r, h)`, bit for bit.
    #[inline]
    fn eval(&self, x1: f64, x2: f64) -> f64 {
        let Self {
            h,
            neg_r,
            d,
            d0,
            d_squared,
            eight_r,
            ..
        } = *self;
        let y = x1 + h * x2;
        let a0 = (d_squared + eight_r * y.abs()).sqrt();
        let a = if y.abs() > d0 {
            x2 + 0.5 * (a0 - d) * y.signum()
        } else {
            x2 + y / h
        };
        if a.abs() > d {
            neg_r * a.signum()
        } else {
            neg_r * a / d
        }
    }
}

impl ReferenceShaper {
    /// A shaper at the period `dt_s`, at rest at zero.
    ///
    /// # Errors
    /// Invalid bounds or period.
    pub fn new(config: ShapingConfig, dt_s: f64) -> Result<Self, SettingsError> {
        config.validate()?;
        positive("dt_s", dt_s)?;
        let lead = (config.lead_s / dt_s).round();
        if lead > MAX_LEAD_TICKS as f64 {
            return Err(SettingsError::new(
                "shaping.feedforward_lead_s",
                "must be at most 128 loop periods",
            ));
        }
        Ok(Self {
            config,
            dt_s,
            pitch_rad: 0.0,
            pitch_rate_rad_per_s: 0.0,
            elevation_rate_rad_per_s: 0.0,
            lead_ticks: lead as usize,
            history: [[0.0; 3]; MAX_LEAD_TICKS],
            next: 0,
            pitch: config
                .pitch_v_d_max_v
                .map(|v_d_max| Fhan::new(config.k1 * v_d_max, dt_s)),
            elevation_max_step: config
                .elevation_v_s_max_v
                .map(|v_s_max| config.k2 * v_s_max * dt_s),
            bounds_v: [
                config.pitch_v_d_max_v.unwrap_or(f64::INFINITY),
                config.elevation_v_s_max_v.unwrap_or(f64::INFINITY),
            ],
        })
    }

    /// The bounds.
    pub fn config(&self) -> &ShapingConfig {
        &self.config
    }

    /// Starts the trajectories from where the helicopter is (finite values only).
    pub fn reset(&mut self, pitch_rad: f64, pitch_rate_rad_per_s: f64, elevation_rate: f64) {
        if pitch_rad.is_finite() && pitch_rate_rad_per_s.is_finite() {
            self.pitch_rad = pitch_rad;
            self.pitch_rate_rad_per_s = pitch_rate_rad_per_s;
        }
        if elevation_rate.is_finite() {
            self.elevation_rate_rad_per_s = elevation_rate;
        }
        let point = [
            self.pitch_rad,
            self.pitch_rate_rad_per_s,
            self.elevation_rate_rad_per_s,
        ];
        self.history = [point; MAX_LEAD_TICKS];
    }

    /// One tick towards the commanded pitch `p_c` (rad) and elevation rate `e_dot_c` (rad/s).
    /// `elevation_is_command` false: `e_dot_c` is an inner loop's output (the elevation
    /// hold's, from the estimated elevation), already slew-limited and noisy, so it passes
    /// through (and the shaper follows it) with no feed-forward: differentiating it would feed
    /// encoder noise to the motors.
    pub fn step(&mut self, p_c: f64, e_dot_c: f64, elevation_is_command: bool) -> Shaped {
        self.step_within(p_c, e_dot_c, elevation_is_command, f64::INFINITY)
    }

    /// [`ReferenceShaper::step`] with the motors' headroom this tick, V: how far `V_s` and
    /// `V_d` can rise from what holds the helicopter before a motor saturates. A bound of
    /// [`ShapingConfig`] above it is lowered to it for this tick (to no less than
    /// [`MIN_BOUND_FRACTION`] of the configured bound): the pitch's both ways (a step
    /// accelerates and brakes), the elevation rate's upward only. So a rig that needs more
    /// voltage to hover than the model says gets slower steps rather than saturated motors,
    /// which would take from the lift the `V_d` the trajectory needs and sink the helicopter.
    /// A non-finite headroom is ignored.
    pub fn step_within(
        &mut self,
        p_c: f64,
        e_dot_c: f64,
        elevation_is_command: bool,
        headroom_v: f64,
    ) -> Shaped {
        let h = self.dt_s;
        let [pitch_bound, elevation_bound] = self.bounds_v;
        // A lowered tracker only in the ticks the headroom is under the bound.
        let lowered_pitch = match &self.pitch {
            Some(_) if headroom_v < pitch_bound => Some(Fhan::new(
                self.config.k1 * headroom_v.max(MIN_BOUND_FRACTION * pitch_bound),
                h,
            )),
            _ => None,
        };
        // The elevation rate's slew `[down, up]` per period: only a rise asks the motors for
        // more than holds the helicopter.
        let elevation_steps = self.elevation_max_step.map(|step| {
            if headroom_v < elevation_bound {
                let up = self.config.k2 * headroom_v.max(MIN_BOUND_FRACTION * elevation_bound) * h;
                [step, up]
            } else {
                [step, step]
            }
        });
        let mut out = Shaped {
            pitch_rad: p_c,
            elevation_rate_rad_per_s: e_dot_c,
            ..Shaped::default()
        };
        if let Some(tracker) = lowered_pitch.as_ref().or(self.pitch.as_ref()) {
            let accel = tracker.eval(self.pitch_rad - p_c, self.pitch_rate_rad_per_s);
            let rate = self.pitch_rate_rad_per_s + h * accel;
            let pitch = self.pitch_rad + h * self.pitch_rate_rad_per_s;
            if accel.is_finite() && rate.is_finite() && pitch.is_finite() {
                self.pitch_rad = pitch;
                self.pitch_rate_rad_per_s = rate;
            }
            out.pitch_rad = self.pitch_rad;
            out.pitch_rate_rad_per_s = self.pitch_rate_rad_per_s;
            out.feedforward_u[1] = if accel.is_finite() {
                accel / self.config.k1
            } else {
                f64::NAN
            };
        }
        let shape_elevation = elevation_is_command && elevation_steps.is_some();
        if !shape_elevation && e_dot_c.is_finite() {
            self.elevation_rate_rad_per_s = e_dot_c;
        }
        if let (true, Some([down, up])) = (shape_elevation, elevation_steps) {
            let delta = (e_dot_c - self.elevation_rate_rad_per_s).clamp(-down, up);
            if delta.is_finite() {
                self.elevation_rate_rad_per_s += delta;
                out.feedforward_u[0] = delta / h / self.config.k2;
            } else {
                out.feedforward_u[0] = f64::NAN;
            }
            out.elevation_rate_rad_per_s = self.elevation_rate_rad_per_s;
        }
        if self.lead_ticks > 0 {
            // The feedback follows the trajectory as it was `lead_ticks` ago.
            let now = [
                out.pitch_rad,
                out.pitch_rate_rad_per_s,
                out.elevation_rate_rad_per_s,
            ];
            let [p, p_dot, e_dot] = std::mem::replace(&mut self.history[self.next], now);
            self.next += 1;
            if self.next == self.lead_ticks {
                self.next = 0;
            }
            if self.pitch.is_some() {
                out.pitch_rad = p;
                out.pitch_rate_rad_per_s = p_dot;
            }
            if shape_elevation {
                out.elevation_rate_rad_per_s = e_dot;
            }
        }
        out
    }
}

/// Han's discrete time-optimal control of the double integrator `x1' = x2`, `x2' = u`,
/// `|u| <= r`, sampled at `h`: the `u` that brings `(x1, x2)` to rest at 0 fastest, without
/// chattering near the end. ([`Fhan::eval`] is it with the constants computed once.)
#[cfg(test)]
fn fhan(x1: f64, x2: f64, r: f64, h: f64) -> f64 {
    let d = r * h;
    let d0 = h * d;
    let y = x1 + h * x2;
    let a0 = (d * d + 8.0 * r * y.abs()).sqrt();
    let a = if y.abs() > d0 {
        x2 + 0.5 * (a0 - d) * y.signum()
    } else {
        x2 + y / h
    };
    if a.abs() > d {
        -r * a.signum()
    } else {
        -r * a / d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shaper(v_d: f64) -> ReferenceShaper {
        ReferenceShaper::new(
            ShapingConfig {
                pitch_v_d_max_v: Some(v_d),
                elevation_v_s_max_v: Some(0.5),
                k1: 0.5,
                k2: 0.1,
                lead_s: 0.0,
            },
            1e-3,
        )
        .unwrap()
    }

    #[test]
    fn the_precomputed_tracker_is_fhan_bit_for_bit() {
        let mut rng = crate::test_rng::Rng(0x2545_f491_4f6c_dd1d);
        let mut value = || rng.value_with(8, 1e-6, 100.0);
        for (r, h) in [(1.03, 1e-3), (0.5, 2e-3), (3.7, 1e-4)] {
            let tracker = Fhan::new(r, h);
            for _ in 0..20_000 {
                let (x1, x2) = (value(), value());
                assert_eq!(
                    tracker.eval(x1, x2).to_bits(),
                    fhan(x1, x2, r, h).to_bits(),
                    "fhan({x1}, {x2}, {r}, {h})"
                );
            }
            for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                assert_eq!(tracker.eval(x, 0.1).is_nan(), fhan(x, 0.1, r, h).is_nan());
                assert_eq!(tracker.eval(0.1, x).is_nan(), fhan(0.1, x, r, h).is_nan());
            }
        }
    }

    #[test]
    fn a_pitch_step_takes_the_time_optimal_trajectory() {
        // a = K1 V_d = 1 rad/s^2: 0.3 rad in 2 sqrt(0.3) = 1.095 s, no overshoot.
        let mut s = shaper(2.0);
        let mut reached = None;
        let mut max_p = 0.0_f64;
        let mut max_v_d = 0.0_f64;
        for k in 0..3000 {
            let out = s.step(0.3, 0.0, true);
            max_p = max_p.max(out.pitch_rad);
            max_v_d = max_v_d.max(out.feedforward_u[1].abs());
            if reached.is_none() && (out.pitch_rad - 0.3).abs() < 1e-6 {
                reached = Some(f64::from(k) * 1e-3);
            }
        }
        let t = reached.expect("reaches the target");
        assert!((t - 2.0 * 0.3_f64.sqrt()).abs() < 0.01, "reached at {t}");
        assert!(max_p <= 0.3 + 1e-6, "overshoot {max_p}");
        assert!(max_v_d <= 2.0 + 1e-12, "V_d {max_v_d}");
        assert!(s.step(0.3, 0.0, true).feedforward_u[1].abs() < 1e-9);
    }

    #[test]
    fn the_elevation_rate_is_slew_limited_with_its_feedforward() {
        let mut s = shaper(2.0);
        // K2 * 0.5 V = 0.05 rad/s^2: 0.1 rad/s in 2 s.
        let first = s.step(0.0, 0.1, true);
        assert!((first.elevation_rate_rad_per_s - 0.05e-3).abs() < 1e-12);
        assert!((first.feedforward_u[0] - 0.5).abs() < 1e-9);
        let mut last = first;
        for _ in 0..2100 {
            last = s.step(0.0, 0.1, true);
        }
        assert!((last.elevation_rate_rad_per_s - 0.1).abs() < 1e-12);
        assert_eq!(last.feedforward_u[0], 0.0);
    }

    #[test]
    fn an_unbounded_axis_passes_through_and_bad_bounds_are_refused() {
        let mut s = ReferenceShaper::new(
            ShapingConfig {
                pitch_v_d_max_v: None,
                elevation_v_s_max_v: None,
                k1: 0.5,
                k2: 0.1,
                lead_s: 0.0,
            },
            1e-3,
        )
        .unwrap();
        let out = s.step(0.3, 0.1, true);
        assert_eq!(
            (
                out.pitch_rad,
                out.elevation_rate_rad_per_s,
                out.feedforward_u
            ),
            (0.3, 0.1, [0.0; 2])
        );
        let bad = ShapingConfig {
            pitch_v_d_max_v: Some(-1.0),
            elevation_v_s_max_v: None,
            k1: 0.5,
            k2: 0.1,
            lead_s: 0.0,
        };
        assert_eq!(
            ReferenceShaper::new(bad, 1e-3).unwrap_err().field,
            "shaping.pitch_v_d_max_v"
        );
    }

    #[test]
    fn a_non_finite_reference_keeps_the_state() {
        let mut s = shaper(2.0);
        for _ in 0..100 {
            s.step(0.3, 0.0, true);
        }
        let before = s;
        let out = s.step(f64::NAN, f64::NAN, true);
        assert!(out.feedforward_u[1].is_nan() && out.feedforward_u[0].is_nan());
        assert_eq!(s.pitch_rad, before.pitch_rad);
        assert_eq!(s.elevation_rate_rad_per_s, before.elevation_rate_rad_per_s);
    }

    #[test]
    fn the_headroom_lowers_a_bound_only_below_it_and_the_elevation_upward_only() {
        // Above the bounds (or not finite) the trajectory is `step`'s, bit for bit.
        for headroom in [2.0, 1e9, f64::INFINITY, f64::NAN] {
            let (mut plain, mut within) = (shaper(2.0), shaper(2.0));
            for k in 0..3000 {
                let (p_c, e_dot_c) = if k < 1500 { (0.3, 0.1) } else { (-0.3, -0.1) };
                assert_eq!(
                    plain.step(p_c, e_dot_c, true),
                    within.step_within(p_c, e_dot_c, true, headroom),
                    "headroom {headroom}, tick {k}"
                );
            }
        }
        // 0.5 V of headroom: the pitch step is the time-optimal one at K1 0.5 V (0.3 rad in
        // 2 sqrt(0.3 / 0.25) s), no overshoot, |V_d| within 0.5 V.
        let mut s = shaper(2.0);
        let (mut reached, mut max_p, mut max_v_d) = (None, 0.0_f64, 0.0_f64);
        for k in 0..5000 {
            let out = s.step_within(0.3, 0.0, true, 0.5);
            max_p = max_p.max(out.pitch_rad);
            max_v_d = max_v_d.max(out.feedforward_u[1].abs());
            if reached.is_none() && (out.pitch_rad - 0.3).abs() < 1e-6 {
                reached = Some(f64::from(k) * 1e-3);
            }
        }
        let t = reached.expect("reaches the target");
        assert!(
            (t - 2.0 * (0.3_f64 / 0.25).sqrt()).abs() < 0.01,
            "reached at {t}"
        );
        assert!(max_p <= 0.3 + 1e-6, "overshoot {max_p}");
        assert!(max_v_d <= 0.5 + 1e-12, "V_d {max_v_d}");
        // No headroom at all: still a step, at the least fraction of the bound.
        let mut s = shaper(2.0);
        let out = s.step_within(0.3, 0.0, true, -3.0);
        assert!((out.feedforward_u[1] - MIN_BOUND_FRACTION * 2.0).abs() < 1e-9);
        // The elevation rate (bound 0.5 V) rises at 0.1 V of headroom, falls at the bound.
        let mut s = shaper(2.0);
        let up = s.step_within(0.0, 0.1, true, 0.1);
        assert!((up.feedforward_u[0] - 0.1).abs() < 1e-9, "{up:?}");
        let mut s = shaper(2.0);
        let down = s.step_within(0.0, -0.1, true, 0.1);
        assert!((down.feedforward_u[0] + 0.5).abs() < 1e-9, "{down:?}");
    }
}
