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
    accel: Accelerations,
}

/// The equations of motion's constant factors, divided out once: each acceleration is one
/// product per term.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Accelerations {
    /// `l_p / J_p`: pitch acceleration per newton of lift difference.
    pitch_per_n: f64,
    /// `L2 / J_e`: elevation acceleration of gravity at `cos e = 1`.
    elevation_gravity: f64,
    /// `l_h / J_e`: elevation acceleration per newton of lift.
    elevation_per_n: f64,
    /// `-l_h / J_lambda`: travel acceleration per newton of lift.
    travel_per_n: f64,
}

impl Plant {
    /// Builds the plant from validated parameters.
    pub fn new(params: Params) -> Self {
        let derived = Derived::from_params(&params);
        Self {
            accel: Accelerations {
                pitch_per_n: params.l_p / derived.j_p,
                elevation_gravity: derived.l2 / derived.j_e,
                elevation_per_n: params.l_h / derived.j_e,
                travel_per_n: -params.l_h / derived.j_lambda,
            },
            derived,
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
    ///
    /// The sines and cosines come from [`sin_cos`] (a polynomial on the angles the rig
    /// reaches, `libm` beyond), and the constant factors are divided out once in
    /// [`Plant::new`]: the same equations as `docs/model.md`'s to a few ulps.
    pub fn derivative_from_lift(&self, x: &State, lift_front_n: f64, lift_back_n: f64) -> State {
        self.derivative_held(x, &self.held_lift(lift_front_n, lift_back_n))
    }

    /// The lift's terms of the accelerations for the lift of each motor (N), for lifts held
    /// over an integration step: computed once per step, not on every stage.
    pub fn held_lift(&self, lift_front_n: f64, lift_back_n: f64) -> HeldLift {
        let a = &self.accel;
        let lift_sum = lift_front_n + lift_back_n;
        HeldLift {
            p_ddot: a.pitch_per_n * (lift_front_n - lift_back_n),
            elevation: a.elevation_per_n * lift_sum,
            travel: a.travel_per_n * lift_sum,
        }
    }

    /// [`Plant::derivative_from_lift`] with the lift's terms from [`Plant::held_lift`] (the
    /// same numbers, bit for bit).
    #[inline]
    pub fn derivative_held(&self, x: &State, lift: &HeldLift) -> State {
        let (sin_p, cos_p) = sin_cos(x[idx::P]);
        let cos_e = sin_cos(x[idx::E]).1;
        let e_ddot = self.accel.elevation_gravity * cos_e + lift.elevation * cos_p;
        let lambda_ddot = lift.travel * cos_e * sin_p;
        State::new(
            x[idx::P_DOT],
            lift.p_ddot,
            x[idx::E_DOT],
            e_ddot,
            x[idx::LAMBDA_DOT],
            lambda_ddot,
        )
    }

    /// The elevation acceleration of [`Plant::derivative_held`] at pitch `p` (rad), given
    /// `cos e` (the same numbers, bit for bit, when `cos_e` is `sin_cos(e).1`): for a caller
    /// that knows `cos e` already (the table's, a constant) and needs only this component.
    #[inline]
    pub fn elevation_accel_held(&self, p: f64, cos_e: f64, lift: &HeldLift) -> f64 {
        let cos_p = sin_cos(p).1;
        self.accel.elevation_gravity * cos_e + lift.elevation * cos_p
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

/// The lift's terms of the accelerations, for lifts held over a step ([`Plant::held_lift`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldLift {
    /// Pitch acceleration `l_p (F_f - F_b) / J_p`, rad/s^2.
    pub p_ddot: f64,
    /// Elevation acceleration at `cos p = 1` from the lift, `l_h (F_f + F_b) / J_e`, rad/s^2.
    pub elevation: f64,
    /// Travel acceleration at `cos e sin p = 1`, `-l_h (F_f + F_b) / J_lambda`, rad/s^2.
    pub travel: f64,
}

/// Up to this magnitude (rad, pi/4) [`sin_cos`] evaluates its polynomials; the rig's angles
/// (pitch within its stops at 0.56 rad, elevation -0.5..0.58 rad) are all inside.
pub const SIN_COS_POLY_RAD: f64 = core::f64::consts::FRAC_PI_4;

/// `(sin x, cos x)`: for `|x| <= SIN_COS_POLY_RAD` the kernels of fdlibm (as musl has them:
/// `__sin` and `__cos`, minimax polynomials of degree 13 and 14 on [-pi/4, pi/4], within
/// an ulp), beyond it (and for NaN) `libm`'s `sin_cos` with its range reduction. About 25
/// multiply-adds for both instead of two library calls: the plant evaluates them on every RK4
/// stage.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > SIN_COS_POLY_RAD || x.is_nan() {
        return libm_sin_cos(x);
    }
    // fdlibm's k_sin.c and k_cos.c coefficients, by their bits.
    let s1 = f64::from_bits(0xBFC5_5555_5555_5549);
    let s2 = f64::from_bits(0x3F81_1111_1110_F8A6);
    let s3 = f64::from_bits(0xBF2A_01A0_19C1_61D5);
    let s4 = f64::from_bits(0x3EC7_1DE3_57B1_FE7D);
    let s5 = f64::from_bits(0xBE5A_E5E6_8A2B_9CEB);
    let s6 = f64::from_bits(0x3DE5_D93A_5ACF_D57C);
    let c1 = f64::from_bits(0x3FA5_5555_5555_554C);
    let c2 = f64::from_bits(0xBF56_C16C_16C1_5177);
    let c3 = f64::from_bits(0x3EFA_01A0_19CB_1590);
    let c4 = f64::from_bits(0xBE92_7E4F_809C_52AD);
    let c5 = f64::from_bits(0x3E21_EE9E_BDB4_B1C4);
    let c6 = f64::from_bits(0xBDA8_FAE9_BE88_38D4);
    let z = x * x;
    let w = z * z;
    // musl's __sin(x, 0, 0).
    let r = s2 + z * (s3 + z * s4) + z * w * (s5 + z * s6);
    let sin = x + z * x * (s1 + z * r);
    // musl's __cos(x, 0).
    let r = z * (c1 + z * (c2 + z * c3)) + w * w * (c4 + z * (c5 + z * c6));
    let hz = 0.5 * z;
    let one_minus = 1.0 - hz;
    let cos = one_minus + (((1.0 - one_minus) - hz) + z * r);
    (sin, cos)
}

/// `libm`'s `sin_cos`, out of line: `f64::sin_cos` inlined is two intrinsics the compiler may
/// compute before the branch that needs them (they are speculatable), a library call on
/// every [`sin_cos`] for the angles the polynomials cover.
#[cold]
#[inline(never)]
fn libm_sin_cos(x: f64) -> (f64, f64) {
    x.sin_cos()
}

/// Up to this magnitude (rad) an RK4 stage's angle offset from the step's start is short
/// enough for [`offset_sin_cos`]'s series; a longer one evaluates [`sin_cos`] at the stage.
/// At 1 kHz and one sub-step, 0.01 rad is a pitch rate of 10 rad/s.
const STAGE_OFFSET_SERIES_RAD: f64 = 0.01;

/// `(sin d, cos d)` for `|d| <= STAGE_OFFSET_SERIES_RAD` by their Taylor series to `d^5` and
/// `d^6`: the first terms left out are below `d^7 / 5040 = 2e-18` and `d^8 / 40320`.
#[inline]
fn offset_sin_cos(d: f64) -> (f64, f64) {
    let d2 = d * d;
    let sin = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)));
    let cos = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)));
    (sin, cos)
}

