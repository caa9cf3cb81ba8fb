//! The control laws: joystick feedforward, PD/PID, travel-rate cascade, LQR and LQR-I.

use heli_model::{MotorVolts, State, idx};
use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use crate::error::{SettingsError, all_finite, finite, positive};
use crate::estimator::AttitudeTrig;
use crate::mixer::{Mixed, Mixer};
use crate::reference::{
    ElevationHold, ElevationHoldConfig, ElevationRef, ReferenceShaper, References, Shaped,
    ShapingConfig,
};

/// Gains of the monovariable controllers (the report's Part 2).
///
/// Elevation PID, added to `V_s_star`:
/// `V_s = V_s_star + K_ep (e_c - e) + K_ei * integral(e_c - e) - K_ed e_dot`
/// (derivative on the measurement, so steps of `e_c` give no kick).
/// Pitch PD: `V_d = K_pp (p_c - p) - K_pd p_dot`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdGains {
    /// Elevation proportional gain, V/rad.
    pub k_ep: f64,
    /// Elevation integral gain, V/(rad s).
    pub k_ei: f64,
    /// Elevation derivative gain, V/(rad/s).
    pub k_ed: f64,
    /// Pitch proportional gain, V/rad.
    pub k_pp: f64,
    /// Pitch derivative gain, V/(rad/s).
    pub k_pd: f64,
    /// Bound on the magnitude of the elevation integral term, V (`f64::INFINITY`: unbounded).
    pub integral_limit_v: f64,
}

impl PdGains {
    /// The lab's elevation PID (`K_ep = 15`, `K_ei = 5`, `K_ed = 12`) and the report's tuned
    /// pitch PD (`K_pp = 4/K1`, `K_pd = 2/K1`; closed loop `s^2 + 2 s + 4`), with the integral
    /// term bounded to 3 V. `k1` is the model's `K1` (rad/s^2 per V).
    pub fn lab(k1: f64) -> Self {
        Self {
            k_ep: 15.0,
            k_ei: 5.0,
            k_ed: 12.0,
            k_pp: 4.0 / k1,
            k_pd: 2.0 / k1,
            integral_limit_v: 3.0,
        }
    }

    fn validate(&self) -> Result<(), SettingsError> {
        for (field, v) in [
            ("k_ep", self.k_ep),
            ("k_ei", self.k_ei),
            ("k_ed", self.k_ed),
            ("k_pp", self.k_pp),
            ("k_pd", self.k_pd),
        ] {
            crate::error::non_negative(field, v)?;
        }
        if self.integral_limit_v.is_nan() || self.integral_limit_v < 0.0 {
            return Err(SettingsError::new("integral_limit_v", "must be >= 0"));
        }
        Ok(())
    }
}

/// A control law with its gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// The report's Part 1, joystick straight to the motors:
    /// `V_s = V_s_star + gain_s_v * y`, `V_d = gain_d_v * x` with `[x, y]` =
    /// [`References::joystick_xy`] (shaped, dimensionless). Gains in V.
    Feedforward {
        /// V per unit of the shaped y axis.
        gain_s_v: f64,
        /// V per unit of the shaped x axis.
        gain_d_v: f64,
    },
    /// Elevation PID and pitch PD ([`PdGains`]) on [`References::pitch_rad`] and
    /// [`References::elevation`].
    Pd(PdGains),
    /// Travel-rate P cascaded onto [`Mode::Pd`]:
    /// `p_c = clamp(K_rp (lambda_dot_c - lambda_dot), +-max_pitch_ref_rad)`, then the PD.
    /// [`References::pitch_rad`] is ignored.
    PdTravel {
        /// The inner PD/PID gains.
        pd: PdGains,
        /// Travel-rate gain, rad per rad/s; must be `< 0` (positive pitch drives travel negative).
        k_rp: f64,
        /// Bound on the generated pitch reference, rad.
        max_pitch_ref_rad: f64,
    },
    /// LQR with feedforward: `x3 = [p, p_dot, e_dot]`, `r = [p_c, e_dot_c]`,
    /// `u = P r - K x3`, `V_s = V_s_star + u[0]`, `V_d = u[1]`.
    Lqr {
        /// State feedback, 2x3 (V per state unit).
        k: SMatrix<f64, 2, 3>,
        /// Reference feedforward, 2x2.
        p: SMatrix<f64, 2, 2>,
    },
    /// LQR with integral action: `x5 = [p, p_dot, e_dot, gamma, zeta]`,
    /// `gamma_dot = p - p_c`, `zeta_dot = e_dot - e_dot_c` (forward Euler each tick),
    /// `u = P r - K x5`.
    LqrI {
        /// State feedback, 2x5.
        k: SMatrix<f64, 2, 5>,
        /// Reference feedforward, 2x2.
        p: SMatrix<f64, 2, 2>,
    },
}

