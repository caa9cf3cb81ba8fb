//! `heli sim` as a user runs it: logs, determinism, refusals.

mod common;

use common::{heli, scratch, stderr, stdout, write_config};

#[test]
fn the_same_seed_gives_a_byte_identical_log_and_another_seed_does_not() {
    let dir = scratch("determinism");
    let run = |name: &str, config: &str| {
        let log = dir.join(name);
        let args = [
            "sim",
            "--config",
            config,
            "--scenario",
            "report",
            "--duration",
            "8",
            "--log",
            log.to_str().unwrap(),
        ];
        let out = heli(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        std::fs::read(log).unwrap()
    };
    let a = run("a.cbor", "configs/sim.toml");
    let b = run("b.cbor", "configs/sim.toml");
    assert!(
        a.len() > 8000 * 100,
        "a log of 8000 ticks: {} bytes",
        a.len()
    );
    assert!(a == b, "two runs of one config and seed differ");
    let other = write_config(
        &dir,
        "seed.toml",
        &std::fs::read_to_string(common::root().join("configs/sim.toml"))
            .unwrap()
            .replace("seed = 1 ", "seed = 2 "),
    );
    let c = run("c.cbor", other.to_str().unwrap());
    assert!(a != c, "another seed gave the same noise");
}

#[test]
fn the_log_holds_every_tick_with_the_config_and_reads_back() {
    let dir = scratch("logread");
    let log = dir.join("run.cbor");
    let out = heli(&[
        "sim",
        "--config",
        "configs/sim.toml",
        "--scenario",
        "steps",
        "--duration",
        "3",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let read = heli_telemetry::read_log(&log).unwrap();
    assert!(!read.truncated);
    assert_eq!(read.ticks.len(), 3000);
    assert_eq!(read.header.source, "sim");
    assert_eq!(read.header.loop_rate_hz, 1000.0);
    assert!(read.header.program.starts_with("heli "));
    // The whole config is in the header, defaults filled in.
    let config = read.header.config.as_map().expect("config map");
    let lqr_i = config
        .iter()
        .find(|(k, _)| k.as_text() == Some("lqr_i"))
        .expect("lqr_i section");
    assert!(lqr_i.1.as_map().is_some());
    assert!(read.events.iter().any(|e| e.kind == "end"));
    let last = read.ticks.last().unwrap();
    assert_eq!(last.tick, 2999);
    assert!((last.time_s - 2.999).abs() < 1e-9);
    assert!(
        last.truth.iter().all(|v| v.is_finite()),
        "the simulator logs the true state"
    );
    // steps starts at the equilibrium: the elevation reads level (counts from the table).
    let first = read.ticks[0];
    assert!(first.measured[1].abs() < 0.01, "{first:?}");
    assert!(
        first.counts[2] < 0,
        "elevation counts run negative as the arm rises: {first:?}"
    );

    // A log cut off mid-record still reads, up to the cut.
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.join("cut.cbor");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3 + 7]).unwrap();
    let partial = heli_telemetry::read_log(&cut).unwrap();
    assert!(partial.truncated);
    assert!(partial.ticks.len() > 1500 && partial.ticks.len() < 3000);
    let bits = |t: &heli_telemetry::TickRecord| t.values().map(f64::to_bits);
    assert!(
        partial
            .ticks
            .iter()
            .zip(&read.ticks)
            .all(|(a, b)| bits(a) == bits(b))
    );
}

#[test]
fn json_summary_has_the_documented_keys() {
    let out = heli(&[
        "sim",
        "--config",
        "configs/sim.toml",
        "--scenario",
        "steps",
        "--duration",
        "12",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    for key in [
        "duration_s",
        "ticks",
        "wall_s",
        "speed",
        "tracking",
        "max_abs_pitch",
        "max_abs_elevation",
        "saturated_fraction",
        "final_state",
    ] {
        assert!(s.get(key).is_some(), "no {key} in {s}");
    }
    assert_eq!(s["ticks"], 12000);
    assert_eq!(s["final_state"].as_array().unwrap().len(), 6);
    let step = &s["tracking"]["pitch"]["steps"][0];
    for key in ["t0", "target", "rise_s", "overshoot", "final_error"] {
        assert!(step.get(key).is_some(), "no {key} in {step}");
    }
    assert!(s["tracking"]["elevation_rate"]["rms"].is_number());
    assert!(
        s["speed"].as_f64().unwrap() > 1.0,
        "lockstep runs faster than real time"
    );
}

#[test]
fn a_config_that_cannot_be_flown_is_refused_before_the_run() {
    let dir = scratch("unflyable");
    let log = dir.join("never.cbor");
    for (text, key) in [
        (
            "[observer]\nmeasured = [\"p\", \"e\"]\n",
            "observer.measured",
        ),
        (
            "[estimator]\nkind = \"kalman\"\n[observer]\nmeasured = [\"p\", \"e\"]\n",
            "observer.measured",
        ),
        ("[observer]\npoles = [-10, -20]\n", "observer.poles"),
        ("[control]\nmode = \"lqr-j\"\n", "control.mode"),
        ("[lqr_i]\nr = [0, 0.1]\n", "lqr_i.r"),
    ] {
        let cfg = write_config(&dir, "bad.toml", text);
        let out = heli(&[
            "sim",
            "--config",
            cfg.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(2), "{text}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(&format!("key `{key}`")),
            "{text}: {}",
            stderr(&out)
        );
        assert!(
            !log.exists(),
            "{text}: a log was created for a run that never started"
        );
    }
    let out = heli(&["sim", "--scenario", "no-such-thing"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("steps, report, hover"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn scenario_files_fly() {
    let dir = scratch("scenario");
    let file = write_config(
        &dir,
        "wave.toml",
        "name = \"wave\"\nduration_s = 6\nstart = \"hover\"\nelevation = \"rate\"\n[[segment]]\nfrom_s = 1\nto_s = 4\npitch_rad = 0.2\n",
    );
    let out = heli(&[
        "sim",
        "--config",
        "configs/sim.toml",
        "--scenario",
        file.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(s["scenario"], "wave");
    assert_eq!(s["ticks"], 6000);
    assert_eq!(s["tracking"]["pitch"]["steps"][0]["target"], 0.2);
}

#[test]
fn a_fault_ends_the_simulation_as_it_ends_the_daemon_with_exit_3() {
    let dir = scratch("sim-fault");
    let cfg = write_config(
        &dir,
        "jump.toml",
        &common::sim_toml_with(
            "[[sim.faults]]\nkind = \"encoder-jump\"\nat_s = 4.0\naxis = \"travel\"\ncounts = 500",
        ),
    );
    let log = dir.join("jump.cbor");
    let out = heli(&[
        "sim",
        "--config",
        cfg.to_str().unwrap(),
        "--scenario",
        "hover",
        "--duration",
        "15",
        "--json",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let s: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(s["exit_reason"], "encoder jump");
    assert_eq!(s["supervisor_state"], "fault");
    assert_eq!(s["exit_code"], 3);
    // Cut within a tick of the jump, and the run ends there.
    let read = heli_telemetry::read_log(&log).unwrap();
    let fault = read.events.iter().find(|e| e.kind == "fault").unwrap();
    assert!((fault.time_s - 4.0).abs() < 0.01, "{}", fault.time_s);
    assert!(s["ticks"].as_u64().unwrap() < 4100, "{}", s["ticks"]);
    let last = read.ticks.last().unwrap();
    assert_eq!((last.v_f, last.v_b), (0.0, 0.0));
    assert!(
        stderr(&out).contains("heli sim: encoder jump"),
        "{}",
        stderr(&out)
    );
}
