//! The lab's rig as wired (`configs/heli-lab-q8.toml`) through the Q8-USB backend: `heli run`
//! loads the stand-in HIL library by path from `[quanser] library`, exactly as it loads
//! Quanser's, and the stand-in talks to `heli emulate-rig --quanser-card` (an emulated Q8-USB
//! with the simulated rig behind it) in another process, as the real library talks to the
//! card over USB. These tests take real seconds.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::emulator::Emulator;
use common::{edited, root, scratch, transitions};

/// One rehearsal at a time: two 1 kHz loops per test already share two CPUs.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `lib{name}.so`, built by `cargo test` beside this test binary (the package dev-depends on
/// the stand-in crates).
fn library(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let lib = exe.parent().unwrap().join(format!("lib{name}.so"));
    assert!(lib.exists(), "{} not built", lib.display());
    lib
}

fn toml_string(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}

/// `heli-lab-q8.toml` with the stand-in library and the emulated card's socket, arming by
/// itself (no joystick here), plus `edits`. On a shared machine the daemon stalls for tens of
/// ms now and then, which the lab's own thresholds would land: the test uses the rehearsal
/// config's (`hil-emulated.toml`), and a card watchdog between the two stall thresholds.
fn lab_with(dir: &Path, edits: &[(&str, &str, Option<&str>)]) -> String {
    lab_config(dir, "lab.toml", edits)
}

/// [`lab_with`], written to `dir/name`.
fn lab_config(dir: &Path, name: &str, edits: &[(&str, &str, Option<&str>)]) -> String {
    let lib = toml_string(&library("hil_standin"));
    let socket = toml_string(&dir.join("heli-q8"));
    let mut all: Vec<(&str, &str, Option<&str>)> = vec![
        ("quanser", "library", Some(&lib)),
        ("quanser", "card_identifier", Some(&socket)),
        ("quanser", "watchdog_s", Some("0.25")),
        ("supervisor", "auto_arm", Some("true")),
        ("supervisor", "stall_land_s", Some("0.1")),
        ("supervisor", "stall_cut_s", Some("0.5")),
        ("supervisor", "overrun_streak_limit", Some("200")),
        ("supervisor", "consistency_threshold_rad_per_s", Some("0.5")),
        ("realtime", "log_dir", None),
    ];
    all.extend_from_slice(edits);
    let path = dir.join(name);
    std::fs::write(&path, edited("heli-lab-q8.toml", &all)).unwrap();
    path.to_str().unwrap().to_owned()
}

fn daemon(config: &str, log: &Path, extra: &[&str]) -> Child {
    let args: Vec<&std::ffi::OsStr> = extra.iter().map(std::ffi::OsStr::new).collect();
    common::spawn_run(config, log, &args)
}

/// The emulator's last line, "... outputs F V, B V": the card's outputs when it stopped.
fn final_outputs(seen: &[String]) -> [f64; 2] {
    let last = seen
        .iter()
        .rev()
        .find(|l| l.contains("heli emulate-rig: stopped"))
        .unwrap_or_else(|| panic!("no summary: {seen:?}"));
    let tail = last.rsplit("outputs ").next().unwrap();
    let v: Vec<f64> = tail
        .split(" V")
        .filter_map(|p| p.trim_start_matches(',').trim().parse().ok())
        .collect();
    [v[0], v[1]]
}

