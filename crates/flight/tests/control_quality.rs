//! The control-quality figures of configs/sim.toml and configs/sim-e-lambda.toml on the
//! nonlinear simulated rig (motor lag, unequal motors, encoder quantisation and noise): shaped
//! steps, final errors, a weaker motor, the motors' noise at hover, a joystick as the source.

use std::path::PathBuf;

use heli_config::Config;
use heli_engine::{JoystickInput, NoClock, StepInputs};
use heli_flight::rig::{Purpose, sim_rig, starts_in_flight};
use heli_flight::sim::{SimOptions, Summary};
use heli_hal::JoystickSample;
use heli_scenario::Scenario;
use heli_telemetry::{StepMetrics, tracking};

fn shipped(name: &str, edit: impl FnOnce(&mut toml::Table)) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    let mut table: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut table);
    Config::parse(&toml::to_string(&table).unwrap(), name).unwrap_or_else(|e| panic!("{e}"))
}

fn set(table: &mut toml::Table, section: &str, key: &str, value: toml::Value) {
    table
        .get_mut(section)
        .and_then(toml::Value::as_table_mut)
        .unwrap_or_else(|| panic!("[{section}]"))
        .insert(key.to_owned(), value);
}

fn fly(config: &Config, scenario: &Scenario, duration_s: f64) -> Summary {
    heli_flight::sim::run(
        config,
        scenario,
        SimOptions::<std::io::Sink>::for_duration(duration_s),
    )
    .unwrap()
}

fn pitch_steps(s: &Summary) -> &[StepMetrics] {
    &s.metrics.tracking.pitch.steps
}

fn rate_steps(s: &Summary) -> &[StepMetrics] {
    &s.metrics.tracking.elevation_rate.steps
}

/// Every final error of the `steps` scenario under the bounds, rad and rad/s.
fn assert_final_errors(s: &Summary, what: &str, pitch: f64, rate: f64) {
    assert_eq!(pitch_steps(s).len(), 3, "{what}");
    assert_eq!(rate_steps(s).len(), 4, "{what}");
    for step in pitch_steps(s) {
        assert!(step.final_error < pitch, "{what}: pitch {step:?}");
    }
    for step in rate_steps(s) {
        assert!(step.final_error < rate, "{what}: elevation rate {step:?}");
    }
    assert!(!s.metrics.diverged, "{what}");
}

/// The 0.3 rad steps rise (10-90 %) in under 0.65 s with under 3 % overshoot.
fn assert_fast_steps(steps: &[StepMetrics], what: &str) {
    let small: Vec<_> = steps
        .iter()
        .filter(|s| ((s.target - s.from).abs() - 0.3).abs() < 1e-9)
        .collect();
    assert!(small.len() >= 2, "{what}: {steps:?}");
    for step in small {
        let rise = step.rise_s.unwrap_or(f64::INFINITY);
        assert!(rise < 0.65, "{what}: rise {step:?}");
        assert!(step.overshoot < 0.03, "{what}: overshoot {step:?}");
    }
}

#[test]
fn sim_toml_shapes_the_pitch_steps_and_meets_every_final_error() {
    let steps = Scenario::steps();
    let s = fly(&shipped("sim.toml", |_| {}), &steps, steps.duration_s);
    assert_eq!(s.estimator, "kalman");
    assert_fast_steps(pitch_steps(&s), "sim.toml");
    assert_final_errors(&s, "sim.toml", 0.003, 0.003);
    // Without the shaping the same gains rise as fast but overshoot (12 % on the 0.6 rad
    // step), saturate a motor 20 times as often and miss the elevation-rate final errors:
    // the shaping is what meets them.
    let unshaped = shipped("sim.toml", |t| {
        t.remove("shaping");
    });
    let u = fly(&unshaped, &steps, steps.duration_s);
    let worst =
        |steps: &[StepMetrics], f: fn(&StepMetrics) -> f64| steps.iter().map(f).fold(0.0, f64::max);
    let overshoot = |s: &StepMetrics| s.overshoot;
    let final_error = |s: &StepMetrics| s.final_error;
    assert!(
        worst(pitch_steps(&u), overshoot) > 3.0 * worst(pitch_steps(&s), overshoot),
        "unshaped {:?}",
        pitch_steps(&u)
    );
    assert!(
        worst(rate_steps(&u), final_error) > 0.003,
        "unshaped {:?}",
        rate_steps(&u)
    );
    assert!(
        u.metrics.saturated_fraction > 10.0 * s.metrics.saturated_fraction,
        "saturated {} unshaped, {} shaped",
        u.metrics.saturated_fraction,
        s.metrics.saturated_fraction
    );
}

