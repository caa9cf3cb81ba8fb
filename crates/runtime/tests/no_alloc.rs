//! The control thread's loop allocates nothing: a counting global allocator watches a whole
//! run of the loop (arming, flying the steps, landing) on a manual clock.

mod common;

use std::sync::Arc;

use heli_runtime::clock::ManualClock;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn a_whole_run_of_the_loop_allocates_nothing() {
    let (probe, n) = heli_alloc_counter::allocations_in(|| std::hint::black_box(vec![1u8]));
    assert!(n > 0, "the counter missed {probe:?}");

    // 20 s: arming, the pitch steps at 5, 10 and 15 s, and the landing the time limit calls.
    let clock = Arc::new(ManualClock::new(1_000_000_000));
    let (thread, consumer) = common::thread(20.0, 40_000, Arc::clone(&clock));
    let (report, n) = heli_alloc_counter::allocations_in(|| thread.run());
    assert!(report.ticks > 19_000, "{} ticks", report.ticks);
    assert!(
        report.outcome.transitions.len() >= 4,
        "{:?}",
        report.outcome.transitions
    );
    assert_eq!(n, 0, "{n} allocations in {} ticks", report.ticks);
    drop(consumer);
}
