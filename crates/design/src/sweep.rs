//! The conditioning sweeps of [`crate::place`] when every requested pole is real: the same
//! steps as the general (complex) sweeps, in real arithmetic on fixed-size arrays.
//!
//! With real poles every admissible space `S(λ)` and every eigenvector is real, and the general
//! sweeps compute on complex numbers whose imaginary parts are all zero: each product, sum and
//! norm is then the real one, so doing the same steps in real arithmetic gives the same
//! eigenvector matrix up to rounding. The steps are: the new column `i` is the normalised
//! projection onto `S(λᵢ)` of the unit vector orthogonal to the other columns (the last column
//! of the Q of a Householder QR of those columns; only its direction matters, the result does
//! not depend on its sign), kept only if the projection is longer than `1e-10`; after each
//! sweep the 2-norm condition number of `V` (Golub–Kahan bidiagonalisation and implicit-shift
//! QR on the bidiagonal, singular values only), the best-conditioned `V` kept, and the stop
//! when the condition number changes by at most `1e-6` relative.
//!
//! The state dimension is a const parameter (up to [`MAX_N`]) so that every loop has a fixed
//! length and nothing is allocated; larger problems take the general sweeps.

use crate::linalg::{EPS, gt, singular_values};
use nalgebra::DMatrix;

/// Maximum number of conditioning sweeps over the eigenvector matrix (as the general sweeps).
pub(crate) const MAX_SWEEPS: usize = 30;

/// Largest state dimension of the real sweeps: the helicopter's six states and the two input
/// biases of an estimator with disturbance states (the tests compare the real and the
/// general sweeps up to that).
pub(crate) const MAX_N: usize = 8;

/// An `N × N` matrix as its columns.
type Mat<const N: usize> = [[f64; N]; N];

/// The result of the sweeps: the best-conditioned eigenvector matrix, its condition number and
/// the number of sweeps made.
#[derive(Debug, Clone)]
pub(crate) struct Swept {
    pub v: DMatrix<f64>,
    pub cond: f64,
    pub sweeps: usize,
}

