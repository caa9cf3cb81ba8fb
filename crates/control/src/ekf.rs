//! The extended Kalman filter on the nonlinear model, with each motor's thrust factor as a
//! state.
//!
//! Why: with the pitch seen through travel alone (`y = [e, lambda]`), an unequal pair of
//! motors is the estimate's largest error. A constant bias on `V_d` (the linear filter's bias
//! state) is right only at the voltages it was learnt at: the weaker motor's missing thrust
//! is a fraction of its voltage, so every change of `V_s` (an elevation-rate step) changes
//! the torque, and the linear filter explains the change by a pitch offset until the bias
//! catches up. Here the thrust of each motor is `(1 + delta) K_f V`, with `delta_f`,
//! `delta_b` random walks: the torque follows the voltages. The gain is the filter's own
//! covariance, propagated each tick from an initial uncertainty, so the thrust factors are
//! learnt in the first seconds (not at the steady-state gain's slow rate) and the gain is
//! right at every attitude and voltage.
//!
//! State `z = [p, p_dot, e, e_dot, lambda, lambda_dot, delta_f, delta_b]`. One tick:
//! ```text
//! a(z, V)   = [K1 V_d', L2/J_e cos e + L3/J_e V_s' cos p, L4/J_lambda V_s' cos e sin p]
//!             with V_f' = (1 + delta_f) V_f, V_b' = (1 + delta_b) V_b, V_s' = V_f' + V_b',
//!             V_d' = V_f' - V_b'
//! z_bar     = angles + T rates + T^2/2 a, rates + T a, deltas      (the accelerations held)
//! P_bar     = F P F^T + Q                 F = dz_bar/dz at (z, V)
//! per measured angle j (scalar updates, in order p, e, lambda):
//!   k = P_bar[:, j] / (P_bar[j, j] + r_j),  z += k (y_j - z_j),  P -= k P[j, :]
//! ```
//! Fixed-size, no allocation. About 3,800 instructions a tick (callgrind, `heli sim --config
//! configs/sim-e-lambda.toml --scenario steps`: 1,800 the prediction, 1,150 keeping the
//! covariance symmetric and checking it finite; 5,400 with the dense `F P F^T`): a few
//! microseconds of the 1 ms period.

use core::ops::AddAssign;

use heli_model::{Plant, State, idx, sin_cos};
use nalgebra::{SMatrix, SVector, Vector2};

use crate::error::{SettingsError, all_finite, positive};
use crate::estimator::{
    AttitudeTrig, Measurement, NonlinearPrediction, OUTPUT_STATE, measured_angles, model_input,
};

/// The filter's state: the helicopter's six, then the thrust factors' deviations
/// `[delta_f, delta_b]` (dimensionless).
type Z = SVector<f64, 8>;
type M8 = SMatrix<f64, 8, 8>;

const DELTA_F: usize = 6;
const DELTA_B: usize = 7;

/// Each axis's `(angle, rate)` states, in the order of the accelerations `[p, e, lambda]`.
const AXES: [(usize, usize); 3] = [
    (idx::P, idx::P_DOT),
    (idx::E, idx::E_DOT),
    (idx::LAMBDA, idx::LAMBDA_DOT),
];
/// The states each acceleration depends on (the nonzero columns of its Jacobian row).
const JAC_COLS: [&[usize]; 3] = [
    &[DELTA_F, DELTA_B],
    &[idx::P, idx::E, DELTA_F, DELTA_B],
    &[idx::P, idx::E, DELTA_F, DELTA_B],
];

/// `F P F^T` for the prediction's Jacobian `F = I + E` (`P` symmetric): per axis, the
/// angle's row of `E` is `T` at its rate plus `T^2/2` times the acceleration's Jacobian row
/// `jac`, the rate's row `T` times it, and the thrust factors' rows are zero. `H = P F^T` is
/// `P` plus a few columns' sums ([`times_f_transposed`]), `H^T = F P` because `P` is
/// symmetric, and `F P F^T = (F P) F^T` the same again: over `E`'s 23 nonzero entries of 64,
/// on whole columns.
fn propagate(p: &M8, jac: &SMatrix<f64, 3, 8>, dt: f64) -> M8 {
    times_f_transposed(&times_f_transposed(p, jac, dt).transpose(), jac, dt)
}

