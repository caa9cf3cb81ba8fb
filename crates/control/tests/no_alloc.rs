//! No allocation in `step`, `update` or `reset`: a counting global allocator (in its own test
//! binary so it does not affect the others) around 10 000 ticks of every mode and estimator.

mod common;

use common::{DT_S, Sim, kalman_gain, lqr_i_reference, lqr3, plant, zoh};
use heli_control::{
    Controller, ControllerConfig, DerivativeFilter, EkfModel, EkfNoise, ElevationRef, Estimator,
    ExtendedKalman, JoystickShaping, LinearObserver, Measurement, Mode, NonlinearPrediction,
    PdGains, References, SaturationPriority, ShapingConfig,
};
use heli_model::State;
use nalgebra::SMatrix;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> u64 {
    heli_alloc_counter::allocations_in(f).1
}

#[test]
fn the_counter_sees_allocations() {
    let n = allocations_in(|| {
        let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
    });
    assert_eq!(n, 1);
}

#[test]
fn no_mode_or_estimator_allocates_per_tick() {
    let plant = plant();
    let k1 = plant.derived().k1;
    let (k3, p3) = lqr3(&plant, [10.0, 1.0, 1000.0], [0.5, 0.1]);
    let (k5, p5) = lqr_i_reference(&plant);
    let (ad, bd) = zoh(&plant, DT_S);
    let l_full = kalman_gain(&ad, [true; 3], [1e-9, 1e-5, 1e-9, 1e-5, 1e-9, 1e-5], 1e-6);
    let l_red = kalman_gain(
        &ad,
        [false, true, true],
        [1e-9, 1e-3, 1e-9, 1e-5, 1e-9, 1e-5],
        1e-6,
    );
    let modes = [
        Mode::Feedforward {
            gain_s_v: 3.0,
            gain_d_v: 2.0,
        },
        Mode::Pd(PdGains::lab(k1)),
        Mode::PdTravel {
            pd: PdGains::lab(k1),
            k_rp: -1.6,
            max_pitch_ref_rad: 0.5,
        },
        Mode::Lqr { k: k3, p: p3 },
        Mode::LqrI { k: k5, p: p5 },
    ];
    let mut estimators = None;
    let mut controllers = None;
    // Construction allocates nothing either.
    let n = allocations_in(|| {
        // The bias states, the nonlinear prediction and the motors' lag (their gain need not
        // be a design here: the test counts allocations).
        let nonlinear = NonlinearPrediction {
            v_s_star_v: 7.3,
            l2_over_j_e: -0.64,
            l3_over_j_e: 0.087,
            l4_over_j_lambda: -0.084,
            dt_s: DT_S,
        };
        let model_based = LinearObserver::new(ad, bd, l_full, [true; 3])
            .unwrap()
            .with_disturbances(
                [true, true, false],
                SMatrix::<f64, 6, 3>::from_element(1e-6),
                SMatrix::<f64, 3, 3>::identity() * 1e-3,
            )
            .unwrap()
            .with_input_lag(0.03, DT_S)
            .unwrap()
            .with_nonlinear_prediction(nonlinear)
            .unwrap();
        let extended = ExtendedKalman::new(
            EkfModel {
                nonlinear,
                k1: 0.54,
            },
            EkfNoise {
                q: [1e-8, 3e-8, 1e-8, 1e-6, 1e-8, 1e-7],
                q_thrust: [1e-8; 2],
                r: [2e-6, 2e-6, 5e-7],
                thrust_variance_initial: 0.1,
            },
            [false, true, true],
        )
        .unwrap()
        .with_input_lag(0.03)
        .unwrap();
        estimators = Some([
            Estimator::Extended(extended),
            Estimator::FilteredDerivative(DerivativeFilter::new(50.0, DT_S).unwrap()),
            Estimator::Luenberger(LinearObserver::new(ad, bd, l_full, [true; 3]).unwrap()),
            Estimator::Kalman(LinearObserver::new(ad, bd, l_red, [false, true, true]).unwrap()),
            Estimator::Kalman(model_based),
        ]);
        // Each mode plain, and with the reference shaping (a lead too), the attitude trim and
        // the pitch first in saturation.
        let mut shaped = ControllerConfig::new(DT_S, 7.3);
        shaped.attitude_trim = true;
        shaped.mixer = shaped.mixer.with_priority(SaturationPriority::Pitch);
        shaped.shaping = Some(ShapingConfig {
            pitch_v_d_max_v: Some(1.9),
            elevation_v_s_max_v: Some(2.0),
            k1,
            k2: 0.087,
            lead_s: 0.03,
        });
        let plain = modes.map(|m| Controller::new(m, ControllerConfig::new(DT_S, 7.3)).unwrap());
        let with_shaping = modes.map(|m| Controller::new(m, shaped).unwrap());
        controllers = Some([plain, with_shaping]);
        // Rejections too: the error type holds only static strings.
        std::hint::black_box(Controller::new(modes[0], ControllerConfig::new(0.0, 7.3)).is_err());
    });
    assert_eq!(n, 0, "construction allocated {n} times");
    let (estimators, controllers) = (estimators.unwrap(), controllers.unwrap());
    let shaping = JoystickShaping::with_scale(0.3, true);
    for ctrl0 in controllers.into_iter().flatten() {
        for est0 in estimators {
            let mut ctrl = ctrl0;
            let mut est = est0;
            let mut sim = Sim::new(State::zeros());
            let n = allocations_in(|| {
                let m = Measurement::from_state(&sim.x);
                est.reset(&m);
                ctrl.reset(&est.estimate());
                let mut u = [0.0; 2];
                for i in 0..10_000 {
                    let t = i as f64 * DT_S;
                    let raw = (0.7 * t).sin();
                    let refs = References {
                        pitch_rad: 0.1 * shaping.shape(raw),
                        elevation: if i < 5_000 {
                            ElevationRef::Angle(0.1)
                        } else {
                            ElevationRef::Rate(shaping.shape(-raw))
                        },
                        travel_rate_rad_per_s: shaping.shape(raw),
                        joystick_xy: [shaping.shape(raw), 0.1 * shaping.shape(-raw)],
                    };
                    let x_hat = est.update(&Measurement::from_state(&sim.x), u);
                    let out = ctrl.step_with_bias(&x_hat, &refs, est.input_bias_v());
                    u = out.applied_u();
                    sim.advance(out.motors);
                    if i == 7_000 {
                        ctrl.reset(&x_hat);
                        est.reset(&Measurement::from_state(&sim.x));
                    }
                }
                std::hint::black_box(&sim.x);
            });
            assert_eq!(
                n,
                0,
                "{} with {} allocated {n} times",
                ctrl0.mode().name(),
                est0.name()
            );
        }
    }
}
