//! State estimators: filtered derivative, Luenberger observer, steady-state Kalman filter
//! (with or without the IMU).

use heli_model::{Plant, State, idx};
use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use crate::ekf::ExtendedKalman;
use crate::error::{SettingsError, all_finite, positive};
use crate::imu::{IMU_STATE, ImuMeasurement};

/// The encoder angles of one tick, rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Pitch, rad.
    pub p_rad: f64,
    /// Elevation, rad.
    pub e_rad: f64,
    /// Travel, rad (continuous, not wrapped).
    pub lambda_rad: f64,
}

impl Measurement {
    /// `y = [p, e, lambda]`, rad.
    pub fn as_array(&self) -> [f64; 3] {
        [self.p_rad, self.e_rad, self.lambda_rad]
    }

    /// The measured angles of a state (for simulation).
    pub fn from_state(x: &State) -> Self {
        Self {
            p_rad: x[idx::P],
            e_rad: x[idx::E],
            lambda_rad: x[idx::LAMBDA],
        }
    }
}

/// The trigonometry of an estimate's attitude that the nonlinear prediction and the
/// controller's attitude trim both evaluate: `sin p`, `cos p`, `cos e` (by
/// [`heli_model::sin_cos`]). An observer with the nonlinear prediction keeps it for its
/// estimate ([`Estimator::attitude_trig`]), so that it is evaluated once per estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeTrig {
    /// `sin p`.
    pub sin_p: f64,
    /// `cos p`.
    pub cos_p: f64,
    /// `cos e`.
    pub cos_e: f64,
}

impl AttitudeTrig {
    /// The trigonometry of `x`'s pitch and elevation.
    #[inline]
    pub fn of(x: &State) -> Self {
        let (sin_p, cos_p) = heli_model::sin_cos(x[idx::P]);
        let (_, cos_e) = heli_model::sin_cos(x[idx::E]);
        Self {
            sin_p,
            cos_p,
            cos_e,
        }
    }
}

/// The state indices of `y = [p, e, lambda]`.
pub(crate) const OUTPUT_STATE: [usize; 3] = [idx::P, idx::E, idx::LAMBDA];

/// A state with the angles of `measured` that `mask` marks measured and that are finite, and
/// zeros elsewhere: where a model-based estimator starts again.
pub(crate) fn measured_angles(mask: &[bool; 3], measured: &Measurement) -> State {
    let mut x = State::zeros();
    for ((&m, &state), y) in mask
        .iter()
        .zip(OUTPUT_STATE.iter())
        .zip(measured.as_array())
    {
        if m && y.is_finite() {
            x[state] = y;
        }
    }
    x
}

/// Angles from the measurement and rates from a filtered derivative `w s / (s + w)` per angle
/// (the lab's Simulink template, `w = 50 rad/s`).
///
/// Discretised with Tustin (bilinear, no prewarp):
/// `r_k = a r_{k-1} + b (y_k - y_{k-1})`, `a = (2 - w T)/(2 + w T)`, `b = 2 w/(2 + w T)`.
/// Tustin is chosen over the ZOH equivalent because it is exact for ramps: the rate of a
/// ramp of slope `s` converges to `s` exactly (the ZOH equivalent converges to
/// `s w T / (1 - exp(-w T))`, 2.5 % high at 50 rad/s and 1 kHz).
///
/// A non-finite angle is not used: that channel holds its angle and rate for the tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DerivativeFilter {
    cutoff_rad_per_s: f64,
    a: f64,
    b: f64,
    angles: [f64; 3],
    rates: [f64; 3],
    rejected: u64,
}

impl DerivativeFilter {
    /// The lab's default cutoff, rad/s.
    pub const DEFAULT_CUTOFF_RAD_PER_S: f64 = 50.0;

    /// A filter with cutoff `w` (rad/s) at period `dt_s` (s), reset to zero angles.
    ///
    /// # Errors
    /// Non-positive or non-finite cutoff or period.
    pub fn new(cutoff_rad_per_s: f64, dt_s: f64) -> Result<Self, SettingsError> {
        positive("cutoff_rad_per_s", cutoff_rad_per_s)?;
        positive("dt_s", dt_s)?;
        let wt = cutoff_rad_per_s * dt_s;
        Ok(Self {
            cutoff_rad_per_s,
            a: (2.0 - wt) / (2.0 + wt),
            b: 2.0 * cutoff_rad_per_s / (2.0 + wt),
            angles: [0.0; 3],
            rates: [0.0; 3],
            rejected: 0,
        })
    }

    /// The cutoff, rad/s.
    pub fn cutoff_rad_per_s(&self) -> f64 {
        self.cutoff_rad_per_s
    }

    /// Angles from `measured` (non-finite ones 0), rates 0.
    pub fn reset(&mut self, measured: &Measurement) {
        for (angle, y) in self.angles.iter_mut().zip(measured.as_array()) {
            *angle = if y.is_finite() { y } else { 0.0 };
        }
        self.rates = [0.0; 3];
    }

    /// One tick: the angles of `measured` and their filtered rates.
    pub fn update(&mut self, measured: &Measurement) -> State {
        for (i, y) in measured.as_array().into_iter().enumerate() {
            if y.is_finite() {
                self.rates[i] = self.a * self.rates[i] + self.b * (y - self.angles[i]);
                self.angles[i] = y;
            } else {
                self.rejected += 1;
            }
        }
        self.estimate()
    }

    /// The current estimate.
    pub fn estimate(&self) -> State {
        let [p, e, lambda] = self.angles;
        let [p_dot, e_dot, lambda_dot] = self.rates;
        State::new(p, p_dot, e, e_dot, lambda, lambda_dot)
    }

    /// Count of non-finite angle samples skipped since construction.
    pub fn rejected_samples(&self) -> u64 {
        self.rejected
    }
}

