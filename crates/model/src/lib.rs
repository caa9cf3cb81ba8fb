//! Plant model of the Quanser 3-DOF helicopter (NTNU TTK4115 lab rig).
//!
//! Pure math: parameters and their presets, the derived constants, the nonlinear equations of
//! motion on `x = [p, p_dot, e, e_dot, lambda, lambda_dot]`, the equilibrium, the analytic
//! linearisation and a fixed-step RK4 integrator. No time, threads or I/O.
//!
//! Conventions (assignment v4.5): positive pitch is front motor up, elevation 0 is the arm
//! horizontal, `V_s = V_f + V_b`, `V_d = V_f - V_b`, lift per motor `F = K_f V`. The signs follow
//! the consistent model (`L2 = g (m_c l_c - 2 m_p l_h)`, `L4 = -l_h K_f`,
//! `K3 = L4 V_s_star / J_lambda`), not the report's slips (see `docs/model.md`).

#![deny(unsafe_code)]

use nalgebra::{SMatrix, SVector};

mod linear;
mod params;

pub use linear::{ControllerModel, IntegralModel, LinearModel};
pub use params::{Derived, Geometry, ModelError, Params, Preset, Thrust};

/// Six-state vector `[p, p_dot, e, e_dot, lambda, lambda_dot]` in rad and rad/s.
pub type State = SVector<f64, 6>;

/// Index of each state in [`State`], so code says `x[idx::E]`, not `x[2]`.
pub mod idx {
    /// Pitch, rad.
    pub const P: usize = 0;
    /// Pitch rate, rad/s.
    pub const P_DOT: usize = 1;
    /// Elevation, rad.
    pub const E: usize = 2;
    /// Elevation rate, rad/s.
    pub const E_DOT: usize = 3;
    /// Travel, rad.
    pub const LAMBDA: usize = 4;
    /// Travel rate, rad/s.
    pub const LAMBDA_DOT: usize = 5;
    /// Names in state order, as used in configs, logs and JSON.
    pub const NAMES: [&str; 6] = ["p", "p_dot", "e", "e_dot", "lambda", "lambda_dot"];
}

pub use heli_hal::MotorVolts;

/// The helicopter plant: parameters with their derived constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    params: Params,
    derived: Derived,
}

impl Plant {
    /// Builds the plant from validated parameters.
    pub fn new(params: Params) -> Self {
        Self {
            derived: Derived::from_params(&params),
            params,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The derived constants (`J_*`, `L1..L4`, `V_s_star`, `K1..K3`).
    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// State derivative with the lift of each motor given in newtons (front, back).
    ///
    /// This is the physics; [`Plant::derivative`] maps volts to lift with `K_f`. A simulator
    /// with unequal motors scales the forces before calling this.
    pub fn derivative_from_lift(&self, x: &State, lift_front_n: f64, lift_back_n: f64) -> State {
        let p = &self.params;
        let d = &self.derived;
        let (sin_p, cos_p) = x[idx::P].sin_cos();
        let cos_e = x[idx::E].cos();
        let lift_sum = lift_front_n + lift_back_n;
        let p_ddot = p.l_p * (lift_front_n - lift_back_n) / d.j_p;
        let e_ddot = (d.l2 * cos_e + p.l_h * lift_sum * cos_p) / d.j_e;
        let lambda_ddot = -p.l_h * lift_sum * cos_e * sin_p / d.j_lambda;
        State::new(
            x[idx::P_DOT],
            p_ddot,
            x[idx::E_DOT],
            e_ddot,
            x[idx::LAMBDA_DOT],
            lambda_ddot,
        )
    }

    /// Nonlinear state derivative for motor voltages `u` (V).
    pub fn derivative(&self, x: &State, u: MotorVolts) -> State {
        let k_f = self.params.k_f;
        self.derivative_from_lift(x, k_f * u.front, k_f * u.back)
    }

    /// The equilibrium: `p = e = lambda = 0`, at rest, with `V_s = V_s_star`, `V_d = 0`.
    pub fn equilibrium(&self) -> (State, MotorVolts) {
        (
            State::zeros(),
            MotorVolts::from_sum_diff(self.derived.v_s_star, 0.0),
        )
    }

    /// Analytic Jacobians of [`Plant::derivative`] at state `x` and inputs `(V_s, V_d)` (V):
    /// `(df/dx, df/d[V_s, V_d])`.
    pub fn jacobian(
        &self,
        x: &State,
        v_s: f64,
        v_d: f64,
    ) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
        let _ = v_d; // V_d enters linearly and only in p_ddot: no state Jacobian term depends on it.
        let d = &self.derived;
        let (sin_p, cos_p) = x[idx::P].sin_cos();
        let (sin_e, cos_e) = x[idx::E].sin_cos();
        let mut a = SMatrix::<f64, 6, 6>::zeros();
        a[(idx::P, idx::P_DOT)] = 1.0;
        a[(idx::E, idx::E_DOT)] = 1.0;
        a[(idx::LAMBDA, idx::LAMBDA_DOT)] = 1.0;
        // e_ddot = (L2 cos e + L3 V_s cos p) / J_e
        a[(idx::E_DOT, idx::P)] = -d.l3 * v_s * sin_p / d.j_e;
        a[(idx::E_DOT, idx::E)] = -d.l2 * sin_e / d.j_e;
        // lambda_ddot = L4 V_s cos e sin p / J_lambda
        a[(idx::LAMBDA_DOT, idx::P)] = d.l4 * v_s * cos_e * cos_p / d.j_lambda;
        a[(idx::LAMBDA_DOT, idx::E)] = -d.l4 * v_s * sin_e * sin_p / d.j_lambda;
        let mut b = SMatrix::<f64, 6, 2>::zeros();
        b[(idx::P_DOT, 1)] = d.l1 / d.j_p;
        b[(idx::E_DOT, 0)] = d.l3 * cos_p / d.j_e;
        b[(idx::LAMBDA_DOT, 0)] = d.l4 * cos_e * sin_p / d.j_lambda;
        (a, b)
    }

    /// The linear model about the equilibrium, inputs `[V_s_tilde, V_d_tilde]`.
    pub fn linearize(&self) -> LinearModel {
        let (x0, u0) = self.equilibrium();
        let (a, b) = self.jacobian(&x0, u0.sum(), u0.diff());
        LinearModel { a, b }
    }
}

/// One fixed RK4 step of the plant over `dt_s` seconds with inputs held (zero-order hold),
/// using a caller-supplied derivative so that simulators can add effects (limits, motor
/// asymmetry) without copying the integrator.
pub fn rk4_step_with<F>(x: &State, dt_s: f64, mut f: F) -> State
where
    F: FnMut(&State) -> State,
{
    let k1 = f(x);
    let k2 = f(&(x + k1 * (0.5 * dt_s)));
    let k3 = f(&(x + k2 * (0.5 * dt_s)));
    let k4 = f(&(x + k3 * dt_s));
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt_s / 6.0)
}

/// One fixed RK4 step of the nonlinear plant with motor voltages `u` held over `dt_s` seconds.
pub fn rk4_step(plant: &Plant, x: &State, u: MotorVolts, dt_s: f64) -> State {
    rk4_step_with(x, dt_s, |s| plant.derivative(s, u))
}
