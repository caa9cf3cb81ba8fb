//! `cargo bench -p heli-sim`: how much faster than real time the lockstep simulation runs.
//!
//! The case the closed-loop issue names: 60 s of `lqr-i` with the `[e, lambda]` observer at
//! 1 kHz, from the table through the `report` scenario, every tick logged to a CBOR file.
//! Seven runs; the median and the best are printed (the flight on one core, the log's
//! encoding and writing on a second thread).

use std::time::Instant;

use heli_config::Config;
use heli_flight::sim::SimOptions;
use heli_scenario::Scenario;
use heli_telemetry::{LogWriter, RunInfo};

fn config() -> Config {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/sim.toml");
    let text = std::fs::read_to_string(path).expect("configs/sim.toml");
    let mut table: toml::Table = toml::from_str(&text).expect("TOML");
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

fn main() {
    let config = config();
    let scenario = Scenario::report();
    let duration_s = 60.0;
    let log_path = std::env::temp_dir().join(format!("heli-bench-{}.cbor", std::process::id()));
    let info = RunInfo {
        source: "sim",
        program: "heli bench".into(),
        loop_rate_hz: config.file.control_loop.rate_hz,
        estimator: None,
        realtime: None,
        flight: None,
    };
    let mut speeds = Vec::new();
    let mut bytes = 0;
    for _ in 0..7 {
        // The last run's log removed first, untimed: replacing it is the file system freeing
        // 16 MB, not the run's work.
        let _ = std::fs::remove_file(&log_path);
        let started = Instant::now();
        // Batched as `heli sim` writes it.
        let mut log = LogWriter::create(&log_path, &info, &config)
            .expect("log file")
            .batched(heli_sim::LOG_FILE_BATCH);
        let summary = heli_flight::sim::run(
            &config,
            &scenario,
            SimOptions {
                duration_s,
                land_at_end: false,
                log: Some(&mut log),
                progress: None,
            },
        )
        .expect("flies");
        log.finish().expect("log written");
        let wall_s = started.elapsed().as_secs_f64();
        assert!(!summary.metrics.diverged);
        bytes = std::fs::metadata(&log_path).map(|m| m.len()).unwrap_or(0);
        // Wall time of the whole run: design, loop, log written and closed.
        speeds.push(duration_s / wall_s);
    }
    let _ = std::fs::remove_file(&log_path);
    speeds.sort_by(|a, b| a.total_cmp(b));
    println!(
        "closed_loop/lqr-i [e, lambda] 60 s logged: median {:.0}x real time, best {:.0}x, worst {:.0}x ({} runs, log {:.1} MB)",
        speeds[speeds.len() / 2],
        speeds[speeds.len() - 1],
        speeds[0],
        speeds.len(),
        bytes as f64 / 1e6
    );
}
