//! Behaviour of the simulated rig against the physics of the plant.
//!
//! Numbers for helicopters 3-10 with `V_s_star = 7.3 V`: `K1 = 0.543 rad/s^2/V`,
//! `K2 = 0.0874 rad/s^2/V`, `L2 / J_e = -0.638 rad/s^2`. Pitch acceleration
//! `p_ddot = l_p (F_f - F_b) / J_p` depends on no state, so with held lifts pitch rate is exactly
//! linear in time: tests on it use a rounding-level tolerance (1e-9 relative).

use core::f64::consts::TAU;

use heli_hal::{ErrorKind, MotorVolts, Rig};
use heli_hal_sim::{Axis, Fault, FaultKind, Motor, SimRig, SimSettings, Start};
use heli_model::{Params, Plant, Preset, State, Thrust, idx};

const DT: f64 = 0.002; // the lab loop, 500 Hz

fn plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

fn v_star() -> f64 {
    plant().derived().v_s_star
}

fn rig(settings: SimSettings) -> SimRig {
    SimRig::new(plant(), settings)
}

fn run(rig: &mut SimRig, seconds: f64) {
    let n = (seconds / DT).round() as usize;
    for _ in 0..n {
        rig.advance(DT);
    }
}

fn hover_cmd() -> MotorVolts {
    MotorVolts::new(0.5 * v_star(), 0.5 * v_star())
}

#[test]
fn rest_start_reads_zero_and_stays_on_table_with_motors_off() {
    let s = SimSettings::default();
    let (rest_e, rest_p) = (s.rest_elevation_rad, s.rest_pitch_rad);
    let mut quiet = rig(SimSettings {
        encoder_noise_counts: 0.0,
        ..SimSettings::default()
    });
    let mut noisy = rig(SimSettings::default());
    for r in [&mut quiet, &mut noisy] {
        assert_eq!(r.applied_motor_volts().sum(), 0.0);
        for _ in 0..2500 {
            r.advance(DT);
            let c = r.read().unwrap().counts;
            // Noise 0.3 counts: a 2-count error needs a 5-sigma draw.
            assert!(c.travel.abs() <= 2 && c.pitch.abs() <= 2 && c.elevation.abs() <= 2);
        }
        let x = r.state();
        assert_eq!(x[idx::E], rest_e);
        assert_eq!(x[idx::P], rest_p);
        assert_eq!(x[idx::LAMBDA], 0.0);
        assert_eq!([x[idx::P_DOT], x[idx::E_DOT], x[idx::LAMBDA_DOT]], [0.0; 3]);
    }
    let c = quiet.read().unwrap().counts;
    assert_eq!((c.travel, c.pitch, c.elevation), (0, 0, 0));

    // Too little thrust to lift off (needs V_s = V_s_star cos(-0.5) = 6.4 V on the table) and a
    // large V_d: contact friction holds pitch and travel, the arm stays down.
    quiet.write_motors(MotorVolts::new(4.0, 0.0)).unwrap();
    run(&mut quiet, 2.0);
    let x = quiet.state();
    assert_eq!(x[idx::E], rest_e);
    assert!((x[idx::P] - rest_p).abs() < 1e-6, "pitch {}", x[idx::P]);
    assert_eq!(x[idx::LAMBDA_DOT], 0.0);
}

#[test]
fn counts_sign_and_scale() {
    let mut r = rig(SimSettings {
        encoder_noise_counts: 0.0,
        ..SimSettings::default()
    });
    let mut x = State::zeros();
    x[idx::LAMBDA] = 3.0 * TAU + TAU / 8.0; // travel is continuous: 3 1/8 turns
    x[idx::P] = TAU / 16.0;
    x[idx::E] = -0.5 + TAU / 4.0; // a quarter turn up from the table
    r.set_state(x);
    let c = r.read().unwrap().counts;
    assert_eq!(c.travel, 3 * 8192 + 1024);
    assert_eq!(c.pitch, 256);
    assert_eq!(c.elevation, -1024, "elevation counts are negative going up");
    assert_eq!(c, r.ideal_counts(&x));

    // Negative angles and rounding to nearest: -0.1 rad of pitch = -65.19 counts.
    x[idx::P] = -0.1;
    x[idx::E] = 0.0; // hover: 0.5 rad above the rest pose = -325.95 counts
    x[idx::LAMBDA] = -1.0; // -1303.8 counts
    r.set_state(x);
    let c = r.read().unwrap().counts;
    assert_eq!((c.travel, c.pitch, c.elevation), (-1304, -65, -326));
}

