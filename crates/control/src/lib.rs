//! Controllers and state estimators for the helicopter, fixed-size and allocation-free.
//!
//! This is the per-tick math of the real-time loop: joystick shaping, reference generation
//! (elevation hold), the control laws of the lab (joystick feedforward, PD/PID, travel-rate
//! cascade, LQR and LQR with integral action), the motor mixer with saturation, and the state
//! estimators (filtered derivative, Luenberger observer, steady-state Kalman filter, also with
//! the IMU's attitude and rates as an intermittent second sensor, and the extended Kalman
//! filter with the motors' thrust factors as states).
//!
//! Rules this crate keeps:
//! * pure and deterministic: no clocks, threads, I/O or logging;
//! * everything fixed-size ([`nalgebra::SMatrix`], arrays); no `step`/`update`/`reset` method
//!   allocates (checked by `tests/no_alloc.rs` with a counting global allocator), and neither
//!   does construction;
//! * gains are computed elsewhere (the design crate) and passed in; nothing here solves a
//!   Riccati equation (the extended Kalman filter's gain is its covariance, propagated one
//!   tick at a time in fixed-size arithmetic, not designed);
//! * the sample period `dt_s` is fixed at construction (the loop rate, 1 kHz by default).
//!
//! Conventions are those of `heli-model` (assignment v4.5): `x = [p, p_dot, e, e_dot, lambda,
//! lambda_dot]` in rad and rad/s, `V_s = V_f + V_b`, `V_d = V_f - V_b` in volts, the linear model
//! input `u = [V_s - V_s_star, V_d]`, LQR integral states `gamma_dot = p - p_c`,
//! `zeta_dot = e_dot - e_dot_c`.
//!
//! Sequence of one tick (current-estimator form):
//! ```text
//! y_k      = measure()
//! x_hat_k  = estimator.update(&y_k, out_{k-1}.applied_u())   // uses the newest measurement
//! out_k    = controller.step(&x_hat_k, &refs_k)
//! write(out_k.motors)
//! ```

#![deny(unsafe_code)]

mod controller;
mod ekf;
mod error;
mod estimator;
mod imu;
mod joystick;
mod mixer;
mod reference;
#[cfg(test)]
mod test_rng;

pub use controller::{AntiWindup, ControlOutput, Controller, ControllerConfig, Mode, PdGains};
pub use ekf::{EkfModel, EkfNoise, ExtendedKalman};
pub use error::SettingsError;
pub use estimator::{
    AttitudeTrig, DerivativeFilter, Estimator, ImuKalman, LinearObserver, Measurement,
    NonlinearPrediction,
};
pub use imu::ImuMeasurement;
pub use joystick::JoystickShaping;
pub use mixer::{Mixed, Mixer, Saturation, SaturationPriority};
pub use reference::{
    ElevationHold, ElevationHoldConfig, ElevationRef, ReferenceShaper, References, Shaped,
    ShapingConfig,
};

pub use heli_model::{MotorVolts, State};

/// The default loop period, s (1 kHz).
pub const DEFAULT_DT_S: f64 = 1e-3;