/// A discrete linear observer on the 6-state model about the equilibrium, in the
/// current-estimator (filtered) form, which uses the newest measurement:
/// ```text
/// x_bar_k = Ad x_hat_{k-1} + Bd u_{k-1}          (predict with the input applied last tick)
/// x_hat_k = x_bar_k + L (y_k - C x_bar_k)        (correct with this tick's measurement)
/// ```
/// with `y = [p, e, lambda]`, `C` selecting those states, and `u = [V_s - V_s_star, V_d]`
/// as actually applied (after saturation). The estimation error obeys
/// `e_k = (I - L C) Ad e_{k-1}`: `L` must make that matrix stable (for a prediction-form gain
/// `L_p` with stable `Ad - L_p C`, `L = Ad^-1 L_p` gives the same poles). For a steady-state
/// Kalman filter `L` is the measurement-update gain `P C^T (C P C^T + R)^-1`.
///
/// `measured` masks `y`: components marked `false` are never used (their innovation is 0, so
/// their columns of `L` do not matter). A non-finite measured value is skipped for that tick
/// (prediction only for that channel), a non-finite input component is taken as 0; both are
/// counted in [`LinearObserver::rejected_samples`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearObserver {
    ad: SMatrix<f64, 6, 6>,
    bd: SMatrix<f64, 6, 2>,
    l: SMatrix<f64, 6, 3>,
    measured: [bool; 3],
    x_hat: State,
    /// Which biases are estimated, `[V_s, V_d, travel]`.
    disturbed: [bool; 3],
    /// How each bias moves the state in one period: `Bd`'s columns for the input biases, the
    /// zero-order hold of a unit travel acceleration for the third.
    gd: SMatrix<f64, 6, 3>,
    /// The bias states' gain (rows `[d_s, d_d, d_lambda]`, columns `[p, e, lambda]`).
    ld: SMatrix<f64, 3, 3>,
    /// The estimated biases `[d_s (V), d_d (V), d_lambda (rad/s^2)]`.
    d_hat: Vector3<f64>,
    nonlinear: Option<NonlinearPrediction>,
    /// [`AttitudeTrig::of`] the estimate, kept with it when the prediction is nonlinear
    /// (zeros otherwise).
    trig: AttitudeTrig,
    /// The motors' first-order lag as `1 - exp(-T / tau)` per period (`None`: no lag).
    input_lag: Option<f64>,
    /// The applied input after the motors' lag, `[V_s_tilde, V_d]`, V.
    u_lagged: Vector2<f64>,
    rejected: u64,
    /// `Ad`, `Bd` and `Gd` are zero outside [`AD_COLS`], [`BD_COLS`], [`GD_COLS`]: the
    /// prediction skips those terms ([`LinearObserver::linear_prediction_sparse`]).
    sparse_predict: bool,
}

/// The columns of `Ad` (6x6) that may be nonzero, per row, in the helicopter's chain
/// structure: `p <- p_dot`, `e <- e_dot`, `lambda <- lambda_dot <- p`, nothing else.
const AD_COLS: [&[usize]; 6] = [
    &[idx::P, idx::P_DOT],
    &[idx::P_DOT],
    &[idx::E, idx::E_DOT],
    &[idx::E_DOT],
    &[idx::P, idx::P_DOT, idx::LAMBDA, idx::LAMBDA_DOT],
    &[idx::P, idx::P_DOT, idx::LAMBDA_DOT],
];
/// The columns `[V_s_tilde, V_d]` of `Bd` (6x2) that may be nonzero, per row.
const BD_COLS: [&[usize]; 6] = [&[1], &[1], &[0], &[0], &[1], &[1]];
/// The columns `[d_s, d_d, d_lambda]` of `Gd` (6x3) that may be nonzero, per row.
const GD_COLS: [&[usize]; 6] = [&[1], &[1], &[0], &[0], &[1, 2], &[1, 2]];

/// Whether every entry of `m` outside the columns `cols` of its row is zero (either sign).
fn within<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>, cols: &[&[usize]; R]) -> bool {
    (0..R).all(|i| (0..C).all(|j| cols[i].contains(&j) || m[(i, j)] == 0.0))
}

/// Row `i` of `m x` over the listed columns only, in nalgebra's order (column by column, the
/// first product first): the dense product's sum with the terms of the other columns left
/// out. Written out (a macro, not a loop over the column lists) so that it compiles to
/// straight-line code.
///
/// Leaving out a term `0 * x_j` (zero coefficient, finite `x_j`: a signed zero) does not
/// change a sum of IEEE additions unless the sum is `-0`: adding a signed zero to a nonzero
/// value gives the value, and a sum is `-0` only when every term is `-0`. So with finite
/// inputs where the coefficients are zero, a sum of such sums equals the dense one bit for
/// bit whenever it is not `-0` ([`none_zero`]); the callers fall back to the dense product
/// then.
macro_rules! dot {
    ($m:expr, $i:expr, $x:expr; $c0:expr $(, $c:expr)*) => {
        $m[($i, $c0)] * $x[$c0] $(+ $m[($i, $c)] * $x[$c])*
    };
}

/// Whether none of `v` is zero (of either sign; nor NaN), by their product: a zero or NaN
/// product says one might be (or the product underflowed), and the caller falls back to the
/// dense product. Fewer instructions than testing each.
#[inline(always)]
fn none_zero(v: &State) -> bool {
    let pairs = [v[0] * v[2] * v[4], v[1] * v[3] * v[5]];
    (pairs[0] * pairs[1]).abs() > 0.0
}

/// Whether every entry of `x` and `d` is finite, without a test per entry: `v * 0` is a signed
/// zero for a finite `v` and NaN otherwise, and a sum of signed zeros is a zero.
#[inline(always)]
fn all_finite_9(x: &State, d: &Vector3<f64>) -> bool {
    let lanes = [
        x[0] * 0.0 + x[2] * 0.0 + x[4] * 0.0 + d[0] * 0.0,
        x[1] * 0.0 + x[3] * 0.0 + x[5] * 0.0 + d[1] * 0.0,
    ];
    lanes[0] + lanes[1] + d[2] * 0.0 == 0.0
}

/// The input a model-based estimator predicts with: `applied_u` with each non-finite
/// component taken as 0 (and counted in `rejected`), then through the motors' first-order lag
/// (`alpha = 1 - exp(-T / tau)` per period, `None`: no lag) kept in `u_lagged`.
#[inline]
pub(crate) fn model_input(
    applied_u: [f64; 2],
    lag: Option<f64>,
    u_lagged: &mut Vector2<f64>,
    rejected: &mut u64,
) -> Vector2<f64> {
    let mut u = Vector2::zeros();
    for (ui, a) in u.iter_mut().zip(applied_u) {
        if a.is_finite() {
            *ui = a;
        } else {
            *rejected += 1;
        }
    }
    if let Some(alpha) = lag {
        *u_lagged += (u - *u_lagged) * alpha;
        u = *u_lagged;
    }
    u
}

