//! Controllability / observability matrices and ranks, stabilisability / detectability tests.

use crate::DesignError;
use crate::linalg::{EPS, check_cols, check_rows, check_square, eigenvalues};
use nalgebra::{Complex, DMatrix};

/// Krylov controllability matrix `[B, AB, A²B, …, Aⁿ⁻¹B]` (n × n·m).
///
/// This raw matrix is badly scaled for fast systems; use [`controllability_rank`] for a
/// numerically reliable rank.
///
/// # Errors
/// `DimensionMismatch` (A not n×n, B not n×m with m ≥ 1), `NonFinite`.
pub fn controllability_matrix(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let n = check_square(a, "a")?;
    let m = check_rows(b, "b", n)?;
    let mut out = DMatrix::<f64>::zeros(n, n * m);
    let mut blk = b.clone();
    for k in 0..n {
        out.view_mut((0, k * m), (n, m)).copy_from(&blk);
        blk = a * blk;
    }
    Ok(out)
}

/// Krylov observability matrix `[C; CA; CA²; …; CAⁿ⁻¹]` (n·p × n).
///
/// # Errors
/// `DimensionMismatch` (A not n×n, C not p×n with p ≥ 1), `NonFinite`.
pub fn observability_matrix(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let n = check_square(a, "a")?;
    let p = check_cols(c, "c", n)?;
    let mut out = DMatrix::<f64>::zeros(n * p, n);
    let mut blk = c.clone();
    for k in 0..n {
        out.view_mut((k * p, 0), (p, n)).copy_from(&blk);
        blk *= a;
    }
    Ok(out)
}

/// Dimension of the controllable subspace of `(A, B)`, i.e. the rank of the controllability
/// matrix, computed without forming it.
///
/// Method: orthogonal controllability staircase (as MATLAB's `ctrbf`): orthogonal similarity
/// transforms built from SVDs of the successive sub-diagonal blocks, starting with `B`; the
/// raw Krylov matrix is never formed. A block contributes the number of its singular values
/// above its tolerance. Tolerances follow a first-order rounding-error estimate:
/// `e₀ = max(n, m)·ε·σ_max(B)` (tolerance `e₀` for `B`), and after a block whose smallest
/// retained singular value is `s`, `e ← n·ε·‖A‖_F + e·‖A‖_F / s` with tolerance `10·e` for the
/// next block (weak couplings amplify the rounding noise of later blocks, which would
/// otherwise be mistaken for new directions).
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`, `NoConvergence` (SVD cap, practically never).
pub fn controllability_rank(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<usize, DesignError> {
    let n = check_square(a, "a")?;
    check_rows(b, "b", n)?;
    Ok(staircase(a, b)?.1)
}

/// Orthogonal staircase reduction of `(A, B)`: returns `(T, k, TᵀAT)` with `T` orthogonal and the
/// first `k` columns of `T` spanning the controllable subspace, so that `TᵀAT` is block upper
/// triangular with the uncontrollable part in its trailing `(n−k)×(n−k)` block.
/// Inputs must already be validated.
pub(crate) fn staircase(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, usize, DMatrix<f64>), DesignError> {
    let n = a.nrows();
    let m = b.ncols();
    let svd_fail = DesignError::NoConvergence {
        what: "controllability staircase (SVD)",
        iterations: 0,
        residual: f64::INFINITY,
    };
    let bmax = crate::linalg::singular_values(b)
        .ok_or_else(|| svd_fail.clone())?
        .max();
    let anorm = a.norm();
    // First-order estimate of the rounding error in the current block.
    let mut est = n.max(m) as f64 * EPS * bmax;
    let mut tol = est;
    let mut at = a.clone();
    let mut t = DMatrix::<f64>::identity(n, n);
    let mut blk = b.clone();
    let mut off = 0;
    while off < n {
        let nr = n - off;
        let (u, rk, smin) = range_split(&blk, tol).ok_or_else(|| svd_fail.clone())?;
        if rk == 0 {
            break;
        }
        est = n as f64 * EPS * anorm + est * anorm / smin;
        tol = 10.0 * est;
        // Similarity with diag(I_off, U).
        let rows = u.transpose() * at.rows(off, nr);
        at.rows_mut(off, nr).copy_from(&rows);
        let cols = at.columns(off, nr) * &u;
        at.columns_mut(off, nr).copy_from(&cols);
        let tc = t.columns(off, nr) * &u;
        t.columns_mut(off, nr).copy_from(&tc);
        let prev = off;
        off += rk;
        if off >= n {
            break;
        }
        blk = at.view((off, prev), (n - off, rk)).into_owned();
    }
    Ok((t, off, at))
}

/// Orthogonal r×r matrix whose first columns are the left singular vectors of the r×c
/// matrix `m` with `σ > tol` (completed by a Householder QR), that count, and the smallest
/// retained singular value.
fn range_split(m: &DMatrix<f64>, tol: f64) -> Option<(DMatrix<f64>, usize, f64)> {
    let r = m.nrows();
    let (u1, smin) = crate::linalg::orth_range_sv(m, tol)?;
    let rk = u1.ncols().min(r);
    let u1 = u1.columns(0, rk).into_owned();
    let u2 = crate::linalg::orth_complement(&u1);
    let mut u = DMatrix::<f64>::zeros(r, r);
    u.columns_mut(0, rk).copy_from(&u1);
    u.columns_mut(rk, r - rk).copy_from(&u2);
    Some((u, rk, smin))
}

/// Rank of the observability matrix of `(A, C)`: [`controllability_rank`] of `(Aᵀ, Cᵀ)`
/// (same method and tolerances).
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`, `NoConvergence` (SVD cap).
pub fn observability_rank(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<usize, DesignError> {
    let n = check_square(a, "a")?;
    check_cols(c, "c", n)?;
    controllability_rank(&a.transpose(), &c.transpose())
}

/// Stability region used by the stabilisability / detectability tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Domain {
    Continuous,
    Discrete,
}

