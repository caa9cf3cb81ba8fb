//! A control thread on the simulated rig for the runtime's tests.

#![allow(dead_code)]

use std::sync::Arc;

use heli_config::Config;
use heli_engine::supervisor::Supervisor;
use heli_engine::{ReferenceSource, SupervisedLoop};
use heli_hal_sim::{SimRig, SimSettings, Start};
use heli_runtime::clock::ManualClock;
use heli_runtime::control::ControlThread;
use heli_scenario::Scenario;
use heli_telemetry::Entry;

pub fn config() -> Config {
    Config::parse("[sim]\nstart = \"hover\"\n", "test.toml").expect("valid")
}

/// Parts of a daemon on the simulated rig, hovering, with a manual clock.
pub struct Parts {
    pub rig: SimRig,
    pub flight: SupervisedLoop,
}

/// The rig (starting at the equilibrium) and the flight of the `steps` scenario for
/// `duration_s`, the supervisor disarmed.
pub fn parts(duration_s: f64) -> Parts {
    parts_flying(duration_s, Scenario::steps())
}

/// [`parts`] flying `scenario`.
pub fn parts_flying(duration_s: f64, scenario: Scenario) -> Parts {
    let config = config();
    let gains = heli_gains::design(&config).expect("designs");
    let (control, _) = heli_flight::settings::control_loop(&config, &gains).expect("builds");
    let supervisor = Supervisor::new(heli_flight::settings::supervisor_settings(&config, &gains));
    let settings = SimSettings {
        start: Start::Hover,
        ..SimSettings::default()
    };
    Parts {
        rig: SimRig::new(gains.plant, settings),
        flight: SupervisedLoop::new(
            control,
            supervisor,
            ReferenceSource {
                scenario,
                joystick_scale: [0.5, 0.3],
            },
            Some(duration_s),
        ),
    }
}

pub fn advance_rig() -> heli_runtime::control::AdvanceRig<SimRig> {
    Box::new(|rig: &mut SimRig, dt: f64| {
        rig.advance(dt);
        let mut x = [0.0; 6];
        x.copy_from_slice(rig.state().as_slice());
        Some(x)
    })
}

/// A control thread for `duration_s` on a manual clock, with a ring of `capacity`.
pub fn thread(
    duration_s: f64,
    capacity: usize,
    clock: Arc<ManualClock>,
) -> (ControlThread<SimRig, ManualClock>, rtrb::Consumer<Entry>) {
    let p = parts(duration_s);
    let (producer, consumer) = rtrb::RingBuffer::new(capacity);
    let t = ControlThread::new(p.rig, p.flight, clock, producer, advance_rig());
    (t, consumer)
}
