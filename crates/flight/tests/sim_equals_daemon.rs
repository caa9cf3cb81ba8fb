//! `heli sim` flies exactly the supervised loop the daemon flies: one configuration and
//! scenario, flown by the lockstep simulator and by the daemon's threads on a manual clock,
//! give the same log, tick for tick and bit for bit (estimates, references, integrators,
//! motor commands, supervisor states, the true state), with the same state changes; and the
//! injected faults end the same way in both.

use std::sync::Arc;
use std::sync::mpsc::Sender;

use heli_config::Config;
use heli_flight::rig::{Purpose, sim_rig, starts_in_flight};
use heli_flight::sim::SimOptions;
use heli_flight::{Preflight, preflight};
use heli_hal_sim::SimRig;
use heli_runtime::clock::ManualClock;
use heli_runtime::daemon::{self, DaemonSettings, DaemonSpec, LogOpener};
use heli_runtime::realtime::RealtimeSettings;
use heli_telemetry::{Log, LogWriter, TickRecord};

fn sim_toml(extra: &str) -> Config {
    let base = include_str!("../../../configs/sim.toml");
    Config::parse(&format!("{base}\n{extra}\n"), "sim.toml").expect("valid")
}

fn read(bytes: &[u8]) -> Log {
    heli_telemetry::read_log_from(bytes).expect("a log")
}

/// `heli sim --land`'s log of the flight.
fn lockstep(p: &Preflight, duration_s: f64) -> Log {
    let info = p.run_info(
        "sim",
        Some(duration_s),
        heli_flight::rig::sim_starts_in_flight(p),
    );
    let mut log = LogWriter::new(Vec::new(), &info, &p.config).unwrap();
    heli_flight::sim::simulate(
        p,
        SimOptions {
            duration_s,
            land_at_end: true,
            log: Some(&mut log),
            progress: None,
        },
    )
    .unwrap();
    read(&log.finish().unwrap())
}

/// Bytes the daemon's logger writes, sent when it closes the log.
struct Sink(Sender<Vec<u8>>, Vec<u8>);

