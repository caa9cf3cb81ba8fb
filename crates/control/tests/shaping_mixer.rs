//! Joystick shaping, references, the mixer, fault handling and construction checks.

mod common;

use approx::assert_relative_eq;
use common::{DT_S, feedforward, lqr_i_reference, lqr3, plant};
use heli_control::{
    Controller, ControllerConfig, ElevationHold, ElevationHoldConfig, ElevationRef,
    JoystickShaping, Mixer, Mode, PdGains, References, Saturation, SaturationPriority,
    SettingsError,
};
use heli_model::{MotorVolts, State, idx};

#[test]
fn joystick_shaping_dead_zone_endpoints_clamp_and_nan() {
    let axis = JoystickShaping::default();
    assert_eq!(axis.shape(0.0), 0.0);
    assert_eq!(axis.shape(0.1), 0.0);
    assert_eq!(axis.shape(-0.1), 0.0);
    assert_relative_eq!(axis.shape(1.0), 1.0, epsilon = 1e-12);
    assert_relative_eq!(axis.shape(-1.0), -1.0, epsilon = 1e-12);
    assert_relative_eq!(axis.shape(0.55), 0.5, epsilon = 1e-12);
    assert_relative_eq!(axis.shape(3.0), 1.0, epsilon = 1e-12);
    assert_relative_eq!(axis.shape(-3.0), -1.0, epsilon = 1e-12);
    assert_eq!(axis.shape(f64::NAN), 0.0);
    assert_eq!(axis.shape(f64::INFINITY), 0.0);
    // Continuous at the dead-zone edge.
    assert!(axis.shape(0.100_001).abs() < 1e-5);

    let y = JoystickShaping::with_scale(0.5, true);
    assert_relative_eq!(y.shape(1.0), -0.5, epsilon = 1e-12);
    assert_relative_eq!(y.shape(-0.55), 0.25, epsilon = 1e-12);
    assert!(y.validate().is_ok());
    let bad = JoystickShaping {
        dead_zone: 1.0,
        ..JoystickShaping::default()
    };
    assert_eq!(bad.validate().unwrap_err().field, "dead_zone");
}

#[test]
fn mixer_splits_sum_and_difference_and_saturates_per_motor() {
    let mixer = Mixer::default();
    let m = mixer.mix(7.3, 1.0);
    assert_relative_eq!(m.motors.front, 4.15, epsilon = 1e-12);
    assert_relative_eq!(m.motors.back, 3.15, epsilon = 1e-12);
    assert!(!m.saturated() && !m.non_finite);

    let m = mixer.mix(8.0, 4.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: 5.0,
            back: 2.0
        }
    );
    assert_eq!((m.front, m.back), (Saturation::High, Saturation::None));
    assert!(m.saturated());
    // Raising V_s would push the front motor further: blocked; lowering it is fine.
    assert!(m.blocks(0.1, 0.0));
    assert!(!m.blocks(-0.1, 0.0));
    // Lowering V_d lowers the front motor: fine.
    assert!(!m.blocks(0.0, -0.1));

    let m = mixer.mix(-12.0, 0.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: -5.0,
            back: -5.0
        }
    );
    assert_eq!((m.front, m.back), (Saturation::Low, Saturation::Low));

    let custom = Mixer::new(0.0, 6.0).unwrap();
    let m = custom.mix(2.0, 4.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: 3.0,
            back: 0.0
        }
    );
    assert_eq!(m.back, Saturation::Low);
    assert!(Mixer::new(1.0, 1.0).is_err());
    assert!(Mixer::new(f64::NAN, 1.0).is_err());
}

#[test]
fn mixer_non_finite_gives_zero_volts_and_the_flag() {
    let mixer = Mixer::default();
    for (v_s, v_d) in [
        (f64::NAN, 0.0),
        (7.3, f64::NAN),
        (f64::INFINITY, 0.0),
        (0.0, f64::NEG_INFINITY),
        (f64::MAX, f64::MAX), // the motor value overflows
    ] {
        let m = mixer.mix(v_s, v_d);
        assert!(m.non_finite, "{v_s} {v_d}");
        assert_eq!(m.motors, MotorVolts::default());
    }
}

