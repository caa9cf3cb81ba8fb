//! `heli run`, the daemon, flying the simulated rig in real time: what a lab engineer running
//! it as a service relies on. These tests take real seconds (the loop runs at 1 kHz on the
//! wall clock).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{heli, root, scratch, sim_toml_with, stderr, stdout, transitions, write_config};
use serde_json::Value;

/// Real-time runs one at a time: several 1 kHz loops competing for two CPUs would measure
/// each other, not the daemon.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn json(out: &std::process::Output) -> Value {
    serde_json::from_str(&stdout(out))
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", stdout(out), stderr(out)))
}

#[test]
fn ten_seconds_of_the_default_config_in_real_time() {
    let _rt = exclusive();
    let dir = scratch("run10");
    let log = dir.join("run.cbor");
    let started = Instant::now();
    let out = heli(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--duration",
        "10",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    let wall = started.elapsed();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // Its log lines are text where stderr is not a terminal (the journal under systemd, a
    // file): no colour's escape sequence, which journald would keep as bytes.
    assert!(
        stderr(&out).contains("state=\"flying\""),
        "{}",
        stderr(&out)
    );
    assert!(!out.stderr.contains(&0x1b), "{}", stderr(&out));
    let s = json(&out);
    let ticks = s["ticks"].as_u64().unwrap();
    let missed = s["missed_periods"].as_u64().unwrap();
    // 10 000 periods, on schedule: ticks plus the periods a late wake-up skipped (counted,
    // never run late) are within 1 % of 10 000.
    assert!(
        (9900..=10_100).contains(&(ticks + missed)),
        "{ticks} ticks + {missed} missed"
    );
    // The ticks themselves are within 1 % of 10 000, less only what the scheduler explains:
    // each missed period is a wake-up more than a period late, measured and flagged.
    let read_for_misses = heli_telemetry::read_log(&log).unwrap();
    let flagged = read_for_misses
        .ticks
        .iter()
        .filter(|t| t.flags & heli_telemetry::flags::DEADLINE_MISSED != 0)
        .count() as u64;
    let late: u64 = read_for_misses
        .ticks
        .iter()
        .map(|t| u64::from(t.timing_ns[0]) / 1_000_000)
        .sum();
    assert_eq!(
        late, missed,
        "every missed period is a measured late wake-up"
    );
    assert!(flagged <= missed);
    // `heli log summary` counts the same missed periods from the log alone.
    let summary = heli(&["log", "summary", log.to_str().unwrap(), "--json"]);
    let from_log: Value = serde_json::from_str(&stdout(&summary)).unwrap();
    assert_eq!(from_log["missed_periods"], missed, "{from_log}");
    assert!(ticks >= 9900 - missed, "{ticks} ticks, {missed} missed");
    if missed > 100 {
        eprintln!(
            "note: this machine's scheduler woke the loop late {flagged} times ({missed} periods skipped)"
        );
    }
    assert_eq!(s["dropped_records"], 0);
    assert!(
        wall >= Duration::from_secs(10) && wall < Duration::from_secs(14),
        "real time: {wall:?}"
    );
    assert_eq!(s["exit_code"], 0);
    assert_eq!(s["supervisor_state"], "disarmed");
    let t = transitions(&s);
    let states: Vec<&str> = t.iter().map(|(to, _)| to.as_str()).collect();
    assert_eq!(states, ["armed", "flying", "landing", "disarmed"], "{t:?}");
    assert_eq!(t[2].1, "duration reached");
    // Lifted off the table and levelled out (the report scenario's first phase), then landed.
    assert!(
        s["level_at_s"].as_f64().unwrap() < 5.0,
        "{}",
        s["level_at_s"]
    );
    let e_end = s["supervisor_state"]
        .as_str()
        .map(|_| ())
        .and(s.get("max_abs_elevation"));
    assert!(e_end.is_some());
    for key in [
        "latency_us",
        "compute_us",
        "missed_periods",
        "transitions",
        "exit_reason",
        "tracking",
        "speed",
        "realtime",
    ] {
        assert!(s.get(key).is_some(), "no {key}");
    }
    for stage in ["read", "estimate", "control", "write"] {
        assert!(s["compute_us"][stage]["p50"].is_number(), "{stage}");
    }
    // The log is complete: every tick, the end marker, flushed and closed.
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated);
    assert_eq!(read.ticks.len() as u64, ticks);
    assert!(
        read.events
            .iter()
            .any(|e| e.kind == "end" && e.detail == "duration reached")
    );
    assert!(
        read.header
            .realtime
            .as_deref()
            .is_some_and(|r| r.starts_with("realtime: ")),
        "{:?}",
        read.header.realtime
    );
    let last = read.ticks.last().unwrap();
    assert_eq!((last.v_f, last.v_b), (0.0, 0.0), "motors at 0 at the end");
}

