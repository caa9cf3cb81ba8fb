//! Algebraic Riccati equations, LQR gains, feedforward and Kalman gains.

use crate::DesignError;
use crate::linalg::{
    EPS, check_cols, check_psd, check_rows, check_shape, check_square, cholesky_spd, eigenvalues,
    gt, inverse_checked, solve_lyapunov, solve_stein, symmetrized,
};
use crate::structure::{Domain, has_undetectable_boundary_mode, is_stabilizable};
use nalgebra::{Complex, DMatrix, SVD};

/// Accepted relative residual of a Riccati solution (see [`Care::residual`]).
const RICCATI_TOL: f64 = 1e-6;
/// Cap on matrix-sign-function iterations.
const SIGN_CAP: usize = 100;
/// Cap on structured-doubling iterations.
const SDA_CAP: usize = 100;
/// Cap on Newton refinement steps.
const NEWTON_CAP: usize = 20;

/// Solution of the continuous algebraic Riccati equation.
#[derive(Debug, Clone, PartialEq)]
pub struct Care {
    /// Stabilising solution `X = Xᵀ ⪰ 0`.
    pub x: DMatrix<f64>,
    /// Relative residual `‖AᵀX + XA − XGX + Q‖_F / (‖Q‖_F + ‖AᵀX + XA‖_F + ‖XGX‖_F)`,
    /// `G = B R⁻¹ Bᵀ`.
    pub residual: f64,
    /// Sign-function iterations plus Newton refinement steps.
    pub iterations: usize,
}

/// Solution of the discrete algebraic Riccati equation.
#[derive(Debug, Clone, PartialEq)]
pub struct Dare {
    /// Stabilising solution `X = Xᵀ ⪰ 0`.
    pub x: DMatrix<f64>,
    /// Relative residual `‖AᵀXA − X − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q‖_F` divided by the sum of the
    /// Frobenius norms of the four terms.
    pub residual: f64,
    /// Doubling iterations plus Newton refinement steps.
    pub iterations: usize,
}

/// An LQR design: gain, Riccati solution, closed-loop poles.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// State-feedback gain (m×n), control law `u = −K x`.
    pub k: DMatrix<f64>,
    /// Riccati solution (n×n).
    pub x: DMatrix<f64>,
    /// Eigenvalues of `A − B K`, sorted by `(re, im)`.
    pub poles: Vec<Complex<f64>>,
}

/// A steady-state discrete Kalman filter gain.
#[derive(Debug, Clone, PartialEq)]
pub struct Kalman {
    /// Measurement-update gain (n×p): `x_post = x_prior + L (y − C x_prior)`.
    pub l: DMatrix<f64>,
    /// Steady-state prior (predicted) error covariance `P = E[(x − x_prior)(x − x_prior)ᵀ]`.
    pub p_prior: DMatrix<f64>,
}

/// Validated common Riccati inputs.
struct RiccatiInputs {
    q: DMatrix<f64>,
    g: DMatrix<f64>,
}

fn riccati_inputs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<RiccatiInputs, DesignError> {
    let n = check_square(a, "a")?;
    let m = check_rows(b, "b", n)?;
    check_shape(q, "q", (n, n))?;
    check_shape(r, "r", (m, m))?;
    let q = symmetrized(q, "q")?;
    check_psd(&q, "q")?;
    let chol = cholesky_spd(r, "r")?;
    let g = b * chol.solve(&b.transpose());
    let g = (&g + g.transpose()) * 0.5;
    Ok(RiccatiInputs { q, g })
}

/// Classifies a Riccati failure: stabilisability first, then boundary detectability.
fn riccati_failure(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    d: Domain,
    what: &'static str,
    iterations: usize,
    residual: f64,
) -> DesignError {
    if !is_stabilizable(a, b, d) {
        DesignError::NotStabilizable
    } else if has_undetectable_boundary_mode(a, q, d) {
        DesignError::NotDetectable
    } else {
        DesignError::NoConvergence {
            what,
            iterations,
            residual,
        }
    }
}

fn care_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let lin = a.transpose() * x + x * a;
    let quad = x * g * x;
    let res = &lin - &quad + q;
    let res = (&res + res.transpose()) * 0.5;
    let denom = q.norm() + lin.norm() + quad.norm();
    let rel = res.norm() / denom.max(f64::MIN_POSITIVE);
    (res, if rel.is_nan() { f64::INFINITY } else { rel })
}