#[test]
fn the_lab_config_flies_the_report_scenario_through_the_stand_in_library() {
    let _rt = exclusive();
    let dir = scratch("q8-report");
    let config = lab_with(&dir, &[]);
    let mut card = Emulator::start_card(&dir, &config, &[]);
    let log = dir.join("q8.cbor");
    // The report scenario's pitch steps run from 12 s to 20 s, and a run's duration includes
    // its landing (about 7 s from level): 27 s is lift-off, both steps held to their end, and
    // the landing.
    let run = daemon(&config, &log, &["--scenario", "report", "--duration", "27"]);
    card.wait_for("card opened", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    let seen = card.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}\n{seen:?}");
    assert_eq!(s["exit_reason"], "duration reached", "{s}");
    let t = transitions(&s);
    let states: Vec<&str> = t.iter().map(|(to, _)| to.as_str()).collect();
    assert_eq!(states, ["armed", "flying", "landing", "disarmed"], "{t:?}");
    let pitch = s["tracking"]["pitch"]["steps"].as_array().unwrap();
    let starts: Vec<f64> = pitch.iter().map(|p| p["t0"].as_f64().unwrap()).collect();
    // A step starts on the first tick at or after its time: a late wake-up on a busy machine
    // that skips that tick moves it by the periods skipped.
    for (start, want) in starts[..2].iter().zip([12.0, 16.0]) {
        assert!(
            (want..want + 0.02).contains(start),
            "{start} for {want}: {}",
            s["tracking"]
        );
    }
    assert!(
        pitch[..2]
            .iter()
            .all(|p| p["hold_s"].as_f64().unwrap() > 3.9),
        "{}",
        s["tracking"]
    );
    for step in pitch {
        let e = step["final_error"].as_f64().unwrap();
        eprintln!("pitch step at {} s: final error {e:.4} rad", step["t0"]);
        assert!(e < 0.01, "pitch step {step}");
    }
    assert_eq!(s["diverged"], false);
    assert_eq!(s["dropped_records"], 0);
    // The log is complete: every tick the summary counts, closed with its end marker.
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated);
    assert_eq!(read.ticks.len() as u64, s["ticks"].as_u64().unwrap());
    assert!(read.events.iter().any(|e| e.kind == "end"), "end marker");
    // The card: opened by the stand-in as a Q8-USB, fed every tick (its watchdog never
    // expired), closed with the motors at 0 V.
    assert!(
        seen.iter().any(|l| l.contains("card type q8_usb")),
        "{seen:?}"
    );
    assert!(
        !seen.iter().any(|l| l.contains("watchdog expired")),
        "{seen:?}"
    );
    assert!(
        seen.iter()
            .any(|l| l.contains("card closed") && l.contains("outputs 0.000 V, 0.000 V")),
        "{seen:?}"
    );
}

#[test]
fn killing_the_daemon_lets_the_cards_watchdog_zero_the_motors_in_time() {
    let _rt = exclusive();
    let dir = scratch("q8-kill");
    // The shipped 0.1 s watchdog.
    let config = lab_with(&dir, &[("quanser", "watchdog_s", Some("0.1"))]);
    let mut card = Emulator::start_card(&dir, &config, &[]);
    let log = dir.join("killed.cbor");
    let mut run = daemon(&config, &log, &["--scenario", "hover"]);
    card.wait_for("watchdog started", Duration::from_secs(15));
    std::thread::sleep(Duration::from_secs(3));
    run.kill().unwrap(); // SIGKILL: no landing, no 0 V written, the card not closed
    let _ = run.wait();
    let line = card.wait_for("watchdog expired", Duration::from_secs(2));
    // "watchdog expired at 3.1234 s: motors 0 V, 100.9 ms after the last reload"
    let ms: f64 = line
        .split(", ")
        .nth(1)
        .and_then(|rest| rest.split(" ms").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("cannot read {line:?}"));
    eprintln!("{line}");
    // The daemon reloaded the watchdog every period until it was killed; the card zeroed
    // the motors by itself within the timeout plus one period of the last reload.
    assert!(ms <= 100.0 + 1.0 + 1e-6, "{line}");
    let seen = card.stop();
    assert!(seen.iter().any(|l| l.contains("host gone")), "{seen:?}");
    assert_eq!(final_outputs(&seen), [0.0, 0.0], "{seen:?}");
}

#[test]
fn an_unplugged_cable_cuts_within_20_ms_and_exits_3_with_the_log_complete() {
    let _rt = exclusive();
    let dir = scratch("q8-cable");
    let config = lab_with(
        &dir,
        &[("emulator", "card_reads_fail_after_s", Some("6.0"))],
    );
    let mut card = Emulator::start_card(&dir, &config, &[]);
    let log = dir.join("cable.cbor");
    let run = daemon(&config, &log, &["--scenario", "hover"]);
    card.wait_for("reads failing", Duration::from_secs(20));
    let failed = Instant::now();
    let (code, s, stderr) = common::finish_run(run);
    let exited = failed.elapsed();
    assert_eq!(code, Some(3), "{stderr}\n{s}");
    assert_eq!(s["supervisor_state"], "fault", "{s}");
    assert!(exited < Duration::from_secs(5), "exit took {exited:?}");
    // The card's own text reaches the summary.
    assert!(
        s["rig_detail"]
            .as_str()
            .is_some_and(|d| d.starts_with("Quanser error -")),
        "{s}"
    );
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated);
    assert!(read.events.iter().any(|e| e.kind == "end"), "end marker");
    let flag = heli_telemetry::flags::HAL_ERROR;
    let first_bad = read
        .ticks
        .iter()
        .position(|t| t.flags & flag != 0)
        .expect("a tick saw the failed read");
    let cut = s["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["to"] == "fault")
        .unwrap_or_else(|| panic!("no cut: {s}"));
    let cut_after_ms = (cut["time_s"].as_f64().unwrap() - read.ticks[first_bad].time_s) * 1e3;
    assert!(
        (0.0..=20.0).contains(&cut_after_ms),
        "cut {cut_after_ms} ms after the first failed read"
    );
    for t in &read.ticks[first_bad..] {
        assert_eq!((t.v_f, t.v_b), (0.0, 0.0), "at {} s", t.time_s);
    }
    // Nothing reaches an unplugged card: its own watchdog puts the motors at 0 V.
    let expired = card.wait_for("watchdog expired", Duration::from_secs(2));
    let seen = card.stop();
    assert_eq!(final_outputs(&seen), [0.0, 0.0], "{seen:?}");
    eprintln!(
        "unplugged cable: cut {cut_after_ms:.1} ms after the first failed read; {}; {expired}",
        s["rig_detail"]
    );
}

