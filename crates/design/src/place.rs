//! Multi-input pole placement by eigenvector assignment (KNV-style conditioning sweeps).

use crate::linalg::{
    EPS, check_cols, check_rows, check_square, eigenvalues, gt, match_eigenvalues, null_space,
    orth_complement, singular_values,
};
use crate::pole::expand_exact;
use crate::structure::{controllability_rank, observability_rank};
use crate::sweep::{MAX_SWEEPS, real_sweeps};
use crate::{DesignError, Pole};
use nalgebra::{Complex, DMatrix, DVector, QR, SVD};

type CMat = DMatrix<Complex<f64>>;

fn to_complex(m: &DMatrix<f64>) -> CMat {
    m.map(|x| Complex::new(x, 0.0))
}

/// 2-norm condition number of a complex square matrix (`inf` if singular or SVD failed).
fn cond(v: &CMat) -> f64 {
    match singular_values(v) {
        Some(sv) if sv.min() > 0.0 => sv.max() / sv.min(),
        _ => f64::INFINITY,
    }
}

/// State-feedback gain `K` (m×n) with `eig(A − BK)` equal to the requested poles.
///
/// `poles` must expand (pairs count twice) to exactly n eigenvalues; a pole may be repeated
/// at most `rank(B)` times. The result is real.
///
/// Method (eigenvector assignment, Kautsky–Nichols–Van Dooren style): with `B = U₁Σ₁V₁ᵀ`
/// (rank r) and `U₂ ⟂ U₁`, the admissible closed-loop eigenvectors for `λ` form the
/// r-dimensional space `S(λ) = null(U₂ᵀ(A − λI))` (complex for complex `λ`, SVD). One vector
/// `vᵢ ∈ S(λᵢ)` is chosen per eigenvalue (conjugate pairs use `v, v̄`) and improved by up to 30
/// sweeps that replace each `vᵢ` by the projection onto `S(λᵢ)` of the direction orthogonal to
/// all other columns (keeping the best-conditioned `V`; when every pole is real, `S(λ)` and `V`
/// are real and, for up to 8 states, the sweeps run in real arithmetic: the same steps without
/// the zero imaginary parts). Then `K̃ V = M` with
/// `mᵢ = U₁ᵀ(A − λᵢI)vᵢ` is solved in real arithmetic (`[Re v, Im v]` for pairs) and
/// `K = V₁Σ₁⁻¹K̃`. Finally `eig(A − BK)` is matched against the request with tolerance
/// `1e-6 · max(|λ|, 1e-3 (max|λ| + ‖A‖_F))` per pole. Problems whose closed-loop eigenvectors
/// are very ill-conditioned (mostly single-input systems, whose eigenvectors are fixed by the
/// poles; the achieved poles then move by about `ε·κ(V)·‖BK‖`) fail this check and return
/// `NoConvergence` rather than a gain with misplaced poles.
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`; `NotControllable { rank, n }` (staircase rank, see
/// [`crate::controllability_rank`]); `BadPole` (non-finite, pair with `im <= 0`, wrong count,
/// multiplicity > rank(B)); `NoConvergence` if the eigenvector matrix is singular or the
/// achieved poles miss the request (ill-conditioned problem).
pub fn place(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    poles: &[Pole],
) -> Result<DMatrix<f64>, DesignError> {
    let n = check_square(a, "a")?;
    check_rows(b, "b", n)?;
    let rank = controllability_rank(a, b)?;
    if rank < n {
        return Err(DesignError::NotControllable { rank, n });
    }
    let eigs = expand_exact(poles, n)?;
    Assignment::new(a.clone(), b.clone()).place(&eigs)
}

/// Observer gain `L` (n×p) with `eig(A − LC)` equal to the requested poles (dual of
/// [`place`]: `L = place(Aᵀ, Cᵀ, poles)ᵀ`). For the estimator
/// `x̂' = Ax̂ + Bu + L(y − Cx̂)`.
///
/// # Errors
/// `DimensionMismatch`, `NonFinite`; `NotObservable { rank, n }` first if `(A, C)` is not
/// observable; then the errors of [`place`] (`BadPole`, `NoConvergence`).
pub fn place_observer(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    poles: &[Pole],
) -> Result<DMatrix<f64>, DesignError> {
    ObserverPlacement::new(a, c)?.place(poles)
}