/// The part of the helicopter's nonlinear model a linear observer's prediction adds, so that
/// the estimate is not biased where the linear model is off (away from `p = e = 0`).
///
/// The linear model says `e_ddot = K2 V_s_tilde` and `lambda_ddot = K3 p`; the rig does
/// `e_ddot = (L2 cos e + L3 V_s cos p) / J_e` and `lambda_ddot = L4 V_s cos e sin p / J_lambda`.
/// Each prediction adds the difference (at the previous estimate and the applied input) for
/// one period: `dt` to the rates, `dt^2 / 2` to the angles. Without it, a pitch seen through
/// travel alone (y = [e, lambda]) is estimated as about `tan p`, 3 % high at 0.3 rad, and the
/// controller holds the wrong pitch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearPrediction {
    /// Hover voltage `V_s_star` the input `V_s_tilde` is counted from, V.
    pub v_s_star_v: f64,
    /// `L2 / J_e`, rad/s^2 (gravity's part of `e_ddot`; negative).
    pub l2_over_j_e: f64,
    /// `L3 / J_e`, rad/s^2 per V.
    pub l3_over_j_e: f64,
    /// `L4 / J_lambda`, rad/s^2 per V.
    pub l4_over_j_lambda: f64,
    /// Loop period, s.
    pub dt_s: f64,
}

impl NonlinearPrediction {
    /// The constants of `plant`'s derived model, at the loop period `dt_s`.
    pub fn of(plant: &Plant, dt_s: f64) -> Self {
        let d = plant.derived();
        Self {
            v_s_star_v: d.v_s_star,
            l2_over_j_e: d.l2 / d.j_e,
            l3_over_j_e: d.l3 / d.j_e,
            l4_over_j_lambda: d.l4 / d.j_lambda,
            dt_s,
        }
    }

    /// `[e_ddot, lambda_ddot]` of the nonlinear model minus the linear model's, at `x` (whose
    /// trigonometry is `trig`) with the input `[V_s_tilde, V_d]`.
    fn residual(&self, x: &State, trig: &AttitudeTrig, u: &Vector2<f64>) -> [f64; 2] {
        let AttitudeTrig {
            sin_p,
            cos_p,
            cos_e,
        } = *trig;
        let v_s = self.v_s_star_v + u[0];
        let e_ddot = self.l2_over_j_e * cos_e + self.l3_over_j_e * v_s * cos_p;
        let e_ddot_linear = self.l3_over_j_e * u[0];
        let lambda_ddot = self.l4_over_j_lambda * v_s * cos_e * sin_p;
        let lambda_ddot_linear = self.l4_over_j_lambda * self.v_s_star_v * x[idx::P];
        [e_ddot - e_ddot_linear, lambda_ddot - lambda_ddot_linear]
    }
}

impl LinearObserver {
    /// An observer from the discretised model (`Ad`, `Bd` at the loop period), the gain `L`
    /// (columns for `[p, e, lambda]`) and the mask of measured outputs. The estimate starts at
    /// zero.
    ///
    /// # Errors
    /// Non-finite matrix entries or an empty mask.
    pub fn new(
        ad: SMatrix<f64, 6, 6>,
        bd: SMatrix<f64, 6, 2>,
        l: SMatrix<f64, 6, 3>,
        measured: [bool; 3],
    ) -> Result<Self, SettingsError> {
        all_finite("ad", ad.as_slice())?;
        all_finite("bd", bd.as_slice())?;
        all_finite("l", l.as_slice())?;
        if !measured.iter().any(|&m| m) {
            return Err(SettingsError::new(
                "measured",
                "at least one output must be measured",
            ));
        }
        // Unmeasured outputs never contribute; zero their columns so `gain()` says so.
        let mut l = l;
        for (j, &m) in measured.iter().enumerate() {
            if !m {
                l.set_column(j, &nalgebra::Vector6::zeros());
            }
        }
        Ok(Self {
            ad,
            bd,
            l,
            measured,
            x_hat: State::zeros(),
            disturbed: [false; 3],
            gd: SMatrix::zeros(),
            ld: SMatrix::zeros(),
            d_hat: Vector3::zeros(),
            nonlinear: None,
            trig: AttitudeTrig::default(),
            input_lag: None,
            u_lagged: Vector2::zeros(),
            rejected: 0,
            sparse_predict: within(&ad, &AD_COLS) && within(&bd, &BD_COLS),
        })
    }

    /// Predicts with the applied input passed through the motors' first-order lag of time
    /// constant `tau_s` (s): the motors reach a new voltage's thrust that much later, which a
    /// model without the lag mistakes for a disturbance during every fast change (a shaped
    /// step). The lag's state follows the applied input on every tick, flying or not.
    ///
    /// # Errors
    /// A non-positive time constant or period.
    pub fn with_input_lag(mut self, tau_s: f64, dt_s: f64) -> Result<Self, SettingsError> {
        positive("motor_lag_s", tau_s)?;
        positive("dt_s", dt_s)?;
        self.input_lag = Some(1.0 - (-dt_s / tau_s).exp());
        Ok(self)
    }

    /// Adds constant-bias states: the model becomes `x[k+1] = Ad x + Bd u + Gd d`,
    /// `d[k+1] = d`, for the biases `d = [d_s, d_d, d_lambda]` marked in `disturbed`: `d_s`,
    /// `d_d` on the inputs `[V_s_tilde, V_d]` (V), `d_lambda` on the travel acceleration
    /// (rad/s^2). `gd` (6x3) is how each moves the state in one period (`Bd`'s columns, the
    /// zero-order hold `[0, 0, 0, 0, T^2/2, T]`), as the design made it. Each correction also
    /// moves `d` by `ld` (rows `[d_s, d_d, d_lambda]`, columns `[p, e, lambda]`) times the
    /// innovation. `gd` and `ld` come from the design on the augmented pair; the columns and
    /// rows of a bias not estimated are ignored. The controller cancels the input biases
    /// ([`Estimator::input_bias_v`]).
    ///
    /// # Errors
    /// Non-finite entries.
    pub fn with_disturbances(
        mut self,
        disturbed: [bool; 3],
        gd: SMatrix<f64, 6, 3>,
        ld: SMatrix<f64, 3, 3>,
    ) -> Result<Self, SettingsError> {
        all_finite("gd", gd.as_slice())?;
        all_finite("ld", ld.as_slice())?;
        let (mut gd, mut ld) = (gd, ld);
        for (i, &d) in disturbed.iter().enumerate() {
            if !d {
                gd.set_column(i, &nalgebra::Vector6::zeros());
                ld.set_row(i, &nalgebra::RowVector3::zeros());
            }
        }
        for (j, &m) in self.measured.iter().enumerate() {
            if !m {
                ld.set_column(j, &Vector3::zeros());
            }
        }
        self.disturbed = disturbed;
        self.sparse_predict &= within(&gd, &GD_COLS);
        self.gd = gd;
        self.ld = ld;
        Ok(self)
    }

