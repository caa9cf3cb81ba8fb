//! Neither the host nor the emulated board allocates per tick after construction.

mod common;

use common::Bench;
use heli_emulators::BoardFaults;
use heli_hal::{MotorVolts, Rig};
use heli_hal_serial::SerialSettings;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn ticks_do_not_allocate_even_with_faults() {
    let faults = BoardFaults {
        drop_every_n: Some(5),
        corrupt_every_n: Some(7),
        stall_after_s: None,
    };
    let mut b = Bench::new(faults, SerialSettings::default());
    b.rig.arm().unwrap();
    b.tick().unwrap();
    let (_, n) = heli_alloc_counter::allocations_in(|| {
        for i in 0..300 {
            b.rig
                .write_motors(MotorVolts::new(2.0, f64::from(i) * 0.01))
                .unwrap();
            b.tick().unwrap();
        }
        // Watchdog trip and its Fault frame; reads of the tripped board are errors.
        for _ in 0..80 {
            let _ = b.tick();
        }
    });
    assert_eq!(n, 0);
    assert!(
        b.tick().is_err(),
        "the tripped board is an error while armed"
    );
    let st = b.rig.stats();
    assert!(
        st.crc_errors > 0 && st.sequence_gaps > 0 && st.faults == 1,
        "{st:?}"
    );
}