/// The sines and cosines an RK4 stage needs, `(sin p, cos p, cos e)`, at `p0 + dp`, `e0 + de`:
/// by the angle-addition formulas from those at the step's start, `(sin p0, cos p0)` and
/// `(sin e0, cos e0)`, when both offsets are short (a few multiply-adds instead of the
/// polynomials), else by [`sin_cos`] at the stage's angles. Within a few ulps of [`sin_cos`]
/// either way. Inlined (it is a few multiply-adds), the long offsets out of line.
#[inline(always)]
fn stage_trig(start: &[f64; 4], p: f64, dp: f64, e: f64, de: f64) -> (f64, f64, f64) {
    let [sin_p0, cos_p0, sin_e0, cos_e0] = *start;
    if dp.abs() <= STAGE_OFFSET_SERIES_RAD && de.abs() <= STAGE_OFFSET_SERIES_RAD {
        let (sin_dp, cos_dp) = offset_sin_cos(dp);
        let (sin_de, cos_de) = offset_sin_cos(de);
        (
            sin_p0 * cos_dp + cos_p0 * sin_dp,
            cos_p0 * cos_dp - sin_p0 * sin_dp,
            cos_e0 * cos_de - sin_e0 * sin_de,
        )
    } else {
        stage_trig_long(p, e)
    }
}