impl Mode {
    /// A short name for logs and telemetry.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Feedforward { .. } => "feedforward",
            Mode::Pd(_) => "pd",
            Mode::PdTravel { .. } => "pd-travel",
            Mode::Lqr { .. } => "lqr",
            Mode::LqrI { .. } => "lqr-i",
        }
    }

    /// Checks the gains (finite; PD gains `>= 0`; `k_rp < 0`; `max_pitch_ref_rad > 0`).
    ///
    /// # Errors
    /// The first offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        match self {
            Mode::Feedforward { gain_s_v, gain_d_v } => {
                finite("gain_s_v", *gain_s_v)?;
                finite("gain_d_v", *gain_d_v)
            }
            Mode::Pd(g) => g.validate(),
            Mode::PdTravel {
                pd,
                k_rp,
                max_pitch_ref_rad,
            } => {
                pd.validate()?;
                if !(k_rp.is_finite() && *k_rp < 0.0) {
                    return Err(SettingsError::new(
                        "k_rp",
                        "must be finite and < 0 (positive pitch drives travel negative)",
                    ));
                }
                positive("max_pitch_ref_rad", *max_pitch_ref_rad)
            }
            Mode::Lqr { k, p } => {
                all_finite("k", k.as_slice())?;
                all_finite("p", p.as_slice())
            }
            Mode::LqrI { k, p } => {
                all_finite("k", k.as_slice())?;
                all_finite("p", p.as_slice())
            }
        }
    }
}

/// Settings shared by every mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Loop period, s.
    pub dt_s: f64,
    /// Hover voltage `V_s_star`, V (the model's, or the measured one).
    pub v_s_star_v: f64,
    /// Motor mixer and saturation.
    pub mixer: Mixer,
    /// The elevation-angle hold used for [`ElevationRef::Angle`].
    pub elevation_hold: ElevationHoldConfig,
    /// Bounds `[min, max]` on the PD modes' elevation angle command `e_c`, rad.
    pub elevation_ref_limits_rad: [f64; 2],
    /// How the integrators are kept from winding up (see [`AntiWindup`]).
    pub anti_windup: AntiWindup,
    /// Bound on each LQR-I integrator's share of `V_s` and of `V_d`, V (with
    /// [`AntiWindup::Clamp`] and [`AntiWindup::Conditional`]).
    pub integrator_limit_v: f64,
    /// LQR-I does not integrate the pitch error while the pitch is farther than this from its
    /// reference and moving toward it, rad (`f64::INFINITY`: always integrate). With the
    /// feed-forward `P` the steps are met without the integrator; integrating a step's
    /// transient only stores an error the integrator must unwind later (overshoot, slow
    /// settling). A standing error, near the reference or far from it, is integrated: that
    /// is the constant torque of unequal motors the integrator is there for.
    pub pitch_integral_band_rad: f64,
    /// The LQR modes' reference shaping ([`ReferenceShaper`]; `None`: references straight to
    /// the controller, the report's).
    pub shaping: Option<ShapingConfig>,
    /// The LQR modes hover at `V_s_star cos e / cos p` (the equilibrium of the nonlinear
    /// model at the estimated attitude) instead of `V_s_star` (the linear model's): the lift
    /// lost to a pitch and the gravity torque's fall with the elevation are given, not left to
    /// the integrators (`false`: the report's).
    pub attitude_trim: bool,
}

