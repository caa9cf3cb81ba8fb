//! [`OffsetsMeasurement`]: the resting pitch and elevation as `[encoders]` offsets.

use heli_control::Measurement;
use heli_hal::{ImuSample, MotorVolts, RigSample};

use crate::Procedure;

/// The offsets found: `offset = true angle at rest - encoder angle at rest`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetsResult {
    /// Mean encoder pitch at rest, without offsets, rad.
    pub encoder_pitch_rad: f64,
    /// Mean encoder elevation at rest, without offsets, rad.
    pub encoder_elevation_rad: f64,
    /// The true pitch at rest (the IMU's, or 0 held level), rad.
    pub true_pitch_rad: f64,
    /// The true elevation at rest, rad.
    pub true_elevation_rad: f64,
    /// IMU readings averaged (0: held level by hand).
    pub imu_readings: u64,
}

impl OffsetsResult {
    /// `[encoders] pitch_offset_rad`.
    pub fn pitch_offset_rad(&self) -> f64 {
        self.true_pitch_rad - self.encoder_pitch_rad
    }

    /// `[encoders] elevation_offset_rad`.
    pub fn elevation_offset_rad(&self) -> f64 {
        self.true_elevation_rad - self.encoder_elevation_rad
    }
}

/// Fewest IMU readings an average is made of.
pub const MIN_IMU_READINGS: u64 = 10;

/// Averages the encoders (converted without offsets) over `average_s`, and the attitude of
/// the IMU's gravity vector over the fresh readings in that time; without an IMU the arm is
/// held level by hand (true angles 0). Moves no motor.
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetsMeasurement {
    average_s: f64,
    with_imu: bool,
    encoder_sum: (f64, f64, u64),
    imu_sum: (f64, f64, u64),
}

/// Pitch and elevation of gravity as the IMU sees it (helicopter frame), rad.
fn imu_attitude(imu: &ImuSample) -> Option<(f64, f64)> {
    let a = heli_protocol::imu::remap_to_heli(imu.accel_m_per_s2);
    heli_protocol::imu::accel_attitude(a)
        .map(|att| (f64::from(att.pitch), f64::from(att.elevation)))
}

impl OffsetsMeasurement {
    /// An average over `average_s`, from the IMU (`with_imu`) or held level by hand.
    pub fn new(average_s: f64, with_imu: bool) -> Self {
        Self {
            average_s,
            with_imu,
            encoder_sum: (0.0, 0.0, 0),
            imu_sum: (0.0, 0.0, 0),
        }
    }

    /// IMU readings so far.
    pub fn imu_readings(&self) -> u64 {
        self.imu_sum.2
    }

    /// The offsets, or `None` when the IMU gave fewer than [`MIN_IMU_READINGS`] readings.
    pub fn result(&self) -> Option<OffsetsResult> {
        let (p, e, n) = self.encoder_sum;
        let n = n.max(1) as f64;
        let (true_pitch_rad, true_elevation_rad, imu_readings) = if self.with_imu {
            let (p, e, k) = self.imu_sum;
            if k < MIN_IMU_READINGS {
                return None;
            }
            (p / k as f64, e / k as f64, k)
        } else {
            (0.0, 0.0, 0)
        };
        Some(OffsetsResult {
            encoder_pitch_rad: p / n,
            encoder_elevation_rad: e / n,
            true_pitch_rad,
            true_elevation_rad,
            imu_readings,
        })
    }
}

impl Procedure for OffsetsMeasurement {
    fn moves_motors(&self) -> bool {
        false
    }

    fn step(&mut self, t_s: f64, sample: &RigSample, m: &Measurement) -> Option<MotorVolts> {
        if t_s >= self.average_s {
            return None;
        }
        self.encoder_sum.0 += m.p_rad;
        self.encoder_sum.1 += m.e_rad;
        self.encoder_sum.2 += 1;
        if let Some(imu) = sample.imu.filter(|i| i.fresh)
            && let Some((p, e)) = imu_attitude(&imu)
        {
            self.imu_sum.0 += p;
            self.imu_sum.1 += e;
            self.imu_sum.2 += 1;
        }
        Some(MotorVolts::ZERO)
    }

    fn stop(&mut self) -> bool {
        false
    }
}