/// [`stage_trig`] for long offsets: [`sin_cos`] at the stage's angles.
#[cold]
#[inline(never)]
fn stage_trig_long(p: f64, e: f64) -> (f64, f64, f64) {
    let (sin_p, cos_p) = sin_cos(p);
    (sin_p, cos_p, sin_cos(e).1)
}

impl Plant {
    /// One RK4 step of `h` seconds with the lift held ([`Plant::held_lift`]) and viscous
    /// travel friction `travel_damping_per_s` (`lambda_ddot -= c lambda_dot`): the step
    /// [`rk4_step_with`] takes with that derivative, on plain arrays the compiler keeps in
    /// registers. The first stage evaluates [`sin_cos`] at the step's start; the other three
    /// reach their angles from there by the angle-addition formulas ([`stage_trig`]): the
    /// same step to a few ulps per stage, far below RK4's own error.
    pub fn rk4_step_held(
        &self,
        x: &State,
        h: f64,
        lift: &HeldLift,
        travel_damping_per_s: f64,
    ) -> State {
        let g = self.accel.elevation_gravity;
        let f = |s: &[f64; 6], (sin_p, cos_p, cos_e): (f64, f64, f64)| -> [f64; 6] {
            [
                s[idx::P_DOT],
                lift.p_ddot,
                s[idx::E_DOT],
                g * cos_e + lift.elevation * cos_p,
                s[idx::LAMBDA_DOT],
                lift.travel * cos_e * sin_p - travel_damping_per_s * s[idx::LAMBDA_DOT],
            ]
        };
        let along = |x: &[f64; 6], k: &[f64; 6], a: f64| -> [f64; 6] {
            core::array::from_fn(|i| x[i] + k[i] * a)
        };
        let x0: [f64; 6] = (*x).into();
        let (sin_p0, cos_p0) = sin_cos(x0[idx::P]);
        let (sin_e0, cos_e0) = sin_cos(x0[idx::E]);
        let start = [sin_p0, cos_p0, sin_e0, cos_e0];
        // A stage at x0 + a k: its angles' offsets are a k[P] and a k[E].
        let stage = |k: &[f64; 6], a: f64| -> ([f64; 6], (f64, f64, f64)) {
            let s = along(&x0, k, a);
            let trig = stage_trig(&start, s[idx::P], a * k[idx::P], s[idx::E], a * k[idx::E]);
            (s, trig)
        };
        let k1 = f(&x0, (sin_p0, cos_p0, cos_e0));
        let (s2, t2) = stage(&k1, 0.5 * h);
        let k2 = f(&s2, t2);
        let (s3, t3) = stage(&k2, 0.5 * h);
        let k3 = f(&s3, t3);
        let (s4, t4) = stage(&k3, h);
        let k4 = f(&s4, t4);
        let sixth = h / 6.0;
        State::from(core::array::from_fn::<f64, 6, _>(|i| {
            x0[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * sixth
        }))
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