/// Distance of `z` into the unstable side of the stability boundary (`> 0` means unstable).
fn margin(z: Complex<f64>, d: Domain) -> f64 {
    match d {
        Domain::Continuous => z.re,
        Domain::Discrete => z.norm() - 1.0,
    }
}

/// Boundary tolerance for classifying modes: `1e-6 · max(1, ‖A‖_F)` (continuous) or `1e-6`
/// (discrete); loose on purpose, since defective eigenvalues are only accurate to `ε^{1/k}`.
fn boundary_tol(a: &DMatrix<f64>, d: Domain) -> f64 {
    match d {
        Domain::Continuous => 1e-6 * a.norm().max(1.0),
        Domain::Discrete => 1e-6,
    }
}

/// Uncontrollable modes of `(A, B)`: eigenvalues of the trailing block of the staircase form.
pub(crate) fn uncontrollable_modes(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Vec<Complex<f64>> {
    match staircase(a, b) {
        Ok((_, k, at)) if k < a.nrows() => {
            let r = a.nrows() - k;
            eigenvalues(&at.view((k, k), (r, r)).into_owned()).unwrap_or_default()
        }
        _ => Vec::new(),
    }
}

/// Stabilisability (Kalman decomposition): every uncontrollable mode strictly stable by more
/// than [`boundary_tol`].
pub(crate) fn is_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>, d: Domain) -> bool {
    let tol = boundary_tol(a, d);
    uncontrollable_modes(a, b)
        .into_iter()
        .all(|z| margin(z, d) < -tol)
}

/// True when some mode of `A` that is unobservable through `q` (`q` has n columns) lies on
/// the stability boundary (within [`boundary_tol`]).
pub(crate) fn has_undetectable_boundary_mode(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    d: Domain,
) -> bool {
    let tol = boundary_tol(a, d);
    uncontrollable_modes(&a.transpose(), &q.transpose())
        .into_iter()
        .any(|z| margin(z, d).abs() <= tol)
}
