//! A simulated IMU: what the lab's MPU-9250 on the helicopter head reports at a plant state.
//!
//! [`imu_from_state`] is the inverse of the conventions of `heli_protocol::imu` (see its module
//! docs): in the helicopter frame the accelerometer reads the specific force of gravity
//! `a = g (sin θ, -sin φ cos θ, -cos φ cos θ)` with pitch `φ = p` and elevation `θ = e`, and the
//! gyro reads the body rates that the ZYX Euler rates `(φ̇, θ̇, ψ̇) = (p_dot, e_dot, lambda_dot)`
//! give; both are then rotated into the board frame with the transpose of
//! [`HELI_FROM_BOARD`] (the remap is orthogonal). So, without noise,
//! `accel_attitude(remap_to_heli(accel))` gives back `(p, e)` and
//! `euler_rates(remap_to_heli(gyro), p, e)` gives back `(p_dot, e_dot, lambda_dot)`, to `f32`
//! rounding.
//!
//! Simplifications (documented, deliberate): the accelerations of the arm itself are ignored
//! (the centripetal `l_h lambda_dot^2` and `l_h e_dot^2`, the tangential `l_h e_ddot`, and those
//! of the head about the pitch axis), as are sensor bias, scale error, misalignment and the
//! latency of the serial reply. The noise is white Gaussian per axis. The magnetometer reads a
//! fixed plausible field ([`SIM_MAG_UT`], board frame, not rotated with the attitude) and the
//! temperature is fixed ([`SIM_TEMPERATURE_C`]).

use heli_hal::ImuSample;
use heli_model::{State, idx};
use heli_protocol::imu::{HELI_FROM_BOARD, ImuReading, imu_sample};

use crate::Rng;

/// Gravity of the simulated accelerometer, m/s² (the model's `g`).
pub const IMU_GRAVITY_M_PER_S2: f64 = 9.81;

/// The fixed magnetometer reading of the simulated IMU, board frame, µT (roughly the field in
/// Trondheim: 13 µT horizontal, 50 µT down).
pub const SIM_MAG_UT: [f32; 3] = [13.0, 0.0, -50.0];

/// The fixed die temperature of the simulated IMU, °C.
pub const SIM_TEMPERATURE_C: f32 = 31.5;

/// `M^T v` with `M =` [`HELI_FROM_BOARD`]: helicopter frame to board frame.
fn board_from_heli(v: [f64; 3]) -> [f32; 3] {
    let m = &HELI_FROM_BOARD;
    let col = |j: usize| {
        (f64::from(m[0][j]) * v[0] + f64::from(m[1][j]) * v[1] + f64::from(m[2][j]) * v[2]) as f32
    };
    [col(0), col(1), col(2)]
}

fn sigma(s: f64) -> f64 {
    if s.is_finite() && s > 0.0 { s } else { 0.0 }
}

/// One IMU reply (board frame) at the plant state `x = [p, p_dot, e, e_dot, lambda,
/// lambda_dot]`, with white Gaussian noise of standard deviation `accel_noise_m_per_s2` on each
/// accelerometer axis and `gyro_noise_rad_per_s` on each gyro axis (non-positive or non-finite
/// means none). Six normal deviates are drawn from `rng` on every call (accel x, y, z, then gyro
/// x, y, z), whatever the noise levels, so the stream does not depend on them.
///
/// See the module docs for the conventions and what is left out (arm accelerations).
pub fn imu_from_state(
    x: &State,
    accel_noise_m_per_s2: f64,
    gyro_noise_rad_per_s: f64,
    rng: &mut Rng,
) -> ImuReading {
    let (phi, theta) = (x[idx::P], x[idx::E]);
    let (phi_dot, theta_dot, psi_dot) = (x[idx::P_DOT], x[idx::E_DOT], x[idx::LAMBDA_DOT]);
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let g = IMU_GRAVITY_M_PER_S2;
    let accel_heli = [g * st, -g * sp * ct, -g * cp * ct];
    // Inverse of heli_protocol::imu::euler_rates (ZYX).
    let gyro_heli = [
        phi_dot - psi_dot * st,
        theta_dot * cp + psi_dot * sp * ct,
        -theta_dot * sp + psi_dot * cp * ct,
    ];
    let (sa, sg) = (sigma(accel_noise_m_per_s2), sigma(gyro_noise_rad_per_s));
    let mut accel = board_from_heli(accel_heli);
    let mut gyro = board_from_heli(gyro_heli);
    for a in &mut accel {
        *a = (f64::from(*a) + sa * rng.gaussian()) as f32;
    }
    for w in &mut gyro {
        *w = (f64::from(*w) + sg * rng.gaussian()) as f32;
    }
    ImuReading {
        accel,
        gyro,
        mag: SIM_MAG_UT,
        temperature: SIM_TEMPERATURE_C,
    }
}

/// The optional IMU of a [`crate::SimRig`] (see [`crate::SimRig::with_imu`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimImuSettings {
    /// Readings per simulated second, Hz (the lab's request rate: 100). A non-positive or
    /// non-finite rate gives a fresh reading on every read.
    pub rate_hz: f64,
    /// Accelerometer noise per axis, m/s² rms.
    pub accel_noise_m_per_s2: f64,
    /// Gyro noise per axis, rad/s rms.
    pub gyro_noise_rad_per_s: f64,
    /// Seed of the IMU's own noise generator (separate from the encoders').
    pub seed: u64,
}