#[test]
fn hover_start_is_counted_from_the_rest_pose() {
    let mut r = rig(SimSettings {
        start: Start::Hover,
        encoder_noise_counts: 0.0,
        ..SimSettings::default()
    });
    assert_eq!(r.state(), State::zeros());
    let v = r.applied_motor_volts();
    assert_eq!((v.front, v.back), (0.5 * v_star(), 0.5 * v_star()));
    let c = r.read().unwrap().counts;
    assert_eq!((c.travel, c.pitch, c.elevation), (0, 0, -326));
}

#[test]
fn ideal_hover_stays_at_equilibrium_for_10_s() {
    let mut r = rig(SimSettings {
        start: Start::Hover,
        ..SimSettings::idealized()
    });
    r.write_motors(hover_cmd()).unwrap();
    run(&mut r, 10.0);
    assert!((r.time_s() - 10.0).abs() < 1e-9);
    // The residual acceleration is rounding (~1e-16 rad/s^2); elevation at e = 0 is a double
    // integrator (d e_ddot / d e = -L2 sin e / J_e = 0), so the error grows like t^2/2:
    // ~1e-14 rad after 10 s. 1e-9 leaves a wide margin and still catches any real bias.
    let x = r.state();
    for (i, v) in x.iter().enumerate() {
        assert!(v.abs() < 1e-9, "{} = {v}", idx::NAMES[i]);
    }
}

#[test]
fn table_stops_the_fall() {
    let mut r = rig(SimSettings {
        start: Start::Hover,
        ..SimSettings::default()
    });
    let mut x = State::zeros();
    x[idx::LAMBDA_DOT] = 0.3;
    x[idx::P] = 0.2;
    r.set_state(x);
    r.write_motors(MotorVolts::ZERO).unwrap();
    let rest = r.settings().rest_elevation_rad;
    // Free fall from e = 0 at about 0.6 rad/s^2 reaches the table after ~1.3 s.
    let mut min_e = f64::INFINITY;
    for _ in 0..1500 {
        r.advance(DT);
        min_e = min_e.min(r.state()[idx::E]);
    }
    assert!(min_e >= rest, "went through the table: {min_e}");
    let x = r.state();
    assert_eq!(x[idx::E], rest);
    assert_eq!(x[idx::E_DOT], 0.0);
    assert_eq!(x[idx::LAMBDA_DOT], 0.0, "contact friction stops travel");
    assert_eq!(x[idx::P_DOT], 0.0);
    assert!(x[idx::P].abs() < 1e-6, "pitch settles flat: {}", x[idx::P]);
    let c = r.read().unwrap().counts;
    assert!(c.elevation.abs() <= 2);
}

#[test]
fn pitch_stops_hold() {
    for sign in [1.0, -1.0] {
        let mut r = rig(SimSettings {
            start: Start::Hover,
            ..SimSettings::default()
        });
        let lim = r.settings().pitch_limit_rad;
        // V_d = +-3 V: |p_ddot| = 1.6 rad/s^2 reaches the stop in under 1 s.
        let h = 0.5 * v_star();
        r.write_motors(MotorVolts::new(h + sign * 1.5, h - sign * 1.5))
            .unwrap();
        let mut max_abs = 0.0f64;
        for _ in 0..1000 {
            r.advance(DT);
            max_abs = max_abs.max(r.state()[idx::P].abs());
        }
        assert!(max_abs <= lim);
        let x = r.state();
        assert_eq!(x[idx::P], sign * lim);
        assert_eq!(x[idx::P_DOT], 0.0);
        assert!(x[idx::E] > r.settings().rest_elevation_rad, "still flying");
    }
}

#[test]
fn upper_elevation_stop_holds() {
    let mut r = rig(SimSettings {
        start: Start::Hover,
        ..SimSettings::default()
    });
    let e_max = r.settings().elevation_max_rad;
    r.write_motors(MotorVolts::new(6.0, 6.0)).unwrap();
    let mut max_e = f64::NEG_INFINITY;
    for _ in 0..2000 {
        r.advance(DT);
        max_e = max_e.max(r.state()[idx::E]);
    }
    assert!(max_e <= e_max);
    assert_eq!(r.state()[idx::E], e_max);
    assert_eq!(r.state()[idx::E_DOT], 0.0);
}

#[test]
fn motor_lag_step_reaches_63_percent_at_tau() {
    let mut r = rig(SimSettings::default());
    let tau = r.settings().motor_time_constant_s;
    let h = DT / f64::from(r.settings().substeps);
    let cmd = 4.0;
    r.write_motors(MotorVolts::new(cmd, -cmd)).unwrap();
    // tau = 15 control periods: the exact discretisation hits 1 - 1/e at t = tau. The allowed
    // error is what v changes in one sub-step there: cmd * h / tau * exp(-1).
    let tol = cmd * h / tau * (-1.0f64).exp();
    let n = (tau / DT).round() as usize;
    for _ in 0..n {
        r.advance(DT);
    }
    let v = r.applied_motor_volts();
    let target = cmd * (1.0 - (-1.0f64).exp());
    assert!((v.front - target).abs() <= tol, "{} vs {target}", v.front);
    assert!((v.back + target).abs() <= tol, "{} vs {}", v.back, -target);
    run(&mut r, 10.0 * tau);
    assert!((r.applied_motor_volts().front - cmd).abs() < 1e-3 * cmd);

    // Ideal: no lag at all.
    let mut i = rig(SimSettings::idealized());
    i.write_motors(MotorVolts::new(cmd, cmd)).unwrap();
    i.advance(DT);
    assert_eq!(i.applied_motor_volts().front, cmd);
}