/// Matrix sign function by the scaled Newton iteration `Z ← (Z/c + c Z⁻¹)/2`,
/// `c = |det Z|^{1/N}` (determinant scaling, switched off once the step is below 1e-2).
/// Returns `(sign, iterations)`, `Err(iterations)` on a singular iterate or no convergence.
fn matrix_sign(h: &DMatrix<f64>) -> Result<(DMatrix<f64>, usize), usize> {
    let nn = h.nrows();
    let mut z = h.clone();
    let mut scaling = true;
    let mut prev_diff = f64::INFINITY;
    for k in 1..=SIGN_CAP {
        let lu = z.clone().lu();
        let zinv = lu.try_inverse().ok_or(k)?;
        if !zinv.iter().all(|v| v.is_finite()) {
            return Err(k);
        }
        let mut c = 1.0;
        if scaling {
            let u = lu.u();
            let logdet: f64 = (0..nn).map(|i| u[(i, i)].abs().ln()).sum::<f64>() / nn as f64;
            let cand = logdet.exp();
            if cand.is_finite() && cand > 0.0 {
                c = cand;
            }
        }
        let znew = (&z / c + zinv * c) * 0.5;
        let diff = (&znew - &z).norm();
        let zn = znew.norm();
        z = znew;
        if !diff.is_finite() || !zn.is_finite() {
            return Err(k);
        }
        if diff <= 1e-2 * zn {
            scaling = false;
        }
        // Converged, or stagnated at rounding level in the quadratic phase.
        if diff <= 1e-13 * zn || (!scaling && diff <= 1e-6 * zn && diff >= 0.5 * prev_diff) {
            return Ok((z, k));
        }
        prev_diff = diff;
    }
    Err(SIGN_CAP)
}

