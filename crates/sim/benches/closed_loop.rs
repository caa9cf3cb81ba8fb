//! `cargo bench -p heli-sim`: how much faster than real time the lockstep simulation runs, the
//! whole run in process (design, loop, log written and closed), every tick logged to a CBOR
//! file as `heli sim --log` writes it (the flight on one core, the log's encoding and writing
//! on a second thread). Two cases, a run of each in turn, seven rounds; each case's median,
//! best and worst printed:
//! - `configs/sim.toml` as shipped, 60 s of the `steps` scenario: the flight issue 15's
//!   targets name (its 2000x whole-run target is for this flight);
//! - the closed-loop issue's case: 60 s of `lqr-i` with the six-state `[e, lambda]` observer
//!   at 1 kHz, from the table through the `report` scenario.
use std::time::Instant;

use heli_config::Config;
use heli_flight::sim::SimOptions;
use heli_scenario::Scenario;
use heli_telemetry::{LogWriter, RunInfo};

/// The closed-loop issue's case: the program's default configuration with the six-state
/// `[e, lambda]` observer.
fn e_lambda() -> Config {
    let mut table: toml::Table = toml::from_str(heli_flight::DEFAULT_CONFIG).expect("TOML");
    let observer = table
        .get_mut("observer")
        .and_then(toml::Value::as_table_mut)
        .expect("[observer]");
    observer.insert(
        "measured".into(),
        toml::Value::try_from(["e", "lambda"]).expect("array"),
    );
    observer.insert(
        "poles".into(),
        toml::Value::try_from([-8.0, -9.0, -10.0, -11.0, -30.0, -35.0]).expect("array"),
    );
    // The six-state observer of the closed-loop issue, without sim.toml's bias states and
    // its Kalman filter.
    observer.insert("disturbances".into(), toml::Value::Array(Vec::new()));
    table
        .get_mut("estimator")
        .and_then(toml::Value::as_table_mut)
        .expect("[estimator]")
        .insert("kind".into(), "luenberger".into());
    Config::parse(
        &toml::to_string(&table).expect("TOML"),
        "sim.toml with y = [e, lambda]",
    )
    .expect("valid")
}

/// One case of the benchmark and its speeds so far.
struct Case {
    name: &'static str,
    config: Config,
    scenario: Scenario,
    speeds: Vec<f64>,
    log_bytes: u64,
}

/// Flies `case` once for `duration_s` with every tick logged to `log_path`, and adds the
/// whole run's real-time factor to its speeds.
fn fly(case: &mut Case, duration_s: f64, log_path: &std::path::Path) {
    let info = RunInfo {
        source: "sim",
        program: "heli bench".into(),
        loop_rate_hz: case.config.file.control_loop.rate_hz,
        estimator: None,
        realtime: None,
        flight: None,
    };
    // The last run's log removed first, untimed: replacing it is the file system freeing
    // 16 MB, not the run's work.
    let _ = std::fs::remove_file(log_path);
    let started = Instant::now();
    // Batched as `heli sim` writes it.
    let mut log = LogWriter::create(log_path, &info, &case.config)
        .expect("log file")
        .batched(heli_sim::LOG_FILE_BATCH);
    let summary = heli_flight::sim::run(
        &case.config,
        &case.scenario,
        SimOptions {
            duration_s,
            land_at_end: false,
            log: Some(&mut log),
            progress: None,
        },
    )
    .expect("flies");
    log.finish().expect("log written");
    // Wall time of the whole run: design, loop, log written and closed.
    let wall_s = started.elapsed().as_secs_f64();
    assert!(!summary.metrics.diverged, "{}", case.name);
    case.log_bytes = std::fs::metadata(log_path).map(|m| m.len()).unwrap_or(0);
    case.speeds.push(duration_s / wall_s);
}

fn main() {
    let duration_s = 60.0;
    let log_path = std::env::temp_dir().join(format!("heli-bench-{}.cbor", std::process::id()));
    let mut cases = [
        Case {
            name: "sim.toml steps",
            // `heli sim`'s own default: configs/sim.toml, built in.
            config: heli_flight::load_config(None).expect("the default configuration"),
            scenario: Scenario::steps(),
            speeds: Vec::new(),
            log_bytes: 0,
        },
        Case {
            name: "lqr-i [e, lambda] report",
            config: e_lambda(),
            scenario: Scenario::report(),
            speeds: Vec::new(),
            log_bytes: 0,
        },
    ];
    // Interleaved: a slow minute of the machine slows both cases, not one.
    for _ in 0..7 {
        for case in &mut cases {
            fly(case, duration_s, &log_path);
        }
    }
    let _ = std::fs::remove_file(&log_path);
    for case in &mut cases {
        let speeds = &mut case.speeds;
        speeds.sort_by(|a, b| a.total_cmp(b));
        println!(
            "closed_loop/{} 60 s logged: median {:.0}x real time, best {:.0}x, worst {:.0}x ({} runs, log {:.1} MB)",
            case.name,
            speeds[speeds.len() / 2],
            speeds[speeds.len() - 1],
            speeds[0],
            speeds.len(),
            case.log_bytes as f64 / 1e6
        );
    }
}