/// [`place_observer`] for one pair `(A, C)` and several pole lists (orderings of the same poles,
/// say): the pair is checked once, and what depends on it alone (the SVD of `Cᵀ`, the
/// admissible eigenvector space of each distinct pole) is computed once and shared.
///
/// `ObserverPlacement::new(a, c)?.place(poles)` is `place_observer(a, c, poles)`, with the same
/// gain and the same errors.
#[derive(Debug, Clone)]
pub struct ObserverPlacement {
    n: usize,
    /// The dual problem `(Aᵀ, Cᵀ)`.
    dual: Assignment,
}

impl ObserverPlacement {
    /// Checks `(A, C)` as [`place_observer`] does.
    ///
    /// # Errors
    /// `DimensionMismatch`, `NonFinite`; `NotObservable { rank, n }`; `NoConvergence` if the
    /// observability rank's SVD hits its cap.
    pub fn new(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<Self, DesignError> {
        let n = check_square(a, "a")?;
        check_cols(c, "c", n)?;
        let rank = observability_rank(a, c)?;
        if rank < n {
            return Err(DesignError::NotObservable { rank, n });
        }
        Ok(Self {
            n,
            dual: Assignment::new(a.transpose(), c.transpose()),
        })
    }

    /// The gain `L` of [`place_observer`] for these poles.
    ///
    /// # Errors
    /// Those of [`place_observer`] after the pair's checks (`BadPole`, `NoConvergence`;
    /// `NonFinite` for a gain or closed loop that overflows).
    pub fn place(&mut self, poles: &[Pole]) -> Result<DMatrix<f64>, DesignError> {
        let eigs = expand_exact(poles, self.n)?;
        Ok(self.dual.place(&eigs)?.transpose())
    }
}

/// Picks the real unit vector in span{Re p, Im p} of largest norm.
fn best_real_direction(p: &DVector<Complex<f64>>) -> Option<DVector<f64>> {
    let x = p.map(|z| z.re);
    let w = p.map(|z| z.im);
    let theta = 0.5 * (2.0 * x.dot(&w)).atan2(x.dot(&x) - w.dot(&w));
    let v = x * theta.cos() + w * theta.sin();
    let nv = v.norm();
    (nv > 0.0 && nv.is_finite()).then(|| v / nv)
}

/// New (unit) column `i` of `v` from its admissible space `s`: the projection onto `s` of the
/// direction orthogonal to all other columns (`skip = 2` for a conjugate pair occupying
/// columns `i, i + 1`, in which case the candidate making `v, v̄` best conditioned is taken).
fn update_column(v: &CMat, s: &CMat, i: usize, skip: usize) -> Option<DVector<Complex<f64>>> {
    let n = v.nrows();
    let mut others = CMat::zeros(n, n);
    for (k, j) in (0..n).filter(|&j| j < i || j >= i + skip).enumerate() {
        others.set_column(k, &v.column(j));
    }
    let q = QR::new(others).q();
    if skip == 1 {
        let y = q.column(n - 1).into_owned();
        let p = s * (s.adjoint() * &y);
        if !gt(p.norm(), 1e-10) {
            return None;
        }
        return best_real_direction(&p).map(|d| d.map(|x| Complex::new(x, 0.0)));
    }
    // Conjugate pair: the 2-dimensional complement is conjugation-invariant; take a real
    // orthonormal basis (t0, t1) of it and try t0 ± j t1.
    let y = q.columns(n - 2, 2);
    let mut ry = DMatrix::<f64>::zeros(n, 4);
    ry.view_mut((0, 0), (n, 2)).copy_from(&y.map(|z| z.re));
    ry.view_mut((0, 2), (n, 2)).copy_from(&y.map(|z| z.im));
    let t = crate::linalg::orth_range(&ry, 1e-8 * ry.norm())?;
    if t.ncols() < 2 {
        return None;
    }
    let (t0, t1) = (
        to_complex(&t.columns(0, 1).into_owned()),
        to_complex(&t.columns(1, 1).into_owned()),
    );
    let jj = Complex::new(0.0, 1.0);
    let mut best: Option<(f64, DVector<Complex<f64>>)> = None;
    for cand in [&t0 + &t1 * jj, &t0 - &t1 * jj] {
        let p = s * (s.adjoint() * cand.column(0));
        let pn = p.norm();
        if !gt(pn, 1e-10) {
            continue;
        }
        let w = p.map(|z| z / pn);
        let tt: Complex<f64> = w.iter().map(|z| z * z).sum();
        let score = pn * (1.0 - tt.norm()).max(0.0).sqrt();
        if best.as_ref().is_none_or(|(b, _)| score > *b) {
            best = Some((score, w));
        }
    }
    best.map(|(_, w)| w)
}

/// The range of `B` from its SVD: `B = U₁Σ₁V₁ᵀ` (rank r), `U₂ ⟂ U₁`.
#[derive(Debug, Clone)]
struct Range {
    r: usize,
    u1: DMatrix<f64>,
    v1: DMatrix<f64>,
    s1_inv: DMatrix<f64>,
    u2: DMatrix<f64>,
}

/// An admissible eigenvector space `S(λ)`, n×r with orthonormal columns.
#[derive(Debug, Clone)]
enum Space {
    /// Of a real `λ`.
    Real(DMatrix<f64>),
    /// Of a complex `λ`.
    Complex(CMat),
}

impl Space {
    fn complex(&self) -> CMat {
        match self {
            Self::Real(s) => to_complex(s),
            Self::Complex(s) => s.clone(),
        }
    }
}

/// Eigenvector assignment for one `(A, B)`, whose inputs are already checked: the range of `B`
/// and the admissible spaces are computed once for every pole list placed with it.
#[derive(Debug, Clone)]
struct Assignment {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    /// The range of `B`, or the error its SVD gave (reported for each pole list once its count
    /// and values are checked, as when everything was computed per call).
    range: Result<Range, DesignError>,
    /// The spaces computed so far, by the exact bits of `λ`.
    spaces: Vec<((u64, u64), Space)>,
}

fn svd_fail() -> DesignError {
    DesignError::NoConvergence {
        what: "place (SVD)",
        iterations: 0,
        residual: f64::INFINITY,
    }
}

fn key(lam: Complex<f64>) -> (u64, u64) {
    (lam.re.to_bits(), lam.im.to_bits())
}

impl Assignment {
    fn new(a: DMatrix<f64>, b: DMatrix<f64>) -> Self {
        let range = Self::range(&b, a.nrows());
        Self {
            a,
            b,
            range,
            spaces: Vec::new(),
        }
    }