/// Solves the continuous algebraic Riccati equation
/// `AᵀX + XA − X B R⁻¹ Bᵀ X + Q = 0` for the stabilising solution (`A − B R⁻¹BᵀX` Hurwitz).
///
/// Inputs: `A` n×n, `B` n×m, `Q` n×n symmetric positive semidefinite, `R` m×m symmetric
/// positive definite. Symmetry tolerance: `‖M − Mᵀ‖_F <= 1e-10‖M‖_F`; PSD tolerance:
/// `λ_min(Q) >= −1e-10 λ_max(Q)`.
///
/// Method: matrix sign function of the Hamiltonian `[[A, −G], [−Q, −Aᵀ]]`, `G = BR⁻¹Bᵀ`
/// (scaled Newton iteration, at most 100 steps), stable invariant subspace from the
/// least-squares system `[S₁₂; S₂₂ + I] X = −[S₁₁ + I; S₂₁]`, then up to 20 Newton–Kleinman
/// refinement steps in correction form (each a Lyapunov equation solved by its Kronecker form;
/// the best iterate is kept, stopping after 3 steps without improvement), then a check that
/// the relative residual ([`Care::residual`]) is at most 1e-6 and that the closed loop is
/// Hurwitz. Well-conditioned problems reach ~1e-15; the acceptance bound leaves room for
/// nearly uncontrollable systems, whose solutions are intrinsically less accurate.
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`, `NotSymmetric`, `NotPositiveDefinite` (Q or R).
/// When no stabilising solution is found (Hamiltonian eigenvalues on the imaginary axis,
/// failed sign iteration, unstable closed loop) the cause is classified on the orthogonal
/// Kalman (staircase) decomposition: `NotStabilizable` if an uncontrollable mode has
/// `Re λ >= −1e-6·max(1, ‖A‖_F)`, else `NotDetectable` if a mode unobservable through `Q` has
/// `|Re λ|` within that bound, else `NoConvergence` (with the residual reached).
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Care, DesignError> {
    let inp = riccati_inputs(a, b, q, r)?;
    let (q, g) = (&inp.q, &inp.g);
    let n = a.nrows();
    let fail = |it, res| riccati_failure(a, b, q, Domain::Continuous, "care", it, res);

    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    let (s, mut iterations) = matrix_sign(&h).map_err(|it| fail(it, f64::INFINITY))?;
    let id = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&s.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(s.view((n, n), (n, n)) + &id));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(s.view((0, 0), (n, n)) + &id)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-s.view((n, 0), (n, n))));
    let svd = SVD::try_new(lhs, true, true, EPS, 1000 + 200 * n)
        .ok_or_else(|| fail(iterations, f64::INFINITY))?;
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !gt(smax, 0.0) || smin <= 2.0 * n as f64 * EPS * smax {
        return Err(fail(iterations, f64::INFINITY));
    }
    let x = svd
        .solve(&rhs, 0.0)
        .map_err(|_| fail(iterations, f64::INFINITY))?;
    let mut x = (&x + x.transpose()) * 0.5;
    if !x.iter().all(|v| v.is_finite()) {
        return Err(fail(iterations, f64::INFINITY));
    }

    // Newton–Kleinman refinement in correction form: (A − GX)ᵀD + D(A − GX) = −Res(X).
    // The residual of Newton iterates need not decrease monotonically: keep the best iterate
    // and stop after 3 steps without improvement.
    let (mut res, mut rel) = care_residual(a, g, q, &x);
    let (mut best_x, mut best_rel) = (x.clone(), rel);
    let mut stale = 0;
    for _ in 0..NEWTON_CAP {
        if best_rel <= 1e-15 || stale >= 3 {
            break;
        }
        let ac = a - g * &x;
        let Some(d) = solve_lyapunov(&ac, &res) else {
            break;
        };
        x = &x + d;
        (res, rel) = care_residual(a, g, q, &x);
        iterations += 1;
        if !rel.is_finite() {
            break;
        }
        if rel < best_rel {
            best_x = x.clone();
            best_rel = rel;
            stale = 0;
        } else {
            stale += 1;
        }
    }
    let (x, rel) = (best_x, best_rel);
    if rel > RICCATI_TOL {
        return Err(fail(iterations, rel));
    }
    let ev = eigenvalues(&(a - g * &x))?;
    if ev.iter().any(|z| z.re >= 0.0) {
        return Err(fail(iterations, rel));
    }
    Ok(Care {
        x,
        residual: rel,
        iterations,
    })
}

/// Continuous-time LQR: minimises `∫ xᵀQx + uᵀRu dt` for `ẋ = Ax + Bu` with `u = −Kx`.
///
/// `K = R⁻¹BᵀX` (m×n) with `X` from [`care`]; `poles = eig(A − BK)`, all with negative real
/// part. Units of `K`: input units per state unit.
///
/// # Errors
/// Those of [`care`]; `NotStabilizable` if the computed closed loop is not Hurwitz.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, DesignError> {
    let sol = care(a, b, q, r)?;
    let chol = cholesky_spd(r, "r")?;
    let k = chol.solve(&(b.transpose() * &sol.x));
    let poles = eigenvalues(&(a - b * &k))?;
    if poles.iter().any(|z| z.re >= 0.0) {
        return Err(DesignError::NotStabilizable);
    }
    Ok(Lqr { k, x: sol.x, poles })
}

/// Static reference feedforward `P = (C (BK − A)⁻¹ B)⁻¹` for `u = P r − K x`, giving unit DC
/// gain from the reference `r` to `y = Cx` for the closed loop `ẋ = (A − BK)x + BPr`.
///
/// Shapes: `A` n×n, `B` n×m, `C` m×n (as many outputs as inputs), `K` m×n; result m×m.
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`; `Singular` when `BK − A` or `C(BK − A)⁻¹B` is
/// numerically singular (`σ_min <= n·ε·σ_max`).
pub fn feedforward(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DesignError> {
    let n = check_square(a, "a")?;
    let m = check_rows(b, "b", n)?;
    let p = check_cols(c, "c", n)?;
    if p != m {
        return Err(DesignError::DimensionMismatch {
            what: "c (needs as many outputs as inputs)",
            expected: (m, n),
            found: c.shape(),
        });
    }
    check_shape(k, "k", (m, n))?;
    let inv = inverse_checked(&(b * k - a), "B K - A")?;
    inverse_checked(&(c * inv * b), "C (B K - A)^-1 B")
}

/// Residual of the DARE plus the gain `(R + BᵀXB)⁻¹BᵀXA`.
fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, f64, DMatrix<f64>)> {
    let bx = b.transpose() * x;
    let s = r + &bx * b;
    let s = (&s + s.transpose()) * 0.5;
    let bxa = &bx * a;
    let k = nalgebra::Cholesky::new(s)?.solve(&bxa);
    let axa = a.transpose() * x * a;
    let corr = bxa.transpose() * &k;
    let res = &axa - x - &corr + q;
    let res = (&res + res.transpose()) * 0.5;
    let denom = q.norm() + x.norm() + axa.norm() + corr.norm();
    let rel = res.norm() / denom.max(f64::MIN_POSITIVE);
    if !rel.is_finite() || !k.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((res, rel, k))
}

