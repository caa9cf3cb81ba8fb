//! Small dense linear-algebra helpers with iteration caps and typed errors.

use crate::DesignError;
use nalgebra::{ColPivQR, Complex, ComplexField, DMatrix, DVector, FullPivLU, QR, SVD, Schur};

/// Machine epsilon.
pub(crate) const EPS: f64 = f64::EPSILON;

/// `x > t`, false for NaN (spelled out so NaN handling is explicit at call sites).
pub(crate) fn gt(x: f64, t: f64) -> bool {
    matches!(x.partial_cmp(&t), Some(std::cmp::Ordering::Greater))
}

/// Iteration cap for nalgebra's SVD (total implicit-shift sweeps).
fn svd_cap(m: &DMatrix<impl ComplexField>) -> usize {
    1000 + 100 * m.nrows().max(m.ncols())
}

/// Errors unless every entry is finite.
pub(crate) fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), DesignError> {
    if m.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DesignError::NonFinite { what })
    }
}

/// Checks that `m` is square with `n >= 1` and finite; returns `n`.
pub(crate) fn check_square(m: &DMatrix<f64>, what: &'static str) -> Result<usize, DesignError> {
    let (r, c) = m.shape();
    if r == 0 || r != c {
        let n = r.max(1);
        return Err(DesignError::DimensionMismatch {
            what,
            expected: (n, n),
            found: (r, c),
        });
    }
    check_finite(m, what)?;
    Ok(r)
}

/// Checks the exact shape and finiteness of `m`.
pub(crate) fn check_shape(
    m: &DMatrix<f64>,
    what: &'static str,
    expected: (usize, usize),
) -> Result<(), DesignError> {
    if m.shape() != expected {
        return Err(DesignError::DimensionMismatch {
            what,
            expected,
            found: m.shape(),
        });
    }
    check_finite(m, what)
}

/// Checks that `m` has `rows` rows and at least one column; returns the column count.
pub(crate) fn check_rows(
    m: &DMatrix<f64>,
    what: &'static str,
    rows: usize,
) -> Result<usize, DesignError> {
    let (r, c) = m.shape();
    if r != rows || c == 0 {
        return Err(DesignError::DimensionMismatch {
            what,
            expected: (rows, c.max(1)),
            found: (r, c),
        });
    }
    check_finite(m, what)?;
    Ok(c)
}

/// Checks that `m` has `cols` columns and at least one row; returns the row count.
pub(crate) fn check_cols(
    m: &DMatrix<f64>,
    what: &'static str,
    cols: usize,
) -> Result<usize, DesignError> {
    let (r, c) = m.shape();
    if c != cols || r == 0 {
        return Err(DesignError::DimensionMismatch {
            what,
            expected: (r.max(1), cols),
            found: (r, c),
        });
    }
    check_finite(m, what)?;
    Ok(r)
}

/// Symmetry check: `‖M - Mᵀ‖_F <= 1e-10 · max(‖M‖_F, tiny)`; returns `(M + Mᵀ)/2`.
pub(crate) fn symmetrized(
    m: &DMatrix<f64>,
    what: &'static str,
) -> Result<DMatrix<f64>, DesignError> {
    let asym = (m - m.transpose()).norm();
    if asym > 1e-10 * m.norm().max(f64::MIN_POSITIVE) {
        return Err(DesignError::NotSymmetric { what });
    }
    Ok((m + m.transpose()) * 0.5)
}

/// Positive-semidefinite check of a symmetric matrix: smallest eigenvalue
/// `>= -1e-10 · max|eig|`.
pub(crate) fn check_psd(m: &DMatrix<f64>, what: &'static str) -> Result<(), DesignError> {
    let n = m.nrows();
    let eig = nalgebra::SymmetricEigen::try_new(m.clone(), EPS, 1000 + 100 * n).ok_or(
        DesignError::NoConvergence {
            what: "symmetric eigenvalues (PSD check)",
            iterations: 1000 + 100 * n,
            residual: f64::INFINITY,
        },
    )?;
    let max = eig.eigenvalues.amax();
    let min = eig.eigenvalues.min();
    if min < -1e-10 * max.max(f64::MIN_POSITIVE) {
        return Err(DesignError::NotPositiveDefinite { what });
    }
    Ok(())
}