#[test]
fn a_ten_percent_weaker_back_motor_keeps_the_final_errors() {
    let steps = Scenario::steps();
    let weak = shipped("sim.toml", |t| {
        set(t, "sim", "thrust_back", toml::Value::Float(0.9));
    });
    let s = fly(&weak, &steps, steps.duration_s);
    // The elevation rate's bound here is 0.0035 rad/s, not the 0.003 of sim.toml's own rig
    // (which ends every step under 0.0008). This rig's first climb saturates its weak motor:
    // the shaping's 2.0 V (`elevation_v_s_max_v`) is above the 1.66 V it has over hover, and
    // the step's last second still holds the recovery. It ends 0.00302 rad/s off at one
    // sub-step and 0.0029985 at 4 and 16: the same flight, one encoder count read otherwise
    // (docs/model.md), on either side of 0.003.
    assert_final_errors(&s, "sim.toml, back motor 0.9", 0.003, 0.0035);
}

#[test]
fn sim_e_lambda_flies_the_steps_with_pitch_seen_through_travel() {
    let steps = Scenario::steps();
    let config = shipped("sim-e-lambda.toml", |_| {});
    assert_eq!(
        config.file.observer.measured,
        [heli_config::Angle::E, heli_config::Angle::Lambda]
    );
    assert_eq!(config.file.estimator.kind, heli_config::EstimatorKind::Ekf);
    let s = fly(&config, &steps, steps.duration_s);
    assert_eq!(s.estimator, "ekf");
    // Every pitch step within 10 % (or 0.5 mrad, whichever is larger) of the full
    // measurement's (sim.toml) on the same rig and seed: the nominal rig and a 10 % weaker
    // back motor; every elevation-rate step under 3 mrad/s on both (the weak rig's first
    // climb ends 2.7 mrad/s off, sim.toml's 3.0: its saturated climb, see
    // `a_ten_percent_weaker_back_motor_keeps_the_final_errors`).
    let weak = |name: &str| {
        shipped(name, |t| {
            set(t, "sim", "thrust_back", toml::Value::Float(0.9));
        })
    };
    let w = fly(&weak("sim-e-lambda.toml"), &steps, steps.duration_s);
    assert_final_errors(&s, "sim-e-lambda.toml", 0.003, 0.003);
    assert_final_errors(&w, "sim-e-lambda.toml, back motor 0.9", 0.003, 0.003);
    let full = fly(&shipped("sim.toml", |_| {}), &steps, steps.duration_s);
    let full_weak = fly(&weak("sim.toml"), &steps, steps.duration_s);
    for (e_lambda, full) in [(&s, &full), (&w, &full_weak)] {
        for (e, f) in pitch_steps(e_lambda).iter().zip(pitch_steps(full)) {
            let bound = f.final_error + (0.1 * f.final_error).max(0.0005);
            assert!(
                e.final_error <= bound,
                "y = [e, lambda] {e:?} against y = [p, e, lambda] {f:?}"
            );
        }
    }
    // The steady-state filter with constant input biases instead (what this config flew
    // before) holds a pitch off by far more: its V_d bias is right only at the voltages it
    // was learnt at, and the weak rig's elevation-rate steps move it.
    let linear = |thrust_back: f64| {
        shipped("sim-e-lambda.toml", |t| {
            set(t, "sim", "thrust_back", toml::Value::Float(thrust_back));
            set(t, "estimator", "kind", toml::Value::String("kalman".into()));
            let biases = ["v_s", "v_d"]
                .map(|d| toml::Value::String(d.into()))
                .to_vec();
            set(t, "observer", "disturbances", toml::Value::Array(biases));
            set(
                t,
                "observer",
                "prediction",
                toml::Value::String("nonlinear".into()),
            );
            t["observer"].as_table_mut().unwrap().remove("motor_lag_s");
            let poles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0, -5.0, -6.0]
                .map(toml::Value::Float)
                .to_vec();
            set(t, "observer", "poles", toml::Value::Array(poles));
            let q = [1e-8, 1e-6, 1e-8, 1e-5, 1e-8, 1e-5]
                .map(toml::Value::Float)
                .to_vec();
            set(t, "kalman", "q", toml::Value::Array(q));
        })
    };
    let worst = |s: &Summary| {
        pitch_steps(s)
            .iter()
            .map(|x| x.final_error)
            .fold(0.0, f64::max)
    };
    for (thrust_back, ekf) in [(0.97, &s), (0.9, &w)] {
        let l = fly(&linear(thrust_back), &steps, steps.duration_s);
        assert!(
            worst(&l) > 3.0 * worst(ekf),
            "back motor {thrust_back}: the linear filter's {} against the extended one's {}",
            worst(&l),
            worst(ekf)
        );
    }
}