impl std::io::Write for Sink {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.1.extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for Sink {
    fn drop(&mut self) {
        let _ = self.0.send(std::mem::take(&mut self.1));
    }
}

/// The daemon's log of the same flight: its control, logger and housekeeping threads, on
/// a clock that wakes exactly on every deadline (no real-time setup, no signals).
fn daemon_on_a_manual_clock(p: &Preflight, duration_s: f64) -> Log {
    let rig = sim_rig(p, Purpose::Flight);
    let in_flight = starts_in_flight(&rig);
    let flight = p.flight(Some(duration_s), in_flight);
    let (tx, rx) = std::sync::mpsc::channel();
    let info = p.run_info("run", Some(duration_s), in_flight);
    let config = p.config.clone();
    let opener: LogOpener<Sink> =
        Box::new(move |_| LogWriter::new(Sink(tx, Vec::new()), &info, &config));
    let report = daemon::run(DaemonSpec {
        rig,
        flight,
        clock: Arc::new(ManualClock::new(1_000_000_000)),
        joystick: None,
        stop_requests: None,
        advance_rig: Box::new(|rig: &mut SimRig, dt_s: f64| {
            rig.advance(dt_s);
            let mut x = [0.0; 6];
            x.copy_from_slice(rig.state().as_slice());
            Some(x)
        }),
        log: Some(opener),
        tap: None,
        settings: DaemonSettings {
            realtime: RealtimeSettings {
                priority: 0,
                cpu: None,
                lock_memory: false,
                prefault_stack_bytes: 0,
                cpu_dma_latency_us: None,
            },
            ring_capacity: 1 << 17,
            status_hz: 5.0,
            stall_logger: None,
            notify_systemd: false,
        },
    })
    .expect("runs");
    assert_eq!(report.control.missed_periods, 0);
    assert_eq!(report.control.dropped_records, 0);
    read(&rx.recv().expect("the log was closed"))
}

/// Every field of two records but the compute timings (the daemon measures them; lockstep
/// writes 0), bit for bit.
fn same(a: &TickRecord, b: &TickRecord) -> bool {
    let strip = |t: &TickRecord| TickRecord {
        timing_ns: [0; 5],
        ..*t
    };
    strip(a).values().map(f64::to_bits) == strip(b).values().map(f64::to_bits)
}

/// `heli replay` of `log` through its own configuration reproduces every record and event.
fn assert_replays(what: &str, log: &Log, config: &Config) {
    let prepared = heli_flight::replay::prepare(log, what, None).unwrap();
    assert_eq!(
        prepared.preflight.config.file, config.file,
        "{what}: config"
    );
    let r = prepared.replay(log);
    if let Some(m) = &r.first_mismatch {
        panic!("{what}: not reproduced: {m}");
    }
    assert_eq!(r.ticks.len(), log.ticks.len(), "{what}: ticks replayed");
    assert!(r.compared_fields > 40 * log.ticks.len() as u64);
}

fn assert_same_flight(what: &str, sim: &Log, run: &Log) {
    assert_eq!(sim.ticks.len(), run.ticks.len(), "{what}: tick count");
    if let Some(k) = (0..sim.ticks.len()).find(|&k| !same(&sim.ticks[k], &run.ticks[k])) {
        panic!(
            "{what}: tick {k} differs:\nsim {:?}\nrun {:?}",
            sim.ticks[k], run.ticks[k]
        );
    }
    let events = |log: &Log| -> Vec<(u64, u64, String, String)> {
        log.events
            .iter()
            .map(|e| (e.tick, e.time_s.to_bits(), e.kind.clone(), e.detail.clone()))
            .collect()
    };
    assert_eq!(events(sim), events(run), "{what}: events");
}

#[test]
fn the_simulator_and_the_daemon_fly_the_same_ticks() {
    for (scenario, duration_s, first_states) in [
        // From the table: arming, take-off, the pitch steps, the landing the time calls.
        (
            "report",
            21.0,
            ["armed", "flying", "landing", "disarmed"].as_slice(),
        ),
        // From the equilibrium: the supervisor in flight from the start, then the landing.
        ("steps", 16.0, ["landing", "disarmed"].as_slice()),
    ] {
        let p = preflight(&sim_toml(""), Some(scenario)).unwrap();
        let sim = lockstep(&p, duration_s);
        let run = daemon_on_a_manual_clock(&p, duration_s);
        assert_same_flight(scenario, &sim, &run);
        assert_replays(scenario, &sim, &p.config);
        assert_replays(scenario, &run, &p.config);
        let states: Vec<&str> = sim
            .events
            .iter()
            .filter(|e| e.kind == "transition")
            .map(|e| e.detail.as_str())
            .collect();
        assert_eq!(states, first_states, "{scenario}");
        let last = sim.ticks.last().unwrap();
        assert_eq!(
            (last.v_f, last.v_b),
            (0.0, 0.0),
            "{scenario}: landed, motors off"
        );
        // Pitch steps were flown (the estimates moved), not an idle rig compared with itself.
        assert!(
            sim.ticks.iter().any(|t| t.estimate[0] > 0.25),
            "{scenario}: no pitch step flown"
        );
        eprintln!(
            "{scenario}: {} ticks equal, {} events equal",
            sim.ticks.len(),
            sim.events.len()
        );
    }
}

#[test]
fn injected_faults_end_the_same_in_lockstep_and_in_the_daemon() {
    for (fault, reason, final_state) in [
        (
            "kind = \"thrust-loss\"\nat_s = 4.0\nmotor = \"back\"\nfactor = 0.5",
            "flight envelope",
            "disarmed",
        ),
        (
            "kind = \"encoder-freeze\"\nat_s = 4.0\naxis = \"pitch\"",
            "encoders implausible (pitch vs travel)",
            "fault",
        ),
        (
            "kind = \"encoder-jump\"\nat_s = 4.0\naxis = \"travel\"\ncounts = 500",
            "encoder jump",
            "fault",
        ),
    ] {
        let config = sim_toml(&format!("[[sim.faults]]\n{fault}"));
        let p = preflight(&config, Some("hover")).unwrap();
        let summary =
            heli_flight::sim::simulate(&p, SimOptions::<std::io::Sink>::for_duration(15.0))
                .unwrap();
        let ending = heli_flight::report::SimSummary::of(&summary).ending;
        assert_eq!(ending.exit_reason, reason, "{fault}");
        assert_eq!(ending.supervisor_state, final_state, "{fault}");
        assert_eq!(ending.exit_code, heli_flight::EXIT_RIG_FAULT, "{fault}");
        // Ended by the fault, not by the time.
        assert!(summary.ticks < 15_000, "{fault}: {} ticks", summary.ticks);
        // The daemon, on the same flight, the same way (tick for tick).
        let sim = lockstep(&p, 15.0);
        let run = daemon_on_a_manual_clock(&p, 15.0);
        assert_same_flight(fault, &sim, &run);
        assert_replays(fault, &sim, &p.config);
        assert_replays(fault, &run, &p.config);
        let last = run.ticks.last().unwrap();
        assert_eq!((last.v_f, last.v_b), (0.0, 0.0), "{fault}: motors at 0 V");
    }
}