/// Cholesky factorisation of a symmetric positive-definite matrix (symmetry checked first).
pub(crate) fn cholesky_spd(
    m: &DMatrix<f64>,
    what: &'static str,
) -> Result<nalgebra::Cholesky<f64, nalgebra::Dyn>, DesignError> {
    let s = symmetrized(m, what)?;
    let chol = nalgebra::Cholesky::new(s).ok_or(DesignError::NotPositiveDefinite { what })?;
    // Reject numerically semidefinite matrices (pivot ratio below working precision).
    let l = chol.l_dirty();
    let d = l.diagonal();
    let (min, max) = d.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), &x| {
        (lo.min(x.abs()), hi.max(x.abs()))
    });
    if !gt(min, 0.0) || (min / max).powi(2) < EPS {
        return Err(DesignError::NotPositiveDefinite { what });
    }
    Ok(chol)
}

/// Singular values (descending), `None` if the SVD iteration hit its cap.
pub(crate) fn singular_values<T: ComplexField<RealField = f64>>(
    m: &DMatrix<T>,
) -> Option<DVector<f64>> {
    if m.is_empty() {
        return Some(DVector::zeros(0));
    }
    let cap = svd_cap(m);
    SVD::try_new(m.clone(), false, false, EPS, cap).map(|s| s.singular_values)
}

/// Numerical rank of `m`: the number of singular values (SVD) larger than
/// `max(rows, cols) · ε · σ_max` — MATLAB's `rank` default tolerance.
///
/// An empty matrix has rank 0. A matrix with NaN/inf entries has no meaningful rank and
/// gives 0. If the SVD iteration does not converge within its cap (practically never), the
/// diagonal of a column-pivoted QR factorisation is used with the same tolerance.
#[must_use]
pub fn rank(m: &DMatrix<f64>) -> usize {
    if m.is_empty() || !m.iter().all(|x| x.is_finite()) {
        return 0;
    }
    let (r, c) = m.shape();
    let factor = r.max(c) as f64 * EPS;
    if let Some(sv) = singular_values(m) {
        let tol = factor * sv.max();
        return sv.iter().filter(|&&s| s > tol).count();
    }
    let qr = ColPivQR::new(m.clone());
    let rr = qr.r();
    let d: Vec<f64> = (0..r.min(c)).map(|i| rr[(i, i)].abs()).collect();
    let tol = factor * d.iter().copied().fold(0.0, f64::max);
    d.iter().filter(|&&s| s > tol).count()
}

/// Inverse with a conditioning check: `Singular` when `σ_min <= n · ε · σ_max`.
pub(crate) fn inverse_checked(
    m: &DMatrix<f64>,
    what: &'static str,
) -> Result<DMatrix<f64>, DesignError> {
    let n = m.nrows();
    if n == 0 || n != m.ncols() {
        return Err(DesignError::DimensionMismatch {
            what,
            expected: (n.max(m.ncols()).max(1), n.max(m.ncols()).max(1)),
            found: m.shape(),
        });
    }
    check_finite(m, what)?;
    let sv = singular_values(m).ok_or(DesignError::Singular { what })?;
    let smax = sv.max();
    let smin = sv.min();
    if !gt(smax, 0.0) || smin <= n as f64 * EPS * smax {
        return Err(DesignError::Singular { what });
    }
    let inv = m
        .clone()
        .lu()
        .try_inverse()
        .ok_or(DesignError::Singular { what })?;
    check_finite(&inv, what)?;
    Ok(inv)
}

/// Solves `Aᵀ X + X A + Q = 0` by the vectorised (Kronecker) linear system; `None` if singular.
pub(crate) fn solve_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let at = a.transpose();
    let id = DMatrix::<f64>::identity(n, n);
    let m = id.kronecker(&at) + at.kronecker(&id);
    solve_vec(m, q, n)
}

