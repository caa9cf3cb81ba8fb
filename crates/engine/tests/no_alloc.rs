//! One control period allocates nothing: a counting global allocator watches steady-state
//! ticks of the engine against the simulated rig, for every mode and estimator.

use heli_config::Config;
use heli_control::{ElevationRef, References};
use heli_engine::{Drive, NoClock};
use heli_hal_sim::{SimRig, SimSettings};

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

#[test]
fn steady_state_ticks_allocate_nothing() {
    // First prove the counter can fail the test.
    let (v, n) = heli_alloc_counter::allocations_in(|| std::hint::black_box(vec![1u64, 2, 3]));
    assert!(n > 0, "the counter missed {v:?}");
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
            let mut control = heli_flight::settings::control_loop(&config, &gains)
                .map(|(c, _)| c)
                .expect("builds");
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
            let ((), n) = heli_alloc_counter::allocations_in(|| {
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
            });
            assert_eq!(n, 0, "{mode} with {kind}: {n} allocations in 5000 ticks");
            checked += 1;
        }
    }
    assert_eq!(checked, 15);
}