#[test]
fn controller_non_finite_estimate_gives_zero_volts_and_keeps_its_state() {
    let (k, p) = lqr_i_reference(&plant());
    let mut ctrl = Controller::new(Mode::LqrI { k, p }, ControllerConfig::new(DT_S, 7.3)).unwrap();
    let mut x = State::zeros();
    x[idx::P] = 0.1;
    for _ in 0..100 {
        ctrl.step(&x, &References::default());
    }
    let before = ctrl.integrators();
    let mut bad = x;
    bad[idx::P_DOT] = f64::NAN;
    let out = ctrl.step(&bad, &References::default());
    assert!(out.non_finite);
    assert_eq!(out.motors, MotorVolts::default());
    assert_relative_eq!(out.applied_v_s_tilde, -7.3, epsilon = 1e-12);
    assert_eq!(out.applied_v_d, 0.0);
    assert_eq!(ctrl.integrators(), before);
    // A non-finite reference is a fault too, and recovery is immediate.
    let refs = References {
        elevation: ElevationRef::Rate(f64::NAN),
        ..References::default()
    };
    assert!(ctrl.step(&x, &refs).non_finite);
    let out = ctrl.step(&x, &References::default());
    assert!(!out.non_finite);
    assert!(out.integrators[0] > before[0]);

    // PD: the integrated elevation command survives a NaN rate reference.
    let mut pd = Controller::new(
        Mode::Pd(PdGains::lab(0.54)),
        ControllerConfig::new(DT_S, 7.3),
    )
    .unwrap();
    pd.reset(&State::zeros());
    assert!(pd.step(&State::zeros(), &refs).non_finite);
    assert_eq!(pd.elevation_command_rad(), 0.0);
}

#[test]
fn feedforward_mode_maps_the_joystick_to_the_motors() {
    let mode = Mode::Feedforward {
        gain_s_v: 2.0,
        gain_d_v: 1.5,
    };
    let mut ctrl = Controller::new(mode, ControllerConfig::new(DT_S, 7.3)).unwrap();
    let refs = References {
        joystick_xy: [0.5, -0.25],
        ..References::default()
    };
    let out = ctrl.step(&State::zeros(), &refs);
    assert_relative_eq!(out.v_s, 6.8, epsilon = 1e-12);
    assert_relative_eq!(out.v_d, 0.75, epsilon = 1e-12);
    assert_relative_eq!(out.motors.front, 3.775, epsilon = 1e-12);
    assert_relative_eq!(out.motors.back, 3.025, epsilon = 1e-12);
    assert_relative_eq!(out.applied_v_s_tilde, -0.5, epsilon = 1e-12);
    assert_relative_eq!(out.applied_v_d, 0.75, epsilon = 1e-12);
    assert_eq!(out.integrators, [0.0; 2]);
    assert_eq!(out.elevation_ref_rad, None);
}

#[test]
fn lqr_output_is_p_r_minus_k_x() {
    let (k, p) = lqr3(&plant(), [10.0, 1.0, 1000.0], [0.5, 0.1]);
    let mut ctrl = Controller::new(Mode::Lqr { k, p }, ControllerConfig::new(DT_S, 7.3)).unwrap();
    let x = State::from([0.05, -0.1, 0.0, 0.02, 3.0, 0.1]);
    let refs = References {
        pitch_rad: 0.1,
        elevation: ElevationRef::Rate(0.05),
        ..References::default()
    };
    let out = ctrl.step(&x, &refs);
    let k02 = (1000.0f64 / 0.5).sqrt();
    let k10 = (10.0f64 / 0.1).sqrt();
    let k11 = (1.0 / 0.1 + 2.0 * k10 / plant().derived().k1).sqrt();
    assert_relative_eq!(out.v_s, 7.3 + k02 * (0.05 - 0.02), epsilon = 1e-12);
    assert_relative_eq!(out.v_d, k10 * (0.1 - 0.05) + k11 * 0.1, epsilon = 1e-12);
}

#[test]
fn closed_form_feedforward_matches_the_inverse_formula() {
    let plant = plant();
    let (k, p) = lqr3(&plant, [10.0, 1.0, 1000.0], [0.5, 0.1]);
    let computed = feedforward(&plant, &k);
    assert_relative_eq!(computed, p, epsilon = 1e-9);
    let (_, p_i) = lqr_i_reference(&plant);
    assert_relative_eq!(p_i[(0, 1)], 45.0439056958, epsilon = 1e-8);
    assert_relative_eq!(p_i[(1, 0)], 10.6793297417, epsilon = 1e-8);
    assert!(p_i[(0, 0)].abs() < 1e-9 && p_i[(1, 1)].abs() < 1e-9);
}

#[test]
fn elevation_hold_bounds_the_rate_and_its_slew() {
    let mut hold = ElevationHold::new(ElevationHoldConfig::default(), DT_S).unwrap();
    // Far below: desired rate is the bound 0.3 rad/s, reached at 1 rad/s^2.
    let first = hold.step(0.0, -0.5);
    assert_relative_eq!(first, 1e-3, epsilon = 1e-15);
    let mut last = first;
    for _ in 0..1000 {
        last = hold.step(0.0, -0.5);
    }
    assert_relative_eq!(last, 0.3, epsilon = 1e-12);
    // Close to the target: proportional, 1 /s.
    let mut near = ElevationHold::new(
        ElevationHoldConfig {
            max_accel_rad_per_s2: f64::INFINITY,
            ..ElevationHoldConfig::default()
        },
        DT_S,
    )
    .unwrap();
    assert_relative_eq!(near.step(0.1, 0.05), 0.05, epsilon = 1e-12);
    assert_relative_eq!(near.command(-0.1, 0.05), -0.15, epsilon = 1e-12);
    near.set_rate_command(f64::NAN);
    assert_relative_eq!(near.rate_command(), 0.05, epsilon = 1e-12);
    near.reset();
    assert_eq!(near.rate_command(), 0.0);
    assert!(ElevationHold::new(ElevationHoldConfig::default(), 0.0).is_err());
}