/// `M F^T = M + M E^T`: column `j` of `M E^T` is the sum over `k` of `E[j, k]` times column
/// `k` of `M` (see [`propagate`]).
fn times_f_transposed(m: &M8, jac: &SMatrix<f64, 3, 8>, dt: f64) -> M8 {
    let half_dt2 = 0.5 * dt * dt;
    let mut out = *m;
    for (axis, (angle, rate)) in AXES.into_iter().enumerate() {
        let mut j_col = SVector::<f64, 8>::zeros();
        for &c in JAC_COLS[axis] {
            j_col += m.column(c) * jac[(axis, c)];
        }
        let angle_col = m.column(rate) * dt + j_col * half_dt2;
        out.column_mut(angle).add_assign(&angle_col);
        out.column_mut(rate).add_assign(&(j_col * dt));
    }
    out
}

/// The model's constants the filter predicts with (from `heli_model::Derived`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfModel {
    /// The hover voltage, the elevation and travel constants and the loop period: those of
    /// the linear observer's nonlinear prediction.
    pub nonlinear: NonlinearPrediction,
    /// `K1 = L1 / J_p`, rad/s^2 per V of `V_d`.
    pub k1: f64,
}

impl EkfModel {
    /// The constants of `plant`'s derived model, at the loop period `dt_s`.
    pub fn of(plant: &Plant, dt_s: f64) -> Self {
        let d = plant.derived();
        Self {
            nonlinear: NonlinearPrediction::of(plant, dt_s),
            k1: d.l1 / d.j_p,
        }
    }
}

/// The filter's noise and start: all variances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfNoise {
    /// Process noise per tick on the six states, state units squared.
    pub q: [f64; 6],
    /// Process noise per tick on `[delta_f, delta_b]`.
    pub q_thrust: [f64; 2],
    /// Measurement noise of `[p, e, lambda]`, rad^2.
    pub r: [f64; 3],
    /// Variance of each thrust factor's deviation at the start (and after a reset).
    pub thrust_variance_initial: f64,
}

/// Variances at a reset of the states the measurement does not give: an unmeasured angle
/// (rad^2, the pitch within its envelope) and the rates ((rad/s)^2, at rest or hovering).
const ANGLE_VARIANCE_UNMEASURED: f64 = 0.01;
const RATE_VARIANCE_INITIAL: f64 = 1e-4;

/// The extended Kalman filter (see the module's documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtendedKalman {
    model: EkfModel,
    noise: EkfNoise,
    measured: [bool; 3],
    z: Z,
    p: M8,
    /// The diagonal of the initial covariance (the states, then the thrust factors): kept as
    /// eight numbers, not a matrix, so that the estimator in the loop stays small.
    p_initial_diagonal: [f64; 8],
    /// The process noise's diagonal, per tick.
    q_diagonal: [f64; 8],
    /// The motors' first-order lag as `1 - exp(-T / tau)` per period (`None`: no lag).
    input_lag: Option<f64>,
    /// The applied input after the motors' lag, `[V_s_tilde, V_d]`, V.
    u_lagged: Vector2<f64>,
    /// The voltages `[V_f, V_b]` of the last prediction (after the lag), V.
    last_motors_v: [f64; 2],
    trig: AttitudeTrig,
    rejected: u64,
}