    /// Orthonormal range of B and its complement.
    fn range(b: &DMatrix<f64>, n: usize) -> Result<Range, DesignError> {
        let m = b.ncols();
        let svd =
            SVD::try_new(b.clone(), true, true, EPS, 1000 + 100 * n.max(m)).ok_or_else(svd_fail)?;
        let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
            return Err(svd_fail());
        };
        let sv = &svd.singular_values;
        let tol = n.max(m) as f64 * EPS * sv.max();
        let r = sv.iter().filter(|&&s| s > tol).count();
        if r == 0 {
            return Err(DesignError::NotControllable { rank: 0, n });
        }
        let u1 = u.columns(0, r).into_owned();
        let v1 = vt.rows(0, r).transpose();
        let s1_inv =
            DMatrix::from_diagonal(&DVector::from_iterator(r, (0..r).map(|i| 1.0 / sv[i])));
        let u2 = orth_complement(&u1);
        Ok(Range {
            r,
            u1,
            v1,
            s1_inv,
            u2,
        })
    }

    /// `S(λ) = null(U₂ᵀ(A − λI))` (complex for complex `λ`, SVD).
    fn space(a: &DMatrix<f64>, range: &Range, lam: Complex<f64>) -> Result<Space, DesignError> {
        let (n, r) = (a.nrows(), range.r);
        Ok(if lam.im == 0.0 {
            Space::Real(if r == n {
                DMatrix::identity(n, n)
            } else {
                let mm = range.u2.transpose() * (a - DMatrix::<f64>::identity(n, n) * lam.re);
                null_space(&mm, r).ok_or_else(svd_fail)?.0
            })
        } else {
            Space::Complex(if r == n {
                CMat::identity(n, n)
            } else {
                let mm = to_complex(&range.u2.transpose())
                    * (to_complex(a) - CMat::identity(n, n) * lam);
                null_space(&mm, r).ok_or_else(svd_fail)?.0
            })
        })
    }