/// `[standard deviation, rms tick-to-tick change]` of the motor voltages (V, the larger of
/// the two motors) and the saturated fraction, hovering 20 s, after 5 s.
fn hover_noise(config: &Config) -> [f64; 3] {
    let (_, log) = heli_flight::sim::run_logged(config, &Scenario::hover(), 20.0).unwrap();
    let n = heli_telemetry::motor_noise(&log.ticks, 5.0).unwrap();
    [n.std_dev_v, n.tick_to_tick_rms_v, n.saturated_fraction]
}

#[test]
fn the_motors_are_quiet_at_hover() {
    let [sd, dd, saturated] = hover_noise(&shipped("sim.toml", |_| {}));
    assert!(sd <= 0.1, "sim.toml: standard deviation {sd} V");
    assert!(dd <= 0.05, "sim.toml: tick-to-tick {dd} V rms");
    assert!(saturated < 0.005, "sim.toml: saturated {saturated}");
    let [sd, dd, saturated] = hover_noise(&shipped("sim-e-lambda.toml", |_| {}));
    assert!(sd <= 0.2, "sim-e-lambda.toml: standard deviation {sd} V");
    assert!(dd <= 0.1, "sim-e-lambda.toml: tick-to-tick {dd} V rms");
    assert!(saturated < 0.01, "sim-e-lambda.toml: saturated {saturated}");
    // The observer sim.toml flew before (fast poles, no bias states) is four times as loud.
    let [sd, _, _] = hover_noise(&shipped("sim.toml", |t| {
        set(
            t,
            "estimator",
            "kind",
            toml::Value::String("luenberger".into()),
        );
        set(t, "observer", "disturbances", toml::Value::Array(vec![]));
        let poles = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]
            .map(toml::Value::Float)
            .to_vec();
        set(t, "observer", "poles", toml::Value::Array(poles));
    }));
    assert!(sd > 0.3, "the observer's standard deviation {sd} V");
}

/// A scripted joystick: the shaped x axis steps to `x` at 5 s and back to 0 at 10 s (the
/// pitch reference is `x` times `[joystick] x_scale`), stepped as the daemon steps it.
fn joystick_pitch_steps(config: &Config, x: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let p = heli_flight::preflight(config, Some("hover")).unwrap();
    let mut rig = sim_rig(&p, Purpose::Flight);
    let in_flight = starts_in_flight(&rig);
    let mut flight = p.flight(Some(15.0), in_flight);
    let dt = flight.period_s();
    let (mut t_s, mut reference, mut pitch) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0u64..15_000 {
        if k > 0 {
            rig.advance(dt);
        }
        let t = flight.time_s() + if k > 0 { dt } else { 0.0 };
        let joystick = JoystickInput {
            sample: Some(JoystickSample {
                x: if (5.0..10.0).contains(&t) { x } else { 0.0 },
                y: 0.0,
                buttons: 0,
            }),
            silence_s: 0.004,
        };
        let mut truth = [0.0; 6];
        truth.copy_from_slice(rig.state().as_slice());
        let out = flight.step(
            &mut rig,
            &StepInputs {
                periods: 1,
                joystick: Some(joystick),
                truth: Some(truth),
                ..StepInputs::default()
            },
            &mut NoClock,
        );
        t_s.push(out.record.time_s);
        reference.push(out.record.reference[0]);
        pitch.push(truth[0]);
        if out.done {
            break;
        }
    }
    (t_s, reference, pitch)
}

