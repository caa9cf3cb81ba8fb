//! Shared fixtures: the helicopter models and comparison helpers.
#![allow(dead_code)]

use heli_design::Complex;
use nalgebra::DMatrix;

/// Case 1 (helicopters 3-10, V_s* = 7.3 V).
pub const C1_K1: f64 = 0.5429638854296397;
pub const C1_K2: f64 = 0.08737552772681133;
pub const C1_K3: f64 = -0.6117390287629593;
/// Case 2 (V_s* = 6.5 V).
pub const C2_K1: f64 = 0.60979020979021;
pub const C2_K2: f64 = 0.098129438831650;

pub fn m(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

pub fn diag(d: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(d))
}

/// x = [p, p_dot, e_dot], u = [V_s_tilde, V_d].
pub fn a3() -> DMatrix<f64> {
    m(3, 3, &[0., 1., 0., 0., 0., 0., 0., 0., 0.])
}
pub fn b3(k1: f64, k2: f64) -> DMatrix<f64> {
    m(3, 2, &[0., 0., 0., k1, k2, 0.])
}
/// y = [p, e_dot].
pub fn c3() -> DMatrix<f64> {
    m(2, 3, &[1., 0., 0., 0., 0., 1.])
}

/// x = [p, p_dot, e_dot, gamma, zeta].
pub fn a5() -> DMatrix<f64> {
    let mut a = DMatrix::zeros(5, 5);
    a.view_mut((0, 0), (3, 3)).copy_from(&a3());
    a.view_mut((3, 0), (2, 3)).copy_from(&c3());
    a
}
pub fn b5(k1: f64, k2: f64) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(5, 2);
    b.view_mut((0, 0), (3, 2)).copy_from(&b3(k1, k2));
    b
}

/// x = [p, p_dot, e, e_dot, lambda, lambda_dot], u = [V_s, V_d].
pub fn a6(k3: f64) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(6, 6);
    a[(0, 1)] = 1.0;
    a[(2, 3)] = 1.0;
    a[(4, 5)] = 1.0;
    a[(5, 0)] = k3;
    a
}
pub fn b6(k1: f64, k2: f64) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(6, 2);
    b[(1, 1)] = k1;
    b[(3, 0)] = k2;
    b
}
/// Output matrix selecting the given state indices.
pub fn select(states: &[usize], n: usize) -> DMatrix<f64> {
    let mut c = DMatrix::zeros(states.len(), n);
    for (i, &s) in states.iter().enumerate() {
        c[(i, s)] = 1.0;
    }
    c
}

/// |x - r| <= rel·|r|, or |x| <= abs when r == 0.
pub fn close(x: f64, r: f64, rel: f64, abs: f64) -> bool {
    if r == 0.0 {
        x.abs() <= abs
    } else {
        (x - r).abs() <= rel * r.abs()
    }
}

pub fn assert_mat_close(x: &DMatrix<f64>, r: &DMatrix<f64>, rel: f64, abs: f64) {
    assert_eq!(x.shape(), r.shape(), "shape");
    for i in 0..r.nrows() {
        for j in 0..r.ncols() {
            assert!(
                close(x[(i, j)], r[(i, j)], rel, abs),
                "entry ({i},{j}): got {:.15e}, want {:.15e}\n got {x}\n want {r}",
                x[(i, j)],
                r[(i, j)]
            );
        }
    }
}

/// Every requested eigenvalue has a distinct computed one within rel·max(|λ|, floor).
pub fn assert_eigs_match(
    computed: &[Complex<f64>],
    requested: &[Complex<f64>],
    rel: f64,
    floor: f64,
) {
    assert_eq!(computed.len(), requested.len());
    let mut used = vec![false; computed.len()];
    for r in requested {
        let (j, d) = computed
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, c)| (j, (c - r).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("an unmatched eigenvalue");
        assert!(
            d <= rel * r.norm().max(floor),
            "requested {r} nearest computed {} (|d| = {d:e})\ncomputed {computed:?}",
            computed[j]
        );
        used[j] = true;
    }
}

pub fn c(re: f64, im: f64) -> Complex<f64> {
    Complex::new(re, im)
}

/// Poles of s² + b·kv·s + b·kp (double-integrator LQR loop), accurate small root.
pub fn double_integrator_poles(b: f64, kp: f64, kv: f64) -> [Complex<f64>; 2] {
    let p = b * kv;
    let q = b * kp;
    let disc = p * p - 4.0 * q;
    if disc >= 0.0 {
        let big = -(p + disc.sqrt()) / 2.0;
        [c(big, 0.0), c(q / big, 0.0)]
    } else {
        let im = (-disc).sqrt() / 2.0;
        [c(-p / 2.0, im), c(-p / 2.0, -im)]
    }
}