    fn place(&mut self, eigs: &[(Complex<f64>, usize)]) -> Result<DMatrix<f64>, DesignError> {
        self.place_with(eigs, true)
    }

    /// [`Self::place`], with the real sweeps for real poles only if `real_sweeps_allowed`
    /// (the tests compare them with the general ones).
    fn place_with(
        &mut self,
        eigs: &[(Complex<f64>, usize)],
        real_sweeps_allowed: bool,
    ) -> Result<DMatrix<f64>, DesignError> {
        let Self {
            a,
            b,
            range,
            spaces,
        } = self;
        let range = range.as_ref().map_err(Clone::clone)?;
        let n = a.nrows();
        let r = range.r;

        // Multiplicity check (exact repeats) and occurrence index per column.
        let mut occ = vec![0usize; n];
        for i in 0..n {
            let k = (0..i).filter(|&j| eigs[j].0 == eigs[i].0).count();
            if k >= r {
                return Err(DesignError::BadPole {
                    index: eigs[i].1,
                    reason: "pole multiplicity exceeds rank(B) (the number of independent inputs)",
                });
            }
            occ[i] = k;
        }

        // Admissible eigenvector spaces S(λ) for master columns: spaces[slot[i]].
        // A column with im < 0 is the conjugate of the previous one.
        let is_conj = |i: usize| eigs[i].0.im < 0.0;
        let mut slot = vec![usize::MAX; n];
        for i in 0..n {
            if is_conj(i) {
                continue;
            }
            let lam = eigs[i].0;
            slot[i] = match spaces.iter().position(|(k, _)| *k == key(lam)) {
                Some(j) => j,
                None => {
                    spaces.push((key(lam), Self::space(a, range, lam)?));
                    spaces.len() - 1
                }
            };
        }

        let real = if real_sweeps_allowed && eigs.iter().all(|e| e.0.im == 0.0) {
            let s: Vec<&DMatrix<f64>> = slot
                .iter()
                .map(|&j| match &spaces[j].1 {
                    Space::Real(s) => s,
                    Space::Complex(_) => unreachable!("a real pole has a real space"),
                })
                .collect();
            let mut v = DMatrix::<f64>::zeros(n, n);
            for i in 0..n {
                v.set_column(i, &s[i].column(occ[i]));
            }
            real_sweeps(&v, &s)
        } else {
            None
        };
        let form = match real {
            Some(swept) => {
                // Real form: K̃ V = M.
                let u1t = range.u1.transpose();
                let mut mr = DMatrix::<f64>::zeros(r, n);
                for (i, &(lam, _)) in eigs.iter().enumerate() {
                    let vi = swept.v.column(i);
                    mr.set_column(i, &(&u1t * (&*a * vi - vi * lam.re)));
                }
                RealForm {
                    vr: swept.v,
                    mr,
                    sweeps: swept.sweeps,
                    best_cond: swept.cond,
                }
            }
            None => {
                let s: Vec<Option<CMat>> = slot
                    .iter()
                    .map(|&j| (j != usize::MAX).then(|| spaces[j].1.complex()))
                    .collect();
                complex_sweeps(a, range, eigs, &occ, &s)
            }
        };
        finish(a, b, range, eigs, &form)
    }
}