#[test]
fn weak_back_motor_pitches_front_up() {
    let mut r = rig(SimSettings {
        start: Start::Hover,
        ..SimSettings::default()
    });
    let thrust_back = r.settings().thrust_back;
    assert!(thrust_back < 1.0);
    r.write_motors(hover_cmd()).unwrap();
    run(&mut r, 0.5);
    let x = r.state();
    assert!(x[idx::P] > 0.0 && x[idx::P_DOT] > 0.0);
    // Applied volts start at the (held) command, so lifts are constant: p_dot = K1 V (1 - 0.97) t.
    let d = *r.plant().derived();
    let expected = d.k1 * 0.5 * v_star() * (1.0 - thrust_back) * 0.5;
    assert!(
        (x[idx::P_DOT] - expected).abs() < 1e-9 * expected,
        "{} vs {expected}",
        x[idx::P_DOT]
    );
}

#[test]
fn thrust_loss_changes_dynamics_from_onset() {
    let onset = 1.0;
    let settings = |faults| SimSettings {
        start: Start::Hover,
        faults,
        ..SimSettings::idealized()
    };
    let mut nominal = rig(settings(vec![]));
    let mut faulty = rig(settings(vec![Fault {
        at_s: onset,
        kind: FaultKind::ThrustLoss {
            motor: Motor::Back,
            factor: 0.5,
        },
    }]));
    for r in [&mut nominal, &mut faulty] {
        r.write_motors(hover_cmd()).unwrap();
    }
    let n = (onset / DT).round() as usize;
    for _ in 0..n {
        nominal.advance(DT);
        faulty.advance(DT);
        assert_eq!(
            nominal.state(),
            faulty.state(),
            "identical before the fault"
        );
    }
    run(&mut faulty, 0.1);
    // Half the back lift: p_ddot = K1 (V_s_star / 2) * 0.5, constant, from exactly t = onset.
    let d = *faulty.plant().derived();
    let expected = d.k1 * 0.5 * v_star() * 0.5 * 0.1;
    let p_dot = faulty.state()[idx::P_DOT];
    assert!(
        (p_dot - expected).abs() < 1e-9 * expected,
        "{p_dot} vs {expected}"
    );
    assert!(faulty.state()[idx::E_DOT] < 0.0, "lost lift: it sinks");
}

#[test]
fn encoder_freeze_freezes_counts() {
    let onset = 0.5;
    let mut r = rig(SimSettings {
        start: Start::Hover,
        faults: vec![Fault {
            at_s: onset,
            kind: FaultKind::EncoderFreeze { axis: Axis::Pitch },
        }],
        ..SimSettings::idealized()
    });
    let h = 0.5 * v_star();
    r.write_motors(MotorVolts::new(h + 0.5, h - 0.5)).unwrap(); // p_ddot = 0.54 rad/s^2
    let mut before = Vec::new();
    let mut frozen_value = None;
    let mut travel_after = Vec::new();
    for k in 1..=750 {
        r.advance(DT);
        let c = r.read().unwrap().counts;
        let t = k as f64 * DT;
        if t < onset - 1e-9 {
            before.push(c.pitch);
            assert_eq!(c, r.ideal_counts(&r.state()));
        } else {
            let f = *frozen_value.get_or_insert(c.pitch);
            assert_eq!(c.pitch, f, "frozen at t = {t}");
            travel_after.push(c.travel);
        }
    }
    assert!(before.first() != before.last(), "pitch counts moved before");
    assert_eq!(
        frozen_value,
        // V_d = 1 V from rest: p = K1 t^2 / 2 at the onset.
        Some((0.5 * plant().derived().k1 * onset * onset * 4096.0 / TAU).round() as i32)
    );
    assert!(r.ideal_counts(&r.state()).pitch > frozen_value.unwrap() + 100);
    assert!(
        travel_after.first() != travel_after.last(),
        "other axes live"
    );
}