#[test]
fn the_daemon_tracks_the_steps_as_the_simulator_does() {
    let _rt = exclusive();
    // Pitch steps at 5, 10 and 15 s; the time limit's landing starts about 13 s in, so the
    // 10 s step is cut short by it (its window ends there).
    let out = heli(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--scenario",
        "steps",
        "--duration",
        "20",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let s = json(&out);
    let steps = s["tracking"]["pitch"]["steps"].as_array().unwrap();
    let first = steps
        .iter()
        .find(|st| (st["t0"].as_f64().unwrap() - 5.0).abs() < 0.01)
        .expect("the 5 s step");
    let second = steps
        .iter()
        .find(|st| (st["t0"].as_f64().unwrap() - 10.0).abs() < 0.01)
        .expect("the 10 s step");
    // The closed-loop thresholds; real-time scheduling adds at most a missed period here and
    // there, which moves nothing at this scale (the loop's own 1 ms is the resolution).
    for st in [first, second] {
        assert!(st["rise_s"].as_f64().unwrap() < 1.5, "{st}");
        assert!(st["overshoot"].as_f64().unwrap() < 0.15, "{st}");
        assert!(st["final_error"].as_f64().unwrap() < 0.02, "{st}");
    }
    // A shared virtual machine wakes the loop a period late hundreds of times in 20 s when a
    // neighbour is busy; the tracking above is what this test is about, and holds anyway.
    // Past a tenth of the periods the run is not a real-time run any more.
    assert!(
        s["missed_periods"].as_u64().unwrap() < 2000,
        "{}",
        s["missed_periods"]
    );
}

#[test]
fn sigterm_in_flight_lands_then_exits_0_with_a_complete_log() {
    let _rt = exclusive();
    let dir = scratch("sigterm");
    let log = dir.join("flight.cbor");
    let child = Command::new(env!("CARGO_BIN_EXE_heli"))
        .args([
            "run",
            "--config",
            "configs/sim.toml",
            "--scenario",
            "hover",
            "--json",
            "--log",
            log.to_str().unwrap(),
        ])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Up and level by about 3 s.
    std::thread::sleep(Duration::from_secs(4));
    let pid = nix::unistd::Pid::from_raw(i32::try_from(child.id()).unwrap());
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let signalled = Instant::now();
    let out = child.wait_with_output().unwrap();
    let landing_took = signalled.elapsed();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // It landed rather than dropping: descending 0.5 rad at 0.15 rad/s takes over 3 s.
    assert!(
        landing_took > Duration::from_secs(3) && landing_took < Duration::from_secs(15),
        "{landing_took:?}"
    );
    let s = json(&out);
    let t = transitions(&s);
    assert!(
        t.iter()
            .any(|(to, why)| to == "landing" && why == "stop requested"),
        "{t:?}"
    );
    assert_eq!(t.last().unwrap().0, "disarmed");
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated, "the log is complete");
    assert!(read.events.iter().any(|e| e.kind == "end"));
    let last = read.ticks.last().unwrap();
    assert_eq!((last.v_f, last.v_b), (0.0, 0.0));
    assert!(last.truth[2] < -0.45, "down on the table: {:?}", last.truth);
    // The motors ramped down over the last second of the landing (the commands are noisy
    // tick to tick, so compare averages): no drop from hover voltage to 0.
    let landing: Vec<f64> = read
        .ticks
        .iter()
        .filter(|t| t.state == 3)
        .map(|t| t.v_f + t.v_b)
        .collect();
    let tail = &landing[landing.len().saturating_sub(1000)..];
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (early, late) = tail.split_at(500);
    assert!(
        mean(early) > mean(late) && mean(late) > 0.3,
        "the landing ramp runs: {} then {}",
        mean(early),
        mean(late)
    );
}

fn fault_run(name: &str, fault: &str) -> (Value, Option<i32>, heli_telemetry::Log) {
    fault_run_for(name, fault, "15")
}

/// [`fault_run`] flying `duration_s` (text, s).
fn fault_run_for(
    name: &str,
    fault: &str,
    duration_s: &str,
) -> (Value, Option<i32>, heli_telemetry::Log) {
    let dir = scratch(name);
    let cfg = write_config(
        &dir,
        "fault.toml",
        &sim_toml_with(&format!("[[sim.faults]]\n{fault}")),
    );
    let log = dir.join("fault.cbor");
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "hover",
        "--duration",
        duration_s,
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    let read = heli_telemetry::read_log(&log).unwrap();
    // A fault's flight replays as it happened, the fault and its detail included.
    common::assert_replays(&log);
    (json(&out), out.status.code(), read)
}

