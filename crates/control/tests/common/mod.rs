//! Shared test fixtures: the report's plant, closed-form gains, ZOH discretisation, a Kalman
//! gain by Riccati iteration and a nonlinear closed-loop simulator (RK4 at 1 kHz).

#![allow(dead_code)]

use heli_control::{ControlOutput, Controller, Estimator, Measurement, References};
use heli_model::{MotorVolts, Params, Plant, Preset, State, Thrust, rk4_step};
use nalgebra::{SMatrix, Vector3};

pub const DT_S: f64 = 1e-3;

/// Helicopters 3-10 with the report's hover voltage 7.3 V.
pub fn plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

/// Feedforward `P = inv(C inv(B K - A) B)` on the 3-state model.
pub fn feedforward(plant: &Plant, kx: &SMatrix<f64, 2, 3>) -> SMatrix<f64, 2, 2> {
    let m = plant.controller_model();
    let inner = (m.b * kx - m.a).try_inverse().expect("B K - A invertible");
    (m.c * inner * m.b)
        .try_inverse()
        .expect("C (BK-A)^-1 B invertible")
}

/// Closed-form LQR on the 3-state model for diagonal `Q = diag(q)`, `R = diag(r)`.
pub fn lqr3(plant: &Plant, q: [f64; 3], r: [f64; 2]) -> (SMatrix<f64, 2, 3>, SMatrix<f64, 2, 2>) {
    let k1 = plant.derived().k1;
    let k02 = (q[2] / r[0]).sqrt();
    let k10 = (q[0] / r[1]).sqrt();
    let k11 = (q[1] / r[1] + 2.0 * k10 / k1).sqrt();
    let k = SMatrix::<f64, 2, 3>::new(0.0, 0.0, k02, k10, k11, 0.0);
    let p = SMatrix::<f64, 2, 2>::new(0.0, k02, k10, 0.0);
    (k, p)
}

/// The reference LQR-I gain (Q = diag(10, 1, 1000, 0.1, 0.8), R = diag(0.5, 0.1), heli 3-10,
/// V_s_star = 7.3) and its feedforward computed from the first three columns.
pub fn lqr_i_reference(plant: &Plant) -> (SMatrix<f64, 2, 5>, SMatrix<f64, 2, 2>) {
    let k = SMatrix::<f64, 2, 5>::new(
        0.0,
        0.0,
        45.0439056958,
        0.0,
        1.2649110641,
        10.6793297417,
        7.0240418664,
        0.0,
        1.0,
        0.0,
    );
    let kx = k.fixed_view::<2, 3>(0, 0).into_owned();
    (k, feedforward(plant, &kx))
}

/// The first three columns of the reference LQR-I gain as a plain LQR, with its feedforward.
pub fn lqr_from_reference(plant: &Plant) -> (SMatrix<f64, 2, 3>, SMatrix<f64, 2, 2>) {
    let (k, _) = lqr_i_reference(plant);
    let kx = k.fixed_view::<2, 3>(0, 0).into_owned();
    (kx, feedforward(plant, &kx))
}

/// ZOH discretisation of the 6-state linear model by the matrix exponential of the block
/// matrix `[[A, B], [0, 0]] dt`.
pub fn zoh(plant: &Plant, dt_s: f64) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
    let lin = plant.linearize();
    let mut m = SMatrix::<f64, 8, 8>::zeros();
    m.fixed_view_mut::<6, 6>(0, 0).copy_from(&lin.a);
    m.fixed_view_mut::<6, 2>(0, 6).copy_from(&lin.b);
    let e = (m * dt_s).exp();
    (
        e.fixed_view::<6, 6>(0, 0).into_owned(),
        e.fixed_view::<6, 2>(0, 6).into_owned(),
    )
}