/// The attitude trim's bound on `cos e / cos p`: beyond the envelope the estimate is not
/// believed (an estimate far off would otherwise ask for much more lift).
const TRIM_RATIO_LIMITS: [f64; 2] = [0.5, 1.5];

/// Anti-windup of the integrators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AntiWindup {
    /// LQR-I: integrate always and bound each integrator's share of the outputs to
    /// [`ControllerConfig::integrator_limit_v`]. The integral of the elevation-rate error is the
    /// elevation error: skipping ticks would forget elevation lost while the motors saturate,
    /// and encoder noise that clips one motor more often than the other would bias it.
    /// Bounding keeps the memory and stops the windup.
    Clamp,
    /// LQR-I: skip an integrator's increment when it would push a clipped motor further into
    /// its saturation (and bound as with `Clamp`). The PD modes' elevation integral (of the
    /// angle error) is conditional under both `Clamp` and `Conditional`.
    Conditional,
    /// Plain integrators, for comparisons.
    Off,
}

impl ControllerConfig {
    /// Defaults around a loop period (s) and hover voltage (V): mixer `[-5, 5]` V per motor,
    /// default elevation hold, `e_c` within `[-0.6, 0.6]` rad, anti-windup on.
    pub fn new(dt_s: f64, v_s_star_v: f64) -> Self {
        Self {
            dt_s,
            v_s_star_v,
            mixer: Mixer::default(),
            elevation_hold: ElevationHoldConfig::default(),
            elevation_ref_limits_rad: [-0.6, 0.6],
            anti_windup: AntiWindup::Clamp,
            integrator_limit_v: 2.0,
            pitch_integral_band_rad: f64::INFINITY,
            shaping: None,
            attitude_trim: false,
        }
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// The first offending field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        positive("dt_s", self.dt_s)?;
        positive("v_s_star_v", self.v_s_star_v)?;
        positive("integrator_limit_v", self.integrator_limit_v)?;
        if self.pitch_integral_band_rad.is_nan() || self.pitch_integral_band_rad <= 0.0 {
            return Err(SettingsError::new(
                "pitch_integral_band_rad",
                "must be > 0 (infinity: always integrate)",
            ));
        }
        self.mixer.validate()?;
        self.elevation_hold.validate()?;
        if let Some(shaping) = &self.shaping {
            shaping.validate()?;
        }
        let [lo, hi] = self.elevation_ref_limits_rad;
        all_finite("elevation_ref_limits_rad", &[lo, hi])?;
        if lo >= hi {
            return Err(SettingsError::new(
                "elevation_ref_limits_rad",
                "min must be below max",
            ));
        }
        Ok(())
    }
}

/// One tick's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// Commanded `V_s` before saturation, V (may be non-finite on a fault).
    pub v_s: f64,
    /// Commanded `V_d` before saturation, V (may be non-finite on a fault).
    pub v_d: f64,
    /// The motor voltages to apply, after saturation (0 V on a fault).
    pub motors: MotorVolts,
    /// `V_f + V_b - V_s_star` of [`Self::motors`], V: the observer's first input.
    pub applied_v_s_tilde: f64,
    /// `V_f - V_b` of [`Self::motors`], V: the observer's second input.
    pub applied_v_d: f64,
    /// A motor was clipped.
    pub saturated: bool,
    /// A non-finite value: motors at 0 V and no internal state was updated this tick.
    pub non_finite: bool,
    /// Integrator states after this tick: `[gamma (rad s), zeta (rad)]` for `LqrI`,
    /// `[elevation integral term (V), 0]` for `Pd`/`PdTravel`, zeros otherwise.
    pub integrators: [f64; 2],
    /// The pitch reference used, rad (generated by the travel loop in `PdTravel`; 0 in
    /// `Feedforward`).
    pub pitch_ref_rad: f64,
    /// The elevation-rate reference used, rad/s (from the hold for angle references; the
    /// rate of `e_c` in the PD modes; 0 in `Feedforward`).
    pub elevation_rate_ref_rad_per_s: f64,
    /// The elevation angle reference: `e_c` in the PD modes, the target of an angle reference
    /// in the LQR modes, `None` otherwise.
    pub elevation_ref_rad: Option<f64>,
}