#[test]
fn each_injected_fault_ends_in_its_failsafe_with_the_motors_at_0_and_exit_3() {
    let _rt = exclusive();
    // A motor losing half its thrust (the report saw it): the pitch leaves the envelope and
    // the rig lands.
    let (s, code, log) = fault_run(
        "thrust",
        "kind = \"thrust-loss\"\nat_s = 4.0\nmotor = \"back\"\nfactor = 0.5",
    );
    assert_eq!(code, Some(3), "{s}");
    assert_eq!(s["exit_reason"], "flight envelope");
    assert!(
        transitions(&s)
            .iter()
            .any(|(to, why)| to == "landing" && why == "flight envelope")
    );
    assert_eq!(s["supervisor_state"], "disarmed");
    let last = log.ticks.last().unwrap();
    assert_eq!((last.v_f, last.v_b), (0.0, 0.0));

    // A frozen pitch encoder: travel accelerates as no measured pitch explains; cut. With
    // the weaker motor's torque cancelled (sim.toml's bias states) the pitch drifts off
    // slowly once its encoder freezes: the check trips when the travel acceleration it
    // cannot explain passes its threshold, about 8 s later (pitch 0.25 rad), before the
    // landing the time limit starts.
    let (s, code, log) = fault_run_for(
        "freeze",
        "kind = \"encoder-freeze\"\nat_s = 2.0\naxis = \"pitch\"",
        "20",
    );
    assert_eq!(code, Some(3), "{s}");
    assert_eq!(s["supervisor_state"], "fault");
    assert!(
        s["exit_reason"].as_str().unwrap().contains("implausible"),
        "{s}"
    );
    assert!(log.events.iter().any(|e| e.kind == "fault"));
    assert_eq!(
        (log.ticks.last().unwrap().v_f, log.ticks.last().unwrap().v_b),
        (0.0, 0.0)
    );

    // An encoder jump larger than the rig can move in a tick: cut at once.
    let (s, code, log) = fault_run(
        "jump",
        "kind = \"encoder-jump\"\nat_s = 4.0\naxis = \"travel\"\ncounts = 500",
    );
    assert_eq!(code, Some(3), "{s}");
    assert_eq!(s["exit_reason"], "encoder jump");
    let fault_at = log
        .events
        .iter()
        .find(|e| e.kind == "fault")
        .unwrap()
        .time_s;
    assert!(
        (fault_at - 4.0).abs() < 0.01,
        "cut within a tick of the jump: {fault_at}"
    );
    assert_eq!(
        (log.ticks.last().unwrap().v_f, log.ticks.last().unwrap().v_b),
        (0.0, 0.0)
    );
}

#[test]
fn a_stalled_logger_drops_records_not_deadlines() {
    let _rt = exclusive();
    let dir = scratch("stall");
    let cfg = write_config(
        &dir,
        "small-ring.toml",
        &sim_toml_with("").replace(
            "[scenario]",
            "[realtime]\nring_capacity = 256\n\n[scenario]",
        ),
    );
    let log = dir.join("stall.cbor");
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "6",
        "--json",
        "--stall-logger-ms",
        "2500",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let s = json(&out);
    let dropped = s["dropped_records"].as_u64().unwrap();
    // About 2.5 s of records did not fit in a 256-record ring.
    assert!(dropped > 2000, "{dropped}");
    // The control thread did not wait: a loop that waited for the logger would miss the 2500
    // periods of the stall; host stalls of a shared machine miss tens.
    assert!(
        s["missed_periods"].as_u64().unwrap() < 500,
        "{}",
        s["missed_periods"]
    );
    let read = heli_telemetry::read_log(&log).unwrap();
    let marked: f64 = read
        .events
        .iter()
        .filter(|e| e.kind == "dropout")
        .map(|e| e.value)
        .sum();
    assert_eq!(
        marked as u64, dropped,
        "the log says what it lost, and where"
    );
}

#[test]
fn a_bad_config_exits_2_before_anything_moves() {
    let _rt = exclusive();
    let dir = scratch("runbad");
    let cfg = write_config(
        &dir,
        "bad.toml",
        "[supervisor]\nlanding_rate_rad_per_s = -1\n",
    );
    let log = dir.join("never.cbor");
    let started = Instant::now();
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("key `supervisor.landing_rate_rad_per_s`"),
        "{}",
        stderr(&out)
    );
    assert!(!log.exists());
    assert!(started.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_refused_realtime_step_warns_with_the_fix_and_the_run_goes_on_degraded() {
    let _rt = exclusive();
    let dir = scratch("degraded");
    // No machine has CPU 4096: the affinity step is refused, whatever the privileges.
    let cfg = write_config(
        &dir,
        "cpu.toml",
        &sim_toml_with("").replace("[scenario]", "[realtime]\ncpu = 4096\n\n[scenario]"),
    );
    let log = dir.join("degraded.cbor");
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "2",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let s = json(&out);
    let status = s["realtime"].as_str().unwrap();
    assert!(
        status.starts_with("realtime: degraded (no affinity to CPU 4096"),
        "{status}"
    );
    assert!(
        stderr(&out).contains("Fix:"),
        "one clear warning with the fix: {}",
        stderr(&out)
    );
    let read = heli_telemetry::read_log(&log).unwrap();
    assert_eq!(
        read.header.realtime.as_deref(),
        Some(status),
        "the log header says so too"
    );
}