    /// Predicts with the nonlinear model's difference from the linear one added
    /// ([`NonlinearPrediction`]).
    ///
    /// # Errors
    /// Non-finite constants or a non-positive period.
    pub fn with_nonlinear_prediction(
        mut self,
        model: NonlinearPrediction,
    ) -> Result<Self, SettingsError> {
        all_finite(
            "nonlinear",
            &[
                model.v_s_star_v,
                model.l2_over_j_e,
                model.l3_over_j_e,
                model.l4_over_j_lambda,
            ],
        )?;
        positive("dt_s", model.dt_s)?;
        self.nonlinear = Some(model);
        self.refresh_trig();
        Ok(self)
    }

    /// Which biases `[V_s, V_d, travel]` are estimated.
    pub fn disturbances(&self) -> [bool; 3] {
        self.disturbed
    }

    /// The estimated input bias `[d_s, d_d]`, V (zeros when none is estimated).
    #[inline]
    pub fn input_bias_v(&self) -> [f64; 2] {
        [self.d_hat[0], self.d_hat[1]]
    }

    /// The error dynamics of the state and the estimated biases together, 9x9 (states, then
    /// `[d_s, d_d, d_lambda]`; a bias not estimated has a row and column of zeros, so its
    /// eigenvalue is 0): its other eigenvalues are the augmented observer's poles (of the
    /// linear model).
    pub fn augmented_error_dynamics(&self) -> SMatrix<f64, 9, 9> {
        let mut a = SMatrix::<f64, 9, 9>::zeros();
        a.fixed_view_mut::<6, 6>(0, 0).copy_from(&self.ad);
        let mut c = SMatrix::<f64, 3, 9>::zeros();
        for (row, &state) in OUTPUT_STATE.iter().enumerate() {
            c[(row, state)] = 1.0;
        }
        let mut l = SMatrix::<f64, 9, 3>::zeros();
        l.fixed_view_mut::<6, 3>(0, 0).copy_from(&self.l);
        for (i, &d) in self.disturbed.iter().enumerate() {
            if d {
                a.fixed_view_mut::<6, 1>(0, 6 + i)
                    .copy_from(&self.gd.column(i));
                a[(6 + i, 6 + i)] = 1.0;
                l.set_row(6 + i, &self.ld.row(i));
            }
        }
        (SMatrix::<f64, 9, 9>::identity() - l * c) * a
    }

    /// The mask of measured outputs `[p, e, lambda]`.
    pub fn measured(&self) -> [bool; 3] {
        self.measured
    }

    /// The gain in use (unmeasured columns zeroed).
    pub fn gain(&self) -> &SMatrix<f64, 6, 3> {
        &self.l
    }

    /// The error-dynamics matrix `(I - L C) Ad` (its eigenvalues are the observer poles).
    pub fn error_dynamics(&self) -> SMatrix<f64, 6, 6> {
        let mut c = SMatrix::<f64, 3, 6>::zeros();
        for (row, &state) in OUTPUT_STATE.iter().enumerate() {
            c[(row, state)] = 1.0;
        }
        (SMatrix::<f64, 6, 6>::identity() - self.l * c) * self.ad
    }

    /// Estimate = the measured angles (unmeasured or non-finite ones 0), rates 0.
    /// The estimated biases start again from zero.
    pub fn reset(&mut self, measured: &Measurement) {
        self.x_hat = measured_angles(&self.measured, measured);
        self.d_hat = Vector3::zeros();
        self.refresh_trig();
    }

    /// Overwrites the estimate (e.g. to hand over from another estimator); ignored unless
    /// every entry is finite.
    pub fn set_estimate(&mut self, x_hat: &State) {
        if x_hat.iter().all(|v| v.is_finite()) {
            self.x_hat = *x_hat;
            self.refresh_trig();
        }
    }

    /// The current estimate.
    #[inline]
    pub fn estimate(&self) -> State {
        self.x_hat
    }

    /// [`AttitudeTrig::of`] `x`, if the observer keeps it and `x` has the estimate's pitch
    /// and elevation (`None` otherwise: the caller evaluates it).
    #[inline]
    pub fn attitude_trig(&self, x: &State) -> Option<AttitudeTrig> {
        let same = |i: usize| x[i].to_bits() == self.x_hat[i].to_bits();
        (self.nonlinear.is_some() && same(idx::P) && same(idx::E)).then_some(self.trig)
    }

    /// Keeps [`LinearObserver::trig`] with the estimate (the nonlinear prediction's).
    fn refresh_trig(&mut self) {
        if self.nonlinear.is_some() {
            self.trig = AttitudeTrig::of(&self.x_hat);
        }
    }

    /// Count of skipped non-finite measurements and inputs since construction.
    pub fn rejected_samples(&self) -> u64 {
        self.rejected
    }

    /// One tick: predict with `applied_u = [V_s_tilde, V_d]` (V, applied last tick), correct
    /// with `measured`.
    pub fn update(&mut self, measured: &Measurement, applied_u: [f64; 2]) -> State {
        let x_bar = self.predict(applied_u);
        let innovation = self.innovation(measured, &x_bar);
        let next = x_bar + self.l * innovation;
        let d_next = self.bias_correction(&innovation);
        self.commit(&next, &d_next)
    }

    /// One tick without a measurement: the estimate moves on by the model alone.
    pub fn predict_only(&mut self, applied_u: [f64; 2]) -> State {
        let x_bar = self.predict(applied_u);
        let d_hat = self.d_hat;
        self.commit(&x_bar, &d_hat)
    }

    /// `x_bar = Ad x_hat + Bd (u + d_hat)` plus the nonlinear model's difference, if used
    /// (non-finite input components taken as 0 and counted).
    fn predict(&mut self, applied_u: [f64; 2]) -> State {
        let u = model_input(
            applied_u,
            self.input_lag,
            &mut self.u_lagged,
            &mut self.rejected,
        );
        let mut x_bar = match self.linear_prediction_sparse(&u) {
            Some(x_bar) => x_bar,
            None => self.linear_prediction_dense(&u),
        };
        if let Some(model) = &self.nonlinear {
            let u_true = u + Vector2::new(self.d_hat[0], self.d_hat[1]);
            let [e_ddot, lambda_ddot] = model.residual(&self.x_hat, &self.trig, &u_true);
            let dt = model.dt_s;
            let half_dt2 = 0.5 * dt * dt;
            x_bar[idx::E] += half_dt2 * e_ddot;
            x_bar[idx::E_DOT] += dt * e_ddot;
            x_bar[idx::LAMBDA] += half_dt2 * lambda_ddot;
            x_bar[idx::LAMBDA_DOT] += dt * lambda_ddot;
        }
        x_bar
    }