/// Solves the discrete algebraic Riccati equation
/// `X = AᵀXA − AᵀXB (R + BᵀXB)⁻¹ BᵀXA + Q` for the stabilising solution
/// (`A − BK` Schur stable, `K = (R + BᵀXB)⁻¹BᵀXA`).
///
/// Inputs as for [`care`] (`Q` symmetric PSD, `R` symmetric positive definite). `A` may be
/// singular.
///
/// Method: structured doubling algorithm (SDA; `A₀ = A, G₀ = BR⁻¹Bᵀ, H₀ = Q`,
/// `Aₖ₊₁ = Aₖ(I + GₖHₖ)⁻¹Aₖ`, `Gₖ₊₁ = Gₖ + Aₖ(I + GₖHₖ)⁻¹GₖAₖᵀ`,
/// `Hₖ₊₁ = Hₖ + AₖᵀHₖ(I + GₖHₖ)⁻¹Aₖ → X`; at most 100 steps, stop at relative change 1e-13),
/// then up to 20 Newton (Hewer) refinement steps (Stein equations by Kronecker form), then a
/// relative-residual check ([`Dare::residual`] <= 1e-6) and a closed-loop stability check.
///
/// # Errors
/// As for [`care`] (`NotStabilizable` / `NotDetectable` classified on the discrete stability boundary |z| = 1).
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Dare, DesignError> {
    let inp = riccati_inputs(a, b, q, r)?;
    let (q, g) = (&inp.q, &inp.g);
    let r = symmetrized(r, "r")?;
    let n = a.nrows();
    let fail = |it, res| riccati_failure(a, b, q, Domain::Discrete, "dare", it, res);
    let id = DMatrix::<f64>::identity(n, n);

    let (mut ak, mut gk, mut hk) = (a.clone(), g.clone(), q.clone());
    let mut iterations = 0;
    let mut converged = false;
    let mut prev_diff = f64::INFINITY;
    for k in 1..=SDA_CAP {
        iterations = k;
        let lu = (&id + &gk * &hk).lu();
        let (Some(wa), Some(wg)) = (lu.solve(&ak), lu.solve(&gk)) else {
            return Err(fail(k, f64::INFINITY));
        };
        let a_new = &ak * &wa;
        let g_new = &gk + &ak * wg * ak.transpose();
        let h_new = &hk + ak.transpose() * (&hk * &wa);
        let g_new = (&g_new + g_new.transpose()) * 0.5;
        let h_new = (&h_new + h_new.transpose()) * 0.5;
        let diff = (&h_new - &hk).norm();
        let hn = h_new.norm();
        if !diff.is_finite() || !hn.is_finite() || !a_new.iter().all(|v| v.is_finite()) {
            return Err(fail(k, f64::INFINITY));
        }
        ak = a_new;
        gk = g_new;
        hk = h_new;
        if diff <= 1e-13 * hn || (k > 3 && diff <= 1e-8 * hn && diff >= prev_diff) {
            converged = true;
            break;
        }
        prev_diff = diff;
    }
    if !converged {
        let rel = dare_residual(a, b, q, &r, &hk).map_or(f64::INFINITY, |t| t.1);
        return Err(fail(iterations, rel));
    }

    let mut x = hk;
    let (mut res, mut rel, mut kgain) =
        dare_residual(a, b, q, &r, &x).ok_or_else(|| fail(iterations, f64::INFINITY))?;
    let (mut best_x, mut best_rel, mut best_k) = (x.clone(), rel, kgain.clone());
    let mut stale = 0;
    for _ in 0..NEWTON_CAP {
        if best_rel <= 1e-15 || stale >= 3 {
            break;
        }
        let ac = a - b * &kgain;
        let Some(d) = solve_stein(&ac, &res) else {
            break;
        };
        x = &x + d;
        let Some(t) = dare_residual(a, b, q, &r, &x) else {
            break;
        };
        (res, rel, kgain) = t;
        iterations += 1;
        if rel < best_rel {
            best_x = x.clone();
            best_rel = rel;
            best_k = kgain.clone();
            stale = 0;
        } else {
            stale += 1;
        }
    }
    let (x, rel, kgain) = (best_x, best_rel, best_k);
    if rel > RICCATI_TOL {
        return Err(fail(iterations, rel));
    }
    let ev = eigenvalues(&(a - b * &kgain))?;
    if ev.iter().any(|z| z.norm() >= 1.0) {
        return Err(fail(iterations, rel));
    }
    Ok(Dare {
        x,
        residual: rel,
        iterations,
    })
}

