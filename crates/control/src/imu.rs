//! The IMU as a measurement for the estimator: attitude from the accelerometer, Euler rates
//! from the gyro.

use heli_model::{State, idx};
use heli_protocol::imu::{accel_attitude, euler_rates, remap_to_heli};

/// One IMU measurement in the model's terms: `y_imu = [p, e, p_dot, e_dot]`, rad and rad/s.
///
/// The angles are those of gravity seen by the accelerometer (so they are absolute: no encoder
/// offsets), the rates the gyro's body rates turned into Euler rates. The accelerations of the
/// arm (centripetal, tangential) are not separated from gravity: they show up as angle error,
/// which `[imu] accel_angle_variance_rad2` has to cover.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuMeasurement {
    /// Pitch from the accelerometer, rad.
    pub p_rad: f64,
    /// Elevation from the accelerometer, rad.
    pub e_rad: f64,
    /// Pitch rate from the gyro, rad/s.
    pub p_dot_rad_per_s: f64,
    /// Elevation rate from the gyro, rad/s.
    pub e_dot_rad_per_s: f64,
}

/// The state indices of `y_imu = [p, e, p_dot, e_dot]`.
pub(crate) const IMU_STATE: [usize; 4] = [idx::P, idx::E, idx::P_DOT, idx::E_DOT];

impl ImuMeasurement {
    /// `y_imu = [p, e, p_dot, e_dot]`.
    pub fn as_array(&self) -> [f64; 4] {
        [
            self.p_rad,
            self.e_rad,
            self.p_dot_rad_per_s,
            self.e_dot_rad_per_s,
        ]
    }

    /// The measured quantities of a state (for simulation).
    pub fn from_state(x: &State) -> Self {
        Self {
            p_rad: x[idx::P],
            e_rad: x[idx::E],
            p_dot_rad_per_s: x[idx::P_DOT],
            e_dot_rad_per_s: x[idx::E_DOT],
        }
    }

    /// From an accelerometer (m/s²) and gyro (rad/s) reading in the *board* frame, as the HAL's
    /// `ImuSample` carries them: both remapped to the helicopter frame, pitch and elevation
    /// from gravity (`heli_protocol::imu::accel_attitude`), the pitch and elevation rates from
    /// the body rates (`heli_protocol::imu::euler_rates`).
    ///
    /// The Euler-rate transform needs the attitude: `attitude = Some((p, e))` uses those angles
    /// (rad; the estimator's, which are much less noisy than the accelerometer's), `None` the
    /// accelerometer's own.
    ///
    /// `None` if the accel vector gives no attitude (too short or not finite), the transform is
    /// singular (elevation near ±90°), or anything is not finite.
    pub fn from_board(
        accel_m_per_s2: [f32; 3],
        gyro_rad_per_s: [f32; 3],
        attitude: Option<(f64, f64)>,
    ) -> Option<Self> {
        let att = accel_attitude(remap_to_heli(accel_m_per_s2))?;
        let (p, e) = match attitude {
            Some((p, e)) if p.is_finite() && e.is_finite() => (p as f32, e as f32),
            Some(_) => return None,
            None => (att.pitch, att.elevation),
        };
        let rates = euler_rates(remap_to_heli(gyro_rad_per_s), p, e)?;
        let m = Self {
            p_rad: f64::from(att.pitch),
            e_rad: f64::from(att.elevation),
            p_dot_rad_per_s: f64::from(rates.pitch),
            e_dot_rad_per_s: f64::from(rates.elevation),
        };
        m.as_array().iter().all(|v| v.is_finite()).then_some(m)
    }
}