#[test]
fn a_missing_library_or_function_exits_3_before_anything_moves() {
    let _rt = exclusive();
    let dir = scratch("q8-missing");
    let config = lab_with(&dir, &[]);
    let card = Emulator::start_card(&dir, &config, &[]);
    let cases = [
        (
            toml_string(&dir.join("no-such-libhil.so")),
            "no-such-libhil.so",
            "install the Quanser SDK",
        ),
        (
            toml_string(&library("hil_standin_partial")),
            "hil_watchdog_reload",
            "Quanser SDK",
        ),
    ];
    for (lib, names, how) in &cases {
        let config = lab_with(&dir, &[("quanser", "library", Some(lib))]);
        let out = Command::new(env!("CARGO_BIN_EXE_heli"))
            .args(["run", "--config", &config, "--duration", "5"])
            .current_dir(root())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{stderr}");
        let lines: Vec<&str> = stderr.lines().filter(|l| l.contains("quanser")).collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].contains(names) && lines[0].contains(how),
            "{stderr}"
        );
        assert!(lines[0].contains("nothing moved"), "{stderr}");
        // check-config on a machine without the library: a warning, exit 0.
        if names.ends_with(".so") {
            let out = Command::new(env!("CARGO_BIN_EXE_heli"))
                .args(["check-config", &config])
                .current_dir(root())
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(0), "{stderr}");
            assert!(
                stderr.contains("warning: key `quanser.library`") && stderr.contains(names),
                "{stderr}"
            );
        }
    }
    // No host ever opened the card: nothing was written to a motor.
    let seen = card.stop();
    assert!(!seen.iter().any(|l| l.contains("card opened")), "{seen:?}");
    let summary = seen.last().unwrap();
    assert!(
        summary.contains("0 opens") && summary.contains("0 writes"),
        "{summary}"
    );
}

#[test]
fn a_card_that_will_not_open_exits_3_with_the_cards_text() {
    let _rt = exclusive();
    let dir = scratch("q8-refused");
    let config = lab_with(&dir, &[("emulator", "card_refuses_open", Some("true"))]);
    let card = Emulator::start_card(&dir, &config, &[]);
    let out = Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(["run", "--config", &config, "--duration", "5"])
        .current_dir(root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("hil_open") && stderr.contains("Quanser error -"),
        "{stderr}"
    );
    assert!(stderr.contains("nothing moved"), "{stderr}");
    let seen = card.stop();
    assert!(seen.iter().any(|l| l.contains("open refused")), "{seen:?}");
    assert!(seen.last().unwrap().contains("0 writes"), "{seen:?}");
}

/// The emulated rig of the bring-up test: k_f 0.15 N/V (not the 7.3 V hover the lab config
/// assumes), resting at pitch +0.05 rad and elevation -0.52 rad (not 0 and -0.5), equal
/// motors; the serial path's bring-up test (`tests/bringup.rs`) plays the same rig.
const TRUE_K_F: f64 = 0.15;
const TRUE_PITCH_OFFSET: f64 = 0.05;
const TRUE_ELEVATION_OFFSET: f64 = -0.52;