/// Solves `Aᵀ X A - X + Q = 0` (discrete Lyapunov / Stein) by the Kronecker system.
pub(crate) fn solve_stein(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let at = a.transpose();
    let m = at.kronecker(&at) - DMatrix::<f64>::identity(n * n, n * n);
    solve_vec(m, q, n)
}

fn solve_vec(m: DMatrix<f64>, q: &DMatrix<f64>, n: usize) -> Option<DMatrix<f64>> {
    let rhs = DVector::from_iterator(n * n, q.iter().map(|x| -x));
    let x = FullPivLU::new(m).solve(&rhs)?;
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    if x.iter().all(|v| v.is_finite()) {
        Some((&x + x.transpose()) * 0.5)
    } else {
        None
    }
}

/// Orthonormal basis (n×(n-r)) of the orthogonal complement of the orthonormal columns `u1`
/// (n×r), via a Householder QR of `[u1, 0]`.
pub(crate) fn orth_complement(u1: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, r) = u1.shape();
    let mut sq = DMatrix::<f64>::zeros(n, n);
    sq.view_mut((0, 0), (n, r)).copy_from(u1);
    let q = QR::new(sq).q();
    q.columns(r, n - r).into_owned()
}

/// Orthonormal basis of the numerical range of `m` (n×k): left singular vectors with
/// `σ > tol`. `None` if the SVD hit its cap.
pub(crate) fn orth_range(m: &DMatrix<f64>, tol: f64) -> Option<DMatrix<f64>> {
    let (n, k) = m.shape();
    if k == 0 || n == 0 {
        return Some(DMatrix::zeros(n, 0));
    }
    let svd = SVD::try_new(m.clone(), true, false, EPS, svd_cap(m))?;
    let u = svd.u?;
    let r = svd.singular_values.iter().filter(|&&s| s > tol).count();
    Some(u.columns(0, r).into_owned())
}

/// Like [`orth_range`], also returning the smallest retained singular value (`inf` if none).
pub(crate) fn orth_range_sv(m: &DMatrix<f64>, tol: f64) -> Option<(DMatrix<f64>, f64)> {
    let (n, k) = m.shape();
    if k == 0 || n == 0 {
        return Some((DMatrix::zeros(n, 0), f64::INFINITY));
    }
    let svd = SVD::try_new(m.clone(), true, false, EPS, svd_cap(m))?;
    let u = svd.u?;
    let r = svd.singular_values.iter().filter(|&&s| s > tol).count();
    let smin = if r == 0 {
        f64::INFINITY
    } else {
        svd.singular_values[r - 1]
    };
    Some((u.columns(0, r).into_owned(), smin))
}

/// Right null-space basis (n×dim, orthonormal) of the k×n matrix `m` (k <= n): the right
/// singular vectors of the `dim` smallest singular values of `m` padded to n×n. Also returns
/// the singular values (descending). `None` if the SVD hit its cap.
pub(crate) fn null_space<T: ComplexField<RealField = f64>>(
    m: &DMatrix<T>,
    dim: usize,
) -> Option<(DMatrix<T>, DVector<f64>)> {
    let (k, n) = m.shape();
    if dim > n || k > n {
        return None;
    }
    let mut sq = DMatrix::<T>::zeros(n, n);
    sq.view_mut((0, 0), (k, n)).copy_from(m);
    let cap = svd_cap(&sq);
    let svd = SVD::try_new(sq, false, true, EPS, cap)?;
    let vt = svd.v_t?;
    let mut out = DMatrix::<T>::zeros(n, dim);
    for j in 0..dim {
        out.set_column(j, &vt.row(n - dim + j).adjoint());
    }
    Some((out, svd.singular_values))
}