    /// `Ad x_hat + Bd u (+ Gd d_hat with bias states)`.
    fn linear_prediction_dense(&self, u: &Vector2<f64>) -> State {
        if self.disturbed == [false; 3] {
            self.ad * self.x_hat + self.bd * u
        } else {
            self.ad * self.x_hat + self.bd * u + self.gd * self.d_hat
        }
    }

    /// [`LinearObserver::linear_prediction_dense`] over the columns of [`AD_COLS`],
    /// [`BD_COLS`] and [`GD_COLS`] only, where the matrices are zero elsewhere; `None` where
    /// it might differ from the dense one (see `dot!`: a non-finite input or a `-0`
    /// result). `x_hat` and `d_hat` are always finite (only finite values are taken).
    #[inline]
    fn linear_prediction_sparse(&self, u: &Vector2<f64>) -> Option<State> {
        // `u` finite (`v * 0` is NaN for a non-finite `v`, else a signed zero).
        if !(self.sparse_predict && u[0] * 0.0 + u[1] * 0.0 == 0.0) {
            return None;
        }
        // The rows and columns of `AD_COLS`, `BD_COLS` and `GD_COLS`.
        use idx::{E, E_DOT, LAMBDA, LAMBDA_DOT, P, P_DOT};
        let (ad, x, bd) = (&self.ad, &self.x_hat, &self.bd);
        let mut x_bar = State::new(
            dot!(ad, 0, x; P, P_DOT) + dot!(bd, 0, u; 1),
            dot!(ad, 1, x; P_DOT) + dot!(bd, 1, u; 1),
            dot!(ad, 2, x; E, E_DOT) + dot!(bd, 2, u; 0),
            dot!(ad, 3, x; E_DOT) + dot!(bd, 3, u; 0),
            dot!(ad, 4, x; P, P_DOT, LAMBDA, LAMBDA_DOT) + dot!(bd, 4, u; 1),
            dot!(ad, 5, x; P, P_DOT, LAMBDA_DOT) + dot!(bd, 5, u; 1),
        );
        if self.disturbed != [false; 3] {
            let (gd, d) = (&self.gd, &self.d_hat);
            x_bar[0] += dot!(gd, 0, d; 1);
            x_bar[1] += dot!(gd, 1, d; 1);
            x_bar[2] += dot!(gd, 2, d; 0);
            x_bar[3] += dot!(gd, 3, d; 0);
            x_bar[4] += dot!(gd, 4, d; 1, 2);
            x_bar[5] += dot!(gd, 5, d; 1, 2);
        }
        none_zero(&x_bar).then_some(x_bar)
    }

    /// `d_hat + Ld innovation` (the estimate as it is when no bias is estimated).
    fn bias_correction(&self, innovation: &Vector3<f64>) -> Vector3<f64> {
        if self.disturbed == [false; 3] {
            self.d_hat
        } else {
            self.d_hat + self.ld * innovation
        }
    }

    /// `y - C x_bar` for the measured, finite encoder angles (0 for the others; non-finite
    /// measured ones are counted).
    fn innovation(&mut self, measured: &Measurement, x_bar: &State) -> Vector3<f64> {
        let mut innovation = Vector3::zeros();
        for (j, y) in measured.as_array().into_iter().enumerate() {
            if !self.measured[j] {
                continue;
            }
            if y.is_finite() {
                innovation[j] = y - x_bar[OUTPUT_STATE[j]];
            } else {
                self.rejected += 1;
            }
        }
        innovation
    }

    /// Takes `next` and `d_next` as the estimate if they are finite (else keeps the old ones
    /// and counts it).
    fn commit(&mut self, next: &State, d_next: &Vector3<f64>) -> State {
        if all_finite_9(next, d_next) {
            self.x_hat = *next;
            self.d_hat = *d_next;
            self.refresh_trig();
        } else {
            self.rejected += 1;
        }
        self.x_hat
    }
}

/// The steady-state Kalman filter with the IMU as a second, intermittent sensor.
///
/// Measurements: the encoder angles `y = [p, e, lambda]` (masked by `measured`) on every tick,
/// and on the ticks with a *new* IMU sample also `y_imu = [p, e, p_dot, e_dot]`
/// ([`ImuMeasurement`]). Two steady-state measurement-update gains are designed beforehand
/// (`heli_gains::kalman_imu_discrete`): `L` (6x3) for the encoders alone, and `L_imu` (6x7)
/// for the encoders and the IMU together, columns `[p, e, lambda, p_imu, e_imu, p_dot_imu,
/// e_dot_imu]`. Each tick predicts as [`LinearObserver`] does, then corrects with the gain of
/// the measurement set present: the IMU rows only when a fresh sample came (the filter
/// corrects only on new data; a repeated sample is not a new measurement).
///
/// With no IMU sample the update is exactly [`LinearObserver::update`] with `L` (bit for bit).
/// An IMU measurement with a non-finite component is dropped for the tick (encoders only) and
/// counted in [`ImuKalman::rejected_samples`]. No allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuKalman {
    observer: LinearObserver,
    l_imu: SMatrix<f64, 6, 7>,
    imu_corrections: u64,
}

impl ImuKalman {
    /// A filter from the discretised model, the encoders-only gain `l` (columns
    /// `[p, e, lambda]`), the encoders-and-IMU gain `l_imu` (columns `[p, e, lambda, p_imu,
    /// e_imu, p_dot_imu, e_dot_imu]`) and the mask of measured encoder angles. The estimate
    /// starts at zero.
    ///
    /// # Errors
    /// Non-finite matrix entries or an empty mask.
    pub fn new(
        ad: SMatrix<f64, 6, 6>,
        bd: SMatrix<f64, 6, 2>,
        l: SMatrix<f64, 6, 3>,
        l_imu: SMatrix<f64, 6, 7>,
        measured: [bool; 3],
    ) -> Result<Self, SettingsError> {
        all_finite("l_imu", l_imu.as_slice())?;
        let observer = LinearObserver::new(ad, bd, l, measured)?;
        let mut l_imu = l_imu;
        for (j, &m) in measured.iter().enumerate() {
            if !m {
                l_imu.set_column(j, &nalgebra::Vector6::zeros());
            }
        }
        Ok(Self {
            observer,
            l_imu,
            imu_corrections: 0,
        })
    }