impl ExtendedKalman {
    /// A filter measuring the angles of `measured` (`[p, e, lambda]`), starting at zero.
    ///
    /// # Errors
    /// Non-finite constants, a non-positive period or variance (`r` of a measured angle,
    /// the initial thrust variance), a negative process noise, or an empty mask.
    pub fn new(
        model: EkfModel,
        noise: EkfNoise,
        measured: [bool; 3],
    ) -> Result<Self, SettingsError> {
        let n = &model.nonlinear;
        all_finite(
            "model",
            &[
                n.v_s_star_v,
                model.k1,
                n.l2_over_j_e,
                n.l3_over_j_e,
                n.l4_over_j_lambda,
            ],
        )?;
        positive("dt_s", n.dt_s)?;
        for &q in noise.q.iter().chain(&noise.q_thrust) {
            if !(q.is_finite() && q >= 0.0) {
                return Err(SettingsError::new("q", "must be finite and >= 0"));
            }
        }
        for (&r, &m) in noise.r.iter().zip(&measured) {
            if m {
                positive("r", r)?;
            }
        }
        positive("thrust_variance_initial", noise.thrust_variance_initial)?;
        if measured == [false; 3] {
            return Err(SettingsError::new("measured", "at least one angle"));
        }
        let mut q_diagonal = [0.0; 8];
        for (q, &v) in q_diagonal
            .iter_mut()
            .zip(noise.q.iter().chain(&noise.q_thrust))
        {
            *q = v;
        }
        let mut p_initial_diagonal = [0.0; 8];
        for (j, &state) in OUTPUT_STATE.iter().enumerate() {
            p_initial_diagonal[state] = if measured[j] {
                noise.r[j]
            } else {
                ANGLE_VARIANCE_UNMEASURED
            };
            p_initial_diagonal[state + 1] = RATE_VARIANCE_INITIAL;
        }
        p_initial_diagonal[DELTA_F] = noise.thrust_variance_initial;
        p_initial_diagonal[DELTA_B] = noise.thrust_variance_initial;
        let mut filter = Self {
            model,
            noise,
            measured,
            z: Z::zeros(),
            p: M8::from_diagonal(&SVector::from(p_initial_diagonal)),
            p_initial_diagonal,
            q_diagonal,
            input_lag: None,
            u_lagged: Vector2::zeros(),
            last_motors_v: [0.0; 2],
            trig: AttitudeTrig::of(&State::zeros()),
            rejected: 0,
        };
        filter.refresh_trig();
        Ok(filter)
    }

    /// Predicts with the motors' first-order lag `tau_s` on the applied input.
    ///
    /// # Errors
    /// A non-positive `tau_s`.
    pub fn with_input_lag(mut self, tau_s: f64) -> Result<Self, SettingsError> {
        positive("motor_lag_s", tau_s)?;
        self.input_lag = Some(1.0 - (-self.model.nonlinear.dt_s / tau_s).exp());
        Ok(self)
    }

    /// The noise the filter was made with.
    pub fn noise(&self) -> &EkfNoise {
        &self.noise
    }

    /// The mask of measured outputs `[p, e, lambda]`.
    pub fn measured(&self) -> [bool; 3] {
        self.measured
    }

    /// The current estimate of the helicopter's state.
    pub fn estimate(&self) -> State {
        self.z.fixed_rows::<6>(0).into_owned()
    }

    /// The estimated thrust factors' deviations `[delta_f, delta_b]` (0: as the model).
    pub fn thrust_deviation(&self) -> [f64; 2] {
        [self.z[DELTA_F], self.z[DELTA_B]]
    }

    /// The covariance of the estimate, 8x8 (states, then `[delta_f, delta_b]`).
    pub fn covariance(&self) -> &M8 {
        &self.p
    }

    /// The thrust factors' effect as input biases `[d_s, d_d]` on `[V_s_tilde, V_d]`, V, at
    /// the voltages of the last prediction: what the controller subtracts from its command.
    pub fn input_bias_v(&self) -> [f64; 2] {
        let [v_f, v_b] = self.last_motors_v;
        let (d_f, d_b) = (self.z[DELTA_F] * v_f, self.z[DELTA_B] * v_b);
        [d_f + d_b, d_f - d_b]
    }