/// The real form `K̃ V_r = M_r` of the assignment (`[Re v, Im v]` for pairs), with the number of
/// sweeps made and the condition number of the `V` kept.
#[derive(Debug)]
struct RealForm {
    vr: DMatrix<f64>,
    mr: DMatrix<f64>,
    sweeps: usize,
    best_cond: f64,
}

/// The general sweeps (complex arithmetic, any poles), from the initial eigenvector matrix to
/// the real form.
fn complex_sweeps(
    a: &DMatrix<f64>,
    range: &Range,
    eigs: &[(Complex<f64>, usize)],
    occ: &[usize],
    spaces: &[Option<CMat>],
) -> RealForm {
    let n = a.nrows();
    let r = range.r;
    let is_conj = |i: usize| eigs[i].0.im < 0.0;
    let is_conj_next = |i: usize| eigs[i].0.im > 0.0 && i + 1 < n && is_conj(i + 1);

    // Initial eigenvector matrix: distinct basis vectors of S(λ) for repeated poles, and a
    // genuinely complex combination for pairs (so that v and v̄ are independent).
    let mut v = CMat::zeros(n, n);
    for i in 0..n {
        if let Some(s) = &spaces[i] {
            let mut col = s.column(occ[i]).into_owned();
            if is_conj_next(i) {
                if r > 1 {
                    col += s.column((occ[i] + 1) % r) * Complex::new(0.0, 1.0);
                }
                let nc = col.norm();
                col /= Complex::new(nc, 0.0);
                v.set_column(i + 1, &col.map(|z| z.conj()));
            }
            v.set_column(i, &col);
        }
    }

    // KNV-style conditioning sweeps.
    let mut best_v = v.clone();
    let mut best_cond = cond(&v);
    let mut prev_cond = best_cond;
    let mut sweeps = 0;
    if n > 1 {
        for _ in 0..MAX_SWEEPS {
            sweeps += 1;
            for (i, space) in spaces.iter().enumerate() {
                let Some(s) = space else { continue };
                let pair = is_conj_next(i);
                let skip = if pair { 2 } else { 1 };
                if let Some(col) = update_column(&v, s, i, skip) {
                    if pair {
                        v.set_column(i + 1, &col.map(|z| z.conj()));
                    }
                    v.set_column(i, &col);
                }
            }
            let c = cond(&v);
            if c < best_cond {
                best_cond = c;
                best_v = v.clone();
            }
            if c.is_finite() && prev_cond.is_finite() && (prev_cond - c).abs() <= 1e-6 * c {
                break;
            }
            prev_cond = c;
        }
    }
    let v = best_v;

    // Real form: K̃ V_r = M_r.
    let ac = to_complex(a);
    let u1t = to_complex(&range.u1.transpose());
    let mut vr = DMatrix::<f64>::zeros(n, n);
    let mut mr = DMatrix::<f64>::zeros(r, n);
    for (i, &(lam, _)) in eigs.iter().enumerate() {
        if is_conj(i) {
            continue;
        }
        let vi = v.column(i).into_owned();
        let mi = &u1t * (&ac * &vi - &vi * lam);
        if lam.im == 0.0 {
            vr.set_column(i, &vi.map(|z| z.re));
            mr.set_column(i, &mi.map(|z| z.re));
        } else if i + 1 < n {
            vr.set_column(i, &vi.map(|z| z.re));
            vr.set_column(i + 1, &vi.map(|z| z.im));
            mr.set_column(i, &mi.map(|z| z.re));
            mr.set_column(i + 1, &mi.map(|z| z.im));
        }
    }
    RealForm {
        vr,
        mr,
        sweeps,
        best_cond,
    }
}

