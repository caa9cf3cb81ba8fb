//! Logs for the tests: flown by the simulator in memory, or made by hand like a run's.

#![allow(dead_code)]

use heli_config::Config;
use heli_flight::sim::{SimOptions, Summary};
use heli_scenario::Scenario;
use heli_telemetry::{COLUMNS, EventRecord, Log, LogHeader, LogWriter, TickRecord, VERSION, flags};

/// The project's default configuration.
pub fn sim_config() -> Config {
    Config::parse(
        include_str!("../../../../configs/sim.toml"),
        "configs/sim.toml",
    )
    .expect("configs/sim.toml is valid")
}

/// Flies `scenario` for `duration_s` and returns the summary and the log's bytes.
pub fn fly_bytes(config: &Config, scenario: &Scenario, duration_s: f64) -> (Summary, Vec<u8>) {
    let preflight = heli_flight::preflight_with(config, scenario.clone()).expect("flyable");
    let info = preflight.run_info(
        "sim",
        None,
        heli_flight::rig::sim_starts_in_flight(&preflight),
    );
    let mut log = LogWriter::new(Vec::new(), &info, config).expect("header");
    let summary = heli_flight::sim::simulate(
        &preflight,
        SimOptions {
            duration_s,
            land_at_end: false,
            log: Some(&mut log),
            progress: None,
        },
    )
    .expect("flies");
    (summary, log.finish().expect("flushes"))
}

/// Reads a log from bytes as `read_log` reads a file.
pub fn read_bytes(bytes: &[u8]) -> Log {
    heli_telemetry::read_log_from(bytes).expect("a log")
}

/// Flies and reads back.
pub fn fly(scenario: &Scenario, duration_s: f64) -> (Summary, Log) {
    let (summary, bytes) = fly_bytes(&sim_config(), scenario, duration_s);
    (summary, read_bytes(&bytes))
}

pub fn event(tick: u64, time_s: f64, kind: &str, detail: &str, value: f64) -> EventRecord {
    EventRecord {
        tick,
        time_s,
        kind: kind.into(),
        detail: detail.into(),
        value,
    }
}

/// What [`run_like_log`] put in.
pub const DROPPED: [u64; 3] = [100, 101, 102];
pub const SKIPPED: [u64; 2] = [500, 501];
pub const MISSED: [usize; 5] = [10, 20, 30, 40, 999];

/// A log as the real-time daemon would write it, made by hand: 1000 records at 1 kHz with
/// tick numbers 0..1005 less 3 dropped records (a dropout event says so) and 2 skipped
/// periods; 5 records flagged DEADLINE_MISSED; wake latencies 1..=1000 us in scrambled
/// order; stage times read 20 us, estimate 30 us, control 1..=1000 ns, write 0; no truth;
/// transitions, a fault, a phase and the end.
pub fn run_like_log() -> Log {
    // As the daemon numbers them: a tick number per tick run, the loop time per period. A
    // skipped period leaves a jump in time only; a dropped record, a gap in both.
    let periods: Vec<(u64, u64)> = (0..1005u64)
        .filter(|p| !SKIPPED.contains(p))
        .enumerate()
        .map(|(tick, period)| (tick as u64, period))
        .filter(|(tick, _)| !DROPPED.contains(tick))
        .collect();
    assert_eq!(periods.len(), 1000);
    let ticks = periods
        .iter()
        .enumerate()
        .map(|(i, &(n, period))| {
            let t = period as f64 * 1e-3;
            let k = i as u32;
            // 7919 is prime to 1000: a permutation of 0..1000.
            let wake_us = (k * 7919) % 1000 + 1;
            let p = 0.2 * (t * 3.0).sin();
            TickRecord {
                tick: n,
                time_s: t,
                counts: [k as i32, -(k as i32), 7],
                measured: [p, -0.1 + 0.01 * t, 0.5 * t],
                estimate: [
                    p + 0.001,
                    0.6 * (t * 3.0).cos(),
                    -0.1 + 0.01 * t,
                    0.01,
                    0.5 * t,
                    0.5,
                ],
                reference: [if t > 0.3 { 0.2 } else { 0.0 }, 0.0, f64::NAN, 0.5],
                v_f: 2.0 + p,
                v_b: 2.0 - p,
                flags: if MISSED.contains(&i) {
                    flags::DEADLINE_MISSED
                } else {
                    0
                } | if i % 4 == 0 { flags::SATURATED } else { 0 },
                state: 2,
                timing_ns: [wake_us * 1000, 20_000, 30_000, k + 1, 0],
                ..TickRecord::default()
            }
        })
        .collect();
    Log {
        header: LogHeader {
            version: VERSION,
            program: "heli 0.1.0".into(),
            source: "run".into(),
            loop_rate_hz: 1000.0,
            realtime: Some("realtime: ok".into()),
            estimator: Some("luenberger".into()),
            columns: COLUMNS.iter().map(|c| (*c).to_owned()).collect(),
            config: ciborium::Value::Null,
            flight: None,
        },
        ticks,
        events: vec![
            event(0, 0.0, "transition", "arming", 1.0),
            event(50, 0.05, "transition", "flying", 2.0),
            event(103, 0.103, "dropout", "", 3.0),
            event(300, 0.3, "phase", "pitch step", 0.0),
            event(700, 0.7, "fault", "pitch encoder frozen, 3 ticks", 0.0),
            event(701, 0.701, "transition", "landing", 3.0),
            event(1005, 1.005, "end", "operator stop", 0.0),
        ],
        truncated: false,
        damage: Vec::new(),
    }
}
