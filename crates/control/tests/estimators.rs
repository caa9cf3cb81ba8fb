//! Estimators: filtered derivative, Luenberger observer and Kalman filter, on the nonlinear
//! plant (RK4 at 1 kHz).

mod common;

use approx::assert_relative_eq;
use common::{DT_S, Sim, kalman_gain, lqr_i_reference, plant, spectral_radius, zoh};
use heli_control::{
    Controller, ControllerConfig, DerivativeFilter, ElevationRef, Estimator, LinearObserver,
    Measurement, Mode, References,
};
use heli_model::{State, idx};
use nalgebra::SMatrix;

#[test]
fn filtered_derivative_of_a_ramp_converges_to_the_slope() {
    let mut f = DerivativeFilter::new(50.0, DT_S).unwrap();
    f.reset(&Measurement {
        p_rad: 0.1,
        e_rad: -0.5,
        lambda_rad: 2.0,
    });
    let slopes = [0.3, -0.2, 1.5];
    let mut x = State::zeros();
    for k in 1..=500 {
        let t = k as f64 * DT_S;
        x = f.update(&Measurement {
            p_rad: 0.1 + slopes[0] * t,
            e_rad: -0.5 + slopes[1] * t,
            lambda_rad: 2.0 + slopes[2] * t,
        });
    }
    // 0.5 s = 25 time constants: converged (Tustin is exact for ramps).
    assert_relative_eq!(x[idx::P_DOT], 0.3, epsilon = 1e-9);
    assert_relative_eq!(x[idx::E_DOT], -0.2, epsilon = 1e-9);
    assert_relative_eq!(x[idx::LAMBDA_DOT], 1.5, epsilon = 1e-9);
    // Angles pass through.
    assert_relative_eq!(x[idx::P], 0.1 + 0.3 * 0.5, epsilon = 1e-12);
    assert_relative_eq!(x[idx::LAMBDA], 2.0 + 1.5 * 0.5, epsilon = 1e-12);
}

#[test]
fn filtered_derivative_is_first_order_at_the_cutoff() {
    // After one time constant (1/50 s) the ramp response is 1 - e^-1 of the slope.
    let mut f = DerivativeFilter::new(50.0, DT_S).unwrap();
    f.reset(&Measurement::default());
    let mut x = State::zeros();
    for k in 1..=20 {
        x = f.update(&Measurement {
            e_rad: k as f64 * DT_S,
            ..Measurement::default()
        });
    }
    assert_relative_eq!(x[idx::E_DOT], 1.0 - (-1.0f64).exp(), epsilon = 2e-3);
    // A NaN sample is skipped, not propagated.
    let held = f.update(&Measurement {
        e_rad: f64::NAN,
        ..Measurement::default()
    });
    assert!(held.iter().all(|v| v.is_finite()));
    assert_eq!(f.rejected_samples(), 1);
    assert!(DerivativeFilter::new(0.0, DT_S).is_err());
}

/// Current-form gain placing both poles of each (angle, rate) pair at `exp(-w T)`:
/// `l1 = 1 - a^2`, `l2 = (1 - a)^2 / T`. With `p`, `e`, `lambda` measured the error dynamics
/// are block triangular, so these are the observer's poles.
fn per_axis_gain(w_rad_per_s: f64) -> SMatrix<f64, 6, 3> {
    let a = (-w_rad_per_s * DT_S).exp();
    let l1 = 1.0 - a * a;
    let l2 = (1.0 - a) * (1.0 - a) / DT_S;
    let mut l = SMatrix::<f64, 6, 3>::zeros();
    for (col, (angle, rate)) in [
        (idx::P, idx::P_DOT),
        (idx::E, idx::E_DOT),
        (idx::LAMBDA, idx::LAMBDA_DOT),
    ]
    .into_iter()
    .enumerate()
    {
        l[(angle, col)] = l1;
        l[(rate, col)] = l2;
    }
    l
}

/// Pitch steps of +-0.15 rad every 2 s and an elevation-rate sine.
fn exciting_refs(t: f64) -> References {
    References {
        pitch_rad: pitch_steps(t).pitch_rad,
        elevation: ElevationRef::Rate(0.1 * (1.3 * t).sin()),
        ..References::default()
    }
}

/// Pitch steps of +-0.15 rad every 2 s only. With `y = [e, lambda]` pitch is seen through
/// `lambda_ddot`, where the linear model drops the `V_s p` product: fast elevation changes
/// (20 % swings of `V_s`) would bias the pitch estimate, so that case is excited in pitch.
fn pitch_steps(t: f64) -> References {
    References {
        pitch_rad: if (t / 2.0).floor() as i64 % 2 == 0 {
            0.15
        } else {
            -0.15
        },
        ..References::default()
    }
}

fn lqr_i() -> Controller {
    let (k, p) = lqr_i_reference(&plant());
    Controller::new(
        Mode::LqrI { k, p },
        ControllerConfig::new(DT_S, plant().derived().v_s_star),
    )
    .unwrap()
}

/// Process noise for the `[e, lambda]` Kalman design: most on the pitch rate.
const REDUCED_Q: [f64; 6] = [1e-9, 1e-3, 1e-9, 1e-5, 1e-9, 1e-5];

fn wrong_estimate() -> State {
    State::from([0.2, 0.5, -0.3, 0.3, 0.5, -0.4])
}

