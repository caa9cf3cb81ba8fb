//! Zero-order-hold discretisation.

use crate::DesignError;
use crate::linalg::{check_finite, check_rows, check_square};
use nalgebra::DMatrix;

/// A discrete-time model `x[k+1] = Ad x[k] + Bd u[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete {
    /// State transition matrix `e^{A·dt}` (n×n).
    pub ad: DMatrix<f64>,
    /// Input matrix `∫₀^dt e^{Aτ} dτ · B` (n×m).
    pub bd: DMatrix<f64>,
}

/// Norm bound on `[[A, B], [0, 0]]·dt` above which the exponential is refused.
const EXP_NORM_LIMIT: f64 = 1e15;

/// Zero-order-hold discretisation of `ẋ = Ax + Bu` with sample time `dt_s` (seconds, in the
/// model's time base): `exp([[A, B], [0, 0]]·dt) = [[Ad, Bd], [0, I]]` (nalgebra's Padé
/// scaling-and-squaring matrix exponential).
///
/// # Errors
/// `DimensionMismatch`, `NonFinite` (inputs, an `‖[A B]‖·dt` above 1e15, or an overflowing
/// result), `NotPositive` unless `dt_s` is finite and `> 0`.
pub fn c2d_zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt_s: f64) -> Result<Discrete, DesignError> {
    let n = check_square(a, "a")?;
    let m = check_rows(b, "b", n)?;
    if !dt_s.is_finite() {
        return Err(DesignError::NonFinite { what: "dt_s" });
    }
    if dt_s <= 0.0 {
        return Err(DesignError::NotPositive { what: "dt_s" });
    }
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt_s));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt_s));
    check_finite(&big, "a*dt, b*dt")?;
    if big.norm() > EXP_NORM_LIMIT {
        return Err(DesignError::NonFinite {
            what: "[A B]*dt (too large for the matrix exponential)",
        });
    }
    let e = big.exp();
    check_finite(&e, "matrix exponential")?;
    Ok(Discrete {
        ad: e.view((0, 0), (n, n)).into_owned(),
        bd: e.view((0, n), (n, m)).into_owned(),
    })
}