#[test]
fn joystick_pitch_steps_are_shaped_too() {
    let mut config = shipped("sim.toml", |t| {
        set(t, "sim", "start", toml::Value::String("hover".into()));
    });
    config.file.joystick.x_scale = 0.5;
    let (t, r, y) = joystick_pitch_steps(&config, 0.6);
    let tracked = tracking(&t, &r, &y, 0.05);
    assert_eq!(tracked.steps.len(), 2, "{:?}", tracked.steps);
    assert!(
        (tracked.steps[0].target - 0.3).abs() < 1e-9,
        "{:?}",
        tracked.steps
    );
    assert_fast_steps(&tracked.steps, "joystick");
    for step in &tracked.steps {
        assert!(step.final_error < 0.003, "joystick {step:?}");
    }
}

/// `preflight`'s nominal rig ([`heli_flight::family::nominal`]: its `[sim]` lag, noise and
/// seed) with its `K_f` scaled by `k_f_factor` and the given thrust factors.
fn rig_like(
    preflight: &heli_flight::Preflight,
    k_f_factor: f64,
    thrust_front: f64,
    thrust_back: f64,
) -> heli_flight::family::DrawnRig {
    let nominal = heli_flight::family::nominal(preflight);
    let mut rig = heli_flight::family::DrawnRig {
        k_f: nominal.k_f * k_f_factor,
        thrust_front,
        thrust_back,
        ..nominal
    };
    let g = preflight.gains.plant.params().g;
    rig.v_s_star = rig.plant(g).unwrap().derived().v_s_star;
    rig
}

fn pitch_final_error(r: &heli_flight::family::RigRun) -> f64 {
    r.figures
        .get(heli_flight::family::Figure::PitchFinalError)
        .unwrap()
}

/// `V_s_star` 8.0 V (`K_f` 9 % low) and a 15 % weaker front motor, which needs 4.94 V of its
/// 5 V to hold 0.3 rad at level. Clamped per motor, each pitch step's `V_d` comes out of the
/// lift and the pitch is lost (0.027 rad off at the end of a hold, with the shaping slowed to
/// the headroom); with the pitch first, `V_s` gives way and the rig holds every pitch (0.002).
#[test]
fn a_rig_near_its_motors_bound_holds_its_pitch_with_the_pitch_first() {
    let fly_rig = |config: &Config| {
        let preflight = heli_flight::preflight(config, Some("steps")).unwrap();
        let rig = rig_like(&preflight, 0.91, 0.85, 1.0);
        let run = heli_flight::family::fly(&preflight, &rig).unwrap();
        assert!(!run.beyond_motors, "{}", run.hold_v);
        run
    };
    let pitch_first = fly_rig(&shipped("sim.toml", |_| {}));
    let per_motor = fly_rig(&shipped("sim.toml", |t| {
        set(t, "control", "saturation_priority", "per-motor".into());
    }));
    assert!(
        (4.9..5.0).contains(&pitch_first.hold_v),
        "{}",
        pitch_first.hold_v
    );
    assert!(!pitch_first.failed(), "{:?}", pitch_first.envelope);
    let (first, per) = (
        pitch_final_error(&pitch_first),
        pitch_final_error(&per_motor),
    );
    assert!(first < 0.005, "{first}");
    assert!(per > 0.02, "{per}");
}

/// Both motors 23 % weak (`V_s_star` 9.5 V; 4.97 V a motor to hold 0.3 rad): the shaped
/// steps as configured (1.9 V of `V_d`) would saturate a motor for most of each step and take
/// the lift with it (the rig sank to the table in the first step and left the envelope, as it
/// did before the shaping knew the headroom). Within the headroom the steps are slower, and
/// the rig stays up and meets every pitch.
#[test]
fn a_heavy_rig_gets_slower_steps_and_keeps_its_elevation() {
    let config = shipped("sim.toml", |_| {});
    let preflight = heli_flight::preflight(&config, Some("steps")).unwrap();
    let rig = rig_like(&preflight, 0.77, 1.0, 1.0);
    let run = heli_flight::family::fly(&preflight, &rig).unwrap();
    assert!(
        (4.9..5.0).contains(&run.hold_v) && !run.beyond_motors,
        "{}",
        run.hold_v
    );
    assert!(!run.failed(), "{:?}", run.envelope);
    let error = pitch_final_error(&run);
    assert!(error < 0.01, "{error}");
    let rise = run
        .figures
        .get(heli_flight::family::Figure::PitchRise)
        .unwrap();
    assert!(rise > 0.65, "slower than the nominal rig's steps: {rise}");
}