/// Parlett–Reinsch balancing with radix 2 (exact similarity), capped at 50 sweeps.
fn balance(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for _ in 0..50 {
        let mut converged = true;
        for i in 0..n {
            let d2 = m[(i, i)] * m[(i, i)];
            let c = (m.column(i).norm_squared() - d2).max(0.0).sqrt();
            let r = (m.row(i).norm_squared() - d2).max(0.0).sqrt();
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let s = c * c + r * r;
            let (mut cc, mut rr, mut f) = (c, r, 1.0_f64);
            let mut guard = 0;
            while cc < rr / 2.0 && guard < 2000 {
                cc *= 2.0;
                rr /= 2.0;
                f *= 2.0;
                guard += 1;
            }
            while cc >= rr * 2.0 && guard < 4000 {
                cc /= 2.0;
                rr *= 2.0;
                f /= 2.0;
                guard += 1;
            }
            if cc * cc + rr * rr < 0.95 * s {
                converged = false;
                m.column_mut(i).scale_mut(f);
                m.row_mut(i).scale_mut(1.0 / f);
            }
        }
        if converged {
            break;
        }
    }
}

/// Eigenvalues of a real square matrix, sorted by `(re, im)` ascending.
///
/// Method: radix-2 balancing (an exact similarity), then nalgebra's real Schur decomposition
/// (`Schur::try_new`, implicit double-shift QR, tolerance ε, at most `1000 + 100·n` QR sweeps).
/// If the QR iteration stalls (nalgebra has no exceptional shifts), it is retried on two fixed
/// orthogonal (Householder) similarity transforms of the matrix before giving up.
///
/// # Errors
/// `DimensionMismatch` if not square (or empty), `NonFinite` for NaN/inf entries,
/// `NoConvergence` if the QR iteration does not converge.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, DesignError> {
    let n = check_square(m, "matrix")?;
    let mut b = m.clone();
    balance(&mut b);
    let cap = 1000 + 100 * n;
    let mut schur = Schur::try_new(b.clone(), EPS, cap);
    for shift in [1.0, 2.0] {
        if schur.is_some() {
            break;
        }
        // Fixed Householder reflector P = I - 2wwᵀ (orthogonal, symmetric), w ∝ (1+s, 2+s, ...).
        let w = DVector::from_iterator(n, (0..n).map(|i| (i as f64 + shift).sqrt()));
        let w = &w / w.norm();
        let p = DMatrix::<f64>::identity(n, n) - (&w * w.transpose()) * 2.0;
        schur = Schur::try_new(&p * &b * &p, EPS, cap);
    }
    let schur = schur.ok_or(DesignError::NoConvergence {
        what: "eigenvalues (Schur QR iteration)",
        iterations: cap,
        residual: f64::INFINITY,
    })?;
    let mut ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    if !ev.iter().all(|z| z.re.is_finite() && z.im.is_finite()) {
        return Err(DesignError::NonFinite {
            what: "eigenvalues",
        });
    }
    ev.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
    Ok(ev)
}

/// Checks whether the requested eigenvalues are matched by the computed ones (greedy nearest
/// match). Returns the largest normalised mismatch `|λ_c - λ_r| / tol_r` (`<= 1` means OK),
/// where `tol_r = 1e-6 · max(|λ_r|, 1e-3 · (max|λ| + ‖A‖_F))`.
pub(crate) fn match_eigenvalues(
    computed: &[Complex<f64>],
    requested: &[Complex<f64>],
    a_norm: f64,
) -> (f64, usize) {
    let big = requested.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let floor = 1e-3 * (big + a_norm);
    let mut used = vec![false; computed.len()];
    let mut worst = 0.0_f64;
    let mut worst_idx = 0;
    for (i, r) in requested.iter().enumerate() {
        let tol = (1e-6 * r.norm().max(floor)).max(f64::MIN_POSITIVE);
        let mut best: Option<(usize, f64)> = None;
        for (j, c) in computed.iter().enumerate() {
            if used[j] {
                continue;
            }
            let d = (c - r).norm();
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        let err = match best {
            Some((j, d)) => {
                used[j] = true;
                d / tol
            }
            None => f64::INFINITY,
        };
        let err = if err.is_nan() { f64::INFINITY } else { err };
        if err > worst {
            worst = err;
            worst_idx = i;
        }
    }
    (worst, worst_idx)
}