#[test]
fn construction_rejects_unusable_settings_and_names_the_field() {
    let field = |r: Result<Controller, SettingsError>| r.unwrap_err().field;
    let ok = ControllerConfig::new(DT_S, 7.3);
    let pd = Mode::Pd(PdGains::lab(0.54));
    assert!(Controller::new(pd, ok).is_ok());
    assert_eq!(
        field(Controller::new(pd, ControllerConfig::new(0.0, 7.3))),
        "dt_s"
    );
    assert_eq!(
        field(Controller::new(pd, ControllerConfig::new(DT_S, f64::NAN))),
        "v_s_star_v"
    );
    let travel = |k_rp| Mode::PdTravel {
        pd: PdGains::lab(0.54),
        k_rp,
        max_pitch_ref_rad: 0.5,
    };
    assert_eq!(field(Controller::new(travel(1.6), ok)), "k_rp");
    assert!(Controller::new(travel(-1.6), ok).is_ok());
    let (mut k, p) = lqr3(&plant(), [1.0; 3], [1.0; 2]);
    k[(0, 0)] = f64::INFINITY;
    assert_eq!(field(Controller::new(Mode::Lqr { k, p }, ok)), "k");
    let mut cfg = ok;
    cfg.elevation_ref_limits_rad = [0.5, -0.5];
    assert_eq!(field(Controller::new(pd, cfg)), "elevation_ref_limits_rad");
    let mut cfg = ok;
    cfg.mixer.max_v = -6.0;
    assert_eq!(field(Controller::new(pd, cfg)), "mixer.max_v");
    let err = Controller::new(pd, ControllerConfig::new(-1.0, 7.3)).unwrap_err();
    assert!(err.to_string().starts_with("dt_s: "));
}

#[test]
fn mixer_with_the_pitch_first_keeps_v_d_and_moves_v_s() {
    let mixer = Mixer::default().with_priority(SaturationPriority::Pitch);
    // Within the bounds: the same as per motor.
    let m = mixer.mix(7.0, 1.0);
    assert_eq!(m.motors, Mixer::default().mix(7.0, 1.0).motors);
    assert!(!m.saturated());
    // The front motor would clip at 5 V: V_d = 2 is kept, V_s falls to 8.
    let m = mixer.mix(9.0, 2.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: 5.0,
            back: 3.0
        }
    );
    assert_eq!((m.sum, m.diff), (Saturation::High, Saturation::None));
    assert_eq!(m.front, Saturation::High);
    assert!(m.saturated());
    assert_eq!(m.motors.diff(), 2.0);
    // Per motor, the same command loses a quarter of V_d.
    let per_motor = Mixer::default().mix(9.0, 2.0);
    assert_eq!(per_motor.motors.diff(), 1.5);
    // Anti-windup: more V_s is blocked, a change of V_d is not (it moves V_s, not the
    // pitch); less V_s is fine.
    assert!(m.blocks(0.1, 0.0));
    assert!(!m.blocks(0.0, 0.1));
    assert!(!m.blocks(0.0, -0.1));
    assert!(!m.blocks(-0.1, 0.0));
    // The back motor would go below -5 V: V_s rises to fit.
    let m = mixer.mix(-9.0, 2.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: -3.0,
            back: -5.0
        }
    );
    assert_eq!(m.sum, Saturation::Low);
    // V_d beyond the motors' range (10 V) is clipped, and V_s is then the middle.
    let m = mixer.mix(4.0, -14.0);
    assert_eq!(
        m.motors,
        MotorVolts {
            front: -5.0,
            back: 5.0
        }
    );
    assert_eq!((m.sum, m.diff), (Saturation::High, Saturation::Low));
    assert!(m.blocks(0.0, -0.1));
    assert!(!m.blocks(0.0, 0.1));
    // Every output within the bounds, over a grid of commands.
    for i in -40..=40 {
        for j in -40..=40 {
            let (v_s, v_d) = (0.5 * f64::from(i), 0.5 * f64::from(j));
            let m = mixer.mix(v_s, v_d);
            for v in [m.motors.front, m.motors.back] {
                assert!((-5.0..=5.0).contains(&v), "{v_s} {v_d} -> {v}");
            }
            if v_d.abs() <= 10.0 {
                assert!((m.motors.diff() - v_d).abs() < 1e-12, "{v_s} {v_d}");
            }
        }
    }
    // A non-finite command is 0 V, as per motor.
    let m = mixer.mix(f64::NAN, 0.0);
    assert!(m.non_finite);
    assert_eq!(m.motors, MotorVolts::default());
}
