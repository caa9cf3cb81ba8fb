//! `heli replay`: a daemon's flight fed back through the engine reproduces every logged field;
//! one changed count is named by its tick; a what-if through another estimator runs a
//! minute's log and plots both; older logs are refused with the reason.

mod common;

use std::path::Path;

use common::{heli, root, scratch, write_config};
use heli_telemetry::{Entry, Event, EventKind, Log, LogWriter, RunInfo};
use serde_json::Value;

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn json(out: &std::process::Output) -> Value {
    serde_json::from_str(&stdout(out))
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", stdout(out), stderr(out)))
}

fn replay(args: &[&str]) -> (Option<i32>, Value, String) {
    let mut all = vec!["replay"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = heli(&all);
    (out.status.code(), json(&out), stderr(&out))
}

/// Writes `log` back as a file, events before the tick they happened at (as the writers do).
fn write_log(log: &Log, path: &Path) {
    let h = &log.header;
    let info = RunInfo {
        source: "sim",
        program: h.program.clone(),
        loop_rate_hz: h.loop_rate_hz,
        estimator: h.estimator.clone(),
        realtime: h.realtime.clone(),
        flight: h.flight.clone(),
    };
    let mut w = LogWriter::create(path, &info, &h.config).unwrap();
    let event = |e: &heli_telemetry::EventRecord| Event {
        tick: e.tick,
        time_s: e.time_s,
        kind: match e.kind.as_str() {
            "fault" => EventKind::Fault,
            "end" => EventKind::End,
            "phase" => EventKind::Phase,
            "dropout" => EventKind::Dropout,
            _ => EventKind::Transition,
        },
        detail: Box::leak(e.detail.clone().into_boxed_str()),
        value: e.value,
    };
    let mut events = log.events.iter().peekable();
    for t in &log.ticks {
        while let Some(e) = events.next_if(|e| e.tick <= t.tick && e.kind != "end") {
            w.write(&Entry::Event(event(e))).unwrap();
        }
        w.write(&Entry::Tick(*t)).unwrap();
    }
    for e in events {
        w.write(&Entry::Event(event(e))).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_twenty_second_daemon_flight_replays_bit_for_bit() {
    let dir = scratch("replay-run");
    let log = dir.join("run.cbor");
    let out = heli(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--duration",
        "20",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let run = json(&out);
    let again = dir.join("again.cbor");
    let (code, s, err) = replay(&[log.to_str().unwrap(), "--log", again.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}\n{s}");
    assert_eq!(s["mode"], "check");
    assert_eq!(s["identical"], true, "{s}");
    assert_eq!(s["ticks_replayed"], run["ticks"], "{s}\n{run}");
    assert_eq!(s["ticks_logged"], run["ticks"]);
    // Every compared field of every tick: estimates, references, integrators, commands,
    // flags, states, the inputs themselves.
    let ticks = s["ticks_replayed"].as_u64().unwrap();
    assert!(s["compared_fields"].as_u64().unwrap() >= 40 * ticks, "{s}");
    // Whatever the scheduler did to the loop (late wake-ups, skipped periods) is in the
    // inputs: the missed periods replay as they happened.
    eprintln!(
        "{ticks} ticks replayed bit for bit; the run missed {} periods",
        run["missed_periods"]
    );
    // The transitions are the run's.
    let states: Vec<&str> = s["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["detail"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["armed", "flying", "landing", "disarmed"], "{s}");
    // The replay's own log replays too.
    let (code, s, err) = replay(&[again.to_str().unwrap()]);
    assert_eq!(
        (code, &s["identical"]),
        (Some(0), &Value::Bool(true)),
        "{err}\n{s}"
    );
}

#[test]
fn one_changed_count_makes_replay_exit_1_naming_its_tick() {
    let dir = scratch("replay-flip");
    let log = dir.join("sim.cbor");
    let out = heli(&[
        "sim",
        "--duration",
        "8",
        "--land",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let mut read = heli_telemetry::read_log(&log).unwrap();
    let (code, s, _) = replay(&[log.to_str().unwrap()]);
    assert_eq!((code, &s["identical"]), (Some(0), &Value::Bool(true)));
    // Written back unchanged, it still replays (the rewriting is faithful).
    let same = dir.join("same.cbor");
    write_log(&read, &same);
    let (code, _, err) = replay(&[same.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    read.ticks[5321].counts[1] += 1;
    let flipped = dir.join("flipped.cbor");
    write_log(&read, &flipped);
    let (code, s, err) = replay(&[flipped.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}\n{s}");
    assert_eq!(s["identical"], false);
    assert_eq!(s["first_mismatch"]["tick"], 5321, "{s}");
    assert_eq!(s["first_mismatch"]["field"], "p", "{s}");
    assert!(err.contains("tick 5321"), "{err}");
}

#[test]
fn a_what_if_through_another_estimator_replays_a_minute_and_plots_both() {
    let dir = scratch("replay-what-if");
    let log = dir.join("sim.cbor");
    let out = heli(&[
        "sim",
        "--scenario",
        "steps",
        "--duration",
        "60",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let sim = std::fs::read_to_string(root().join("configs/sim.toml")).unwrap();
    // The other estimator: the Luenberger observer without bias states.
    let observer = sim
        .replace("kind = \"kalman\"", "kind = \"luenberger\"")
        .replace("disturbances = [\"v_s\", \"v_d\"]", "disturbances = []")
        .replace(
            "poles = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0, -0.5, -1.0]",
            "poles = [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]",
        );
    assert_ne!(observer, sim);
    let observer_config = write_config(&dir, "observer.toml", &observer);
    let png = dir.join("what-if.png");
    let (code, s, err) = replay(&[
        log.to_str().unwrap(),
        "--config",
        observer_config.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{err}\n{s}");
    assert_eq!(s["mode"], "what-if");
    assert_eq!(s["open_loop"], true);
    assert_eq!(s["logged_estimator"], "kalman");
    assert_eq!(s["estimator"], "luenberger");
    assert_eq!(s["ticks_replayed"], 60_000, "{s}");
    let diff = |signal: &str| {
        s["differences"]
            .as_array()
            .unwrap()
            .iter()
            .find(|d| d["signal"] == signal)
            .unwrap_or_else(|| panic!("{signal}: {s}"))["rms"]
            .as_f64()
            .unwrap()
    };
    assert!(diff("est_e_dot") > 1e-4, "{s}");
    assert!(diff("v_f") > 1e-3, "{s}");
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    assert!(bytes.len() > 20_000, "{} bytes", bytes.len());
    // The text says what a what-if is.
    let text = heli(&[
        "replay",
        log.to_str().unwrap(),
        "--config",
        observer_config.to_str().unwrap(),
    ]);
    assert!(stdout(&text).contains("open loop"), "{}", stdout(&text));
    eprintln!(
        "what-if of 60 s: {} s wall in this (test) build",
        s["wall_s"]
    );
}

#[test]
fn older_and_unreadable_logs_are_refused_with_the_reason() {
    let v1 = root().join("crates/telemetry/tests/fixtures/v1-300.cbor");
    let out = heli(&["replay", v1.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("format-version-1")
            && stderr(&out).contains("does not record the inputs"),
        "{}",
        stderr(&out)
    );
    // It still reads for the other tools.
    assert_eq!(
        heli(&["log", "summary", v1.to_str().unwrap()])
            .status
            .code(),
        Some(0)
    );
    let dir = scratch("replay-refused");
    let junk = dir.join("junk.cbor");
    std::fs::write(&junk, b"not a log at all").unwrap();
    let out = heli(&["replay", junk.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let out = heli(&["replay", dir.join("missing.cbor").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
}