/// Runs the observer alongside the true-state controller; returns max |x_hat - x| per state
/// over `t >= from_s`.
fn estimation_error(
    est: &mut Estimator,
    seconds: f64,
    from_s: f64,
    refs: fn(f64) -> References,
) -> [f64; 6] {
    let mut sim = Sim::new(State::zeros());
    let mut ctrl = lqr_i();
    ctrl.reset(&sim.x);
    let log = sim.run_estimated(&mut ctrl, est, seconds, true, refs);
    let mut worst = [0.0f64; 6];
    for s in common::after(&log, from_s) {
        for (i, w) in worst.iter_mut().enumerate() {
            *w = w.max((s.x_hat[i] - s.x[i]).abs());
        }
    }
    worst
}

fn observer(l: SMatrix<f64, 6, 3>, measured: [bool; 3]) -> LinearObserver {
    let (ad, bd) = zoh(&plant(), DT_S);
    let mut o = LinearObserver::new(ad, bd, l, measured).unwrap();
    o.set_estimate(&wrong_estimate());
    o
}

#[test]
fn luenberger_full_measurement_converges_on_the_nonlinear_plant() {
    let obs = observer(per_axis_gain(50.0), [true; 3]);
    let a = (-50.0 * DT_S).exp();
    assert_relative_eq!(spectral_radius(&obs.error_dynamics()), a, epsilon = 1e-3);
    let mut est = Estimator::Luenberger(obs);
    let worst = estimation_error(&mut est, 8.0, 1.0, exciting_refs);
    for (i, w) in worst.iter().enumerate() {
        let tol = if i % 2 == 0 { 1e-4 } else { 3e-3 };
        assert!(*w < tol, "{}: {w}", idx::NAMES[i]);
    }
}

#[test]
fn luenberger_elevation_and_travel_only_converges_on_the_nonlinear_plant() {
    let (ad, _) = zoh(&plant(), DT_S);
    let measured = [false, true, true];
    let l = kalman_gain(&ad, measured, REDUCED_Q, 1e-6);
    let obs = observer(l, measured);
    let rho = spectral_radius(&obs.error_dynamics());
    assert!(rho < 1.0);
    assert_eq!(obs.gain().column(0).amax(), 0.0);
    let mut est = Estimator::Luenberger(obs);
    let worst = estimation_error(&mut est, 20.0, 8.0, pitch_steps);
    for (i, w) in worst.iter().enumerate() {
        // Pitch is seen through lambda_ddot only: a few mrad of model mismatch remain.
        assert!(*w < 3e-3, "{}: {w}", idx::NAMES[i]);
    }
}

#[test]
fn kalman_estimates_close_the_loop_with_elevation_and_travel_only() {
    let (ad, _) = zoh(&plant(), DT_S);
    let measured = [false, true, true];
    let l = kalman_gain(&ad, measured, REDUCED_Q, 1e-6);
    let mut est = Estimator::Kalman(observer(l, measured));
    est.reset(&Measurement::default());
    let mut sim = Sim::new(State::zeros());
    let mut ctrl = lqr_i();
    ctrl.reset(&sim.x);
    let log = sim.run_estimated(&mut ctrl, &mut est, 20.0, false, pitch_steps);
    let worst_p = common::max_abs_after(&log, 10.0, |s| s.x_hat[idx::P] - s.x[idx::P]);
    assert!(worst_p < 3e-3, "pitch estimate error {worst_p}");
    // Pitch tracks the steps on estimated feedback.
    let at = common::after(&log, 17.9).next().unwrap();
    assert!(
        (at.x[idx::P] - pitch_steps(17.9).pitch_rad).abs() < 0.02,
        "{}",
        at.x[idx::P]
    );
    assert!(log.iter().all(|s| !s.out.non_finite));
}

#[test]
fn observer_reset_uses_measured_angles_only() {
    let (ad, bd) = zoh(&plant(), DT_S);
    let mut obs = LinearObserver::new(ad, bd, per_axis_gain(50.0), [false, true, true]).unwrap();
    obs.set_estimate(&wrong_estimate());
    let m = Measurement {
        p_rad: 0.3,
        e_rad: -0.4,
        lambda_rad: 1.0,
    };
    obs.reset(&m);
    assert_eq!(obs.estimate(), State::from([0.0, 0.0, -0.4, 0.0, 1.0, 0.0]));
    let mut est = Estimator::FilteredDerivative(DerivativeFilter::new(50.0, DT_S).unwrap());
    est.reset(&m);
    assert_eq!(est.estimate(), State::from([0.3, 0.0, -0.4, 0.0, 1.0, 0.0]));
    assert_eq!(est.name(), "derivative");
    assert!(LinearObserver::new(ad, bd, per_axis_gain(50.0), [false; 3]).is_err());
}

#[test]
fn observer_skips_non_finite_measurements_and_inputs() {
    let (ad, bd) = zoh(&plant(), DT_S);
    let mut obs = LinearObserver::new(ad, bd, per_axis_gain(50.0), [true; 3]).unwrap();
    obs.reset(&Measurement::default());
    let x = obs.update(
        &Measurement {
            p_rad: f64::NAN,
            ..Measurement::default()
        },
        [f64::INFINITY, 0.0],
    );
    assert!(x.iter().all(|v| v.is_finite()));
    assert_eq!(obs.rejected_samples(), 2);
    // The first input is the applied V_s - V_s_star: with 0 V applied the model falls.
    let mut obs = LinearObserver::new(ad, bd, SMatrix::zeros(), [true; 3]).unwrap();
    obs.reset(&Measurement::default());
    let x = obs.update(&Measurement::default(), [-7.3, 0.0]);
    assert!(x[idx::E_DOT] < 0.0);
    assert_relative_eq!(
        x[idx::E_DOT],
        -7.3 * plant().derived().k2 * DT_S,
        max_relative = 1e-6
    );
}
