//! The writer allocates nothing per record in steady state: its block buffer is reused (it
//! runs on the daemon's logger thread and in the lockstep simulator).

mod common;

use heli_telemetry::{Event, EventKind, LogWriter};

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn writing_ticks_events_and_flushes_allocates_nothing_once_warm() {
    let (probe, n) = heli_alloc_counter::allocations_in(|| std::hint::black_box(vec![1u8]));
    assert!(n > 0, "the counter missed {probe:?}");

    let mut w = LogWriter::new(std::io::sink(), &common::info(), &common::config()).unwrap();
    let event = |i: u64| Event {
        tick: i,
        time_s: i as f64 * 1e-3,
        kind: EventKind::Fault,
        detail: "pitch encoder frozen, 3 ticks",
        value: 1.5,
    };
    let run = |w: &mut LogWriter<std::io::Sink>, from: u64, to: u64| {
        for i in from..to {
            w.write_tick(&common::record(i)).unwrap();
            if i % 7 == 0 {
                w.write_event(&event(i)).unwrap();
            }
            if i % 500 == 499 {
                w.flush().unwrap();
            }
        }
    };
    run(&mut w, 0, 200);
    let ((), n) = heli_alloc_counter::allocations_in(|| run(&mut w, 200, 20_200));
    assert_eq!(n, 0, "{n} allocations in 20000 ticks");
    w.finish().unwrap();
}
