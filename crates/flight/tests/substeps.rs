//! The simulated rig's default of one RK4 sub-step per control period flies the `steps` and
//! `report` scenarios as 16 sub-steps do: every step's rise time, overshoot and final error
//! within 1 % (or 1e-4 absolute, whichever is larger), on configs/sim.toml and
//! configs/report.toml, on the configs' seed (`scripts/substeps-table.py` prints the whole
//! table, docs/model.md has it, and what other seeds give).

use heli_config::Config;
use heli_flight::sim::SimOptions;
use heli_scenario::Scenario;
use heli_sim::StepMetrics;

fn config(text: &str, name: &str, substeps: u32) -> Config {
    let line = "substeps = 1 ";
    assert!(text.contains(line), "{name} sets substeps = 1");
    let text = text.replace(line, &format!("substeps = {substeps} "));
    Config::parse(&text, name).expect("valid")
}

/// Every step's figures, named.
fn figures(text: &str, name: &str, scenario: &Scenario, substeps: u32) -> Vec<(String, f64)> {
    let summary = heli_flight::sim::run(
        &config(text, name, substeps),
        scenario,
        SimOptions::<std::io::Sink>::for_duration(scenario.duration_s),
    )
    .expect("flies");
    let t = &summary.metrics.tracking;
    let mut out = Vec::new();
    let mut add = |axis: &str, steps: &[StepMetrics]| {
        for (k, s) in steps.iter().enumerate() {
            out.push((format!("{axis} {k} rise"), s.rise_s.unwrap_or(f64::NAN)));
            out.push((format!("{axis} {k} overshoot"), s.overshoot));
            out.push((format!("{axis} {k} final error"), s.final_error));
        }
    };
    add("pitch", &t.pitch.steps);
    add("elevation rate", &t.elevation_rate.steps);
    // `steps` has 3 pitch and 4 elevation-rate steps, `report` 3 and 2.
    assert!(out.len() >= 15, "{name}: {} figures", out.len());
    out
}

/// The largest deviation of `got` from `reference`, in units of the tolerance.
fn worst(reference: &[(String, f64)], got: &[(String, f64)]) -> (f64, String) {
    assert_eq!(reference.len(), got.len());
    let mut worst = (0.0, String::new());
    for ((name, r), (_, g)) in reference.iter().zip(got) {
        let dev = match (r.is_nan(), g.is_nan()) {
            (true, true) => 0.0,
            // A rise reached on one side only is a failure.
            (true, false) | (false, true) => f64::INFINITY,
            (false, false) => (g - r).abs() / (0.01 * r.abs()).max(1e-4),
        };
        if dev > worst.0 {
            worst = (dev, format!("{name}: {g} against {r}"));
        }
    }
    worst
}

#[test]
fn one_substep_flies_the_steps_and_the_report_as_sixteen_do() {
    for (text, name) in [
        (include_str!("../../../configs/sim.toml"), "sim.toml"),
        (include_str!("../../../configs/report.toml"), "report.toml"),
    ] {
        for scenario in [Scenario::steps(), Scenario::report()] {
            let reference = figures(text, name, &scenario, 16);
            let (dev, what) = worst(&reference, &figures(text, name, &scenario, 1));
            assert!(
                dev <= 1.0,
                "{name}, {}, 1 sub-step: {dev:.2} of the tolerance ({what}). A change to the \
                 flight's arithmetic flies another sample of the loop's spread, which is wider \
                 than this tolerance: docs/model.md (\"The tolerance and the loop's spread\") tells \
                 it from the integration's error",
                scenario.name
            );
        }
    }
}
