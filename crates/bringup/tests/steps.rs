//! The bring-up steps through the driver on a manual clock against the nonlinear simulated
//! rig: the encoders are watched for their duration, the motor pulses tell a correctly wired
//! rig from a swapped one, the offsets come back from the IMU, and a step that drives the rig
//! out of the envelope is cut.

use std::sync::Arc;
use std::sync::atomic::AtomicU32;

use heli_bringup::{
    BringupError, EncoderWatch, Ended, Limits, MotorCheck, MotorName, OffsetsMeasurement,
    Procedure, PulseVerdict,
};
use heli_config::Config;
use heli_control::Measurement;
use heli_flight::settings;
use heli_hal::{MotorVolts, RigSample};
use heli_hal_sim::SimRig;
use heli_runtime::clock::ManualClock;
use heli_runtime::ticker::Ticker;

/// A rig at rest on the table, with its IMU, as `[plant]`/`[sim]` of `extra` say.
fn rig(extra: &str) -> (SimRig, Config) {
    let config = Config::parse(extra, "rig.toml").unwrap();
    let gains = heli_gains::design(&config).unwrap();
    let rig = SimRig::new(gains.plant, settings::sim_settings(&config, None))
        .with_imu(settings::sim_imu_settings(&config));
    (rig, config)
}

fn drive<P: Procedure>(
    rig: &mut SimRig,
    config: &Config,
    procedure: &mut P,
    zero_offsets: bool,
) -> Result<Ended, BringupError> {
    let gains = heli_gains::design(config).unwrap();
    let mut conversion = settings::encoder_conversion(config);
    if zero_offsets {
        conversion.offset_rad = [0.0; 3];
    }
    let mut ticker = Ticker::at_rate_hz(Arc::new(ManualClock::new(0)), 1000.0);
    heli_bringup::run(
        rig,
        &mut |rig: &mut SimRig, dt| rig.advance(dt),
        &mut ticker,
        &Limits {
            conversion,
            envelope: settings::supervisor_settings(config, &gains).envelope(),
        },
        &AtomicU32::new(0),
        procedure,
        &mut |_, _| {},
    )
}

#[test]
fn the_encoders_are_watched_for_their_duration() {
    let (mut rig, config) = rig("");
    let mut watch = EncoderWatch::new(Some(1.5));
    assert_eq!(
        drive(&mut rig, &config, &mut watch, false),
        Ok(Ended::Finished)
    );
    assert!((rig.time_s() - 1.5).abs() < 2e-3, "{}", rig.time_s());
    let (counts, m) = watch.last().unwrap();
    assert!(counts.elevation.abs() <= 2, "{counts:?}");
    // The table is where the elevation offset says.
    assert!((m.e_rad + 0.5).abs() < 0.01, "{m:?}");
    let [_, _, (lo, hi)] = watch.range_rad();
    assert!(lo <= hi && hi - lo < 0.01);
}

#[test]
fn offsets_come_back_from_the_imu_at_rest() {
    let (mut rig, config) = rig("[sim]\nrest_pitch_rad = 0.05\nrest_elevation_rad = -0.52\n");
    let mut m = OffsetsMeasurement::new(3.0, true);
    assert_eq!(drive(&mut rig, &config, &mut m, true), Ok(Ended::Finished));
    let r = m.result().expect("enough IMU readings");
    assert!(r.imu_readings >= 250, "{r:?}");
    // Counts are zeroed at rest, so the offsets are the resting angles.
    assert!((r.pitch_offset_rad() - 0.05).abs() < 0.005, "{r:?}");
    assert!((r.elevation_offset_rad() + 0.52).abs() < 0.005, "{r:?}");
}

/// A head that pitches in proportion to the motor difference, the wires swapped or not:
/// enough physics to tell a pulse's direction, none of the table's friction.
struct Seesaw {
    pitch_rad: f64,
    motors: MotorVolts,
    swapped: bool,
}

impl heli_hal::Rig for Seesaw {
    fn read(&mut self) -> Result<RigSample, heli_hal::HalError> {
        let counts = (self.pitch_rad * 4096.0 / std::f64::consts::TAU).round() as i32;
        Ok(RigSample {
            counts: heli_hal::EncoderCounts {
                pitch: counts,
                ..Default::default()
            },
            ..RigSample::default()
        })
    }
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), heli_hal::HalError> {
        self.motors = cmd;
        Ok(())
    }
}

fn pulses(swapped: bool) -> (MotorCheck, Seesaw) {
    let config = Config::parse("", "rig.toml").unwrap();
    let gains = heli_gains::design(&config).unwrap();
    let mut rig = Seesaw {
        pitch_rad: 0.0,
        motors: MotorVolts::ZERO,
        swapped,
    };
    let mut check = MotorCheck::new(1.5, 1.0, 1.0);
    let mut ticker = Ticker::at_rate_hz(Arc::new(ManualClock::new(0)), 1000.0);
    let ended = heli_bringup::run(
        &mut rig,
        &mut |rig: &mut Seesaw, dt| {
            let v_d = rig.motors.diff() * if rig.swapped { -1.0 } else { 1.0 };
            // 0.05 rad/s per volt of difference, back toward level when off.
            rig.pitch_rad += (0.05 * v_d - 2.0 * rig.pitch_rad) * dt;
        },
        &mut ticker,
        &Limits {
            conversion: settings::encoder_conversion(&config),
            envelope: settings::supervisor_settings(&config, &gains).envelope(),
        },
        &AtomicU32::new(0),
        &mut check,
        &mut |_, _| {},
    );
    assert_eq!(ended, Ok(Ended::Finished));
    (check, rig)
}

#[test]
fn the_motor_pulses_tell_the_direction_and_find_swapped_wires() {
    let (check, rig) = pulses(false);
    let verdicts: Vec<(MotorName, PulseVerdict)> =
        check.results().map(|r| (r.motor, r.verdict)).collect();
    assert_eq!(
        verdicts,
        [
            (MotorName::Front, PulseVerdict::Right),
            (MotorName::Back, PulseVerdict::Right),
            (MotorName::Front, PulseVerdict::Right),
            (MotorName::Back, PulseVerdict::Right),
        ]
    );
    assert_eq!(check.wrong().count(), 0);
    assert_eq!(rig.motors, MotorVolts::ZERO, "motors stopped at the end");
    let (check, _) = pulses(true);
    assert_eq!(
        check.wrong().collect::<Vec<_>>(),
        [
            MotorName::Front,
            MotorName::Back,
            MotorName::Front,
            MotorName::Back
        ]
    );
}

/// Full voltage on both motors until something stops it.
struct Runaway;

impl Procedure for Runaway {
    fn moves_motors(&self) -> bool {
        true
    }
    fn step(&mut self, t_s: f64, _: &RigSample, _: &Measurement) -> Option<MotorVolts> {
        (t_s < 30.0).then_some(MotorVolts::new(5.0, 5.0))
    }
    fn stop(&mut self) -> bool {
        false
    }
}

#[test]
fn leaving_the_envelope_cuts_the_motors() {
    let (mut rig, config) = rig("");
    let ended = drive(&mut rig, &config, &mut Runaway, false);
    let Err(BringupError::Envelope(m)) = ended else {
        panic!("{ended:?}");
    };
    assert!(m.e_rad > 0.5, "{m:?}");
    assert_eq!(rig.commanded_motor_volts(), MotorVolts::ZERO);
}
