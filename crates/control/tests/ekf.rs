//! The extended Kalman filter with the motors' thrust factors as states, on the nonlinear
//! plant: LQR-I flown on its estimate with the pitch seen through travel alone.

mod common;

use common::{DT_S, Sim, lqr_i_reference, plant};
use heli_control::{
    Controller, ControllerConfig, EkfModel, EkfNoise, Estimator, ExtendedKalman, Measurement, Mode,
    References,
};
use heli_model::{State, idx};

fn filter(measured: [bool; 3]) -> ExtendedKalman {
    ExtendedKalman::new(
        EkfModel::of(&plant(), DT_S),
        EkfNoise {
            q: [1e-8, 3e-8, 1e-8, 1e-6, 1e-8, 1e-7],
            q_thrust: [1e-8; 2],
            r: [2e-6, 2e-6, 5e-7],
            thrust_variance_initial: 0.1,
        },
        measured,
    )
    .unwrap()
}

struct Flown {
    /// Max |p - p_c| over the last 2 s, rad.
    pitch_error_end: f64,
    /// Max |p_hat - p| over the last 2 s, rad.
    estimate_error_end: f64,
    thrust_deviation: [f64; 2],
}

/// LQR-I on the filter's estimate (the estimated thrust cancelled as an input bias), a
/// 10 % weaker back motor, 0.2 rad of pitch from 5 s, an elevation-rate step from 15 s to
/// 18 s, held to 30 s.
fn fly(mut est: Estimator) -> Flown {
    let (k, p) = lqr_i_reference(&plant());
    let config = ControllerConfig::new(DT_S, plant().derived().v_s_star);
    let mut ctrl = Controller::new(Mode::LqrI { k, p }, config).unwrap();
    let mut sim = Sim::new(State::zeros());
    sim.back_scale = 0.9;
    est.reset(&Measurement::from_state(&sim.x));
    ctrl.reset(&est.estimate());
    let mut u = [0.0; 2];
    let (mut pitch_error_end, mut estimate_error_end) = (0.0f64, 0.0f64);
    let n = 30_000;
    for i in 0..n {
        let t = i as f64 * DT_S;
        let refs = References {
            pitch_rad: if t >= 5.0 { 0.2 } else { 0.0 },
            elevation: heli_control::ElevationRef::Rate(if (15.0..18.0).contains(&t) {
                0.05
            } else {
                0.0
            }),
            ..References::default()
        };
        let x_hat = est.update(&Measurement::from_state(&sim.x), u);
        let out = ctrl.step_with_bias(&x_hat, &refs, est.input_bias_v());
        u = out.applied_u();
        if i >= n - 2_000 {
            pitch_error_end = pitch_error_end.max((sim.x[idx::P] - 0.2).abs());
            estimate_error_end = estimate_error_end.max((x_hat[idx::P] - sim.x[idx::P]).abs());
        }
        sim.advance(out.motors);
    }
    let Estimator::Extended(k) = est else {
        unreachable!()
    };
    Flown {
        pitch_error_end,
        estimate_error_end,
        thrust_deviation: k.thrust_deviation(),
    }
}

#[test]
fn the_thrust_factors_are_learnt_and_the_pitch_seen_through_travel_is_held() {
    let flown = fly(Estimator::Extended(filter([false, true, true])));
    // The back motor gives 90 % of its thrust: delta_b = -0.1, delta_f = 0.
    let [d_f, d_b] = flown.thrust_deviation;
    assert!(d_f.abs() < 0.005, "delta_f {d_f}");
    assert!((d_b + 0.1).abs() < 0.005, "delta_b {d_b}");
    // The elevation-rate step changed V_s (so the weak motor's torque) and the pitch
    // estimate stayed with the truth through it.
    assert!(
        flown.estimate_error_end < 5e-4,
        "estimate error {}",
        flown.estimate_error_end
    );
    assert!(
        flown.pitch_error_end < 1e-3,
        "pitch error {}",
        flown.pitch_error_end
    );
}

#[test]
fn a_non_finite_measurement_or_input_is_skipped_and_counted() {
    let mut k = filter([false, true, true]);
    k.reset(&Measurement::from_state(&State::zeros()));
    let y = Measurement::from_state(&State::zeros());
    let mut bad = y;
    bad.e_rad = f64::NAN;
    k.update(&bad, [0.0, 0.0]);
    assert_eq!(k.rejected_samples(), 1);
    k.update(&y, [f64::INFINITY, 0.0]);
    assert_eq!(k.rejected_samples(), 2);
    assert!(k.estimate().iter().all(|v| v.is_finite()));
    assert!(k.covariance().iter().all(|v| v.is_finite()));
    // A measurement off by far more than its noise still leaves a finite estimate.
    let mut wild = y;
    wild.lambda_rad = 1e12;
    k.update(&wild, [0.0, 0.0]);
    assert!(k.estimate().iter().all(|v| v.is_finite()));
}

#[test]
fn a_reset_starts_the_covariance_again() {
    let mut k = filter([false, true, true]);
    let start = *k.covariance();
    let y = Measurement::from_state(&State::zeros());
    for _ in 0..1_000 {
        k.update(&y, [0.0, 0.0]);
    }
    assert_ne!(*k.covariance(), start);
    k.reset(&y);
    assert_eq!(*k.covariance(), start);
    assert_eq!(k.thrust_deviation(), [0.0, 0.0]);
}

#[test]
fn bad_settings_are_refused() {
    let good = filter([true; 3]);
    let noise = *good.noise();
    let model = EkfModel::of(&plant(), DT_S);
    assert!(ExtendedKalman::new(model, noise, [false; 3]).is_err());
    let mut q = noise;
    q.q[1] = -1.0;
    assert!(ExtendedKalman::new(model, q, [true; 3]).is_err());
    let mut r = noise;
    r.r[2] = 0.0;
    assert!(ExtendedKalman::new(model, r, [true; 3]).is_err());
    // An unmeasured angle's r does not matter.
    assert!(ExtendedKalman::new(model, r, [true, true, false]).is_ok());
    let mut p0 = noise;
    p0.thrust_variance_initial = f64::NAN;
    assert!(ExtendedKalman::new(model, p0, [true; 3]).is_err());
    let mut dt = model;
    dt.nonlinear.dt_s = 0.0;
    assert!(ExtendedKalman::new(dt, noise, [true; 3]).is_err());
    assert!(good.with_input_lag(0.0).is_err());
}
