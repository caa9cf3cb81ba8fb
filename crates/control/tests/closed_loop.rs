//! Control laws on the nonlinear plant (RK4 at 1 kHz, ideal full-state feedback unless noted).

mod common;

use common::{
    DT_S, Sim, after, at_elevation, lqr_from_reference, lqr_i_reference, lqr3, max_abs_after, plant,
};
use heli_control::{
    AntiWindup, Controller, ControllerConfig, ElevationRef, Mode, PdGains, References,
};
use heli_model::{State, idx};

fn config() -> ControllerConfig {
    ControllerConfig::new(DT_S, plant().derived().v_s_star)
}

fn controller(mode: Mode) -> Controller {
    Controller::new(mode, config()).unwrap()
}

fn pitch_ref(p_c: f64) -> References {
    References {
        pitch_rad: p_c,
        ..References::default()
    }
}

fn lqr_mode() -> Mode {
    let (k, p) = lqr3(&plant(), [10.0, 1.0, 1000.0], [0.5, 0.1]);
    Mode::Lqr { k, p }
}

#[test]
fn pd_pitch_step_is_tracked_from_hover() {
    let mut ctrl = controller(Mode::Pd(PdGains::lab(plant().derived().k1)));
    let mut sim = Sim::new(State::zeros());
    ctrl.reset(&sim.x);
    let log = sim.run(&mut ctrl, 10.0, |_| pitch_ref(0.3));
    let settle = after(&log, 4.0).next().unwrap();
    assert!(
        (settle.x[idx::P] - 0.3).abs() < 0.02,
        "p(4 s) = {}",
        settle.x[idx::P]
    );
    assert!(max_abs_after(&log, 6.0, |s| s.x[idx::P] - 0.3) < 0.005);
    // The elevation PID holds the arm despite the lift lost to pitch.
    assert!(max_abs_after(&log, 0.0, |s| s.x[idx::E]) < 0.05);
    assert!(max_abs_after(&log, 8.0, |s| s.x[idx::E]) < 0.01);
}

#[test]
fn pd_elevation_angle_reference_lifts_off_from_the_table() {
    let mut ctrl = controller(Mode::Pd(PdGains::lab(plant().derived().k1)));
    let mut sim = Sim::new(at_elevation(-0.5));
    ctrl.reset(&sim.x);
    assert!((ctrl.elevation_command_rad() + 0.5).abs() < 1e-12);
    let refs = References {
        elevation: ElevationRef::Angle(0.0),
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 25.0, |_| refs);
    // The angle command is rate limited by the hold (0.3 rad/s).
    for w in log.windows(2) {
        let de = w[1].out.elevation_ref_rad.unwrap() - w[0].out.elevation_ref_rad.unwrap();
        assert!(de.abs() <= 0.3 * DT_S + 1e-12);
    }
    assert!(max_abs_after(&log, 20.0, |s| s.x[idx::E]) < 0.02);
}

#[test]
fn pd_rate_reference_integrates_into_the_angle_command() {
    let mut ctrl = controller(Mode::Pd(PdGains::lab(plant().derived().k1)));
    let mut sim = Sim::new(State::zeros());
    ctrl.reset(&sim.x);
    let refs = References {
        elevation: ElevationRef::Rate(0.1),
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 3.0, |_| refs);
    let last = log.last().unwrap();
    assert!((last.out.elevation_ref_rad.unwrap() - 0.3).abs() < 1e-6);
    assert!((last.out.elevation_rate_ref_rad_per_s - 0.1).abs() < 1e-9);
    // Holding after the ramp settles at the commanded angle.
    let log = sim.run(&mut ctrl, 20.0, |_| References::default());
    assert!(max_abs_after(&log, 15.0, |s| s.x[idx::E] - 0.3) < 0.01);
}

#[test]
fn pd_travel_rate_is_tracked() {
    let mode = Mode::PdTravel {
        pd: PdGains::lab(plant().derived().k1),
        k_rp: -1.6,
        max_pitch_ref_rad: 0.5,
    };
    let mut ctrl = controller(mode);
    let mut sim = Sim::new(State::zeros());
    ctrl.reset(&sim.x);
    let refs = References {
        travel_rate_rad_per_s: 0.3,
        pitch_rad: 1.0, // ignored by this mode
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 25.0, |_| refs);
    assert!(log.iter().all(|s| s.out.pitch_ref_rad.abs() <= 0.5));
    assert!(max_abs_after(&log, 15.0, |s| s.x[idx::LAMBDA_DOT] - 0.3) < 0.01);
    // Positive travel rate needs negative pitch on the way (K3 < 0).
    assert!(log.iter().any(|s| s.x[idx::P] < -0.05));
}

