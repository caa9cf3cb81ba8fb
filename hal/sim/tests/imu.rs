//! The simulated rig's optional IMU: rate, fresh flag, attitude, and an unchanged encoder
//! noise stream.

use heli_hal::{MotorVolts, Rig};
use heli_hal_sim::{SimImuSettings, SimRig, SimSettings, Start, imu_reading};
use heli_model::{Params, Plant, Preset, Thrust, idx};
use heli_protocol::imu::{accel_attitude, remap_to_heli};

const DT: f64 = 0.001;

fn plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

fn hover() -> SimSettings {
    SimSettings {
        start: Start::Hover,
        seed: 11,
        ..SimSettings::default()
    }
}

#[test]
fn without_imu_nothing_is_reported() {
    let mut rig = SimRig::new(plant(), hover());
    assert!(rig.imu_settings().is_none());
    assert!(rig.read().unwrap().imu.is_none());
}

#[test]
fn fresh_readings_come_at_the_configured_rate() {
    let settings = SimImuSettings {
        rate_hz: 100.0,
        ..SimImuSettings::default()
    };
    let mut rig = SimRig::new(plant(), hover()).with_imu(settings);
    assert_eq!(rig.imu_settings(), Some(&settings));
    let mut fresh_ticks = Vec::new();
    let mut last = None;
    for k in 0..1000 {
        let s = rig.read().unwrap().imu.expect("the rig has an IMU");
        if s.fresh {
            fresh_ticks.push(k);
        } else {
            // A stale sample repeats the last fresh one.
            assert_eq!(Some(imu_reading(&s)), last);
        }
        last = Some(imu_reading(&s));
        rig.advance(DT);
    }
    assert_eq!(fresh_ticks.len(), 100);
    assert!(
        fresh_ticks.iter().enumerate().all(|(i, &k)| k == 10 * i),
        "{fresh_ticks:?}"
    );
}

#[test]
fn reads_slower_than_the_imu_rate_give_no_burst() {
    let mut rig = SimRig::new(plant(), hover()).with_imu(SimImuSettings {
        rate_hz: 1000.0,
        ..SimImuSettings::default()
    });
    assert!(rig.read().unwrap().imu.unwrap().fresh);
    for _ in 0..50 {
        rig.advance(0.01);
        assert!(rig.read().unwrap().imu.unwrap().fresh);
        // Read again at the same time: nothing new (ten readings were missed, not queued).
        assert!(!rig.read().unwrap().imu.unwrap().fresh);
    }
    rig.advance(0.001);
    assert!(rig.read().unwrap().imu.unwrap().fresh);
}

#[test]
fn the_encoder_noise_stream_does_not_change_with_an_imu() {
    let mut plain = SimRig::new(plant(), hover());
    let mut with = SimRig::new(plant(), hover()).with_imu(SimImuSettings::default());
    for k in 0..2000 {
        let cmd = MotorVolts::new(3.8 + 0.3 * f64::from(k % 7), 3.6);
        plain.write_motors(cmd).unwrap();
        with.write_motors(cmd).unwrap();
        assert_eq!(plain.read().unwrap().counts, with.read().unwrap().counts);
        plain.advance(DT);
        with.advance(DT);
    }
    assert_eq!(plain.state(), with.state());
}

#[test]
fn the_imu_sees_the_true_attitude_within_its_noise() {
    let mut rig = SimRig::new(plant(), hover()).with_imu(SimImuSettings {
        rate_hz: 1000.0,
        accel_noise_m_per_s2: 0.0,
        gyro_noise_rad_per_s: 0.0,
        seed: 1,
    });
    for k in 0..1500 {
        rig.write_motors(MotorVolts::new(4.0, 3.3 + 0.1 * f64::from(k % 3)))
            .unwrap();
        let imu = rig.read().unwrap().imu.unwrap();
        let x = rig.state();
        let att = accel_attitude(remap_to_heli(imu.accel_m_per_s2)).unwrap();
        assert!((f64::from(att.pitch) - x[idx::P]).abs() < 1e-5);
        assert!((f64::from(att.elevation) - x[idx::E]).abs() < 1e-5);
        rig.advance(DT);
    }
    assert!(
        rig.state()[idx::P].abs() > 0.05,
        "the head should have pitched"
    );
}