    /// [`AttitudeTrig::of`] `x`, if `x` has the estimate's pitch and elevation (`None`
    /// otherwise: the caller evaluates it).
    pub fn attitude_trig(&self, x: &State) -> Option<AttitudeTrig> {
        let same = |i: usize| x[i].to_bits() == self.z[i].to_bits();
        (same(idx::P) && same(idx::E)).then_some(self.trig)
    }

    /// Count of skipped non-finite measurements and inputs, and of ticks whose result was
    /// not finite (the filter started again from the measurement), since construction.
    pub fn rejected_samples(&self) -> u64 {
        self.rejected
    }

    /// Estimate = the measured angles (unmeasured or non-finite ones 0), rates 0, thrust as
    /// the model; the covariance starts again from its initial value.
    pub fn reset(&mut self, measured: &Measurement) {
        self.z = Z::zeros();
        self.z
            .fixed_rows_mut::<6>(0)
            .copy_from(&measured_angles(&self.measured, measured));
        self.p = M8::from_diagonal(&SVector::from(self.p_initial_diagonal));
        self.refresh_trig();
    }

    /// Overwrites the state estimate (e.g. to hand over from another estimator); ignored
    /// unless every entry is finite. The thrust factors and the covariance are kept.
    pub fn set_estimate(&mut self, x_hat: &State) {
        if x_hat.iter().all(|v| v.is_finite()) {
            self.z.fixed_rows_mut::<6>(0).copy_from(x_hat);
            self.refresh_trig();
        }
    }

    /// One tick: predict with `applied_u = [V_s_tilde, V_d]` (V, applied last tick), correct
    /// with `measured`.
    pub fn update(&mut self, measured: &Measurement, applied_u: [f64; 2]) -> State {
        let (mut z, mut p) = self.predict(applied_u);
        for (j, y) in measured.as_array().into_iter().enumerate() {
            if !self.measured[j] {
                continue;
            }
            if !y.is_finite() {
                self.rejected += 1;
                continue;
            }
            let s = OUTPUT_STATE[j];
            let k = p.column(s) / (p[(s, s)] + self.noise.r[j]);
            z += k * (y - z[s]);
            let row = p.row(s).into_owned();
            p -= k * row;
        }
        self.commit(z, p, Some(measured))
    }

    /// One tick without a measurement: the estimate moves on by the model alone.
    pub fn predict_only(&mut self, applied_u: [f64; 2]) -> State {
        let (z, p) = self.predict(applied_u);
        self.commit(z, p, None)
    }

    /// The prediction of the state and its covariance (see the module's documentation).
    fn predict(&mut self, applied_u: [f64; 2]) -> (Z, M8) {
        let u = model_input(
            applied_u,
            self.input_lag,
            &mut self.u_lagged,
            &mut self.rejected,
        );
        let (m, k1) = (&self.model.nonlinear, self.model.k1);
        let v_s = m.v_s_star_v + u[0];
        let (v_f, v_b) = (0.5 * (v_s + u[1]), 0.5 * (v_s - u[1]));
        self.last_motors_v = [v_f, v_b];
        let z = &self.z;
        let (v_f_true, v_b_true) = ((1.0 + z[DELTA_F]) * v_f, (1.0 + z[DELTA_B]) * v_b);
        let (v_s_true, v_d_true) = (v_f_true + v_b_true, v_f_true - v_b_true);
        let AttitudeTrig {
            sin_p,
            cos_p,
            cos_e,
        } = self.trig;
        let sin_e = sin_cos(z[idx::E]).0;
        let acc = [
            k1 * v_d_true,
            m.l2_over_j_e * cos_e + m.l3_over_j_e * v_s_true * cos_p,
            m.l4_over_j_lambda * v_s_true * cos_e * sin_p,
        ];
        // d(acc)/dz: rows [p_ddot, e_ddot, lambda_ddot], columns the eight states.
        let mut jac = SMatrix::<f64, 3, 8>::zeros();
        jac[(0, DELTA_F)] = k1 * v_f;
        jac[(0, DELTA_B)] = -k1 * v_b;
        jac[(1, idx::P)] = -m.l3_over_j_e * v_s_true * sin_p;
        jac[(1, idx::E)] = -m.l2_over_j_e * sin_e;
        jac[(1, DELTA_F)] = m.l3_over_j_e * v_f * cos_p;
        jac[(1, DELTA_B)] = m.l3_over_j_e * v_b * cos_p;
        let travel = m.l4_over_j_lambda * cos_e * sin_p;
        jac[(2, idx::P)] = m.l4_over_j_lambda * v_s_true * cos_e * cos_p;
        jac[(2, idx::E)] = -m.l4_over_j_lambda * v_s_true * sin_e * sin_p;
        jac[(2, DELTA_F)] = travel * v_f;
        jac[(2, DELTA_B)] = travel * v_b;

        let dt = m.dt_s;
        let half_dt2 = 0.5 * dt * dt;
        let mut z_bar = *z;
        for (axis, (angle, rate)) in AXES.into_iter().enumerate() {
            z_bar[angle] += dt * z[rate] + half_dt2 * acc[axis];
            z_bar[rate] += dt * acc[axis];
        }
        let mut p_bar = propagate(&self.p, &jac, dt);
        for (i, q) in self.q_diagonal.iter().enumerate() {
            p_bar[(i, i)] += q;
        }
        (z_bar, p_bar)
    }