#[test]
fn lqr_pitch_step_is_tracked() {
    let mut ctrl = controller(lqr_mode());
    let mut sim = Sim::new(State::zeros());
    ctrl.reset(&sim.x);
    let log = sim.run(&mut ctrl, 6.0, |_| pitch_ref(0.3));
    let at = after(&log, 2.5).next().unwrap();
    assert!(
        (at.x[idx::P] - 0.3).abs() < 0.02,
        "p(2.5 s) = {}",
        at.x[idx::P]
    );
    assert!(max_abs_after(&log, 4.0, |s| s.x[idx::P] - 0.3) < 1e-3);
    // e_dot is held near 0 (small steady error from the lift lost to pitch).
    assert!(max_abs_after(&log, 0.0, |s| s.x[idx::E_DOT]) < 0.02);
}

#[test]
fn lqr_elevation_rate_step_is_tracked() {
    let mut ctrl = controller(lqr_mode());
    let mut sim = Sim::new(State::zeros());
    ctrl.reset(&sim.x);
    let refs = References {
        elevation: ElevationRef::Rate(0.2),
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 2.0, |_| refs);
    assert!(max_abs_after(&log, 1.25, |s| s.x[idx::E_DOT] - 0.2) < 0.01);
    assert!(max_abs_after(&log, 0.0, |s| s.x[idx::P]) < 1e-9);
}

#[test]
fn lqr_elevation_angle_hold_lifts_off_and_holds() {
    let mut ctrl = controller(lqr_mode());
    let mut sim = Sim::new(at_elevation(-0.5));
    ctrl.reset(&sim.x);
    let refs = References {
        elevation: ElevationRef::Angle(0.0),
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 12.0, |_| refs);
    // Rate command within its bound and slew limit.
    for w in log.windows(2) {
        let r0 = w[0].out.elevation_rate_ref_rad_per_s;
        let r1 = w[1].out.elevation_rate_ref_rad_per_s;
        assert!(r1.abs() <= 0.3 + 1e-12);
        assert!((r1 - r0).abs() <= 1.0 * DT_S + 1e-12);
    }
    assert!(max_abs_after(&log, 10.0, |s| s.x[idx::E]) < 0.02);
    assert_eq!(log[0].out.elevation_ref_rad, Some(0.0));
}

#[test]
fn lqr_i_removes_the_pitch_error_of_a_weak_back_motor_and_lqr_does_not() {
    let p_c = 0.1;
    let (k, p) = lqr_i_reference(&plant());
    let mut with_i = controller(Mode::LqrI { k, p });
    let mut sim = Sim::new(State::zeros());
    sim.back_scale = 0.9;
    with_i.reset(&sim.x);
    let log_i = sim.run(&mut with_i, 60.0, |_| pitch_ref(p_c));

    let (kx, px) = lqr_from_reference(&plant());
    let mut without = controller(Mode::Lqr { k: kx, p: px });
    let mut sim = Sim::new(State::zeros());
    sim.back_scale = 0.9;
    without.reset(&sim.x);
    let log = sim.run(&mut without, 60.0, |_| pitch_ref(p_c));

    let err_i = max_abs_after(&log_i, 50.0, |s| s.x[idx::P] - p_c);
    let err = after(&log, 50.0).map(|s| s.x[idx::P] - p_c).sum::<f64>() / 10_000.0;
    assert!(err_i < 0.003, "LQR-I steady pitch error {err_i}");
    assert!(
        err.abs() > 0.02,
        "LQR steady pitch error {err} should be visible"
    );
    // The integrators settle and are reported.
    let last = log_i.last().unwrap();
    assert_eq!(last.out.integrators, with_i.integrators());
    assert!(last.out.integrators[0].abs() > 0.1);
    // LQR-I also removes the elevation-rate error of the lost lift.
    assert!(max_abs_after(&log_i, 50.0, |s| s.x[idx::E_DOT]) < 1e-3);
}

struct WindupRun {
    log: Vec<common::Sample>,
    /// max |zeta| while the reference is held (t < 2 s).
    max_zeta_held: f64,
    /// Elevation climbed after the release, e(7 s) - e(2 s), rad.
    climb_after_release: f64,
    /// Mean |e_dot| over 4..7 s (the reference is 0 there), rad/s.
    tail_rate: f64,
}

/// From the table (e = -0.5 rad), asks for 0.8 rad/s of elevation rate for 2 s: far more than
/// 10 V can give, so V_s saturates high (both motors at 5 V) the whole time; then releases to
/// e_dot_c = 0.
/// A bound the 2 s of saturation below would exceed (zeta's share reaches about 1.3 V).
const WINDUP_LIMIT_V: f64 = 0.3;

