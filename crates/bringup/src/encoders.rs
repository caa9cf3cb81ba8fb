//! [`EncoderWatch`]: live counts and angles while the axes are moved by hand.

use heli_control::Measurement;
use heli_hal::{EncoderCounts, MotorVolts, RigSample};

use crate::Procedure;

/// Watches the encoders for `duration_s` (or until stopped): the last counts and angles and
/// the range each axis was seen over. Moves no motor.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderWatch {
    duration_s: Option<f64>,
    last: Option<(EncoderCounts, Measurement)>,
    /// `(min, max)` per axis `[travel, pitch, elevation]`, rad.
    range_rad: [(f64, f64); 3],
}

impl EncoderWatch {
    /// A watch for `duration_s` (`None`: until stopped).
    pub fn new(duration_s: Option<f64>) -> Self {
        Self {
            duration_s,
            last: None,
            range_rad: [(f64::INFINITY, f64::NEG_INFINITY); 3],
        }
    }

    /// The last counts and angles, once there was a tick.
    pub fn last(&self) -> Option<(EncoderCounts, Measurement)> {
        self.last
    }

    /// The range each axis `[travel, pitch, elevation]` was seen over, `(min, max)` rad.
    pub fn range_rad(&self) -> [(f64, f64); 3] {
        self.range_rad
    }
}

impl Procedure for EncoderWatch {
    fn moves_motors(&self) -> bool {
        false
    }

    fn step(&mut self, t_s: f64, sample: &RigSample, m: &Measurement) -> Option<MotorVolts> {
        if self.duration_s.is_some_and(|d| t_s >= d) {
            return None;
        }
        for (k, v) in [m.lambda_rad, m.p_rad, m.e_rad].into_iter().enumerate() {
            self.range_rad[k].0 = self.range_rad[k].0.min(v);
            self.range_rad[k].1 = self.range_rad[k].1.max(v);
        }
        self.last = Some((sample.counts, *m));
        Some(MotorVolts::ZERO)
    }

    fn stop(&mut self) -> bool {
        false
    }
}