/// Up to [`MAX_SWEEPS`] sweeps from the initial eigenvector matrix `v` (n × n, real), column
/// `i` kept in `spaces[i]` (n × r, orthonormal columns, the same r for all); `None` when
/// `n > MAX_N`.
pub(crate) fn real_sweeps(v: &DMatrix<f64>, spaces: &[&DMatrix<f64>]) -> Option<Swept> {
    if v.nrows() > MAX_N {
        return None;
    }
    macro_rules! dispatch {
        ($($n:literal)*) => {
            match v.nrows() {
                $($n => Some(run::<$n>(v, spaces)),)*
                _ => None,
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8)
}

/// The condition number of the real sweeps for an n × n matrix (`None` when `n > MAX_N`).
#[cfg(test)]
pub(crate) fn real_cond(v: &DMatrix<f64>) -> Option<f64> {
    macro_rules! dispatch {
        ($($n:literal)*) => {
            match v.nrows() {
                $($n => Some(cond::<$n>(&to_array(v))),)*
                _ => None,
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8)
}

fn to_array<const N: usize>(m: &DMatrix<f64>) -> Mat<N> {
    let mut out = [[0.0; N]; N];
    for (j, col) in out.iter_mut().enumerate().take(m.ncols()) {
        col.copy_from_slice(m.column(j).as_slice());
    }
    out
}

fn to_dmatrix<const N: usize>(m: &Mat<N>) -> DMatrix<f64> {
    DMatrix::from_fn(N, N, |i, j| m[j][i])
}

fn run<const N: usize>(v0: &DMatrix<f64>, spaces: &[&DMatrix<f64>]) -> Swept {
    debug_assert_eq!(v0.shape(), (N, N));
    debug_assert_eq!(spaces.len(), N);
    let r = spaces.first().map_or(0, |s| s.ncols());
    let mut s = [[[0.0; N]; N]; N];
    for (si, space) in s.iter_mut().zip(spaces) {
        debug_assert_eq!(space.shape(), (N, r));
        *si = to_array(space);
    }
    let mut v: Mat<N> = to_array(v0);
    let mut best_v = v;
    let mut best_cond = cond(&v);
    let mut prev_cond = best_cond;
    let mut sweeps = 0;
    if N > 1 {
        for _ in 0..MAX_SWEEPS {
            sweeps += 1;
            sweep(&mut v, &s, r);
            let c = cond(&v);
            if c < best_cond {
                best_cond = c;
                best_v = v;
            }
            if c.is_finite() && prev_cond.is_finite() && (prev_cond - c).abs() <= 1e-6 * c {
                break;
            }
            prev_cond = c;
        }
    }
    Swept {
        v: to_dmatrix(&best_v),
        cond: best_cond,
        sweeps,
    }
}

/// `Σ a[l] b[l]`.
#[inline(always)]
fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut t = 0.0;
    for l in 0..N {
        t += a[l] * b[l];
    }
    t
}

/// `w -= 2 (u·w) u`: the reflection `I − 2uuᵀ` (u unit).
///
/// The reflections here act on the rows from some k on; their vectors are stored with zeros
/// above row k, so that these loops have a fixed length: the zero terms leave every sum and
/// difference exactly as over the rows from k on.
#[inline(always)]
fn reflect<const N: usize>(u: &[f64; N], w: &mut [f64; N]) {
    let t = 2.0 * dot(u, w);
    for l in 0..N {
        w[l] -= t * u[l];
    }
}

/// One sweep: column `i = 0, 1, …` in turn replaced by the projection onto the first `r`
/// columns of `s[i]` of the unit vector orthogonal to the other columns of `v`, normalised
/// (kept when the projection is not longer than `1e-10` or not finite).
///
/// The unit vector is the last column of the Q of a Householder QR of the other columns. The
/// other columns of `i` and of `i − 1` differ only in position `i − 1`, so the reflections
/// before it, and the later columns as they reflect them, are those of the previous column's
/// QR: they are kept from it (the same operations on the same numbers, so the same bits as a
/// QR from scratch) and only column `i − 1` is reflected anew.
fn sweep<const N: usize>(v: &mut Mat<N>, s: &[Mat<N>; N], r: usize) {
    let m = N - 1;
    // Columns 0..k: the reflections' vectors (zero above their row k); from k on: the other
    // columns, reflected by those.
    let mut w = [[0.0; N]; N];
    // `w` of the previous column before its reflection `i − 1`.
    let mut kept = w;
    let mut reflected = [false; N];
    for i in 0..N {
        let start = if i == 0 {
            for (k, j) in (1..N).enumerate() {
                w[k] = v[j];
            }
            0
        } else {
            w = kept;
            let mut col = v[i - 1];
            for k in 0..i - 1 {
                if reflected[k] {
                    reflect(&w[k], &mut col);
                }
            }
            w[i - 1] = col;
            i - 1
        };
        // An index loop, as the others here: with fixed lengths they unroll.
        #[allow(clippy::needless_range_loop)]
        for k in start..m {
            if k == i {
                kept = w;
            }
            reflected[k] = householder_step(&mut w, k, m);
        }
        if let Some(col) = new_column(&w, &reflected, &s[i], r) {
            v[i] = col;
        }
    }
}

/// Step `k` of the Householder QR of the first `m` columns of `w`: column `k` from row `k` on
/// replaced by the unit vector `u` of its reflection `I − 2uuᵀ` (zero above row `k`), applied
/// to columns `k + 1..m`; `false` when the column is zero there (no reflection).
#[inline(always)]
fn householder_step<const N: usize>(w: &mut Mat<N>, k: usize, m: usize) -> bool {
    let (done, rest) = w.split_at_mut(k + 1);
    let u = &mut done[k];
    u[..k].fill(0.0);
    let sq = dot(u, u);
    let norm = sq.sqrt();
    let x0 = u[k];
    let factor = 2.0 * (sq + x0.abs() * norm);
    u[k] += norm.copysign(x0);
    if factor == 0.0 {
        return false;
    }
    let f = factor.sqrt();
    for x in u.iter_mut() {
        *x /= f;
    }
    let un = dot(u, u).sqrt();
    for x in u.iter_mut() {
        *x /= un;
    }
    for col in &mut rest[..m - k - 1] {
        reflect(u, col);
    }
    true
}

/// The new column from the QR `w` of the other columns (its `N − 1` reflections): `y = Q e_n`
/// projected onto the first `r` columns of `s` and normalised, `None` when the projection is
/// not longer than `1e-10` or not finite.
fn new_column<const N: usize>(
    w: &Mat<N>,
    reflected: &[bool; N],
    s: &Mat<N>,
    r: usize,
) -> Option<[f64; N]> {
    // y = Q e_n: the reflections applied to the last unit vector, last one first.
    let mut y = [0.0; N];
    y[N - 1] = 1.0;
    for k in (0..N - 1).rev() {
        if reflected[k] {
            reflect(&w[k], &mut y);
        }
    }
    // p = S Sᵀ y.
    let mut p = [0.0; N];
    for sj in &s[..r] {
        let t = dot(sj, &y);
        for l in 0..N {
            p[l] += t * sj[l];
        }
    }
    let pn = dot(&p, &p).sqrt();
    if !gt(pn, 1e-10) || !pn.is_finite() {
        return None;
    }
    for x in &mut p {
        *x /= pn;
    }
    Some(p)
}

/// 2-norm condition number `σ_max / σ_min` of `v` (`inf` if singular or not finite).
fn cond<const N: usize>(v: &Mat<N>) -> f64 {
    match singular_value_range(v) {
        Some((max, min)) if min > 0.0 => max / min,
        Some(_) => f64::INFINITY,
        // The bidiagonal iteration declined (a numerically zero diagonal entry, or its cap):
        // the general SVD, as the general sweeps use.
        None => match singular_values(&to_dmatrix(v)) {
            Some(sv) if sv.min() > 0.0 => sv.max() / sv.min(),
            _ => f64::INFINITY,
        },
    }
}

/// Largest and smallest singular value of `v`, or `None` when the bidiagonal QR declines.
fn singular_value_range<const N: usize>(v: &Mat<N>) -> Option<(f64, f64)> {
    if !v.iter().flatten().all(|x| x.is_finite()) {
        return Some((f64::NAN, f64::NAN));
    }
    let amax = v.iter().flatten().fold(0.0_f64, |m, x| m.max(x.abs()));
    if amax == 0.0 {
        return Some((0.0, 0.0));
    }
    let mut a = *v;
    for x in a.iter_mut().flatten() {
        *x /= amax;
    }
    // Golub–Kahan bidiagonalisation: reflections from the left on columns, from the right on
    // rows, alternately; d the diagonal, e the superdiagonal.
    let mut d = [0.0; N];
    let mut e = [0.0; N];
    for k in 0..N {
        let (done, rest) = a.split_at_mut(k + 1);
        // Rows above k of column k are no longer needed: zeros, for the reflection's vector.
        let u = &mut done[k];
        u[..k].fill(0.0);
        let (beta, reflected) = householder(u, k);
        d[k] = beta;
        if reflected {
            for col in rest.iter_mut() {
                reflect(u, col);
            }
        }
        if k + 2 < N {
            // Row k from column k+1 on, as a vector with zeros above k+1.
            let mut u = [0.0; N];
            for j in k + 1..N {
                u[j] = a[j][k];
            }
            let (beta, reflected) = householder(&mut u, k + 1);
            e[k] = beta;
            if reflected {
                // Index loops: with fixed lengths they unroll.
                #[allow(clippy::needless_range_loop)]
                for row in k + 1..N {
                    let mut t = 0.0;
                    for j in 0..N {
                        t += u[j] * a[j][row];
                    }
                    let t = 2.0 * t;
                    for j in 0..N {
                        a[j][row] -= t * u[j];
                    }
                }
            }
        } else if k + 1 < N {
            e[k] = a[k + 1][k];
        }
    }
    bidiagonal_singular_values(&mut d, &mut e[..N.saturating_sub(1)])?;
    let (max, min) = d.iter().fold((0.0_f64, f64::INFINITY), |(hi, lo), x| {
        (hi.max(x.abs()), lo.min(x.abs()))
    });
    Some((max * amax, min * amax))
}

/// Replaces `x`, zero above row `from`, by the unit vector `u` (also zero there) of the
/// reflection `I − 2uuᵀ` taking it to `(β, 0, …)` from row `from` on; returns `β` and whether a
/// reflection was needed (not for a zero `x`, left as it is).
#[inline(always)]
fn householder<const N: usize>(x: &mut [f64; N], from: usize) -> (f64, bool) {
    let norm = dot(x, x).sqrt();
    if norm == 0.0 {
        return (0.0, false);
    }
    let beta = -norm.copysign(x[from]);
    x[from] -= beta;
    let un = dot(x, x).sqrt();
    for v in x.iter_mut() {
        *v /= un;
    }
    (beta, true)
}

/// `sqrt(f² + g²)` for the scaled entries here (at most about `n²`), so the plain square root
/// cannot overflow; `hypot` only where it would underflow.
#[inline(always)]
fn pythag(f: f64, g: f64) -> f64 {
    let r2 = f * f + g * g;
    if r2 > 1e-290 { r2.sqrt() } else { f.hypot(g) }
}

/// `(c, s, r)` with `[c s; −s c] [f; g] = [r; 0]`.
#[inline(always)]
fn rotation(f: f64, g: f64) -> (f64, f64, f64) {
    if g == 0.0 {
        return (1.0, 0.0, f);
    }
    let r = pythag(f, g);
    (f / r, g / r, r)
}

/// Singular values (as `|d|`, unsorted) of the upper bidiagonal matrix with diagonal `d` and
/// superdiagonal `e`, by Golub–Kahan implicit-shift QR steps (Wilkinson shift) with the usual
/// relative splitting test `|eᵢ| <= ε (|dᵢ| + |dᵢ₊₁|)`. `None` when a diagonal entry of an
/// unsplit block is numerically zero (`<= ε ‖B‖`), after `30 n` steps, or for a non-finite
/// result, for the caller's general fallback.
fn bidiagonal_singular_values(d: &mut [f64], e: &mut [f64]) -> Option<()> {
    let n = d.len();
    if n <= 1 {
        return Some(());
    }
    let bnorm = d
        .iter()
        .chain(e.iter())
        .fold(0.0_f64, |m, x| m.max(x.abs()));
    let tiny = EPS * bnorm;
    let mut hi = n - 1;
    let mut steps = 0;
    while hi > 0 {
        for i in 0..hi {
            if e[i].abs() <= EPS * (d[i].abs() + d[i + 1].abs()) {
                e[i] = 0.0;
            }
        }
        if e[hi - 1] == 0.0 {
            hi -= 1;
            continue;
        }
        let mut lo = hi - 1;
        while lo > 0 && e[lo - 1] != 0.0 {
            lo -= 1;
        }
        if d[lo..=hi].iter().any(|x| x.abs() <= tiny) {
            return None;
        }
        steps += 1;
        if steps > 30 * n {
            return None;
        }
        // Wilkinson shift from the trailing 2 × 2 of BᵀB on the block.
        let (dm1, dm, em1) = (d[hi - 1], d[hi], e[hi - 1]);
        let em2 = if hi - 1 > lo { e[hi - 2] } else { 0.0 };
        let t11 = dm1 * dm1 + em2 * em2;
        let t12 = dm1 * em1;
        let t22 = dm * dm + em1 * em1;
        let delta = 0.5 * (t11 - t22);
        let denom = delta + pythag(delta, t12).copysign(if delta == 0.0 { 1.0 } else { delta });
        let mu = if denom == 0.0 {
            t22
        } else {
            t22 - t12 * t12 / denom
        };
        let mut y = d[lo] * d[lo] - mu;
        let mut z = d[lo] * e[lo];
        for k in lo..hi {
            // From the right on columns k, k+1: clears z (at row k−1, or starts the chase).
            let (c, s, r) = rotation(y, z);
            if k > lo {
                e[k - 1] = r;
            }
            y = c * d[k] + s * e[k];
            e[k] = c * e[k] - s * d[k];
            z = s * d[k + 1];
            d[k + 1] *= c;
            // From the left on rows k, k+1: clears the bulge z at (k+1, k).
            let (c, s, r) = rotation(y, z);
            d[k] = r;
            y = c * e[k] + s * d[k + 1];
            d[k + 1] = c * d[k + 1] - s * e[k];
            if k + 1 < hi {
                z = s * e[k + 1];
                e[k + 1] *= c;
            }
        }
        e[hi - 1] = y;
    }
    d.iter().all(|x| x.is_finite()).then_some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    #[test]
    fn condition_numbers_match_the_general_svd() {
        let mut seed = 0x2545_F491_4F6C_DD1D;
        for n in 1..=MAX_N {
            for trial in 0..50_i32 {
                let mut v = DMatrix::from_fn(n, n, |_, _| rng(&mut seed));
                if trial % 5 == 0 && n > 1 {
                    // Nearly dependent columns: condition numbers up to about 1e10.
                    let c0 = v.column(0).into_owned();
                    let scale = 10f64.powi(-(trial / 5));
                    v.set_column(1, &(&c0 + v.column(1) * scale));
                }
                let sv = singular_values(&v).unwrap();
                let want = sv.max() / sv.min();
                let got = real_cond(&v).unwrap();
                // Both are accurate to about ε·κ relative.
                assert!(
                    (got - want).abs() <= 50.0 * EPS * want * want,
                    "n {n} trial {trial}: {got:e} vs {want:e}"
                );
            }
        }
        assert_eq!(real_cond(&DMatrix::identity(MAX_N + 1, MAX_N + 1)), None);
    }

    /// The sweep keeping the QR of the previous column's other columns gives, bit for bit,
    /// the columns of a Householder QR of the other columns made from scratch for each.
    #[test]
    fn a_sweep_is_that_of_a_qr_from_scratch_per_column() {
        fn check<const N: usize>(seed: &mut u64) {
            let rand = |seed: &mut u64| -> Mat<N> {
                let mut m = [[0.0; N]; N];
                m.iter_mut().flatten().for_each(|x| *x = rng(seed));
                m
            };
            for trial in 0..20 {
                let mut v = rand(seed);
                if trial % 4 == 0 {
                    v[1] = v[0];
                }
                let r = 1 + trial % N;
                let mut s = [[[0.0; N]; N]; N];
                for si in &mut s {
                    // Orthonormal columns: Q of a random matrix.
                    let q = rand(seed);
                    let q = to_dmatrix(&q).qr().q();
                    *si = to_array(&q);
                }
                let mut fresh = v;
                for i in 0..N {
                    let mut w = [[0.0; N]; N];
                    for (k, j) in (0..N).filter(|&j| j != i).enumerate() {
                        w[k] = fresh[j];
                    }
                    let mut reflected = [false; N];
                    for (k, flag) in reflected.iter_mut().enumerate().take(N - 1) {
                        *flag = householder_step(&mut w, k, N - 1);
                    }
                    if let Some(col) = new_column(&w, &reflected, &s[i], r) {
                        fresh[i] = col;
                    }
                }
                sweep(&mut v, &s, r);
                assert_eq!(v, fresh, "N {N} trial {trial}");
            }
        }
        let mut seed = 0x0123_4567_89AB_CDEF;
        check::<2>(&mut seed);
        check::<3>(&mut seed);
        check::<4>(&mut seed);
        check::<5>(&mut seed);
        check::<6>(&mut seed);
    }

    #[test]
    fn condition_of_singular_and_non_finite_matrices() {
        assert_eq!(real_cond(&DMatrix::zeros(3, 3)), Some(f64::INFINITY));
        let mut v = DMatrix::identity(3, 3);
        v.set_column(2, &v.column(0).into_owned());
        assert!(real_cond(&v).unwrap() > 1e15);
        let mut v = DMatrix::identity(3, 3);
        v[(1, 1)] = f64::NAN;
        assert_eq!(real_cond(&v), Some(f64::INFINITY));
    }
}