/// Steady-state Kalman measurement-update gain for `y = [p, e, lambda]` masked by `measured`,
/// process noise `Q = diag(q)`, measurement noise variance `r` per output, by iterating the
/// discrete Riccati recursion.
pub fn kalman_gain(
    ad: &SMatrix<f64, 6, 6>,
    measured: [bool; 3],
    q: [f64; 6],
    r: f64,
) -> SMatrix<f64, 6, 3> {
    let mut c = SMatrix::<f64, 3, 6>::zeros();
    for (row, (&m, state)) in measured.iter().zip([0usize, 2, 4]).enumerate() {
        if m {
            c[(row, state)] = 1.0;
        }
    }
    let qm = SMatrix::<f64, 6, 6>::from_diagonal(&q.into());
    let rm = SMatrix::<f64, 3, 3>::identity() * r;
    let mut p = SMatrix::<f64, 6, 6>::identity();
    let mut gain = SMatrix::<f64, 6, 3>::zeros();
    for _ in 0..200_000 {
        let s = c * p * c.transpose() + rm;
        gain = p * c.transpose() * s.try_inverse().unwrap();
        let p_post = (SMatrix::<f64, 6, 6>::identity() - gain * c) * p;
        let next = ad * p_post * ad.transpose() + qm;
        let change = (next - p).abs().max();
        p = 0.5 * (next + next.transpose());
        if change < 1e-18 {
            break;
        }
    }
    gain
}

/// Spectral radius of a 6x6 matrix.
pub fn spectral_radius(m: &SMatrix<f64, 6, 6>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// One logged tick.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub t_s: f64,
    pub x: State,
    pub x_hat: State,
    pub out: ControlOutput,
}

/// The nonlinear plant under a controller, at 1 kHz.
pub struct Sim {
    pub plant: Plant,
    pub x: State,
    /// Scale of the back motor's voltage before the plant (1.0: nominal; 0.9: 10 % weaker).
    pub back_scale: f64,
    pub t_s: f64,
}

impl Sim {
    pub fn new(x0: State) -> Self {
        Self {
            plant: plant(),
            x: x0,
            back_scale: 1.0,
            t_s: 0.0,
        }
    }

    /// Advances the plant one tick with `motors` held.
    pub fn advance(&mut self, motors: MotorVolts) {
        let applied = MotorVolts {
            front: motors.front,
            back: motors.back * self.back_scale,
        };
        self.x = rk4_step(&self.plant, &self.x, applied, DT_S);
        self.t_s += DT_S;
    }

    /// Runs `seconds` with ideal full-state feedback.
    pub fn run(
        &mut self,
        ctrl: &mut Controller,
        seconds: f64,
        refs: impl Fn(f64) -> References,
    ) -> Vec<Sample> {
        let n = (seconds / DT_S).round() as usize;
        let mut log = Vec::with_capacity(n);
        for _ in 0..n {
            let out = ctrl.step(&self.x, &refs(self.t_s));
            log.push(Sample {
                t_s: self.t_s,
                x: self.x,
                x_hat: self.x,
                out,
            });
            self.advance(out.motors);
        }
        log
    }

    /// Runs `seconds` with the controller on the estimator's output (the estimator is fed
    /// the applied input of the previous tick). `truth_feedback` runs the controller on the
    /// true state instead while the estimator still runs alongside.
    pub fn run_estimated(
        &mut self,
        ctrl: &mut Controller,
        est: &mut Estimator,
        seconds: f64,
        truth_feedback: bool,
        refs: impl Fn(f64) -> References,
    ) -> Vec<Sample> {
        let n = (seconds / DT_S).round() as usize;
        let mut log = Vec::with_capacity(n);
        let mut last_u = [0.0; 2];
        for _ in 0..n {
            let x_hat = est.update(&Measurement::from_state(&self.x), last_u);
            let fb = if truth_feedback { self.x } else { x_hat };
            let out = ctrl.step(&fb, &refs(self.t_s));
            last_u = out.applied_u();
            log.push(Sample {
                t_s: self.t_s,
                x: self.x,
                x_hat,
                out,
            });
            self.advance(out.motors);
        }
        log
    }
}

/// The samples with `t >= from_s`.
pub fn after(log: &[Sample], from_s: f64) -> impl Iterator<Item = &Sample> {
    log.iter().filter(move |s| s.t_s >= from_s)
}

/// Max over `t >= from_s` of `|f(sample)|`.
pub fn max_abs_after(log: &[Sample], from_s: f64, f: impl Fn(&Sample) -> f64) -> f64 {
    after(log, from_s).map(|s| f(s).abs()).fold(0.0, f64::max)
}

/// A hover state with elevation `e` (rad).
pub fn at_elevation(e: f64) -> State {
    let mut x = State::zeros();
    x[2] = e;
    x
}

pub fn v3(a: f64, b: f64, c: f64) -> Vector3<f64> {
    Vector3::new(a, b, c)
}