/// Discrete-time LQR: minimises `Σ x[k]ᵀQx[k] + u[k]ᵀRu[k]` for `x[k+1] = Ax[k] + Bu[k]`
/// with `u[k] = −Kx[k]`.
///
/// `K = (R + BᵀXB)⁻¹BᵀXA` with `X` from [`dare`]; `poles = eig(A − BK)`, all strictly inside
/// the unit circle.
///
/// # Errors
/// Those of [`dare`]; `NotStabilizable` if the computed closed loop is not Schur stable.
pub fn dlqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, DesignError> {
    let sol = dare(a, b, q, r)?;
    let r = symmetrized(r, "r")?;
    let bx = b.transpose() * &sol.x;
    let s = &r + &bx * b;
    let chol = cholesky_spd(&s, "R + B'XB")?;
    let k = chol.solve(&(bx * a));
    let poles = eigenvalues(&(a - b * &k))?;
    if poles.iter().any(|z| z.norm() >= 1.0) {
        return Err(DesignError::NotStabilizable);
    }
    Ok(Lqr { k, x: sol.x, poles })
}

/// Steady-state discrete Kalman filter gain for `x[k+1] = Ad x[k] + Bd u[k] + w[k]`,
/// `y[k] = C x[k] + v[k]`, `cov(w) = Qw` (n×n, symmetric PSD), `cov(v) = Rv` (p×p, SPD).
///
/// `P` (the prior / predicted covariance) is the stabilising solution of the filter DARE
/// `P = Ad P Adᵀ − Ad P Cᵀ(C P Cᵀ + Rv)⁻¹ C P Adᵀ + Qw`, computed as `dare(Adᵀ, Cᵀ, Qw, Rv)`.
/// The returned gain is the **measurement-update** form
/// `L = P Cᵀ (C P Cᵀ + Rv)⁻¹`, used as `x_post = x_prior + L (y − C x_prior)`,
/// `x_prior[k+1] = Ad x_post[k] + Bd u[k]` (the predictor-form gain is `Ad L`).
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`, `NotSymmetric`, `NotPositiveDefinite` (Qw, Rv);
/// `NotDetectable` when `(Ad, C)` is not detectable; `NotStabilizable` when a mode on the unit
/// circle is not excited by `Qw`; `NoConvergence` as for [`dare`].
pub fn kalman_gain_discrete(
    ad: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q_w: &DMatrix<f64>,
    r_v: &DMatrix<f64>,
) -> Result<Kalman, DesignError> {
    let n = check_square(ad, "ad")?;
    let p = check_cols(c, "c", n)?;
    check_shape(q_w, "q_w", (n, n))?;
    check_shape(r_v, "r_v", (p, p))?;
    let q_w = symmetrized(q_w, "q_w")?;
    check_psd(&q_w, "q_w")?;
    let r_v = symmetrized(r_v, "r_v")?;
    cholesky_spd(&r_v, "r_v")?;
    let sol = dare(&ad.transpose(), &c.transpose(), &q_w, &r_v).map_err(|e| match e {
        DesignError::NotStabilizable => DesignError::NotDetectable,
        DesignError::NotDetectable => DesignError::NotStabilizable,
        other => other,
    })?;
    let pp = sol.x;
    let s = c * &pp * c.transpose() + &r_v;
    let chol = cholesky_spd(&s, "C P C' + R_v")?;
    let l = chol.solve(&(c * &pp)).transpose();
    Ok(Kalman { l, p_prior: pp })
}
