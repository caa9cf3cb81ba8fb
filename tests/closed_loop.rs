//! The closed loop on the nonlinear simulated rig (realism on unless said): the requirements
//! a control engineer checks before flying.

mod common;

use common::configs::shipped_with;
use heli_config::Config;
use heli_flight::sim::{SimOptions, Summary};
use heli_scenario::Scenario;

fn fly(config: &Config, scenario: &Scenario, duration_s: f64) -> Summary {
    heli_flight::sim::run(
        config,
        scenario,
        SimOptions::<std::io::Sink>::for_duration(duration_s),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", config.source))
}

/// `(section, key, value)` edits of a shipped config.
type Edits = Vec<(&'static str, &'static str, Option<&'static str>)>;

const REDUCED_OBSERVER: [(&str, &str, Option<&str>); 4] = [
    ("estimator", "kind", Some("\"luenberger\"")),
    ("observer", "measured", Some(r#"["e", "lambda"]"#)),
    ("observer", "disturbances", Some("[]")),
    // The alternative sim.toml documents for elevation and travel only (without its two bias
    // poles: configs/sim-e-lambda.toml flies the bias states).
    (
        "observer",
        "poles",
        Some("[-8.0, -9.0, -10.0, -11.0, -30.0, -35.0]"),
    ),
];

/// sim.toml's estimator replaced by `kind` (a TOML string), without bias states (so with six
/// poles).
fn without_bias_states(kind: &'static str) -> Edits {
    vec![
        ("estimator", "kind", Some(kind)),
        ("observer", "disturbances", Some("[]")),
        (
            "observer",
            "poles",
            Some("[-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]"),
        ),
    ]
}

/// Pitch steps of +-0.3 rad and elevation-rate steps of +-0.1 rad/s (the `steps` scenario).
fn assert_tracks(s: &Summary, what: &str, pitch_final: f64, rate_final: f64, strict: bool) {
    let pitch = &s.metrics.tracking.pitch.steps;
    let rate = &s.metrics.tracking.elevation_rate.steps;
    assert_eq!(pitch.len(), 3, "{what}: pitch steps {pitch:?}");
    assert_eq!(rate.len(), 4, "{what}: rate steps {rate:?}");
    for step in pitch {
        assert!(step.final_error < pitch_final, "{what}: pitch {step:?}");
        if strict {
            let rise = step.rise_s.unwrap_or(f64::INFINITY);
            assert!(rise < 1.5, "{what}: pitch rise {step:?}");
            assert!(step.overshoot < 0.15, "{what}: pitch overshoot {step:?}");
        }
    }
    for step in rate {
        assert!(
            step.final_error < rate_final,
            "{what}: elevation rate {step:?}"
        );
    }
    assert!(!s.metrics.diverged, "{what}: diverged");
}

#[test]
fn sim_toml_lqr_i_meets_the_step_requirements_with_every_velocity_source() {
    let steps = Scenario::steps();
    let variants: [(&str, Edits); 4] = [
        (
            "kalman with bias states y = [p, e, lambda] (sim.toml)",
            vec![],
        ),
        (
            "observer y = [p, e, lambda]",
            without_bias_states(r#""luenberger""#),
        ),
        ("observer y = [e, lambda]", REDUCED_OBSERVER.to_vec()),
        (
            "filtered derivative",
            without_bias_states(r#""derivative""#),
        ),
    ];
    for (what, edits) in variants {
        let config = shipped_with("sim.toml", &edits);
        let s = fly(&config, &steps, steps.duration_s);
        assert_tracks(&s, what, 0.02, 0.02, true);
        // The elevation rate is the reference, so the elevation goes where the commanded
        // rates put it (+0.3 rad and back): it must not stray from that by 0.15 rad.
        assert!(
            s.metrics.max_elevation_drift < 0.15,
            "{what}: elevation drift {}",
            s.metrics.max_elevation_drift
        );
        assert!(
            s.metrics.max_abs_pitch < 0.45,
            "{what}: max pitch {}",
            s.metrics.max_abs_pitch
        );
    }
}

#[test]
fn sim_toml_lqr_i_does_not_diverge_over_120_s() {
    let steps = Scenario::steps();
    for edits in [
        vec![],
        REDUCED_OBSERVER.to_vec(),
        without_bias_states(r#""derivative""#),
    ] {
        let config = shipped_with("sim.toml", &edits);
        let s = fly(&config, &steps, 120.0);
        assert!(!s.metrics.diverged, "{:?}", s.metrics.final_state);
        // After the last step (26 s) the references are zero for 94 s: the rig must be calm.
        let [p, p_dot, _, e_dot, _, _] = s.metrics.final_state;
        assert!(
            p.abs() < 0.02 && p_dot.abs() < 0.05 && e_dot.abs() < 0.02,
            "{:?}",
            s.metrics.final_state
        );
        assert!(
            s.metrics.max_elevation_drift < 0.15,
            "drift {}",
            s.metrics.max_elevation_drift
        );
    }
}

#[test]
fn report_toml_is_stable_and_tracks() {
    let steps = Scenario::steps();
    for (what, edits) in [
        ("eq. 52 observer", vec![]),
        (
            "filtered derivative",
            vec![("estimator", "kind", Some("\"derivative\""))],
        ),
    ] {
        let config = shipped_with("report.toml", &edits);
        let s = fly(&config, &steps, steps.duration_s);
        assert_tracks(&s, what, 0.05, 0.05, false);
    }
    // The report's Figure 14 observer (elevation and travel only) was "stable, if only
    // barely": it must stay stable here too, with the pitch within reach of its references.
    let config = shipped_with(
        "report.toml",
        &[
            ("observer", "measured", Some(r#"["e", "lambda"]"#)),
            (
                "observer",
                "poles",
                Some("[-130.0, -150.0, -100.0, -60.0, -7.0, -0.5]"),
            ),
        ],
    );
    let s = fly(&config, &steps, 60.0);
    assert!(
        !s.metrics.diverged && s.metrics.max_abs_pitch < 0.5,
        "{s:?}"
    );
    assert!(
        s.metrics
            .tracking
            .pitch
            .steps
            .iter()
            .all(|st| st.final_error < 0.1),
        "{:?}",
        s.metrics.tracking.pitch
    );
}

#[test]
fn every_closed_loop_mode_lifts_off_from_the_table_and_levels_out() {
    let report = Scenario::report();
    for mode in ["lqr", "lqr-i", "pd", "pd-travel"] {
        let config = shipped_with(
            "sim.toml",
            &[("control", "mode", Some(&format!("\"{mode}\"")))],
        );
        assert_eq!(config.file.sim.start, heli_config::SimStart::Rest);
        let s = fly(&config, &report, report.duration_s);
        assert!(
            s.metrics.level_at_s < 10.0,
            "{mode}: never came level ({})",
            s.metrics.level_at_s
        );
        let [_, _, e, e_dot, _, _] = s.metrics.final_state;
        assert!(
            e.abs() < 0.05 && e_dot.abs() < 0.05,
            "{mode}: ends at e {e}, e_dot {e_dot}"
        );
        assert!(!s.metrics.diverged, "{mode}");
    }
}

#[test]
fn a_weak_back_motor_leaves_a_pitch_error_that_only_integral_action_removes() {
    // The report saw a constant pitch with zero V_d: unequal motors. Back motor 10 % weaker,
    // hovering with p_c = 0 for 40 s.
    let hover = Scenario::hover();
    let weak = |mode: &str| {
        let config = shipped_with(
            "sim.toml",
            &[
                ("control", "mode", Some(&format!("\"{mode}\""))),
                ("sim", "thrust_back", Some("0.9")),
                ("sim", "start", Some("\"hover\"")),
            ],
        );
        fly(&config, &hover, 40.0).metrics.final_state[0]
    };
    let p_lqr = weak("lqr");
    let p_lqr_i = weak("lqr-i");
    // LQR: holding the torque of the weak motor takes V_d = V_f - V_b with V_f = 0.9 V_b,
    // about -0.38 V at hover, which K_pp = 10 V/rad only gives with a steady pitch error of
    // about 0.04 rad (measured 0.043); LQR-I integrates it away.
    assert!((0.02..0.06).contains(&p_lqr), "lqr pitch error {p_lqr}");
    assert!(p_lqr_i.abs() < 0.003, "lqr-i pitch error {p_lqr_i}");
}

#[test]
fn the_kalman_filter_flies_the_steps_without_bias_states_too() {
    let config = shipped_with("sim.toml", &without_bias_states(r#""kalman""#));
    let steps = Scenario::steps();
    let s = fly(&config, &steps, steps.duration_s);
    assert_eq!(s.estimator, "kalman");
    assert_tracks(&s, "kalman, y = [p, e, lambda]", 0.02, 0.02, true);
}

/// Runs with the log in memory and reads it back.
fn fly_logged(
    config: &Config,
    scenario: &Scenario,
    duration_s: f64,
) -> (Summary, heli_telemetry::Log) {
    heli_flight::sim::run_logged(config, scenario, duration_s).unwrap()
}

#[test]
fn faults_in_the_config_reach_the_simulated_rig() {
    let hover = Scenario::hover();
    let config = shipped_with("sim.toml", &[("sim", "start", Some("\"hover\""))]);
    let mut with_faults = config.clone();
    with_faults.file.sim.faults = vec![
        heli_config::SimFault::EncoderFreeze {
            at_s: 2.0,
            axis: heli_config::AxisName::Pitch,
        },
        heli_config::SimFault::EncoderJump {
            at_s: 3.0,
            axis: heli_config::AxisName::Travel,
            counts: 500,
        },
    ];
    let (_, log) = fly_logged(&with_faults, &hover, 4.0);
    let pitch_counts: Vec<i32> = log
        .ticks
        .iter()
        .filter(|t| t.time_s >= 2.01)
        .map(|t| t.counts[1])
        .collect();
    assert!(
        pitch_counts.windows(2).all(|w| w[0] == w[1]),
        "the pitch encoder froze at 2 s"
    );
    let travel = |t: f64| log.ticks.iter().find(|r| r.time_s >= t).unwrap().counts[0];
    assert!(
        travel(3.0) - travel(2.998) > 450,
        "travel jumped by 500 counts at 3 s"
    );

    // A motor losing thrust (the report saw sudden losses). At 80 % the back motor needs
    // 3.65 / 0.8 = 4.6 V to hover, within the 5 V limit: the loop drives it harder and holds.
    let with_loss = |factor: f64| {
        let mut c = config.clone();
        c.file.sim.faults = vec![heli_config::SimFault::ThrustLoss {
            at_s: 5.0,
            motor: heli_config::MotorName::Back,
            factor,
        }];
        fly_logged(&c, &hover, 12.0)
    };
    let (held, log) = with_loss(0.8);
    let before = log.ticks.iter().find(|t| t.time_s >= 4.9).unwrap();
    let after = log.ticks.last().unwrap();
    assert!(
        after.v_b - after.v_f > before.v_b - before.v_f + 0.5,
        "the back motor is driven harder: {before:?} {after:?}"
    );
    assert!(
        held.metrics.final_state[2].abs() < 0.05 && held.metrics.final_state[0].abs() < 0.05,
        "{:?}",
        held.metrics.final_state
    );
    // At 50 % it would need 7.3 V: beyond the limit, the arm falls to the table. With the
    // pitch first (sim.toml's `saturation_priority`) it sinks level: the pitch torque is kept
    // and the lift gives way.
    let (fell, _) = with_loss(0.5);
    assert!(
        fell.metrics.final_state[2] < -0.45 && fell.metrics.max_abs_pitch < 0.2,
        "{:?} max |pitch| {}",
        fell.metrics.final_state,
        fell.metrics.max_abs_pitch
    );
    // Clamped per motor (the lab's saturation blocks) the clipped motor takes the pitch torque
    // with it: the arm pitches to its stop as it falls. (Landing it is the supervisor's job.)
    let mut per_motor = config.clone();
    per_motor.file.control.saturation_priority = heli_config::SaturationPriorityMode::PerMotor;
    per_motor.file.sim.faults = vec![heli_config::SimFault::ThrustLoss {
        at_s: 5.0,
        motor: heli_config::MotorName::Back,
        factor: 0.5,
    }];
    let (tumbled, _) = fly_logged(&per_motor, &hover, 12.0);
    assert!(
        tumbled.metrics.final_state[2] < -0.45 && tumbled.metrics.max_abs_pitch > 0.5,
        "{:?}",
        tumbled.metrics.final_state
    );
}

#[test]
fn feedforward_mode_flies_the_joystick_straight_to_the_motors() {
    // No joystick in a scenario: both axes at 0, so V_s = V_s_star and V_d = 0 every tick.
    let config = shipped_with(
        "sim.toml",
        &[
            ("control", "mode", Some("\"feedforward\"")),
            ("sim", "start", Some("\"hover\"")),
        ],
    );
    let (s, log) = fly_logged(&config, &Scenario::hover(), 2.0);
    assert_eq!(s.mode, "feedforward");
    assert!(
        log.ticks
            .iter()
            .all(|t| (t.v_f - 3.65).abs() < 1e-9 && (t.v_b - 3.65).abs() < 1e-9),
        "{:?}",
        log.ticks[0]
    );
}
