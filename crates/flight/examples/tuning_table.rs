//! The estimator table of docs/tuning.md: each estimator of configs/sim.toml with and without
//! bias states, with and without reference shaping, flown on the nonlinear simulated rig.
//! Per row: the `steps` scenario's worst pitch rise, overshoot and final error, the worst
//! elevation-rate final error and the saturated fraction; then the motors' noise hovering 20 s
//! (after 5 s: standard deviation, rms tick-to-tick change, saturated fraction).
//!
//!   cargo run --release -p heli-flight --example tuning_table [-- --back-motor 0.9]

use heli_config::Config;
use heli_flight::sim::{SimOptions, Summary};
use heli_scenario::Scenario;

type Edit = (&'static str, &'static str, &'static str);

const SIX_POLES: &str = "[-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]";
const EIGHT_POLES_E_LAMBDA: &str = "[-8.0, -9.0, -10.0, -11.0, -30.0, -35.0, -5.0, -6.0]";
/// An edit's value that removes the key instead.
const REMOVE: &str = "";

fn config(file: &str, edits: &[Edit], shaped: bool, back_motor: Option<f64>) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(file);
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(&path).expect("a shipped config")).unwrap();
    for (section, key, value) in edits {
        let section = table
            .entry((*section).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .unwrap();
        if *value == REMOVE {
            section.remove(*key);
            continue;
        }
        let v: toml::Table = toml::from_str(&format!("x = {value}")).unwrap();
        section.insert((*key).to_owned(), v["x"].clone());
    }
    if !shaped {
        table.remove("shaping");
    }
    if let Some(f) = back_motor {
        table["sim"]
            .as_table_mut()
            .unwrap()
            .insert("thrust_back".into(), toml::Value::Float(f));
    }
    Config::parse(&toml::to_string(&table).unwrap(), file).unwrap_or_else(|e| panic!("{e}"))
}

fn steps(config: &Config) -> Summary {
    let scenario = Scenario::steps();
    heli_flight::sim::run(
        config,
        &scenario,
        SimOptions::<std::io::Sink>::for_duration(scenario.duration_s),
    )
    .unwrap()
}

/// `[standard deviation (V), tick-to-tick rms (V), saturated fraction]` hovering 20 s, after
/// 5 s, the larger of the two motors.
fn hover_noise(config: &Config) -> [f64; 3] {
    let (_, log) = heli_flight::sim::run_logged(config, &Scenario::hover(), 20.0).unwrap();
    let n = heli_telemetry::motor_noise(&log.ticks, 5.0).unwrap();
    [n.std_dev_v, n.tick_to_tick_rms_v, n.saturated_fraction]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let back_motor = args
        .iter()
        .position(|a| a == "--back-motor")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse::<f64>().expect("--back-motor F"));
    let no_bias: &[Edit] = &[
        ("observer", "disturbances", "[]"),
        ("observer", "poles", SIX_POLES),
    ];
    let rows: Vec<(&str, &str, Vec<Edit>)> = vec![
        (
            "kalman, y = [p, e, lambda], bias states v_s, v_d (sim.toml)",
            "sim.toml",
            vec![],
        ),
        ("kalman, y = [p, e, lambda]", "sim.toml", no_bias.to_vec()),
        (
            "ekf, y = [p, e, lambda], thrust factors",
            "sim.toml",
            [
                no_bias,
                &[
                    ("estimator", "kind", "\"ekf\""),
                    ("observer", "motor_lag_s", "0.03"),
                    ("kalman", "q", "[1e-8, 1e-6, 1e-8, 1e-6, 1e-8, 1e-7]"),
                ],
            ]
            .concat(),
        ),
        (
            "observer, y = [p, e, lambda], bias states v_s, v_d",
            "sim.toml",
            vec![("estimator", "kind", "\"luenberger\"")],
        ),
        (
            "observer, y = [p, e, lambda]",
            "sim.toml",
            [no_bias, &[("estimator", "kind", "\"luenberger\"")]].concat(),
        ),
        (
            "filtered derivative",
            "sim.toml",
            [no_bias, &[("estimator", "kind", "\"derivative\"")]].concat(),
        ),
        (
            "ekf, y = [e, lambda], thrust factors (sim-e-lambda.toml)",
            "sim-e-lambda.toml",
            vec![],
        ),
        (
            "kalman, y = [e, lambda], bias states v_s, v_d (sim-e-lambda.toml before)",
            "sim-e-lambda.toml",
            vec![
                ("estimator", "kind", "\"kalman\""),
                ("observer", "disturbances", "[\"v_s\", \"v_d\"]"),
                ("observer", "poles", EIGHT_POLES_E_LAMBDA),
                ("kalman", "q", "[1e-8, 1e-6, 1e-8, 1e-5, 1e-8, 1e-5]"),
                ("observer", "motor_lag_s", REMOVE),
            ],
        ),
        (
            "kalman, y = [e, lambda]",
            "sim-e-lambda.toml",
            vec![("estimator", "kind", "\"kalman\"")],
        ),
        (
            "observer, y = [e, lambda] (sim.toml's documented poles)",
            "sim-e-lambda.toml",
            vec![("estimator", "kind", "\"luenberger\"")],
        ),
    ];
    println!(
        "| estimator | shaping | pitch rise (worst 0.3 rad step) | pitch overshoot | pitch final error, rad | rate final error, rad/s | saturated (steps) | hover V sd | hover V tick-to-tick | saturated (hover) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (name, file, edits) in &rows {
        for shaped in [true, false] {
            let c = config(file, edits, shaped, back_motor);
            let s = steps(&c);
            let pitch = &s.metrics.tracking.pitch.steps;
            let rate = &s.metrics.tracking.elevation_rate.steps;
            let rise = pitch
                .iter()
                .filter(|p| ((p.target - p.from).abs() - 0.3).abs() < 1e-9)
                .map(|p| p.rise_s.unwrap_or(f64::NAN))
                .fold(0.0, f64::max);
            let worst = |v: &[heli_telemetry::StepMetrics],
                         f: fn(&heli_telemetry::StepMetrics) -> f64| {
                v.iter().map(f).fold(0.0, f64::max)
            };
            let diverged = if s.metrics.diverged || !s.outcome.transitions.is_empty() {
                format!(" ({})", s.outcome.exit_reason())
            } else {
                String::new()
            };
            let [sd, dd, sat] = hover_noise(&c);
            println!(
                "| {name}{diverged} | {} | {rise:.3} s | {:.1} % | {:.4} | {:.4} | {:.2} % | {sd:.3} | {dd:.3} | {:.2} % |",
                if shaped { "on" } else { "off" },
                100.0 * worst(pitch, |p| p.overshoot),
                worst(pitch, |p| p.final_error),
                worst(rate, |p| p.final_error),
                100.0 * s.metrics.saturated_fraction,
                100.0 * sat,
            );
        }
    }
}
