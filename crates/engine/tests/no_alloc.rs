//! One control period allocates nothing: a counting global allocator watches steady-state
//! ticks of the engine against the simulated rig, for every mode and estimator.

#![allow(unsafe_code)] // The counting allocator is the one unsafe thing here; see SAFETY below.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use heli_config::Config;
use heli_control::{ElevationRef, References};
use heli_engine::{ControlLoop, Drive, NoClock};
use heli_hal_sim::{SimRig, SimSettings};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is an atomic
// and allocates nothing itself.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout contract is passed on as is.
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
        // SAFETY: as for alloc and dealloc.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_ticks_allocate_nothing() {
    // One test function: the counter is global, and tests run on threads in parallel.
    // First prove the counter can fail the test.
    COUNTING.store(true, Ordering::SeqCst);
    let v: Vec<u64> = std::hint::black_box(vec![1, 2, 3]);
    COUNTING.store(false, Ordering::SeqCst);
    assert!(
        ALLOCATIONS.load(Ordering::SeqCst) > 0,
        "the counter missed {v:?}"
    );
    let mut checked = 0;
    for mode in ["feedforward", "pd", "pd-travel", "lqr", "lqr-i"] {
        for (kind, measured) in [
            ("derivative", "[\"p\", \"e\", \"lambda\"]"),
            ("luenberger", "[\"e\", \"lambda\"]"),
            ("kalman", "[\"p\", \"e\", \"lambda\"]"),
        ] {
            let poles = if measured.contains('p') {
                "[-150, -155, -130, -135, -140, -145]"
            } else {
                "[-8, -9, -10, -11, -30, -35]"
            };
            let text = format!(
                "[control]\nmode = \"{mode}\"\n[estimator]\nkind = \"{kind}\"\n[observer]\nmeasured = {measured}\npoles = {poles}\n"
            );
            let config = Config::parse(&text, "test.toml").expect("valid");
            let gains = heli_gains::design(&config).expect("designs");
            let mut control = ControlLoop::new(&config, &gains).expect("builds");
            let mut rig = SimRig::new(gains.plant, SimSettings::default());
            let mut clock = NoClock;
            let dt = control.period_s();
            let refs = [
                References {
                    elevation: ElevationRef::Angle(0.0),
                    ..References::default()
                },
                References {
                    pitch_rad: 0.2,
                    elevation: ElevationRef::Rate(0.05),
                    travel_rate_rad_per_s: 0.1,
                    joystick_xy: [0.1, 0.2],
                },
            ];
            // Warm up (lift-off, first reset) outside the count.
            for k in 0..500 {
                control.tick(&mut rig, &refs[0], k as f64 * dt, Drive::Fly, &mut clock);
                rig.advance(dt);
            }
            ALLOCATIONS.store(0, Ordering::SeqCst);
            COUNTING.store(true, Ordering::SeqCst);
            for k in 500..5500u32 {
                let r = &refs[(k / 1000 % 2) as usize];
                let drive = if k % 2000 == 1999 {
                    Drive::Idle
                } else {
                    Drive::Fly
                };
                let outcome = control.tick(&mut rig, r, f64::from(k) * dt, drive, &mut clock);
                std::hint::black_box(outcome);
                rig.advance(dt);
            }
            COUNTING.store(false, Ordering::SeqCst);
            let n = ALLOCATIONS.load(Ordering::SeqCst);
            assert_eq!(n, 0, "{mode} with {kind}: {n} allocations in 5000 ticks");
            checked += 1;
        }
    }
    assert_eq!(checked, 15);
}
