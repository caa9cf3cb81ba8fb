//! Control-design toolbox: Riccati equations, LQR, pole placement, discretisation, Kalman gains.
//!
//! This is the design-time ("MATLAB") part of the helicopter controller: pure linear algebra on
//! heap matrices ([`nalgebra::DMatrix<f64>`]), with no time, threads or I/O. Every function
//! validates its inputs (dimensions, finiteness, symmetry, definiteness) and returns a typed
//! [`DesignError`] instead of panicking; every iterative method has an iteration cap and
//! reports [`DesignError::NoConvergence`] instead of hanging.
//!
//! Units are whatever the caller's model uses (the helicopter model uses SI: rad, rad/s, V, s);
//! the functions here are unit-agnostic except [`c2d_zoh`], whose sample time is in seconds of
//! the model's time base.
//!
//! Conventions (all as in MATLAB):
//! * continuous LQR: `u = -K x`, minimising `∫ x'Qx + u'Ru dt` ([`lqr`], [`care`]);
//! * discrete LQR: `u[k] = -K x[k]` ([`dlqr`], [`dare`]);
//! * pole placement: `eig(A - B K)` ([`place`]) and `eig(A - L C)` ([`place_observer`]);
//! * Kalman: measurement-update ("current estimator") gain ([`kalman_gain_discrete`]).

#![deny(unsafe_code)]

mod discrete;
mod error;
mod linalg;
mod place;
mod pole;
mod riccati;
mod structure;
mod sweep;

pub use nalgebra::Complex;

pub use discrete::{Discrete, c2d_zoh};
pub use error::DesignError;
pub use linalg::{eigenvalues, rank};
pub use place::{ObserverPlacement, place, place_observer};
pub use pole::{Pole, expand_poles};
pub use riccati::{
    Care, Dare, Kalman, Lqr, care, dare, dlqr, feedforward, kalman_gain_discrete, lqr,
};
pub use structure::{
    controllability_matrix, controllability_rank, observability_matrix, observability_rank,
};
