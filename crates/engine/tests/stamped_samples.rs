//! A rig whose board stamps its samples (the serial I/O board): a tick with no new sample
//! predicts instead of correcting with the old one, and a sample older than the tick (the
//! board and the host stalled together, the host woke first) is corrected at its own time and
//! predicted on, so that a late tick does not read as the rig stopping.

use heli_config::Config;
use heli_engine::NoClock;
use heli_hal::{EncoderCounts, HalError, MotorVolts, Rig, RigSample};
use heli_model::idx;

/// Travel turning at a constant rate; `board_time_us` is when the board took the sample the
/// next read returns, `stamped` whether it says so.
struct Turning {
    rate_rad_per_s: f64,
    board_time_us: u32,
    returned_us: Option<u32>,
    stamped: bool,
}

impl Rig for Turning {
    fn read(&mut self) -> Result<RigSample, HalError> {
        let lambda = self.rate_rad_per_s * f64::from(self.board_time_us) * 1e-6;
        let counts = EncoderCounts {
            travel: (lambda * 8192.0 / std::f64::consts::TAU).round() as i32,
            pitch: 0,
            elevation: 0,
        };
        let elapsed = self.returned_us.map(|p| self.board_time_us - p);
        self.returned_us = Some(self.board_time_us);
        Ok(RigSample {
            counts,
            imu: None,
            board_elapsed_us: if self.stamped { elapsed } else { None },
        })
    }
    fn write_motors(&mut self, _cmd: MotorVolts) -> Result<(), HalError> {
        Ok(())
    }
}

/// Flies 2 s of steady turning (one sample a period), then one tick 36 periods late that
/// reads a sample taken one period after the previous: returns the travel-rate estimate
/// before and after.
fn late_tick_with_an_old_sample(stamped: bool) -> (f64, f64) {
    let config = Config::parse("[sim]\nideal = true\n", "t.toml").unwrap();
    let gains = heli_gains::design(&config).unwrap();
    let mut control = heli_flight::settings::control_loop(&config, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let mut rig = Turning {
        rate_rad_per_s: -0.68,
        board_time_us: 0,
        returned_us: None,
        stamped,
    };
    let mut before = 0.0;
    for _ in 0..2000 {
        before = control.sense_over(&mut rig, &mut NoClock, 1).estimate[idx::LAMBDA_DOT];
        rig.board_time_us += 1000;
    }
    let after = control.sense_over(&mut rig, &mut NoClock, 36).estimate[idx::LAMBDA_DOT];
    (before, after)
}

#[test]
fn an_old_sample_after_a_stall_is_corrected_at_its_time_and_predicted_on() {
    let (before, after) = late_tick_with_an_old_sample(true);
    assert!((before + 0.68).abs() < 0.01, "{before}");
    assert!(
        (after - before).abs() < 0.02,
        "stamped: {before} -> {after}"
    );
    // Without the stamp the same read looks like 36 periods in which travel hardly moved.
    let (before, after) = late_tick_with_an_old_sample(false);
    assert!(
        (after - before).abs() > 0.2,
        "unstamped: {before} -> {after}"
    );
}

#[test]
fn no_new_sample_predicts_instead_of_correcting_with_the_old_one() {
    let config = Config::parse("[sim]\nideal = true\n", "t.toml").unwrap();
    let gains = heli_gains::design(&config).unwrap();
    let mut control = heli_flight::settings::control_loop(&config, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let mut rig = Turning {
        rate_rad_per_s: -0.68,
        board_time_us: 0,
        returned_us: None,
        stamped: true,
    };
    for _ in 0..2000 {
        control.sense_over(&mut rig, &mut NoClock, 1);
        rig.board_time_us += 1000;
    }
    // Five ticks without a new sample (the same one read again), then the board catches up.
    let mut rates = Vec::new();
    for _ in 0..5 {
        rates.push(control.sense_over(&mut rig, &mut NoClock, 1).estimate[idx::LAMBDA_DOT]);
    }
    assert!(rates.iter().all(|r| (r + 0.68).abs() < 0.01), "{rates:?}");
}
