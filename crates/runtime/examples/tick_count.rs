//! The daemon's control loop on the simulated rig, driven on a virtual clock (no sleeping),
//! for counting instructions per tick (`scripts/bench-tick.sh`): the real
//! [`ControlThread::run`] (wake, the simulated rig's physics step, read, estimate, supervise,
//! control, write, the record, the stage timings, the telemetry push, the status), flying the
//! scenario of a configuration for a given time. The ring holds every entry (nothing is
//! dropped, nothing drains it during the loop), so the loop's work is all that is counted
//! besides start-up; the script subtracts a short run from a long one.
//!
//!   tick_count CONFIG.toml SCENARIO SECONDS
//!
//! Prints the ticks run.

use std::sync::Arc;

use heli_config::Config;
use heli_flight::rig::{Purpose, sim_rig, starts_in_flight};
use heli_hal_sim::SimRig;
use heli_runtime::clock::ManualClock;
use heli_runtime::control::ControlThread;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, scenario, seconds] = args.as_slice() else {
        eprintln!("usage: tick_count CONFIG.toml SCENARIO SECONDS");
        std::process::exit(2);
    };
    let duration_s: f64 = seconds.parse().expect("SECONDS is a number");
    let text = std::fs::read_to_string(path).expect("the config is readable");
    let config = Config::parse(&text, path).expect("a valid config");
    let preflight = heli_flight::preflight(&config, Some(scenario)).expect("preflight passes");
    let rig = sim_rig(&preflight, Purpose::Flight);
    let flight = preflight.flight(Some(duration_s), starts_in_flight(&rig));
    let ticks = (duration_s * config.file.control_loop.rate_hz).ceil() as usize;
    // Room for every entry of a run that lands after its time (a short one does).
    let (producer, consumer) = rtrb::RingBuffer::new(2 * ticks + 20_000);
    let thread = ControlThread::new(
        rig,
        flight,
        Arc::new(ManualClock::new(1_000_000_000)),
        producer,
        Box::new(|rig: &mut SimRig, dt_s: f64| {
            rig.advance(dt_s);
            let mut x = [0.0; 6];
            x.copy_from_slice(rig.state().as_slice());
            Some(x)
        }),
    );
    let report = thread.run();
    assert_eq!(report.dropped_records, 0, "the ring dropped records");
    println!("{}", report.ticks);
    drop(consumer);
}