impl ControlOutput {
    /// `[V_s_tilde, V_d]` as applied (after saturation), V: the input to feed the estimator
    /// on the next tick.
    pub fn applied_u(&self) -> [f64; 2] {
        [self.applied_v_s_tilde, self.applied_v_d]
    }
}

/// A control law with its state (elevation command, integrators, elevation hold).
///
/// Elevation references: the LQR modes control the elevation rate, so a
/// [`ElevationRef::Rate`] goes straight into `r`, and an [`ElevationRef::Angle`] goes through
/// the [`ElevationHold`] on the estimated elevation. The PD modes control an angle command
/// `e_c` (reset to the estimated elevation): a rate reference integrates into it
/// (`e_c += e_dot_c dt`), an angle reference moves it towards the target at the hold's rate
/// (the hold runs on `e_c`, as a rate- and slew-limited prefilter); `e_c` stays within
/// [`ControllerConfig::elevation_ref_limits_rad`].
///
/// Anti-windup (when [`ControllerConfig::anti_windup`] is on) is conditional integration: each
/// tick the output is computed with the current integrator values, mixed and saturated; then
/// each integrator's forward-Euler increment is skipped if its effect on the motor voltages
/// would push a clipped motor further into its saturation. The PD modes additionally clamp the
/// elevation integral term to `+-integral_limit_v`. On a non-finite tick nothing integrates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    mode: Mode,
    config: ControllerConfig,
    hold: ElevationHold,
    /// PD modes' elevation angle command, rad.
    e_c_rad: f64,
    /// PD modes' elevation integral term, V.
    pd_integral_v: f64,
    /// LQR-I `[gamma, zeta]`.
    lqr_integrators: [f64; 2],
    /// Elevation estimate of the previous tick, rad: zeta integrates `e_dot - e_dot_c` as the
    /// change of the elevation estimate, so it is exactly the elevation error whatever the
    /// rate estimate's bias.
    last_e_rad: f64,
    /// The LQR modes' reference shaping, if configured.
    shaper: Option<ReferenceShaper>,
    /// LQR-I with anti-windup: the bound on each integrator `[gamma, zeta]` that keeps its
    /// share of each output within [`ControllerConfig::integrator_limit_v`] (infinite where
    /// the integrator has no gain), from the mode's gains.
    lqr_integrator_bounds: [f64; 2],
    /// The last pitch reference the shaping's headroom saw and its cosine.
    cos_pitch_ref: (f64, f64),
}

/// The bounds of [`Controller::lqr_integrator_bounds`] for `mode`.
fn lqr_integrator_bounds(mode: &Mode, config: &ControllerConfig) -> [f64; 2] {
    let mut bounds = [f64::INFINITY; 2];
    if let Mode::LqrI { k, .. } = mode {
        for (j, bound) in bounds.iter_mut().enumerate() {
            let gain = k[(0, 3 + j)].abs().max(k[(1, 3 + j)].abs());
            if gain > 0.0 {
                *bound = config.integrator_limit_v / gain;
            }
        }
    }
    bounds
}