/// Solves `K̃ V_r = M_r`, forms `K = V₁Σ₁⁻¹K̃` and verifies the achieved poles.
fn finish(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    range: &Range,
    eigs: &[(Complex<f64>, usize)],
    form: &RealForm,
) -> Result<DMatrix<f64>, DesignError> {
    let RealForm {
        vr,
        mr,
        sweeps,
        best_cond,
    } = form;
    let (sweeps, best_cond) = (*sweeps, *best_cond);
    let n = a.nrows();
    let singular = DesignError::NoConvergence {
        what: "place (closed-loop eigenvector matrix is singular)",
        iterations: sweeps,
        residual: best_cond,
    };
    let svr = singular_values(vr).ok_or_else(|| singular.clone())?;
    if !gt(svr.min(), n as f64 * EPS * svr.max()) {
        return Err(singular);
    }
    let kt = vr
        .transpose()
        .lu()
        .solve(&mr.transpose())
        .ok_or_else(|| singular.clone())?;
    let k = &range.v1 * &range.s1_inv * kt.transpose();
    if !k.iter().all(|x| x.is_finite()) {
        return Err(DesignError::NonFinite { what: "place gain" });
    }

    // Verify the achieved poles.
    let achieved = eigenvalues(&(a - b * &k))?;
    let requested: Vec<Complex<f64>> = eigs.iter().map(|e| e.0).collect();
    let (worst, _) = match_eigenvalues(&achieved, &requested, a.norm());
    if worst > 1.0 {
        return Err(DesignError::NoConvergence {
            what: "place (achieved poles miss the request; problem ill-conditioned)",
            iterations: sweeps,
            residual: worst,
        });
    }
    Ok(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn mat(&mut self, r: usize, c: usize) -> DMatrix<f64> {
            DMatrix::from_fn(r, c, |_, _| 4.0 * self.next() - 2.0)
        }
    }

    /// The real sweeps against the general (complex) ones on 1000 random controllable problems
    /// (n = 2..8, m = 1..3; 2..3 for n > 6) with real poles: both fail alike, or give the
    /// same gain to 1e-9 relative (most of them bit for bit; up to 6 states the worst differ by
    /// a few 1e-12, with 7 and 8 random states by up to 3.2e-10: the rounding of either,
    /// amplified by those eigenvector matrices' conditioning).
    #[test]
    fn real_sweeps_give_the_general_gains() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let (mut tried, mut worst) = (0, 0.0_f64);
        let mut diffs = Vec::new();
        while tried < 1000 {
            let n = 2 + (rng.next() * 7.0) as usize;
            // One input and seven or eight random states: the single eigenvector matrix is so
            // ill-conditioned that rounding decides whether the achieved poles match, in either
            // sweep (one such problem misses by 3.8 in one and passes in the other). The
            // models' problems of that size have two or three inputs (observers: outputs).
            let m = if n > 6 {
                2 + (rng.next() * 2.0) as usize
            } else {
                1 + (rng.next() * 3.0) as usize
            };
            let (a, b) = (rng.mat(n, n), rng.mat(n, m));
            if controllability_rank(&a, &b).unwrap() < n {
                continue;
            }
            let poles: Vec<Pole> = (0..n)
                .map(|i| Pole::Real(-(0.7 + 1.1 * i as f64 + 0.5 * rng.next())))
                .collect();
            let eigs = expand_exact(&poles, n).unwrap();
            tried += 1;
            let mut fast = Assignment::new(a.clone(), b.clone());
            let mut general = Assignment::new(a.clone(), b.clone());
            match (
                fast.place_with(&eigs, true),
                general.place_with(&eigs, false),
            ) {
                (Ok(k1), Ok(k2)) => {
                    let d = (&k1 - &k2).norm() / k2.norm();
                    diffs.push(d);
                    worst = worst.max(d);
                }
                (Err(e1), Err(e2)) => assert_eq!(
                    std::mem::discriminant(&e1),
                    std::mem::discriminant(&e2),
                    "{e1:?} vs {e2:?}"
                ),
                (r1, r2) => panic!("n {n} m {m}: {:?} vs {:?}", r1.err(), r2.err()),
            }
        }
        diffs.sort_by(f64::total_cmp);
        println!(
            "placed {} of {tried}; relative gain differences: median {:e}, 99% {:e}, worst {worst:e}",
            diffs.len(),
            diffs[diffs.len() / 2],
            diffs[diffs.len() * 99 / 100]
        );
        assert!(worst <= 1e-9, "worst {worst:e}");
    }
}
