//! Bias states in the estimators (`[observer] disturbances`): designed on the augmented pair,
//! they find a constant input bias that the estimators without them mistake for a state
//! error; a choice the measurements cannot tell apart from the state is refused, naming the
//! key.

use heli_config::Config;
use heli_control::{LinearObserver, Measurement};
use heli_model::{State, idx};
use nalgebra::Vector2;

fn config(extra: &str) -> Config {
    Config::parse(extra, "test.toml").unwrap_or_else(|e| panic!("{e}"))
}

/// The designed discrete estimator of `config` (`luenberger` or `kalman`), built as the loop
/// builds it (bias states when configured).
fn observer(config: &Config) -> LinearObserver {
    let gains = heli_gains::design(config).unwrap_or_else(|e| panic!("{e}"));
    let g = match config.file.estimator.kind {
        heli_config::EstimatorKind::Kalman => heli_gains::kalman_discrete(config, &gains),
        _ => heli_gains::luenberger_discrete(config, &gains),
    }
    .unwrap_or_else(|e| panic!("{e}"));
    let o = LinearObserver::new(g.ad, g.bd, g.l, g.measured).unwrap();
    if g.disturbed.iter().any(|&d| d) {
        o.with_disturbances(g.disturbed, g.gd, g.ld).unwrap()
    } else {
        o
    }
}

/// 60 s on the discretised linear model at hover with a constant bias `bias` on the inputs
/// `[V_s_tilde, V_d]`: the estimator is told the inputs a controller that knows the bias would
/// apply (small excitations minus the bias), the rig gets the excitations; returns the true
/// state.
fn fly_biased(config: &Config, o: &mut LinearObserver, bias: [f64; 2]) -> State {
    let gains = heli_gains::design(config).unwrap();
    let g = heli_gains::luenberger_discrete(&without_biases(config), &gains).unwrap();
    let (ad, bd) = (g.ad, g.bd);
    let mut x = State::zeros();
    o.reset(&Measurement::from_state(&x));
    for k in 0..60_000 {
        let t = f64::from(k) * 1e-3;
        let excitation = Vector2::new(0.05 * (0.5 * t).sin(), 0.02 * (0.7 * t).sin());
        let told = excitation - Vector2::from(bias);
        o.update(&Measurement::from_state(&x), [told[0], told[1]]);
        x = ad * x + bd * excitation;
    }
    x
}

fn without_biases(config: &Config) -> Config {
    let mut c = config.clone();
    c.file.observer.disturbances.clear();
    c.file.observer.poles.truncate(6);
    c
}

#[test]
fn the_kalman_filter_with_bias_states_finds_an_input_bias_with_pitch_seen_through_travel() {
    let c = config(
        r#"
[estimator]
kind = "kalman"
[observer]
measured = ["e", "lambda"]
disturbances = ["v_s", "v_d"]
poles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0, -5.0, -6.0]
[kalman]
q_disturbance = [1e-5, 1e-5, 1e-8]
"#,
    );
    let bias = [-0.11, 0.11];
    let mut o = observer(&c);
    assert_eq!(o.disturbances(), [true, true, false]);
    let x = fly_biased(&c, &mut o, bias);
    let [d_s, d_d] = o.input_bias_v();
    assert!((d_s - bias[0]).abs() < 0.005, "d_s {d_s}");
    assert!((d_d - bias[1]).abs() < 0.005, "d_d {d_d}");
    let p_error = (o.estimate()[idx::P] - x[idx::P]).abs();
    assert!(p_error < 1e-3, "pitch error {p_error}");
    // The same filter without bias states explains the V_d bias by a wrong pitch.
    let c0 = without_biases(&c);
    let mut o0 = observer(&c0);
    let x0 = fly_biased(&c0, &mut o0, bias);
    let p_error0 = (o0.estimate()[idx::P] - x0[idx::P]).abs();
    assert!(
        p_error0 > 10.0 * p_error.max(1e-4),
        "without bias states the pitch error is {p_error0}, with them {p_error}"
    );
}

#[test]
fn the_luenberger_observer_places_the_augmented_poles_and_finds_the_bias() {
    let c = config(
        r#"
[observer]
disturbances = ["v_d"]
poles = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0, -20.0]
"#,
    );
    let gains = heli_gains::design(&c).unwrap();
    assert_eq!(gains.observer.l.shape(), (7, 3));
    assert_eq!(gains.observer.poles.len(), 7);
    assert_eq!(gains.observer.obsv_rank, 7);
    let d = heli_gains::luenberger_discrete(&c, &gains).unwrap();
    assert_eq!(d.poles_z.len(), 7);
    // The bias pole is where it was asked: exp(-20 T).
    let z_bias = (-20.0e-3_f64).exp();
    assert!(
        d.poles_z
            .iter()
            .any(|z| (z.re - z_bias).abs() < 1e-6 && z.im.abs() < 1e-9),
        "{:?}",
        d.poles_z
    );
    let mut o = observer(&c);
    let rho = o
        .augmented_error_dynamics()
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    assert!(rho < 1.0 && rho > 0.97, "spectral radius {rho}");
    fly_biased(&c, &mut o, [0.0, 0.2]);
    let [d_s, d_d] = o.input_bias_v();
    assert_eq!(d_s, 0.0);
    assert!((d_d - 0.2).abs() < 1e-3, "d_d {d_d}");
}

#[test]
fn biases_the_measurements_cannot_tell_from_the_state_are_refused_naming_the_key() {
    // With travel and elevation only, a travel torque and a pitch offset both give a constant
    // travel acceleration: no measurement separates them.
    let c = config(
        r#"
[estimator]
kind = "kalman"
[observer]
measured = ["e", "lambda"]
disturbances = ["v_d", "travel"]
poles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0, -5.0, -6.0]
"#,
    );
    let err = heli_gains::design(&c).unwrap_err().to_string();
    assert!(err.contains("observer.disturbances"), "{err}");
    assert!(err.contains("rank 7 of 8"), "{err}");
    // Measured pitch separates them.
    let ok = config(
        r#"
[estimator]
kind = "kalman"
[observer]
disturbances = ["v_d", "travel"]
poles = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0, -20.0, -21.0]
"#,
    );
    let gains = heli_gains::design(&ok).unwrap();
    assert_eq!(gains.observer.obsv_rank, 8);
    heli_gains::kalman_discrete(&ok, &gains).unwrap();
}

#[test]
fn the_pole_count_follows_the_bias_states() {
    let err = Config::parse("[observer]\ndisturbances = [\"v_s\"]\n", "test.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("observer.poles") && err.contains("must give 7 poles"),
        "{err}"
    );
    let err = Config::parse(
        "[estimator]\nkind = \"derivative\"\n[observer]\ndisturbances = [\"v_s\"]\npoles = [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0, -7.0]\n",
        "test.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("observer.disturbances"), "{err}");
}
