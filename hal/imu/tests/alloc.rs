//! Neither the host nor the emulated Arduino allocates per poll after construction, through
//! replies, timeouts, truncated and non-finite replies.

mod common;

use common::Bench;
use heli_emulators::ImuFaults;
use heli_hal_imu::ImuSettings;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn polls_do_not_allocate_even_with_faults() {
    let (v, n) = heli_alloc_counter::allocations_in(|| std::hint::black_box(vec![1u8, 2]));
    assert!(n > 0, "the counter missed {v:?}");
    let mut b = Bench::new(
        ImuSettings::default(),
        common::emulator_settings(),
        ImuFaults {
            ignore_every_n: Some(5),
            truncate_every_n: Some(7),
            non_finite_every_n: Some(3),
        },
    );
    b.tick().unwrap();
    let (_, n) = heli_alloc_counter::allocations_in(|| {
        for k in 0..5000u32 {
            b.state[0] = 0.2 * (f64::from(k) * 1e-3).sin();
            std::hint::black_box(b.tick().unwrap());
        }
    });
    assert_eq!(n, 0);
    let (st, em) = (b.port.stats(), b.emu.stats());
    assert!(
        st.replies > 100 && st.timeouts > 10 && st.bad_replies > 10,
        "{st:?} {em:?}"
    );
    assert!(em.truncated > 0 && em.ignored > 0, "{em:?}");
}