#[test]
fn encoder_jump_offsets_counts() {
    let onset = 0.3;
    let jump = -500;
    let mut plain = rig(SimSettings::default());
    let mut jumpy = rig(SimSettings {
        faults: vec![Fault {
            at_s: onset,
            kind: FaultKind::EncoderJump {
                axis: Axis::Elevation,
                counts: jump,
            },
        }],
        ..SimSettings::default()
    });
    for k in 1..=500 {
        plain.advance(DT);
        jumpy.advance(DT);
        let (a, b) = (plain.read().unwrap().counts, jumpy.read().unwrap().counts);
        let t = k as f64 * DT;
        let offset = if t < onset - 1e-9 { 0 } else { jump };
        assert_eq!(b.elevation - a.elevation, offset, "t = {t}");
        assert_eq!((a.travel, a.pitch), (b.travel, b.pitch));
    }
}

fn count_sequence(seed: u64, noise: f64, n: usize) -> Vec<[i32; 3]> {
    let mut r = rig(SimSettings {
        seed,
        encoder_noise_counts: noise,
        ..SimSettings::default()
    });
    (0..n)
        .map(|_| {
            r.advance(DT);
            let c = r.read().unwrap().counts;
            [c.travel, c.pitch, c.elevation]
        })
        .collect()
}

#[test]
fn same_seed_same_counts_different_seed_different_noise() {
    let a = count_sequence(7, 0.3, 1000);
    assert_eq!(a, count_sequence(7, 0.3, 1000));
    let b = count_sequence(8, 0.3, 1000);
    assert_ne!(a, b);
    // At rest the counts are pure noise: P(|N(0, 0.3)| > 0.5) = 9.6 %, so of 3000 values about
    // 287 are non-zero (binomial sd 16).
    let nonzero = a.iter().flatten().filter(|&&c| c != 0).count();
    assert!((200..380).contains(&nonzero), "{nonzero}");
}

#[test]
fn encoder_noise_has_the_configured_spread() {
    let sigma = 2.0;
    let seq = count_sequence(3, sigma, 5000);
    let v: Vec<f64> = seq.iter().flatten().map(|&c| f64::from(c)).collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|c| (c - mean) * (c - mean)).sum::<f64>() / n).sqrt();
    // Rounding adds 1/12 count^2: sd = sqrt(4 + 1/12) = 2.02. Standard errors with n = 15000:
    // mean 0.016, sd 0.012; 6 sigma.
    assert!(mean.abs() < 0.1, "mean {mean}");
    assert!(
        (sd - (sigma * sigma + 1.0 / 12.0).sqrt()).abs() < 0.08,
        "sd {sd}"
    );
}

#[test]
fn substeps_agree_to_rk4_accuracy() {
    let final_state = |substeps| {
        let mut r = rig(SimSettings {
            start: Start::Hover,
            substeps,
            ..SimSettings::idealized()
        });
        r.write_motors(MotorVolts::new(4.0, 3.8)).unwrap();
        run(&mut r, 2.0);
        r.state()
    };
    let coarse = final_state(1);
    let fine = final_state(64);
    // RK4's global error is ~ T h^4 max|x^(5)|. The fastest motion here has rates of order
    // 1 rad/s (p_ddot = 0.11, e_ddot = 0.04 rad/s^2, travel ~0.6 p), so with h = 2 ms and
    // T = 2 s the error is ~1e-10; 1e-8 is a wide margin that still fails for a first-order
    // method (Euler's error here is ~1e-4).
    let err = (coarse - fine).abs().max();
    assert!(err < 1e-8, "{err}");
    assert!(
        fine[idx::P] > 0.1 && fine[idx::LAMBDA] < 0.0,
        "non-trivial motion"
    );
    // Substeps are clamped to at least one.
    let mut r = rig(SimSettings {
        substeps: 0,
        ..SimSettings::idealized()
    });
    assert_eq!(r.settings().substeps, 1);
    r.advance(DT);
}

#[test]
fn non_finite_command_is_refused_and_motors_go_to_zero() {
    let mut r = rig(SimSettings::default());
    r.write_motors(MotorVolts::new(3.0, 3.0)).unwrap();
    let e = r.write_motors(MotorVolts::new(f64::NAN, 3.0)).unwrap_err();
    assert_eq!(e.kind, ErrorKind::OutOfRange);
    assert_eq!(r.commanded_motor_volts().sum(), 0.0);
    assert!(r.write_motors(MotorVolts::new(1.0, f64::INFINITY)).is_err());
    r.stop_motors().unwrap();
}

#[test]
fn non_finite_state_reads_out_of_range() {
    let mut r = rig(SimSettings::default());
    let mut x = r.state();
    x[idx::E_DOT] = f64::NAN;
    r.set_state(x);
    assert_eq!(r.read().unwrap_err().kind, ErrorKind::OutOfRange);
}

#[test]
fn sim_is_a_rig_behind_dyn() {
    let mut boxed: Box<dyn Rig> = Box::new(rig(SimSettings::default()));
    assert!(boxed.read().unwrap().imu.is_none());
    boxed.write_motors(MotorVolts::ZERO).unwrap();
}