fn bringup(args: &[&str], config: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_heli"))
        .arg("bringup")
        .args(args)
        .args(["--config", config])
        .current_dir(root())
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn key(path: &Path, section: &str, key: &str) -> f64 {
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v[section][key]
        .as_float()
        .unwrap_or_else(|| panic!("{section}.{key}"))
}

#[test]
fn offsets_then_hover_over_the_card_recover_the_emulated_rig_within_2_percent() {
    let _rt = exclusive();
    let dir = scratch("q8-bringup");
    let (k_f, rest_e, rest_p) = (
        TRUE_K_F.to_string(),
        TRUE_ELEVATION_OFFSET.to_string(),
        TRUE_PITCH_OFFSET.to_string(),
    );
    let truth = lab_config(
        &dir,
        "emulated-rig.toml",
        &[
            ("plant", "v_s_star", None),
            ("plant", "k_f", Some(&k_f)),
            ("sim", "rest_elevation_rad", Some(&rest_e)),
            ("sim", "rest_pitch_rad", Some(&rest_p)),
            ("sim", "thrust_front", Some("1.0")),
            ("sim", "thrust_back", Some("1.0")),
        ],
    );
    // The lab's IMU on its own serial line beside the card, as on the rig.
    let imu_link = dir.join("heli-imu");
    let imu = toml_string(&imu_link);
    let host = lab_config(&dir, "new-rig.toml", &[("imu", "device", Some(&imu))]);
    let card = Emulator::start_card(&dir, &truth, &["--imu-link", imu_link.to_str().unwrap()]);

    let with_offsets = dir.join("with-offsets.toml");
    let out = bringup(&["offsets", "--out", with_offsets.to_str().unwrap()], &host);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{err}");
    let p = key(&with_offsets, "encoders", "pitch_offset_rad");
    let e = key(&with_offsets, "encoders", "elevation_offset_rad");
    assert!(
        (p - TRUE_PITCH_OFFSET).abs() <= 0.02 * TRUE_PITCH_OFFSET.abs(),
        "pitch offset {p}"
    );
    assert!(
        (e - TRUE_ELEVATION_OFFSET).abs() <= 0.02 * TRUE_ELEVATION_OFFSET.abs(),
        "elevation offset {e}"
    );

    let with_k_f = dir.join("with-k_f.toml");
    let out = bringup(
        &["hover", "--yes", "--out", with_k_f.to_str().unwrap()],
        with_offsets.to_str().unwrap(),
    );
    let (stdout, err) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{err}");
    let found = key(&with_k_f, "plant", "k_f");
    assert!(
        (found - TRUE_K_F).abs() <= 0.02 * TRUE_K_F,
        "K_f {found}\n{stdout}"
    );
    let seen = card.stop();
    // Two hosts (offsets, then hover), each opening the card and closing it at 0 V; the
    // watchdog never had to act.
    assert_eq!(
        seen.iter().filter(|l| l.contains("card opened")).count(),
        2,
        "{seen:?}"
    );
    assert!(
        !seen.iter().any(|l| l.contains("watchdog expired")),
        "{seen:?}"
    );
    assert_eq!(final_outputs(&seen), [0.0, 0.0], "{seen:?}");
    eprintln!(
        "over the card: offsets p {p} (true {TRUE_PITCH_OFFSET}), e {e} (true {TRUE_ELEVATION_OFFSET}); K_f {found} (true {TRUE_K_F})"
    );
}

#[test]
fn on_the_cards_clock_every_tick_is_a_card_sample() {
    let _rt = exclusive();
    let dir = scratch("q8-card-clock");
    // A task buffer of a second: the emulated card is a process on a shared machine, and the
    // loop (three socket round trips a tick) falls tens of ms behind it now and then.
    let config = lab_with(
        &dir,
        &[
            ("quanser", "clock", Some("\"card\"")),
            ("quanser", "task_buffer_samples", Some("1000")),
        ],
    );
    let mut card = Emulator::start_card(&dir, &config, &[]);
    let log = dir.join("card-clock.cbor");
    let run = daemon(&config, &log, &["--scenario", "hover", "--duration", "10"]);
    card.wait_for("card opened", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    let seen = card.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}\n{seen:?}");
    let states: Vec<String> = transitions(&s).into_iter().map(|(to, _)| to).collect();
    assert_eq!(states, ["armed", "flying", "landing", "disarmed"], "{s}");
    // The loop woke on the card's samples, never on its own timer: no period was skipped,
    // and the card's encoder task sampled once per tick (more while the daemon started its
    // threads and log after the open, and closed: up to half a second on a busy machine),
    // never overflowing its buffer.
    assert_eq!(s["missed_periods"], 0, "{s}");
    let ticks = s["ticks"].as_u64().unwrap();
    assert!((9_900..=10_100).contains(&ticks), "{ticks}");
    let summary = seen.last().unwrap();
    let samples: u64 = summary
        .split(" task samples")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{summary}"));
    assert!(
        (ticks..=ticks + 500).contains(&samples),
        "{samples} samples for {ticks} ticks: {summary}"
    );
    assert!(summary.contains("(0 overflows)"), "{summary}");
    assert!(
        summary.contains(" 0 reads"),
        "encoders read through the task only: {summary}"
    );
}