    /// The encoders-only filter inside (its gain, mask and error dynamics).
    pub fn encoder_observer(&self) -> &LinearObserver {
        &self.observer
    }

    /// The encoders-and-IMU gain (unmeasured encoder columns zeroed).
    pub fn imu_gain(&self) -> &SMatrix<f64, 6, 7> {
        &self.l_imu
    }

    /// The error dynamics `(I - L_imu C_imu) Ad` of a tick with an IMU correction.
    pub fn imu_error_dynamics(&self) -> SMatrix<f64, 6, 6> {
        let mut c = SMatrix::<f64, 7, 6>::zeros();
        for (row, &state) in OUTPUT_STATE.iter().chain(IMU_STATE.iter()).enumerate() {
            c[(row, state)] = 1.0;
        }
        (SMatrix::<f64, 6, 6>::identity() - self.l_imu * c) * self.observer.ad
    }

    /// Ticks corrected with an IMU measurement since construction.
    pub fn imu_corrections(&self) -> u64 {
        self.imu_corrections
    }

    /// Count of skipped non-finite measurements and inputs since construction (encoders and
    /// IMU).
    pub fn rejected_samples(&self) -> u64 {
        self.observer.rejected
    }

    /// Estimate = the measured encoder angles (unmeasured or non-finite ones 0), rates 0.
    pub fn reset(&mut self, measured: &Measurement) {
        self.observer.reset(measured);
    }

    /// Overwrites the estimate; ignored unless every entry is finite.
    pub fn set_estimate(&mut self, x_hat: &State) {
        self.observer.set_estimate(x_hat);
    }

    /// The current estimate.
    pub fn estimate(&self) -> State {
        self.observer.x_hat
    }

    /// One tick: predict with `applied_u = [V_s_tilde, V_d]` (V, applied last tick), correct
    /// with the encoder angles `measured` and, if given, the new IMU measurement `imu`.
    pub fn update(
        &mut self,
        measured: &Measurement,
        imu: Option<&ImuMeasurement>,
        applied_u: [f64; 2],
    ) -> State {
        let o = &mut self.observer;
        let x_bar = o.predict(applied_u);
        let innovation = o.innovation(measured, &x_bar);
        // The IMU filter has no bias states (refused at design): `d_hat` stays as it is.
        let d_hat = o.d_hat;
        let next = match imu.map(ImuMeasurement::as_array) {
            Some(y) if y.iter().all(|v| v.is_finite()) => {
                let mut full = SVector::<f64, 7>::zeros();
                full.fixed_rows_mut::<3>(0).copy_from(&innovation);
                for (i, (&yi, &state)) in y.iter().zip(IMU_STATE.iter()).enumerate() {
                    full[3 + i] = yi - x_bar[state];
                }
                self.imu_corrections += 1;
                x_bar + self.l_imu * full
            }
            Some(_) => {
                o.rejected += 1;
                x_bar + o.l * innovation
            }
            None => x_bar + o.l * innovation,
        };
        self.observer.commit(&next, &d_hat)
    }
}

/// The estimator in use.
// Fixed-size by design (no allocation, not even at construction, so no `Box`): one lives in
// the control loop, a few hundred bytes more for the IMU filter's second gain do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Estimator {
    /// Measured angles, rates by filtered derivative.
    FilteredDerivative(DerivativeFilter),
    /// Observer with a gain from pole placement.
    Luenberger(LinearObserver),
    /// Observer with the steady-state Kalman (measurement-update) gain; same update as
    /// [`Estimator::Luenberger`].
    Kalman(LinearObserver),
    /// The steady-state Kalman filter that also corrects with new IMU samples
    /// (`[imu] use_in_estimator`).
    KalmanImu(ImuKalman),
    /// The extended Kalman filter on the nonlinear model, with the motors' thrust factors as
    /// states.
    Extended(ExtendedKalman),
}