impl Controller {
    /// A controller in `mode`, with its state reset as for a helicopter at rest with zero
    /// elevation (call [`Controller::reset`] with the first estimate before the first step).
    ///
    /// # Errors
    /// Invalid gains or settings.
    pub fn new(mode: Mode, config: ControllerConfig) -> Result<Self, SettingsError> {
        config.validate()?;
        mode.validate()?;
        let hold = ElevationHold::new(config.elevation_hold, config.dt_s)?;
        let shaper = match config.shaping {
            Some(shaping) => Some(ReferenceShaper::new(shaping, config.dt_s)?),
            None => None,
        };
        Ok(Self {
            shaper,
            lqr_integrator_bounds: lqr_integrator_bounds(&mode, &config),
            mode,
            config,
            hold,
            e_c_rad: 0.0,
            pd_integral_v: 0.0,
            lqr_integrators: [0.0; 2],
            last_e_rad: 0.0,
            cos_pitch_ref: (0.0, 1.0),
        })
    }

    /// The active mode.
    pub fn mode(&self) -> &Mode {
        &self.mode
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Switches mode and resets the state from the estimate `x_hat`.
    ///
    /// # Errors
    /// Invalid gains; the controller is unchanged then.
    pub fn set_mode(&mut self, mode: Mode, x_hat: &State) -> Result<(), SettingsError> {
        mode.validate()?;
        self.mode = mode;
        self.lqr_integrator_bounds = lqr_integrator_bounds(&mode, &self.config);
        self.reset(x_hat);
        Ok(())
    }

    /// Resets integrators and the elevation hold to zero and the PD elevation command to the
    /// estimated elevation (clamped to the limits; kept if non-finite).
    pub fn reset(&mut self, x_hat: &State) {
        let [lo, hi] = self.config.elevation_ref_limits_rad;
        let e = x_hat[idx::E];
        if e.is_finite() {
            self.e_c_rad = e.clamp(lo, hi);
        }
        self.pd_integral_v = 0.0;
        self.lqr_integrators = [0.0; 2];
        if e.is_finite() {
            self.last_e_rad = e;
        }
        self.hold.reset();
        if let Some(shaper) = &mut self.shaper {
            shaper.reset(x_hat[idx::P], x_hat[idx::P_DOT], x_hat[idx::E_DOT]);
        }
    }

    /// The integrator states, as in [`ControlOutput::integrators`].
    pub fn integrators(&self) -> [f64; 2] {
        match self.mode {
            Mode::Pd(_) | Mode::PdTravel { .. } => [self.pd_integral_v, 0.0],
            Mode::LqrI { .. } => self.lqr_integrators,
            Mode::Feedforward { .. } | Mode::Lqr { .. } => [0.0; 2],
        }
    }

    /// The PD modes' elevation angle command `e_c`, rad.
    pub fn elevation_command_rad(&self) -> f64 {
        self.e_c_rad
    }

    /// One tick on the state estimate `x_hat` with the references `refs`.
    pub fn step(&mut self, x_hat: &State, refs: &References) -> ControlOutput {
        self.step_with_bias(x_hat, refs, [0.0; 2])
    }

    /// [`Controller::step`] with the estimator's input bias `[d_s, d_d]` (V, on
    /// `[V_s_tilde, V_d]`): the LQR modes subtract it from their command, so the bias an
    /// estimator with disturbance states sees is cancelled at once instead of by the
    /// integrators. The other modes ignore it.
    pub fn step_with_bias(
        &mut self,
        x_hat: &State,
        refs: &References,
        input_bias_v: [f64; 2],
    ) -> ControlOutput {
        self.step_with_trig(x_hat, None, refs, input_bias_v)
    }

    /// [`Controller::step_with_bias`] with the trigonometry of `x_hat`'s attitude, where the
    /// estimator has it ([`crate::Estimator::attitude_trig`]; `None`: evaluated here if the
    /// attitude trim needs it). It must be [`AttitudeTrig::of`] `x_hat`.
    pub fn step_with_trig(
        &mut self,
        x_hat: &State,
        trig: Option<AttitudeTrig>,
        refs: &References,
        input_bias_v: [f64; 2],
    ) -> ControlOutput {
        match self.mode {
            Mode::Feedforward { gain_s_v, gain_d_v } => {
                let v_s = self.config.v_s_star_v + gain_s_v * refs.joystick_xy[1];
                let v_d = gain_d_v * refs.joystick_xy[0];
                let mixed = self.config.mixer.mix(v_s, v_d);
                self.output(v_s, v_d, &mixed, 0.0, 0.0, None)
            }
            Mode::Pd(gains) => self.step_pd(&gains, x_hat, refs.pitch_rad, refs.elevation),
            Mode::PdTravel {
                pd,
                k_rp,
                max_pitch_ref_rad,
            } => {
                let p_c = (k_rp * (refs.travel_rate_rad_per_s - x_hat[idx::LAMBDA_DOT]))
                    .clamp(-max_pitch_ref_rad, max_pitch_ref_rad);
                self.step_pd(&pd, x_hat, p_c, refs.elevation)
            }
            Mode::Lqr { k, p } => {
                let (e_dot_c, e_ref) = self.lqr_elevation_rate(x_hat, refs.elevation);
                let headroom = self.headroom_v(x_hat, trig, refs.pitch_rad, -input_bias_v[0]);
                let shaped = self.shape(refs.pitch_rad, e_dot_c, refs.elevation, headroom);
                let x3 = Vector3::new(x_hat[idx::P], x_hat[idx::P_DOT], x_hat[idx::E_DOT]);
                let r = Vector2::new(shaped.pitch_rad, shaped.elevation_rate_rad_per_s);
                let u = p * r - k * x3
                    + k.column(1) * shaped.pitch_rate_rad_per_s
                    + Vector2::from(shaped.feedforward_u);
                let v_s = self.hover_v_s(x_hat, trig) + u[0] - input_bias_v[0];
                let v_d = u[1] - input_bias_v[1];
                let mixed = self.config.mixer.mix(v_s, v_d);
                if !mixed.non_finite {
                    self.hold.set_rate_command(e_dot_c);
                }
                self.output(v_s, v_d, &mixed, refs.pitch_rad, e_dot_c, e_ref)
            }
            Mode::LqrI { .. } => {
                let (e_dot_c, e_ref) = self.lqr_elevation_rate(x_hat, refs.elevation);
                let p_c = refs.pitch_rad;
                let headroom = match (&self.shaper, &self.mode) {
                    (Some(_), Mode::LqrI { k, .. }) => {
                        // What holds the helicopter besides the trim: the integrators' share
                        // and the estimated bias.
                        let [gamma, zeta] = self.lqr_integrators;
                        let slow_v_s = -k[(0, 3)] * gamma - k[(0, 4)] * zeta - input_bias_v[0];
                        self.headroom_v(x_hat, trig, p_c, slow_v_s)
                    }
                    _ => f64::INFINITY,
                };
                let shaped = self.shape(p_c, e_dot_c, refs.elevation, headroom);
                // The gains by reference (not a copy of the mode's 112 bytes each tick).
                let Mode::LqrI { k, p } = &self.mode else {
                    unreachable!("matched above")
                };
                let (p_r, e_dot_r) = (shaped.pitch_rad, shaped.elevation_rate_rad_per_s);
                let [gamma, zeta] = self.lqr_integrators;
                let x5 = SVector::<f64, 5>::from([
                    x_hat[idx::P],
                    x_hat[idx::P_DOT],
                    x_hat[idx::E_DOT],
                    gamma,
                    zeta,
                ]);
                let r = Vector2::new(p_r, e_dot_r);
                let u = p * r - k * x5
                    + k.column(1) * shaped.pitch_rate_rad_per_s
                    + Vector2::from(shaped.feedforward_u);
                let v_s = self.hover_v_s(x_hat, trig) + u[0] - input_bias_v[0];
                let v_d = u[1] - input_bias_v[1];
                let mixed = self.config.mixer.mix(v_s, v_d);
                if !mixed.non_finite {
                    self.hold.set_rate_command(e_dot_c);
                    let dt = self.config.dt_s;
                    // zeta_dot = e_dot - e_dot_c, integrated as the elevation's change: the same
                    // state, without the bias a rate estimate has while the model is off
                    // (lift falls with cos p; the linear model does not know it).
                    let e_now = x_hat[idx::E];
                    // Far from the pitch reference and moving toward it: a step's transient,
                    // which the feed-forward answers. A standing error far from the
                    // reference (no motion) is integrated like any other.
                    let pitch_error = p_r - x_hat[idx::P];
                    let approaching_pitch_ref = pitch_error.abs()
                        > self.config.pitch_integral_band_rad
                        && pitch_error * x_hat[idx::P_DOT] > 0.0;
                    let increments = [
                        (x_hat[idx::P] - p_r) * dt,
                        (e_now - self.last_e_rad) - e_dot_r * dt,
                    ];
                    self.last_e_rad = e_now;
                    for (j, d) in increments.into_iter().enumerate() {
                        // Effect of this increment on u = P r - K x5.
                        let du_s = -k[(0, 3 + j)] * d;
                        let du_d = -k[(1, 3 + j)] * d;
                        let blocked = match self.config.anti_windup {
                            AntiWindup::Conditional => mixed.blocks(du_s, du_d),
                            AntiWindup::Clamp | AntiWindup::Off => false,
                        } || (j == 0 && approaching_pitch_ref);
                        let mut next = self.lqr_integrators[j] + d;
                        if self.config.anti_windup != AntiWindup::Off {
                            // Bound the integrator's share of each output to the limit (an
                            // integrator without gain is unbounded: its bound is infinite).
                            let bound = self.lqr_integrator_bounds[j];
                            next = next.clamp(-bound, bound);
                        }
                        if !blocked && next.is_finite() {
                            self.lqr_integrators[j] = next;
                        }
                    }
                }
                self.output(v_s, v_d, &mixed, p_c, e_dot_c, e_ref)
            }
        }
    }

    /// The references shaped (when configured) within `headroom_v`
    /// ([`ReferenceShaper::step_within`]), else as given.
    fn shape(
        &mut self,
        p_c: f64,
        e_dot_c: f64,
        elevation: ElevationRef,
        headroom_v: f64,
    ) -> Shaped {
        let is_command = matches!(elevation, ElevationRef::Rate(_));
        match &mut self.shaper {
            Some(shaper) => shaper.step_within(p_c, e_dot_c, is_command, headroom_v),
            None => Shaped {
                pitch_rad: p_c,
                elevation_rate_rad_per_s: e_dot_c,
                ..Shaped::default()
            },
        }
    }

    /// How far the shaped references may raise `V_s` or `V_d` before a motor saturates, V
    /// (infinite without shaping): twice the upper motor bound less the `V_s` that holds the
    /// helicopter at the steeper of its pitch and the pitch reference `p_c` (the trim
    /// [`Controller::hover_v_s`] plus `slow_v_s`, the integrators' share of `V_s` and the
    /// estimated bias). No reserve is kept for the feedback: one (0.3 V, and the `V_d` share
    /// too) slowed the nominal rig's steps and left the rigs of the family that hover near
    /// their bound a fraction of a volt, too slow to settle between steps.
    fn headroom_v(
        &mut self,
        x_hat: &State,
        trig: Option<AttitudeTrig>,
        p_c: f64,
        slow_v_s: f64,
    ) -> f64 {
        if self.shaper.is_none() {
            return f64::INFINITY;
        }
        let p = x_hat[idx::P];
        let cos_p = trig.map_or_else(|| p.cos(), |t| t.cos_p);
        if p_c.to_bits() != self.cos_pitch_ref.0.to_bits() {
            self.cos_pitch_ref = (p_c, p_c.cos());
        }
        let steepest_cos = if p_c.abs() > p.abs() {
            self.cos_pitch_ref.1
        } else {
            cos_p
        };
        let hold_v_s = (self.hover_v_s(x_hat, trig) + slow_v_s) * cos_p / steepest_cos;
        2.0 * self.config.mixer.max_v - hold_v_s
    }

    /// The LQR modes' `V_s` at `V_s_tilde = 0`: `V_s_star`, or with the attitude trim the
    /// nonlinear model's equilibrium `V_s_star cos e / cos p` at the estimate (`trig`, if
    /// given, is its trigonometry).
    #[inline]
    fn hover_v_s(&self, x_hat: &State, trig: Option<AttitudeTrig>) -> f64 {
        let v_s_star = self.config.v_s_star_v;
        if !self.config.attitude_trim {
            return v_s_star;
        }
        let AttitudeTrig { cos_p, cos_e, .. } = trig.unwrap_or_else(|| AttitudeTrig::of(x_hat));
        let ratio = cos_e / cos_p;
        let [lo, hi] = TRIM_RATIO_LIMITS;
        // NaN stays NaN (clamp keeps it): a non-finite estimate gives a non-finite output.
        v_s_star * ratio.clamp(lo, hi)
    }

    /// The LQR modes' elevation-rate reference and (for angle references) the target.
    fn lqr_elevation_rate(&self, x_hat: &State, elevation: ElevationRef) -> (f64, Option<f64>) {
        match elevation {
            ElevationRef::Rate(rate) => (rate, None),
            ElevationRef::Angle(target) => (self.hold.command(target, x_hat[idx::E]), Some(target)),
        }
    }

    fn step_pd(
        &mut self,
        gains: &PdGains,
        x_hat: &State,
        p_c: f64,
        elevation: ElevationRef,
    ) -> ControlOutput {
        let dt = self.config.dt_s;
        let [lo, hi] = self.config.elevation_ref_limits_rad;
        // Rate references integrate into e_c; angle references move e_c towards the target
        // through the elevation hold (a rate- and slew-limited reference prefilter).
        let rate = match elevation {
            ElevationRef::Rate(rate) => rate,
            ElevationRef::Angle(target) => self.hold.command(target, self.e_c_rad),
        };
        let e_c = (self.e_c_rad + rate * dt).clamp(lo, hi);
        let e_dot_c = (e_c - self.e_c_rad) / dt;
        let error = e_c - x_hat[idx::E];
        let v_s = self.config.v_s_star_v + gains.k_ep * error + self.pd_integral_v
            - gains.k_ed * x_hat[idx::E_DOT];
        let v_d = gains.k_pp * (p_c - x_hat[idx::P]) - gains.k_pd * x_hat[idx::P_DOT];
        let mixed = self.config.mixer.mix(v_s, v_d);
        if !mixed.non_finite && e_c.is_finite() {
            self.e_c_rad = e_c;
            self.hold.set_rate_command(rate);
            let delta_v = gains.k_ei * error * dt;
            // The PD integral is of the angle error, which persists while the motors saturate:
            // skipping increments loses nothing, so the PD modes integrate conditionally
            // under either anti-windup mode (and clamp to `integral_limit_v`).
            let blocked = self.config.anti_windup != AntiWindup::Off && mixed.blocks(delta_v, 0.0);
            let next = self.pd_integral_v + delta_v;
            if !blocked && next.is_finite() {
                self.pd_integral_v = next.clamp(-gains.integral_limit_v, gains.integral_limit_v);
            }
        }
        self.output(v_s, v_d, &mixed, p_c, e_dot_c, Some(e_c))
    }

    fn output(
        &self,
        v_s: f64,
        v_d: f64,
        mixed: &Mixed,
        pitch_ref_rad: f64,
        elevation_rate_ref_rad_per_s: f64,
        elevation_ref_rad: Option<f64>,
    ) -> ControlOutput {
        ControlOutput {
            v_s,
            v_d,
            motors: mixed.motors,
            applied_v_s_tilde: mixed.motors.sum() - self.config.v_s_star_v,
            applied_v_d: mixed.motors.diff(),
            saturated: mixed.saturated(),
            non_finite: mixed.non_finite,
            integrators: self.integrators(),
            pitch_ref_rad,
            elevation_rate_ref_rad_per_s,
            elevation_ref_rad,
        }
    }
}