impl Default for SimImuSettings {
    /// 100 Hz, 0.05 m/s² and 0.005 rad/s rms (the `[emulator]` defaults), seed 0.
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            accel_noise_m_per_s2: 0.05,
            gyro_noise_rad_per_s: 0.005,
            seed: 0,
        }
    }
}

/// Tolerance on the IMU's due times for accumulated rounding in simulated time, s.
const DUE_TOLERANCE_S: f64 = 1e-9;

/// The running state of a simulated IMU.
#[derive(Debug, Clone)]
pub(crate) struct SimImu {
    pub(crate) settings: SimImuSettings,
    rng: Rng,
    next_due_s: f64,
    last: Option<ImuReading>,
}

impl SimImu {
    pub(crate) fn new(settings: SimImuSettings, now_s: f64) -> Self {
        Self {
            settings,
            rng: Rng::new(settings.seed),
            next_due_s: now_s,
            last: None,
        }
    }

    /// The sample of a read at `t_s` of state `x`: a new reading when one is due, else the
    /// last one with `fresh = false`.
    pub(crate) fn read(&mut self, t_s: f64, x: &State) -> ImuSample {
        let s = self.settings;
        if self.last.is_none() || t_s >= self.next_due_s - DUE_TOLERANCE_S {
            let r = imu_from_state(
                x,
                s.accel_noise_m_per_s2,
                s.gyro_noise_rad_per_s,
                &mut self.rng,
            );
            self.last = Some(r);
            if s.rate_hz.is_finite() && s.rate_hz > 0.0 {
                let period = 1.0 / s.rate_hz;
                self.next_due_s += period;
                if self.next_due_s <= t_s + DUE_TOLERANCE_S {
                    // Reads came slower than the IMU rate: no burst of catch-up readings.
                    self.next_due_s = t_s + period;
                }
            }
            return imu_sample(&r, true);
        }
        self.last.map(|r| imu_sample(&r, false)).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heli_protocol::imu::{accel_attitude, euler_rates, remap_to_heli};

    fn state(p: f64, p_dot: f64, e: f64, e_dot: f64, l_dot: f64) -> State {
        State::new(p, p_dot, e, e_dot, 1.234, l_dot)
    }

    #[test]
    fn attitude_and_rates_round_trip_without_noise() {
        let mut rng = Rng::new(3);
        for &p in &[-0.55, -0.2, 0.0, 0.1, 0.4, 0.56] {
            for &e in &[-0.5, -0.1, 0.0, 0.3, 0.576] {
                let x = state(p, 0.7, e, -0.3, 0.45);
                let r = imu_from_state(&x, 0.0, 0.0, &mut rng);
                let h = r.to_heli();
                let att = accel_attitude(remap_to_heli(r.accel)).unwrap();
                assert!(
                    (f64::from(att.pitch) - p).abs() < 2e-6,
                    "p {p} e {e}: {att:?}"
                );
                assert!(
                    (f64::from(att.elevation) - e).abs() < 2e-6,
                    "p {p} e {e}: {att:?}"
                );
                let norm = h.accel.iter().map(|a| a * a).sum::<f32>().sqrt();
                assert!((f64::from(norm) - IMU_GRAVITY_M_PER_S2).abs() < 1e-4);
                let rates = euler_rates(h.gyro, p as f32, e as f32).unwrap();
                assert!((f64::from(rates.pitch) - 0.7).abs() < 2e-6, "{rates:?}");
                assert!((f64::from(rates.elevation) + 0.3).abs() < 2e-6, "{rates:?}");
                assert!((f64::from(rates.travel) - 0.45).abs() < 2e-6, "{rates:?}");
                assert_eq!((r.mag, r.temperature), (SIM_MAG_UT, SIM_TEMPERATURE_C));
            }
        }
    }

    #[test]
    fn level_and_at_rest_reads_gravity_on_the_board_axis() {
        // Level: heli-frame specific force (0, 0, -g); board = M^T a = (g, 0, 0).
        let r = imu_from_state(&State::zeros(), 0.0, 0.0, &mut Rng::new(0));
        assert_eq!(r.accel, [9.81, 0.0, 0.0]);
        assert_eq!(r.gyro, [0.0; 3]);
    }

    #[test]
    fn noise_has_the_requested_spread_and_is_seeded() {
        let x = state(0.1, 0.0, 0.2, 0.0, 0.0);
        let clean = imu_from_state(&x, 0.0, 0.0, &mut Rng::new(1));
        let (mut rng, n) = (Rng::new(9), 20_000);
        let (mut sa, mut sg) = (0.0, 0.0);
        for _ in 0..n {
            let r = imu_from_state(&x, 0.05, 0.005, &mut rng);
            sa += f64::from(r.accel[1] - clean.accel[1]).powi(2);
            sg += f64::from(r.gyro[2] - clean.gyro[2]).powi(2);
        }
        let (ra, rg) = ((sa / f64::from(n)).sqrt(), (sg / f64::from(n)).sqrt());
        assert!((ra - 0.05).abs() < 0.002, "{ra}");
        assert!((rg - 0.005).abs() < 0.0002, "{rg}");
        let a = imu_from_state(&x, 0.05, 0.005, &mut Rng::new(4));
        let b = imu_from_state(&x, 0.05, 0.005, &mut Rng::new(4));
        assert_eq!(a, b);
    }

    #[test]
    fn sample_conversion_round_trips() {
        let r = imu_from_state(&state(0.1, 0.2, 0.3, 0.4, 0.5), 0.1, 0.1, &mut Rng::new(5));
        let s = imu_sample(&r, true);
        assert!(s.fresh);
        assert_eq!(heli_protocol::imu::imu_reading(&s), r);
    }
}
