//! The control thread's loop allocates nothing: a counting global allocator watches a whole
//! run of the loop (arming, flying the steps, landing) on a manual clock.

#![allow(unsafe_code)] // The counting allocator; see SAFETY below.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use heli_runtime::clock::ManualClock;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator; the counters are atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_whole_run_of_the_loop_allocates_nothing() {
    COUNTING.store(true, Ordering::SeqCst);
    let probe: Vec<u8> = std::hint::black_box(vec![1]);
    COUNTING.store(false, Ordering::SeqCst);
    assert!(
        ALLOCATIONS.load(Ordering::SeqCst) > 0,
        "the counter missed {probe:?}"
    );

    // 20 s: arming, the pitch steps at 5, 10 and 15 s, and the landing the time limit calls.
    let clock = Arc::new(ManualClock::new(1_000_000_000));
    let (thread, consumer) = common::thread(20.0, 40_000, Arc::clone(&clock));
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let report = thread.run(1000.0);
    COUNTING.store(false, Ordering::SeqCst);
    let n = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(report.ticks > 19_000, "{} ticks", report.ticks);
    assert!(report.transitions.len() >= 4, "{:?}", report.transitions);
    assert_eq!(n, 0, "{n} allocations in {} ticks", report.ticks);
    drop(consumer);
}