    /// Takes `z` and `p` (symmetrised) if they are finite; else counts it and starts again
    /// from `measured` (or keeps the old estimate without one).
    fn commit(&mut self, z: Z, p: M8, measured: Option<&Measurement>) -> State {
        // `v * 0` is 0 for every finite `v` and NaN otherwise: one sum, no branch per entry.
        let finite = z.iter().chain(p.iter()).fold(0.0, |sum, v| sum + v * 0.0) == 0.0;
        if finite {
            self.z = z;
            // Symmetric again (the updates and the propagation round each triangle on its
            // own): each pair averaged.
            let mut p = p;
            for j in 0..8 {
                for i in j + 1..8 {
                    let mean = 0.5 * (p[(i, j)] + p[(j, i)]);
                    p[(i, j)] = mean;
                    p[(j, i)] = mean;
                }
            }
            self.p = p;
            self.refresh_trig();
        } else {
            self.rejected += 1;
            if let Some(y) = measured {
                self.reset(y);
            }
        }
        self.estimate()
    }

    fn refresh_trig(&mut self) {
        self.trig = AttitudeTrig::of(&self.estimate());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `F P F^T` with `F` built whole, as [`propagate`] describes it.
    fn dense(p: &M8, jac: &SMatrix<f64, 3, 8>, dt: f64) -> M8 {
        let mut f = M8::identity();
        for (axis, (angle, rate)) in AXES.into_iter().enumerate() {
            f[(angle, rate)] = dt;
            for c in 0..8 {
                f[(angle, c)] += 0.5 * dt * dt * jac[(axis, c)];
                f[(rate, c)] += dt * jac[(axis, c)];
            }
        }
        f * p * f.transpose()
    }

    #[test]
    fn the_structured_propagation_is_the_dense_product() {
        let mut rng = crate::test_rng::Rng(0x9e37_79b9_7f4a_7c15);
        // Values in (-1, 1).
        let mut v = move || rng.value_with(u64::MAX, 0.0, 0.0);
        for _ in 0..200 {
            let a = M8::from_fn(|_, _| v());
            let p = a * a.transpose();
            let mut jac = SMatrix::<f64, 3, 8>::zeros();
            for (axis, cols) in JAC_COLS.iter().enumerate() {
                for &c in *cols {
                    jac[(axis, c)] = 10.0 * v();
                }
            }
            let dt = 1e-3 * (1.0 + 0.5 * v());
            let (s, d) = (propagate(&p, &jac, dt), dense(&p, &jac, dt));
            let scale = d.amax();
            assert!(
                (s - d).amax() <= 1e-14 * scale,
                "{}",
                (s - d).amax() / scale
            );
        }
    }
}
