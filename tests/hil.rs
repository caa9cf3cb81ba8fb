//! Hardware-in-the-loop rehearsal over a real pseudo-terminal: `heli emulate-rig --pty` plays
//! the I/O board with the simulated rig, `heli run --config configs/hil-emulated.toml` flies
//! it through the serial backend. Both are separate processes, as on the lab PC; these tests
//! take real seconds.

mod common;

use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

use common::emulator::Emulator;
use common::{edited, scratch, transitions};

/// One rehearsal at a time: two 1 kHz loops per test already share two CPUs.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

const CONFIG: &str = "configs/hil-emulated.toml";

fn daemon(config: &str, port: &Path, log: &Path, extra: &[&str]) -> Child {
    let mut args = vec!["--port".as_ref(), port.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    common::spawn_run(config, log, &args)
}

/// The shipped hil-emulated.toml with `edits`, written into `dir`.
fn hil_with(dir: &Path, edits: &[(&str, &str, Option<&str>)]) -> String {
    let path = dir.join("hil.toml");
    std::fs::write(&path, edited("hil-emulated.toml", edits)).unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn the_report_scenario_flies_end_to_end_over_a_pty() {
    let _rt = exclusive();
    let dir = scratch("hil-report");
    let mut emulator = Emulator::start(&dir, CONFIG);
    let log = dir.join("hil.cbor");
    let run = daemon(
        CONFIG,
        &emulator.link,
        &log,
        &["--scenario", "report", "--duration", "45"],
    );
    emulator.wait_for("armed at", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    let seen = emulator.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}");
    assert_eq!(s["exit_reason"], "duration reached");
    let t = transitions(&s);
    let states: Vec<&str> = t.iter().map(|(to, _)| to.as_str()).collect();
    assert_eq!(states, ["armed", "flying", "landing", "disarmed"], "{t:?}");
    // The closed-loop issue's thresholds, now through the serial line and a second process:
    // every pitch and elevation-rate step of the report scenario settles within 0.05 (rad,
    // rad/s) over its last second.
    let pitch = s["tracking"]["pitch"]["steps"].as_array().unwrap();
    let rate = s["tracking"]["elevation_rate"]["steps"].as_array().unwrap();
    assert_eq!((pitch.len(), rate.len()), (3, 2), "{}", s["tracking"]);
    for step in pitch {
        let e = step["final_error"].as_f64().unwrap();
        assert!(e < 0.05, "pitch step {step}");
    }
    assert!(s["level_at_s"].as_f64().unwrap() < 5.0);
    assert_eq!(s["diverged"], false);
    let read = heli_telemetry::read_log(&log).unwrap();
    // Without the simulator's truth the daemon's metrics are the estimates': the elevation
    // rate estimate carries tick-to-tick noise (sd about 0.017 rad/s here and in `heli sim`
    // alike), so the rate is judged on its 100 ms means over the step's last second.
    for step in rate {
        let t0 = step["t0"].as_f64().unwrap();
        let end = t0 + step["hold_s"].as_f64().unwrap();
        let target = step["target"].as_f64().unwrap();
        let window: Vec<(f64, f64)> = read
            .ticks
            .iter()
            .filter(|t| t.time_s >= end - 1.0 && t.time_s < end)
            .map(|t| (t.time_s, t.estimate[3]))
            .collect();
        // A busy shared machine skips periods (counted in `missed_periods`, checked below):
        // CI saw 874 ticks in one such second. The means are over 100 ms of time, not over a
        // count of ticks, so a skipped period does not stretch a window.
        assert!(
            window.len() > 500,
            "{} ticks in the step's last second",
            window.len()
        );
        let mut worst = 0.0f64;
        let mut last = 0;
        for first in 0..window.len() {
            while last < window.len() && window[last].0 < window[first].0 + 0.1 {
                last += 1;
            }
            if window[last - 1].0 - window[first].0 < 0.09 {
                break; // fewer than 90 ms left: the last full window has been seen
            }
            let span = &window[first..last];
            let mean = span.iter().map(|(_, r)| r).sum::<f64>() / span.len() as f64;
            worst = worst.max((mean - target).abs());
        }
        assert!(worst < 0.05, "elevation rate step at {t0} s: {worst}");
        eprintln!("elevation-rate step at {t0} s: worst 100 ms mean error {worst:.4} rad/s");
    }
    for step in pitch {
        eprintln!(
            "pitch step at {} s: final error {:.4} rad",
            step["t0"], step["final_error"]
        );
    }
    // Every period ran (or was skipped and counted): the periods cover the loop's wall time
    // (the daemon's, less its start-up), at least the 45 s asked for (a landing that takes
    // longer than its reserve runs on: CI's busy machine flew 48.2 s). Nothing was dropped.
    let periods = s["ticks"].as_u64().unwrap() + s["missed_periods"].as_u64().unwrap();
    let wall_s = s["wall_s"].as_f64().unwrap();
    assert!(periods >= 44_900, "{periods}");
    assert!(
        (periods as f64 * 1e-3 - wall_s).abs() < 1.0,
        "{periods} periods in {wall_s} s"
    );
    assert_eq!(s["dropped_records"], 0);
    // The emulator followed the arming and never tripped its watchdog in flight.
    assert!(
        seen.iter().any(|l| l.contains("host connected")),
        "{seen:?}"
    );
    assert!(
        !seen.iter().any(|l| l.contains("watchdog tripped")),
        "{seen:?}"
    );
    assert!(!read.truncated);
    assert_eq!(read.ticks.len() as u64, s["ticks"].as_u64().unwrap());
    assert_eq!(read.header.source, "run");
    let link = &s["link"];
    assert_eq!(link["crc_errors"], 0, "{link}");
    // 45 000 sent; an emulator process on a busy shared machine misses some of its periods
    // (counted as lost samples, a few per cent when a neighbour is busy).
    assert!(link["samples"].as_u64().unwrap() > 40_000, "{link}");
}

#[test]
fn killing_the_emulator_in_flight_cuts_within_20_ms_and_exits_3() {
    let _rt = exclusive();
    let dir = scratch("hil-kill-emulator");
    let mut emulator = Emulator::start(&dir, CONFIG);
    let log = dir.join("kill.cbor");
    let run = daemon(CONFIG, &emulator.link, &log, &["--scenario", "hover"]);
    emulator.wait_for("armed at", Duration::from_secs(15));
    std::thread::sleep(Duration::from_secs(3));
    emulator.child.kill().unwrap();
    let killed = Instant::now();
    let _ = emulator.child.wait();
    let (code, s, stderr) = common::finish_run(run);
    let exited = killed.elapsed();
    assert_eq!(code, Some(3), "{stderr}\n{s}");
    assert_eq!(s["exit_reason"], "link lost", "{s}");
    assert_eq!(s["supervisor_state"], "fault");
    assert!(exited < Duration::from_secs(5), "exit took {exited:?}");
    // The log is flushed and closed, and tells when the link went: the first tick that saw
    // the error comes at most 20 ms after the last good sample, and from then on the motors
    // are at 0 V.
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated);
    let flag = heli_telemetry::flags::HAL_ERROR;
    let first_bad = read
        .ticks
        .iter()
        .position(|t| t.flags & flag != 0)
        .expect("a tick saw the lost link");
    let last_good = &read.ticks[first_bad - 1];
    let detected_ms = (read.ticks[first_bad].time_s - last_good.time_s) * 1000.0;
    assert!(detected_ms <= 20.0, "lost link seen after {detected_ms} ms");
    for t in &read.ticks[first_bad..] {
        assert_eq!((t.v_f, t.v_b), (0.0, 0.0), "at {} s", t.time_s);
    }
    assert!(read.events.iter().any(|e| e.kind == "end"), "end marker");
    eprintln!(
        "lost link seen {detected_ms:.1} ms after the last good sample; exit after {exited:?}"
    );
}

#[test]
fn killing_the_daemon_lets_the_board_watchdog_cut_within_50_ms() {
    let _rt = exclusive();
    let dir = scratch("hil-kill-daemon");
    // A 40 ms watchdog: the trip lands within 50 ms of the host's last command even when the
    // emulator (a process on a shared machine, not a board) runs a few ms late. The shipped
    // 50 ms trips at 50 ms plus the board's period.
    let config = hil_with(&dir, &[("rig", "watchdog_ms", Some("40"))]);
    let mut emulator = Emulator::start(&dir, &config);
    let log = dir.join("killed.cbor");
    let mut run = daemon(&config, &emulator.link, &log, &["--scenario", "hover"]);
    emulator.wait_for("armed at", Duration::from_secs(15));
    std::thread::sleep(Duration::from_secs(2));
    run.kill().unwrap(); // SIGKILL: no landing, no stop_motors, nothing flushed
    let _ = run.wait();
    let line = emulator.wait_for("watchdog tripped", Duration::from_secs(2));
    // "watchdog tripped at 3.1234 s: motors 0 V, 40.9 ms after the last motor command"
    let ms: f64 = line
        .split(", ")
        .nth(1)
        .and_then(|rest| rest.split(" ms").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("cannot read {line:?}"));
    assert!(ms <= 50.0, "{line}");
    eprintln!("{line}");
    let seen = emulator.stop();
    assert_eq!(
        seen.iter()
            .filter(|l| l.contains("watchdog tripped"))
            .count(),
        1,
        "{seen:?}"
    );
}

#[test]
fn corrupted_bytes_below_the_limit_fly_on_above_it_the_rig_lands() {
    let _rt = exclusive();
    // 1 in 50 frames corrupted (2 %) is under max_error_rate 0.05: the flight goes on.
    let dir = scratch("hil-corrupt-low");
    let config_low = hil_with(&dir, &[("emulator", "corrupt_every_n", Some("50"))]);
    let mut emulator = Emulator::start(&dir, &config_low);
    let log = dir.join("low.cbor");
    let run = daemon(
        &config_low,
        &emulator.link,
        &log,
        &["--scenario", "hover", "--duration", "12"],
    );
    emulator.wait_for("armed at", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    let seen = emulator.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}");
    assert_eq!(s["exit_reason"], "duration reached", "{s}");
    let corrupted: u64 = seen
        .iter()
        .find_map(|l| {
            l.split(", ")
                .find(|p| p.ends_with(" corrupted"))
                .and_then(|p| p.trim_end_matches(" corrupted").parse().ok())
        })
        .unwrap_or_else(|| panic!("{seen:?}"));
    assert!(corrupted > 100, "{seen:?}");
    // Every corrupted frame the host read is counted: all but the ones on the line before its
    // handshake ended or after its last read.
    let counted = s["link"]["crc_errors"].as_u64().unwrap();
    assert!(
        counted <= corrupted && counted + 3 >= corrupted,
        "host counted {counted}, board corrupted {corrupted}"
    );
    assert!(s["link"]["error_rate"].as_f64().unwrap() < 0.05, "{s}");

    // 1 in 5 (20 %) is over it: the supervisor lands (a fault: exit 3).
    let dir = scratch("hil-corrupt-high");
    let config = hil_with(
        &dir,
        &[
            ("emulator", "corrupt_every_n", Some("5")),
            ("emulator", "faults_after_s", Some("4.0")),
        ],
    );
    let mut emulator = Emulator::start(&dir, &config);
    let log = dir.join("high.cbor");
    let run = daemon(&config, &emulator.link, &log, &["--scenario", "hover"]);
    emulator.wait_for("armed at", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    emulator.stop();
    assert_eq!(code, Some(3), "{stderr}\n{s}");
    assert_eq!(s["exit_reason"], "link error rate", "{s}");
    let t = transitions(&s);
    assert!(
        t.iter()
            .any(|(to, why)| to == "landing" && why == "link error rate"),
        "{t:?}"
    );
    assert_eq!(s["supervisor_state"], "disarmed", "landed, not cut: {t:?}");
    let rate = s["link"]["error_rate"].as_f64().unwrap();
    assert!(rate > 0.05, "{s}");
}

#[test]
fn a_board_lost_while_disarmed_is_reconnected() {
    let _rt = exclusive();
    let dir = scratch("hil-reconnect");
    // A real rig's config: it arms from the joystick's button, so it waits disarmed.
    let config = hil_with(&dir, &[("supervisor", "auto_arm", Some("false"))]);
    let mut first = Emulator::start(&dir, &config);
    let link = first.link.clone();
    let log = dir.join("reconnect.cbor");
    let run = daemon(&config, &link, &log, &["--scenario", "hover"]);
    first.wait_for("host connected", Duration::from_secs(15));
    std::thread::sleep(Duration::from_millis(500));
    first.child.kill().unwrap();
    let _ = first.child.wait();
    drop(first);
    std::thread::sleep(Duration::from_millis(500));
    // A new board on the same link (the cable plugged back in): the daemon finds it.
    let mut second = Emulator::start(&dir, &config);
    second.wait_for("host connected", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(500));
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let (code, s, stderr) = common::finish_run(run);
    let seen = second.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}");
    assert_eq!(s["exit_reason"], "stop requested", "{s}");
    assert_eq!(s["supervisor_state"], "disarmed");
    assert_eq!(s["link"]["reconnects"], 1, "{}", s["link"]);
    assert!(transitions(&s).is_empty(), "never armed: {s}");
    assert!(!seen.iter().any(|l| l.contains("armed at")), "{seen:?}");
    assert!(stderr.contains("reconnected"), "{stderr}");
}

#[test]
fn the_kalman_filter_flies_with_the_imu_over_its_own_pty() {
    let _rt = exclusive();
    let dir = scratch("hil-imu");
    let imu_link = dir.join("heli-imu");
    let imu_device = format!("\"{}\"", imu_link.display());
    let config = hil_with(
        &dir,
        &[
            ("estimator", "kind", Some("\"kalman\"")),
            ("imu", "device", Some(&imu_device)),
            ("imu", "use_in_estimator", Some("true")),
        ],
    );
    let mut emulator =
        Emulator::start_with(&dir, &config, &["--imu-link", imu_link.to_str().unwrap()]);
    let log = dir.join("imu.cbor");
    let run = daemon(
        &config,
        &emulator.link,
        &log,
        &["--scenario", "hover", "--duration", "12"],
    );
    emulator.wait_for("armed at", Duration::from_secs(15));
    let (code, s, stderr) = common::finish_run(run);
    let seen = emulator.stop();
    assert_eq!(code, Some(0), "{stderr}\n{s}");
    assert_eq!(s["estimator"], "kalman-imu");
    assert_eq!(s["exit_reason"], "duration reached");
    assert!(s["level_at_s"].as_f64().unwrap() < 5.0, "{s}");
    // About 100 readings a second were asked for and answered over the second pty.
    let line = seen
        .iter()
        .find(|l| l.contains("IMU: "))
        .unwrap_or_else(|| panic!("{seen:?}"));
    let replies: u64 = line
        .split(", ")
        .find_map(|p| p.strip_suffix(" replies").and_then(|n| n.parse().ok()))
        .unwrap_or_else(|| panic!("{line}"));
    assert!(replies > 1000, "{line}");
    // The flight over the board and the IMU replays bit for bit: the board's sample times
    // and the IMU's readings are in the log, as the engine had them.
    let read = heli_telemetry::read_log(&log).unwrap();
    let has = |bit: u32| {
        read.ticks
            .iter()
            .filter(|t| t.inputs.flags & bit != 0)
            .count()
    };
    assert!(has(heli_telemetry::input_flags::IMU_FRESH) > 1000);
    assert!(has(heli_telemetry::input_flags::BOARD_TIME) > 1000);
    common::assert_replays(&log);
}