fn windup_run(anti_windup: AntiWindup) -> WindupRun {
    let (k, p) = lqr_i_reference(&plant());
    let mut cfg = config();
    cfg.anti_windup = anti_windup;
    cfg.integrator_limit_v = WINDUP_LIMIT_V;
    let mut ctrl = Controller::new(Mode::LqrI { k, p }, cfg).unwrap();
    let mut sim = Sim::new(at_elevation(-0.5));
    ctrl.reset(&sim.x);
    let log = sim.run(&mut ctrl, 7.0, |t| References {
        elevation: ElevationRef::Rate(if t < 2.0 { 0.8 } else { 0.0 }),
        ..References::default()
    });
    let max_zeta_held = log
        .iter()
        .filter(|s| s.t_s < 2.0)
        .map(|s| s.out.integrators[1].abs())
        .fold(0.0, f64::max);
    let e_release = after(&log, 2.0).next().unwrap().x[idx::E];
    let climb_after_release = log.last().unwrap().x[idx::E] - e_release;
    let tail: Vec<f64> = after(&log, 4.0).map(|s| s.x[idx::E_DOT].abs()).collect();
    let tail_rate = tail.iter().sum::<f64>() / tail.len() as f64;
    WindupRun {
        log,
        max_zeta_held,
        climb_after_release,
        tail_rate,
    }
}

#[test]
fn lqr_i_anti_windup_bounds_integrators_and_reduces_overshoot() {
    let conditional = windup_run(AntiWindup::Conditional);
    let clamp = windup_run(AntiWindup::Clamp);
    let raw = windup_run(AntiWindup::Off);
    for run in [&conditional, &clamp, &raw] {
        let saturated = run
            .log
            .iter()
            .filter(|s| s.t_s < 2.0 && s.out.saturated)
            .count();
        assert!(
            saturated >= 1990,
            "the test must saturate while the reference is held: {saturated}"
        );
        assert!(
            run.log
                .iter()
                .all(|s| s.out.motors.front.abs() <= 5.0 && s.out.motors.back.abs() <= 5.0)
        );
    }
    // Conditional: while saturated high in V_s, zeta < 0 would raise V_s further, so zeta
    // never decreases.
    for w in conditional.log.windows(2) {
        if w[0].out.saturated && w[0].out.v_s > 10.0 {
            assert!(w[1].out.integrators[1] >= w[0].out.integrators[1]);
        }
    }
    assert!(
        conditional.max_zeta_held < 1e-9,
        "zeta wound up to {}",
        conditional.max_zeta_held
    );
    // Clamp: zeta's share of V_s stays within the limit (K_zeta = 1.2649 V/rad).
    let (k, _) = lqr_i_reference(&plant());
    let limit = WINDUP_LIMIT_V;
    assert!(
        clamp.max_zeta_held * k[(0, 4)].abs() <= limit + 1e-9,
        "zeta share {} V over the {limit} V bound",
        clamp.max_zeta_held * k[(0, 4)].abs()
    );
    assert!(
        raw.max_zeta_held * k[(0, 4)].abs() > 2.0 * limit,
        "without anti-windup zeta winds up: {}",
        raw.max_zeta_held
    );
    for (name, aw) in [("conditional", &conditional), ("clamp", &clamp)] {
        assert!(
            aw.climb_after_release < 0.7 * raw.climb_after_release,
            "{name}: overshoot after release: {} vs {}",
            aw.climb_after_release,
            raw.climb_after_release
        );
        assert!(
            aw.tail_rate < 0.5 * raw.tail_rate,
            "{name}: tail {} vs {}",
            aw.tail_rate,
            raw.tail_rate
        );
    }
}

#[test]
fn pd_integrator_does_not_wind_up_while_saturated() {
    let gains = PdGains {
        integral_limit_v: f64::INFINITY,
        ..PdGains::lab(plant().derived().k1)
    };
    let mut ctrl = controller(Mode::Pd(gains));
    // Far below the target: the PID saturates V_s high for a while.
    let mut sim = Sim::new(at_elevation(-0.5));
    ctrl.reset(&sim.x);
    // Start the command high at once through a big pitch-free step of the reference.
    let refs = References {
        elevation: ElevationRef::Rate(50.0),
        ..References::default()
    };
    let log = sim.run(&mut ctrl, 0.5, |_| refs);
    assert!(log.iter().skip(20).all(|s| s.out.saturated));
    let first = log[20].out.integrators[0];
    let last = log.last().unwrap().out.integrators[0];
    assert!(
        last <= first + 1e-12,
        "integral grew while saturated: {first} -> {last}"
    );
}

#[test]
fn reset_clears_integrators_and_restarts_the_command_at_the_estimate() {
    let (k, p) = lqr_i_reference(&plant());
    let mut ctrl = controller(Mode::LqrI { k, p });
    let mut x = State::zeros();
    x[idx::P] = 0.2;
    for _ in 0..1000 {
        ctrl.step(&x, &References::default());
    }
    assert!(ctrl.integrators()[0] > 0.19);
    ctrl.reset(&x);
    assert_eq!(ctrl.integrators(), [0.0; 2]);
    ctrl.set_mode(Mode::Pd(PdGains::lab(1.0)), &at_elevation(0.25))
        .unwrap();
    assert_eq!(ctrl.elevation_command_rad(), 0.25);
    assert_eq!(ctrl.mode().name(), "pd");
}
