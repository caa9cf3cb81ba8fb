//! The failsafe contract under a hostile environment, as the service (systemd) and a user see
//! it: exit codes by precedence, every stop signal lands, a frozen loop is a fault, a full
//! disk lands the flight, a closed standard output costs the output and never the process,
//! inputs that cannot be flown are refused. Real seconds (the daemon flies in real time).

mod common;

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{heli, root, scratch, sim_toml_with, stderr, stdout, transitions, write_config};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// Real-time runs one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn json(out: &Output) -> Value {
    serde_json::from_str(&stdout(out))
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", stdout(out), stderr(out)))
}

fn no_panic(out: &Output) {
    assert_ne!(out.status.code(), Some(101), "{}", stderr(out));
    assert!(!stderr(out).contains("panicked"), "{}", stderr(out));
}

fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(args)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn pid(child: &std::process::Child) -> Pid {
    Pid::from_raw(i32::try_from(child.id()).unwrap())
}

/// A 200 kB file system for a disk that fills in flight, or `None` where this user may not
/// mount one (the test then says it skipped).
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(name: &str) -> Option<Self> {
        let dir = scratch(name);
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=200k", "tmpfs"])
            .arg(&dir)
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            Some(Self(dir))
        } else {
            eprintln!("skipped: cannot mount a 200 kB tmpfs here (needs root)");
            None
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_rig_fault_outranks_a_full_disk_and_the_summary_says_the_exit_code() {
    let _rt = exclusive();
    let Some(disk) = SmallDisk::mount("full-disk-fault") else {
        return;
    };
    let cfg = write_config(
        &scratch("full-disk-fault-cfg"),
        "jump.toml",
        &sim_toml_with(
            "[[sim.faults]]\nkind = \"encoder-jump\"\nat_s = 2.0\naxis = \"pitch\"\ncounts = 500",
        ),
    );
    let log = disk.0.join("f.cbor");
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "6",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let s = json(&out);
    assert_eq!(s["exit_code"], 3, "the summary says the process's status");
    assert_eq!(s["exit_reason"], "encoder jump");
    assert!(
        stderr(&out).contains("the log could not be written"),
        "the disk's failure is reported too: {}",
        stderr(&out)
    );
}

#[test]
fn a_disk_that_fills_in_flight_lands_the_rig_and_exits_4() {
    let _rt = exclusive();
    let Some(disk) = SmallDisk::mount("full-disk") else {
        return;
    };
    let log = disk.0.join("f.cbor");
    let started = Instant::now();
    let out = heli(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--duration",
        "30",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    let s = json(&out);
    assert_eq!(s["exit_code"], 4);
    assert_eq!(s["exit_reason"], "log write failed");
    assert_eq!(s["supervisor_state"], "disarmed", "landed, not cut");
    let t = transitions(&s);
    assert!(
        t.iter()
            .any(|(to, why)| to == "landing" && why == "log write failed"),
        "{t:?}"
    );
    // It landed as soon as the disk filled, not at the end of the 30 s.
    assert!(
        started.elapsed() < Duration::from_secs(15),
        "{:?}",
        started.elapsed()
    );
    // Loudly, once.
    assert_eq!(
        stderr(&out).matches("the log cannot be written").count(),
        1,
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_closed_standard_output_is_an_error_never_a_panic() {
    let _rt = exclusive();
    // `heli run ... | true`: the reader is gone before the summary is written.
    let mut child = Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(["run", "--config", "configs/sim.toml", "--duration", "3"])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    no_panic(&out);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(stderr(&out).contains("cannot write to standard output"));

    let dir = scratch("closed-stdout");
    let log = dir.join("s.cbor");
    let full = || std::fs::File::create("/dev/full").unwrap();
    let run_full = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_heli"))
            .args(args)
            .current_dir(root())
            .stdout(full())
            .stderr(Stdio::piped())
            .output()
            .unwrap()
    };
    let log_arg = log.to_str().unwrap();
    for args in [
        vec![
            "sim",
            "--scenario",
            "steps",
            "--duration",
            "2",
            "--log",
            log_arg,
        ],
        vec!["log", "summary", log_arg],
        vec!["check-config", "configs/sim.toml"],
        vec!["design", "--json"],
    ] {
        let out = run_full(&args);
        no_panic(&out);
        assert_eq!(out.status.code(), Some(4), "{args:?}: {}", stderr(&out));
    }
    // A closed standard error loses the messages, not the exit status.
    let out = Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(["check-config", "no-such-file.toml"])
        .current_dir(root())
        .stderr(full())
        .output()
        .unwrap();
    no_panic(&out);
    assert_eq!(out.status.code(), Some(2));
}

/// Flies `configs/sim.toml` for `duration`, signals `signal` at `after`, and returns the
/// output and the wall time from the signal to the exit.
fn signalled(signal: Signal, after: Duration, duration: &str) -> (Output, Duration) {
    let child = spawn(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--duration",
        duration,
        "--json",
    ]);
    std::thread::sleep(after);
    kill(pid(&child), signal).unwrap();
    let at = Instant::now();
    let out = child.wait_with_output().unwrap();
    (out, at.elapsed())
}

/// Loop time from the landing's start to touchdown, s.
fn landing_time_s(s: &Value) -> f64 {
    let t = s["transitions"].as_array().unwrap();
    let at = |to: &str| {
        t.iter()
            .rfind(|x| x["to"] == to)
            .and_then(|x| x["time_s"].as_f64())
            .unwrap()
    };
    at("disarmed") - at("landing")
}

#[test]
fn every_stop_signal_lands_and_ends_the_run_at_touchdown() {
    let _rt = exclusive();
    for signal in [
        Signal::SIGTERM,
        Signal::SIGINT,
        Signal::SIGHUP,
        Signal::SIGQUIT,
    ] {
        let (out, took) = signalled(signal, Duration::from_millis(1500), "10");
        assert_eq!(out.status.code(), Some(0), "{signal}: {}", stderr(&out));
        let s = json(&out);
        assert_eq!(s["exit_reason"], "stop requested", "{signal}");
        assert_eq!(s["supervisor_state"], "disarmed", "{signal}");
        let landing = landing_time_s(&s);
        assert!(
            took.as_secs_f64() < landing + 1.0,
            "{signal}: exited {took:?} after the signal, the landing took {landing} s"
        );
    }
    // Whatever --duration says.
    let (out, took) = signalled(Signal::SIGTERM, Duration::from_millis(2500), "999999");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(took < Duration::from_secs(10), "{took:?}");
}

#[test]
fn a_second_signal_cuts_and_exits_at_once_and_sigusr_is_ignored() {
    let _rt = exclusive();
    let child = spawn(&["run", "--config", "configs/sim.toml", "--json"]);
    std::thread::sleep(Duration::from_secs(3));
    kill(pid(&child), Signal::SIGUSR1).unwrap();
    kill(pid(&child), Signal::SIGUSR2).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    kill(pid(&child), Signal::SIGTERM).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    kill(pid(&child), Signal::SIGTERM).unwrap();
    let at = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        at.elapsed() < Duration::from_millis(500),
        "{:?}",
        at.elapsed()
    );
    // An operator's cut: motors at 0 V, a clean exit.
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let s = json(&out);
    assert_eq!(s["supervisor_state"], "fault");
    let t = transitions(&s);
    assert!(
        t.iter()
            .any(|(to, why)| to == "fault" && why == "second stop request"),
        "{t:?}"
    );
    assert!(stderr(&out).contains("signal ignored"), "{}", stderr(&out));
}

#[test]
fn a_frozen_loop_is_a_stall_failsafe_with_its_own_cause() {
    let _rt = exclusive();
    let dir = scratch("sigstop");
    let log = dir.join("stop.cbor");
    let child = spawn(&[
        "run",
        "--config",
        "configs/sim.toml",
        "--scenario",
        "hover",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    std::thread::sleep(Duration::from_secs(4));
    kill(pid(&child), Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_secs(1));
    kill(pid(&child), Signal::SIGCONT).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let s = json(&out);
    assert_eq!(s["exit_reason"], "loop stalled", "{s}");
    assert_eq!(s["supervisor_state"], "fault", "a second's stall cuts");
    let longest = s["longest_stall_s"].as_f64().unwrap();
    assert!((0.9..1.5).contains(&longest), "{longest}");
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(
        read.events
            .iter()
            .any(|e| e.kind == "fault" && e.detail == "loop stalled")
    );
    let last = read.ticks.last().unwrap();
    assert_eq!((last.v_f, last.v_b), (0.0, 0.0));
    // The log says so too: its summary shows the longest stall.
    let summary = heli(&["log", "summary", log.to_str().unwrap(), "--json"]);
    let from_log: Value = serde_json::from_str(&stdout(&summary)).unwrap();
    let logged = from_log["longest_stall_s"].as_f64().unwrap();
    assert!((longest - logged).abs() < 0.002, "{logged} vs {longest}");
}

#[test]
fn a_log_that_cannot_even_start_refuses_the_run() {
    let _rt = exclusive();
    for cmd in ["run", "sim"] {
        let out = heli(&[
            cmd,
            "--config",
            "configs/sim.toml",
            "--duration",
            "5",
            "--log",
            "/dev/full",
        ]);
        assert_eq!(out.status.code(), Some(4), "{cmd}: {}", stderr(&out));
        let err = stderr(&out);
        assert!(err.contains("/dev/full: cannot create the log"), "{err}");
        // Nothing flew: no state change, no summary.
        assert!(!err.contains("armed"), "{err}");
        assert!(out.stdout.is_empty(), "{}", stdout(&out));
    }
}

#[test]
fn durations_are_bounded_and_a_long_simulation_stays_small() {
    for cmd in ["run", "sim"] {
        let out = heli(&[cmd, "--duration", "1e300"]);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {}", stderr(&out));
        assert!(stderr(&out).contains("--duration"), "{}", stderr(&out));
    }
    // An hour of simulated flight, no log: the statistics stream, memory does not grow.
    let out = Command::new(env!("CARGO_BIN_EXE_heli"))
        .args([
            "sim",
            "--config",
            "configs/sim.toml",
            "--scenario",
            "hover",
            "--duration",
            "3600",
            "--json",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let usage =
        nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN).unwrap();
    let max_rss_mb = usage.max_rss() as f64 / 1024.0;
    eprintln!("heli sim --duration 3600: at most {max_rss_mb:.1} MB resident");
    assert!(max_rss_mb < 100.0, "{max_rss_mb} MB");
    assert_eq!(json(&out)["ticks"], 3_600_000);
}

#[test]
fn a_log_never_replaces_the_config_or_a_file_that_is_not_a_log() {
    let dir = scratch("log-paths");
    let cfg = write_config(&dir, "rig.toml", &sim_toml_with(""));
    let before = std::fs::read(&cfg).unwrap();
    let other = write_config(&dir, "notes.txt", "my notes\n");
    for log in [&cfg, &other] {
        for cmd in ["run", "sim"] {
            let out = heli(&[
                cmd,
                "--config",
                cfg.to_str().unwrap(),
                "--duration",
                "1",
                "--log",
                log.to_str().unwrap(),
            ]);
            assert_eq!(out.status.code(), Some(2), "{cmd} {}", stderr(&out));
            assert!(stderr(&out).contains("refusing"), "{}", stderr(&out));
        }
    }
    assert_eq!(std::fs::read(&cfg).unwrap(), before);
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "my notes\n");
    // A heli log of that name is replaced (a new run).
    let log = dir.join("run.cbor");
    for _ in 0..2 {
        let out = heli(&[
            "sim",
            "--scenario",
            "steps",
            "--duration",
            "1",
            "--log",
            log.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
}