impl Estimator {
    /// The estimator's one name, as configs (`estimator.kind`), summaries and logs say it;
    /// the Kalman filter with the IMU is `kalman-imu`.
    pub fn name(&self) -> &'static str {
        match self {
            Estimator::FilteredDerivative(_) => "derivative",
            Estimator::Luenberger(_) => "luenberger",
            Estimator::Kalman(_) => "kalman",
            Estimator::KalmanImu(_) => "kalman-imu",
            Estimator::Extended(_) => "ekf",
        }
    }

    /// Whether this estimator uses IMU measurements ([`Estimator::update_with_imu`]).
    pub fn uses_imu(&self) -> bool {
        matches!(self, Estimator::KalmanImu(_))
    }

    /// One tick: the state estimate from this tick's measurement and the input
    /// `[V_s_tilde, V_d]` (V) applied on the previous tick (ignored by the filtered derivative).
    /// No IMU measurement (see [`Estimator::update_with_imu`]).
    pub fn update(&mut self, measured: &Measurement, applied_u: [f64; 2]) -> State {
        self.update_with_imu(measured, None, applied_u)
    }

    /// [`Estimator::update`] with, on a tick where a new IMU sample came, its measurement
    /// (`None` on the ticks without one). Only [`Estimator::KalmanImu`] uses it; the others
    /// ignore it.
    pub fn update_with_imu(
        &mut self,
        measured: &Measurement,
        imu: Option<&ImuMeasurement>,
        applied_u: [f64; 2],
    ) -> State {
        match self {
            Estimator::FilteredDerivative(f) => f.update(measured),
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.update(measured, applied_u),
            Estimator::KalmanImu(k) => k.update(measured, imu, applied_u),
            Estimator::Extended(k) => k.update(measured, applied_u),
        }
    }

    /// One tick without a new measurement (the rig's sample is the previous one again, or
    /// older than this tick): the observers move on by the model alone; the filtered
    /// derivative holds its angles and rates.
    pub fn predict_only(&mut self, applied_u: [f64; 2]) -> State {
        match self {
            Estimator::FilteredDerivative(f) => f.estimate(),
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.predict_only(applied_u),
            Estimator::KalmanImu(k) => k.observer.predict_only(applied_u),
            Estimator::Extended(k) => k.predict_only(applied_u),
        }
    }

    /// The estimated input bias `[d_s, d_d]` on `[V_s_tilde, V_d]`, V: what the controller
    /// subtracts from its command (zeros for an estimator without bias states).
    #[inline]
    pub fn input_bias_v(&self) -> [f64; 2] {
        match self {
            Estimator::FilteredDerivative(_) => [0.0; 2],
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.input_bias_v(),
            Estimator::KalmanImu(k) => k.observer.input_bias_v(),
            Estimator::Extended(k) => k.input_bias_v(),
        }
    }

    /// Resets to the measured angles with zero rates.
    pub fn reset(&mut self, measured: &Measurement) {
        match self {
            Estimator::FilteredDerivative(f) => f.reset(measured),
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.reset(measured),
            Estimator::KalmanImu(k) => k.reset(measured),
            Estimator::Extended(k) => k.reset(measured),
        }
    }

    /// [`AttitudeTrig::of`] `x` where the estimator keeps it for its estimate and `x` has the
    /// estimate's attitude (an observer with the nonlinear prediction); `None` otherwise.
    #[inline]
    pub fn attitude_trig(&self, x: &State) -> Option<AttitudeTrig> {
        match self {
            Estimator::FilteredDerivative(_) => None,
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.attitude_trig(x),
            Estimator::KalmanImu(k) => k.observer.attitude_trig(x),
            Estimator::Extended(k) => k.attitude_trig(x),
        }
    }

    /// The current estimate.
    #[inline]
    pub fn estimate(&self) -> State {
        match self {
            Estimator::FilteredDerivative(f) => f.estimate(),
            Estimator::Luenberger(o) | Estimator::Kalman(o) => o.estimate(),
            Estimator::KalmanImu(k) => k.estimate(),
            Estimator::Extended(k) => k.estimate(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heli_model::{MotorVolts, Params, Preset, Thrust};

    fn prediction(plant: &Plant) -> NonlinearPrediction {
        NonlinearPrediction::of(plant, 1e-3)
    }

    /// Helicopters 3-10 at the report's hover voltage.
    fn heli_3_10() -> Plant {
        Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
    }

    /// `(I + A dt, B dt)` of the plant's hover linearisation.
    fn euler_discrete(plant: &Plant, dt: f64) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
        let linear = plant.linearize();
        (SMatrix::identity() + linear.a * dt, linear.b * dt)
    }

    use crate::test_rng::Rng;

    impl Rng {
        /// Mostly ordinary values of either sign, sometimes a signed zero, a tiny or a huge one.
        fn value(&mut self) -> f64 {
            self.value_with(16, 1e-300, 1e300)
        }

        /// A matrix with random entries where `cols` allows them (sometimes zero) and zeros
        /// elsewhere.
        fn within<const R: usize, const C: usize>(
            &mut self,
            cols: &[&[usize]; R],
        ) -> SMatrix<f64, R, C> {
            SMatrix::from_fn(|i, j| {
                if cols[i].contains(&j) {
                    self.value()
                } else if self.next().is_multiple_of(2) {
                    0.0
                } else {
                    -0.0
                }
            })
        }
    }

    #[test]
    fn the_sparse_prediction_is_the_dense_one_bit_for_bit() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let bits = |x: &State| x.map(f64::to_bits);
        let mut sparse_ticks = 0;
        for case in 0..400 {
            let ad = rng.within::<6, 6>(&AD_COLS);
            let bd = rng.within::<6, 2>(&BD_COLS);
            let gd = rng.within::<6, 3>(&GD_COLS);
            let mut o = LinearObserver::new(ad, bd, SMatrix::zeros(), [true; 3]).unwrap();
            assert!(o.sparse_predict);
            if case % 2 == 0 {
                let disturbed = [true, case % 4 == 0, case % 8 == 0];
                o = o
                    .with_disturbances(disturbed, gd, SMatrix::zeros())
                    .unwrap();
                assert!(o.sparse_predict);
            }
            for tick in 0..50 {
                o.x_hat = State::from_fn(|_, _| rng.value());
                o.d_hat = Vector3::from_fn(|_, _| rng.value());
                if tick == 0 {
                    o.x_hat = State::zeros();
                }
                let mut u = Vector2::from_fn(|_, _| rng.value());
                match rng.next() % 32 {
                    0 => u[0] = f64::NAN,
                    1 => u[1] = f64::INFINITY,
                    _ => {}
                }
                let dense = o.linear_prediction_dense(&u);
                if let Some(sparse) = o.linear_prediction_sparse(&u) {
                    sparse_ticks += 1;
                    assert_eq!(bits(&sparse), bits(&dense), "case {case} tick {tick}");
                }
            }
        }
        assert!(
            sparse_ticks > 10_000,
            "the sparse path ran {sparse_ticks} times"
        );
        // A dense matrix: the prediction is the dense one.
        let ad = SMatrix::<f64, 6, 6>::from_fn(|i, j| 1.0 + (i * 6 + j) as f64 * 0.01);
        let o = LinearObserver::new(ad, SMatrix::zeros(), SMatrix::zeros(), [true; 3]).unwrap();
        assert!(!o.sparse_predict);
        let mut a = o;
        a.set_estimate(&State::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6));
        let mut b = a;
        let x = a.predict_only([0.1, 0.2]);
        assert_eq!(bits(&x), bits(&(ad * b.estimate())));
        b.sparse_predict = false;
        assert_eq!(bits(&b.predict_only([0.1, 0.2])), bits(&x));
    }

    #[test]
    fn the_finiteness_test_is_that_of_each_entry() {
        let mut rng = Rng(777);
        for _ in 0..20_000 {
            let mut x = State::from_fn(|_, _| rng.value());
            let mut d = Vector3::from_fn(|_, _| rng.value());
            let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX];
            for _ in 0..rng.next() % 3 {
                let v = bad[(rng.next() % 4) as usize];
                match (rng.next() % 9) as usize {
                    i @ 0..6 => x[i] = v,
                    i => d[i - 6] = v,
                }
            }
            let want = x.iter().chain(d.iter()).all(|v| v.is_finite());
            assert_eq!(all_finite_9(&x, &d), want, "{x} {d}");
        }
    }

    #[test]
    fn an_observer_updates_as_with_dense_products() {
        // Whole ticks of the heli's own model, with bias states and the nonlinear prediction,
        // against the same observer forced onto the dense products.
        let plant = heli_3_10();
        let dt = 1e-3;
        let (ad, bd) = euler_discrete(&plant, dt);
        let mut l = SMatrix::<f64, 6, 3>::zeros();
        for (j, &state) in OUTPUT_STATE.iter().enumerate() {
            l[(state, j)] = 0.1;
            l[(state + 1, j)] = 2.0;
        }
        let gd = SMatrix::<f64, 6, 3>::from_fn(|i, j| if j < 2 { bd[(i, j)] } else { 0.0 });
        let ld = SMatrix::<f64, 3, 3>::from_element(0.01);
        let mut fast = LinearObserver::new(ad, bd, l, [true; 3])
            .unwrap()
            .with_disturbances([true, true, false], gd, ld)
            .unwrap()
            .with_nonlinear_prediction(prediction(&plant))
            .unwrap();
        assert!(fast.sparse_predict);
        let mut dense = fast;
        dense.sparse_predict = false;
        let mut rng = Rng(12345);
        for k in 0..5000 {
            let t = f64::from(k) * dt;
            let mut y = Measurement {
                p_rad: 0.2 * (3.0 * t).sin(),
                e_rad: 0.1 * t.cos(),
                lambda_rad: 0.5 * t,
            };
            let mut u = [0.3 * (7.0 * t).sin(), -0.2 * t.cos()];
            match rng.next() % 64 {
                0 => y.e_rad = f64::NAN,
                1 => u[1] = f64::INFINITY,
                2 => u = [0.0, -0.0],
                _ => {}
            }
            let (a, b) = if k % 100 == 7 {
                (fast.predict_only(u), dense.predict_only(u))
            } else {
                (fast.update(&y, u), dense.update(&y, u))
            };
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "tick {k}");
            assert_eq!(fast, dense_but_sparse(&dense), "tick {k}");
        }
    }

    /// `o` with the sparse prediction flag set (to compare the rest of the state).
    fn dense_but_sparse(o: &LinearObserver) -> LinearObserver {
        let mut o = *o;
        o.sparse_predict = true;
        o
    }

    #[test]
    fn the_input_lag_predicts_with_the_motors_first_order_response() {
        // A pure integrator from V_d to p_dot (Ad = I + e_{p} T, Bd = K1 T on p_dot): the
        // predicted rate after a step of V_d follows K1 V (t - tau (1 - exp(-t / tau))).
        let (dt, tau, k1, v) = (1e-3, 0.03, 0.5, 2.0);
        let mut ad = SMatrix::<f64, 6, 6>::identity();
        ad[(idx::P, idx::P_DOT)] = dt;
        let mut bd = SMatrix::<f64, 6, 2>::zeros();
        bd[(idx::P_DOT, 1)] = k1 * dt;
        let plain = LinearObserver::new(ad, bd, SMatrix::zeros(), [true; 3]).unwrap();
        let mut lagged = plain.with_input_lag(tau, dt).unwrap();
        let mut instant = plain;
        for _ in 0..100 {
            lagged.predict_only([0.0, v]);
            instant.predict_only([0.0, v]);
        }
        let t = 0.1;
        let want = k1 * v * (t - tau * (1.0 - (-t / tau).exp()));
        let got = lagged.estimate()[idx::P_DOT];
        assert!((got - want).abs() < 0.01 * want, "{got} against {want}");
        assert!((instant.estimate()[idx::P_DOT] - k1 * v * t).abs() < 1e-9);
        assert!(lagged.with_input_lag(0.0, dt).is_err());
    }

    #[test]
    fn the_kept_trigonometry_is_that_of_the_estimate() {
        let plant = heli_3_10();
        let dt = 1e-3;
        let (ad, bd) = euler_discrete(&plant, dt);
        let l = SMatrix::<f64, 6, 3>::from_element(0.05);
        let plain = LinearObserver::new(ad, bd, l, [true; 3]).unwrap();
        // A linear prediction keeps none: the controller evaluates its own.
        assert_eq!(plain.attitude_trig(&plain.estimate()), None);
        let mut o = plain.with_nonlinear_prediction(prediction(&plant)).unwrap();
        let check = |o: &LinearObserver| {
            let x = o.estimate();
            assert_eq!(o.attitude_trig(&x), Some(AttitudeTrig::of(&x)));
            let mut other = x;
            other[idx::E] += 1e-9;
            assert_eq!(o.attitude_trig(&other), None, "another attitude");
        };
        check(&o);
        o.reset(&Measurement {
            p_rad: 0.2,
            e_rad: -0.1,
            lambda_rad: 0.5,
        });
        check(&o);
        for k in 0..200 {
            let t = f64::from(k) * dt;
            let y = Measurement {
                p_rad: 0.2 + 0.1 * t,
                e_rad: -0.1 + 0.2 * t,
                lambda_rad: 0.5,
            };
            o.update(&y, [0.3, -0.2]);
            check(&o);
        }
        o.predict_only([0.1, 0.1]);
        check(&o);
        o.set_estimate(&State::new(0.3, 0.0, 0.2, 0.0, 1.0, 0.0));
        check(&o);
        // A refused estimate keeps the old one and its trigonometry.
        o.set_estimate(&State::from_element(f64::NAN));
        assert_eq!(o.estimate()[idx::P], 0.3);
        check(&o);
    }

    #[test]
    fn the_nonlinear_residual_is_the_plants_difference_from_its_linearisation() {
        let plant = heli_3_10();
        let model = prediction(&plant);
        let linear = plant.linearize();
        // At hover the two agree.
        let zero = State::zeros();
        let [e, l] = model.residual(&zero, &AttitudeTrig::of(&zero), &Vector2::zeros());
        assert!(e.abs() < 1e-12 && l.abs() < 1e-12, "{e} {l}");
        // Away from it the residual is exactly what the linear model misses.
        let x = State::new(0.3, 0.1, 0.25, -0.05, 1.0, 0.2);
        let u = Vector2::new(0.4, -0.3);
        let v_s = plant.derived().v_s_star + u[0];
        let f = plant.derivative(&x, MotorVolts::from_sum_diff(v_s, u[1]));
        let f_linear = linear.a * x + linear.b * u;
        let [e, l] = model.residual(&x, &AttitudeTrig::of(&x), &u);
        assert!((e - (f[idx::E_DOT] - f_linear[idx::E_DOT])).abs() < 1e-12);
        assert!((l - (f[idx::LAMBDA_DOT] - f_linear[idx::LAMBDA_DOT])).abs() < 1e-12);
        // The rows the residual leaves alone are linear in the model.
        assert!((f[idx::P_DOT] - f_linear[idx::P_DOT]).abs() < 1e-12);
    }
}
