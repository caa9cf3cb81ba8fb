//! The log's writer thread: a log that cannot be written ends the flight with the error (the
//! flight neither hangs on the full ring nor loses the error), and a log that can is
//! complete, in order, the same bytes on every run.

use heli_config::Config;
use heli_flight::sim::SimOptions;
use heli_scenario::Scenario;
use heli_telemetry::{LogWriter, RunInfo};

fn config() -> Config {
    Config::parse(include_str!("../../../configs/sim.toml"), "sim.toml").expect("valid")
}

fn info() -> RunInfo {
    RunInfo {
        source: "sim",
        program: "test".into(),
        loop_rate_hz: 1000.0,
        estimator: None,
        realtime: None,
        flight: None,
    }
}

/// `steps` on `config` for `duration_s`, into `log` if given.
fn fly<W: std::io::Write + Send>(
    config: &Config,
    duration_s: f64,
    land_at_end: bool,
    log: Option<&mut LogWriter<W>>,
) -> Result<heli_flight::sim::Summary, heli_flight::Failure> {
    heli_flight::sim::run(
        config,
        &Scenario::steps(),
        SimOptions {
            duration_s,
            land_at_end,
            log,
            progress: None,
        },
    )
}

/// Takes the header, then fails every write once `room` bytes have gone.
struct Failing {
    room: usize,
}

impl std::io::Write for Failing {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        if b.len() > self.room {
            return Err(std::io::Error::other("the disk is full"));
        }
        self.room -= b.len();
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_failing_log_ends_the_flight_with_its_error() {
    let config = config();
    let mut log = LogWriter::new(Failing { room: 200_000 }, &info(), &config).expect("header");
    let err = fly(&config, 20.0, false, Some(&mut log)).expect_err("the log fails");
    assert!(err.message.contains("the disk is full"), "{err:?}");
}

#[test]
fn the_log_is_complete_and_the_same_every_run() {
    let config = config();
    let fly = || {
        let mut log = LogWriter::new(Vec::new(), &info(), &config).expect("header");
        let summary = fly(&config, 6.0, false, Some(&mut log)).expect("flies");
        (summary.ticks, log.finish().expect("written"))
    };
    let (ticks, a) = fly();
    let (_, b) = fly();
    assert_eq!(a, b, "the same bytes");
    let read = heli_telemetry::read_log_from(&a[..]).expect("reads");
    assert_eq!(read.ticks.len() as u64, ticks);
    for (k, t) in read.ticks.iter().enumerate() {
        assert_eq!(t.tick, k as u64, "in order");
    }
    assert!(!read.truncated);
    assert_eq!(read.events.last().map(|e| e.kind.as_str()), Some("end"));
}

#[test]
fn the_figures_are_the_same_with_the_log_as_without() {
    // With a log the statistics are kept on the log's thread, from the records it takes off
    // the ring; without, on the flight's. A flight with steps, a landing and its events.
    let config = config();
    let fly = |logged: bool| {
        let mut log = LogWriter::new(Vec::new(), &info(), &config).expect("header");
        let summary = fly(&config, 12.0, true, logged.then_some(&mut log)).expect("flies");
        (summary.ticks, summary.metrics)
    };
    let (ticks_logged, logged) = fly(true);
    let (ticks, bare) = fly(false);
    assert_eq!(ticks_logged, ticks);
    assert!(ticks > 10_000, "{ticks}");
    assert!(!logged.tracking.pitch.steps.is_empty(), "{logged:?}");
    assert_eq!(logged, bare);
}
