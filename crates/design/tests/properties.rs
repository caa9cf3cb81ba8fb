//! Property tests over random systems (bounded case counts so they run in seconds).

mod common;
use common::*;
use heli_design::*;
use nalgebra::DMatrix;
use proptest::prelude::*;

fn mat(rows: usize, cols: usize, lo: f64, hi: f64) -> impl Strategy<Value = DMatrix<f64>> {
    proptest::collection::vec(lo..hi, rows * cols)
        .prop_map(move |v| DMatrix::from_row_slice(rows, cols, &v))
}

/// Random (A, B, Q, R): A n×n, B n×m, Q = MᵀM + 0.1 I, R = NᵀN + 0.5 I.
fn system(
    a_range: f64,
) -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
    (2usize..=6, 1usize..=3).prop_flat_map(move |(n, m)| {
        (
            mat(n, n, -a_range, a_range),
            mat(n, m, -2.0, 2.0),
            mat(n, n, -1.0, 1.0),
            mat(m, m, -1.0, 1.0),
        )
            .prop_map(move |(a, b, mq, mr)| {
                let q = mq.transpose() * &mq + DMatrix::identity(n, n) * 0.1;
                let r = mr.transpose() * &mr + DMatrix::identity(m, m) * 0.5;
                (a, b, q, r)
            })
    })
}

/// Random requested poles: n eigenvalues, a random number of them as well-separated pairs.
fn pole_set(n: usize) -> impl Strategy<Value = Vec<Pole>> {
    (0..=n / 2, proptest::collection::vec(0.0..1.0f64, 2 * n)).prop_map(move |(pairs, jit)| {
        let mut v = Vec::new();
        for i in 0..pairs {
            v.push(Pole::Pair {
                re: -(1.0 + 1.3 * i as f64 + 0.5 * jit[2 * i]),
                im: 0.5 + jit[2 * i + 1],
            });
        }
        for i in 0..(n - 2 * pairs) {
            v.push(Pole::Real(-(0.7 + 1.1 * i as f64 + 0.5 * jit[n + i])));
        }
        v
    })
}

/// Distance-to-uncontrollability proxy: min over eigenvalues λ of A of σ_min([A − λI, B]),
/// relative to ‖[A, B]‖_F. Random systems below 1e-2 are nearly uncontrollable and have
/// Riccati solutions too ill-conditioned for tight residual checks.
fn pbh_margin(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    let scale = (a.norm_squared() + b.norm_squared()).sqrt();
    eigenvalues(a)
        .unwrap()
        .iter()
        .map(|z| {
            let mut f = DMatrix::<Complex<f64>>::zeros(n + b.ncols(), n);
            for i in 0..n {
                for j in 0..n {
                    f[(j, i)] = Complex::new(a[(i, j)], 0.0)
                        - if i == j { *z } else { Complex::new(0.0, 0.0) };
                }
                for j in 0..b.ncols() {
                    f[(n + j, i)] = Complex::new(b[(i, j)], 0.0);
                }
            }
            f.singular_values().min() / scale
        })
        .fold(f64::INFINITY, f64::min)
}

fn care_terms(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> (f64, f64) {
    let lin = a.transpose() * x + x * a;
    let quad = x * g * x;
    let res = (&lin - &quad + q).norm();
    (res, q.norm() + lin.norm() + quad.norm())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn care_residual_small_and_closed_loop_hurwitz((a, b, q, r) in system(2.0)) {
        prop_assume!(pbh_margin(&a, &b) > 1e-2);
        let sol = care(&a, &b, &q, &r).unwrap();
        let g = &b * r.clone().try_inverse().unwrap() * b.transpose();
        let (res, terms) = care_terms(&a, &g, &q, &sol.x);
        prop_assert!(res <= 1e-8 * terms, "res {res:e} terms {terms:e}");
        prop_assert!(res <= 1e-6 * q.norm() * (1.0 + sol.x.norm()).powi(2), "res {res:e}");
        prop_assert!(sol.residual <= 1e-8);
        prop_assert!((&sol.x - sol.x.transpose()).norm() <= 1e-12 * sol.x.norm());
        let l = lqr(&a, &b, &q, &r).unwrap();
        prop_assert!(l.poles.iter().all(|z| z.re < 0.0));
        let ev = eigenvalues(&(&a - &b * &l.k)).unwrap();
        assert_eigs_match(&ev, &l.poles, 1e-9, 1e-6);
        // X is positive definite (Q > 0).
        prop_assert!(sol.x.clone().cholesky().is_some());
    }

    #[test]
    fn dare_residual_small_and_dlqr_schur_stable((a, b, q, r) in system(1.5)) {
        prop_assume!(pbh_margin(&a, &b) > 1e-2);
        let sol = dare(&a, &b, &q, &r).unwrap();
        let x = &sol.x;
        let bx = b.transpose() * x;
        let s = &r + &bx * &b;
        let corr = (&bx * &a).transpose() * s.clone().try_inverse().unwrap() * (&bx * &a);
        let axa = a.transpose() * x * &a;
        let res = (&axa - x - &corr + &q).norm();
        let terms = q.norm() + x.norm() + axa.norm() + corr.norm();
        prop_assert!(res <= 1e-8 * terms, "res {res:e} terms {terms:e}");
        prop_assert!(sol.residual <= 1e-8);
        let d = dlqr(&a, &b, &q, &r).unwrap();
        prop_assert!(d.poles.iter().all(|z| z.norm() < 1.0));
        let k = s.try_inverse().unwrap() * (&bx * &a);
        assert_mat_close(&d.k, &k, 1e-8, 1e-8 * k.norm().max(1.0));
    }

    #[test]
    fn kalman_gain_is_consistent((a, b, q, r) in system(1.5)) {
        prop_assume!(pbh_margin(&a.transpose(), &b) > 1e-2);
        // Use Bᵀ as a measurement matrix (p = m outputs).
        let c = b.transpose();
        let kf = kalman_gain_discrete(&a, &c, &q, &r).unwrap();
        let p = &kf.p_prior;
        let s = &c * p * c.transpose() + &r;
        let l = p * c.transpose() * s.clone().try_inverse().unwrap();
        assert_mat_close(&kf.l, &l, 1e-8, 1e-8 * l.norm().max(1.0));
        // Filter DARE: P = A P Aᵀ − A P Cᵀ S⁻¹ C P Aᵀ + Q.
        let rhs = &a * p * a.transpose() - &a * p * c.transpose() * s.try_inverse().unwrap() * &c * p * a.transpose() + &q;
        prop_assert!((p - &rhs).norm() <= 1e-8 * (p.norm() + q.norm()));
        // Prior error dynamics A(I − LC) are Schur stable.
        let n = a.nrows();
        let ev = eigenvalues(&(&a * (DMatrix::identity(n, n) - &kf.l * &c))).unwrap();
        prop_assert!(ev.iter().all(|z| z.norm() < 1.0));
    }

    #[test]
    fn place_observer_achieves_random_poles(
        (a, cm, poles) in (2usize..=6, 1usize..=3).prop_flat_map(|(n, p)| {
            let p = p.min(n);
            (mat(n, n, -2.0, 2.0), mat(p, n, -2.0, 2.0), pole_set(n))
        })
    ) {
        let n = a.nrows();
        prop_assume!(observability_rank(&a, &cm).unwrap() == n);
        // Contract: either the poles are placed (verified inside at 1e-6 relative; 1e-5 here
        // because an independent eigenvalue computation of an ill-conditioned closed loop
        // differs at that level), or the problem is reported as too ill-conditioned.
        // `placement_success_rate` bounds how often the latter happens.
        match place_observer(&a, &cm, &poles) {
            Ok(l) => {
                let ev = eigenvalues(&(&a - &l * &cm)).unwrap();
                assert_eigs_match(&ev, &expand_poles(&poles).unwrap(), 1e-5, 1.0);
            }
            Err(e) => prop_assert!(matches!(e, DesignError::NoConvergence { .. }), "{e:?}"),
        }
    }

    #[test]
    fn place_achieves_random_poles(
        (a, b, poles) in (2usize..=6, 1usize..=3).prop_flat_map(|(n, m)| {
            (mat(n, n, -2.0, 2.0), mat(n, m, -2.0, 2.0), pole_set(n))
        })
    ) {
        let n = a.nrows();
        prop_assume!(controllability_rank(&a, &b).unwrap() == n);
        match place(&a, &b, &poles) {
            Ok(k) => {
                let ev = eigenvalues(&(&a - &b * &k)).unwrap();
                assert_eigs_match(&ev, &expand_poles(&poles).unwrap(), 1e-5, 1.0);
            }
            Err(e) => prop_assert!(matches!(e, DesignError::NoConvergence { .. }), "{e:?}"),
        }
    }

    #[test]
    fn staircase_rank_finds_controllable_dimension(
        (n, k, t, a11, a12, a22, b1) in (2usize..=6).prop_flat_map(|n| (Just(n), 1..n)).prop_flat_map(|(n, k)| {
            (Just(n), Just(k), mat(n, n, -1.0, 1.0), mat(k, k, -2.0, 2.0), mat(k, n - k, -2.0, 2.0),
             mat(n - k, n - k, -2.0, 2.0), mat(k, 1, 0.5, 2.0))
        })
    ) {
        // Orthogonal similarity of a Kalman-decomposed system whose controllable part has
        // dimension k (a companion-like chain keeps (A11, b1) controllable).
        let mut a11 = a11;
        for i in 1..k { a11[(i, i - 1)] = 3.0; }
        for i in 1..k { for j in 0..i - 1 { a11[(i, j)] = 0.0; } }
        let mut b1m = DMatrix::zeros(k, 1);
        b1m[(0, 0)] = b1[(0, 0)];
        let mut at = DMatrix::zeros(n, n);
        at.view_mut((0, 0), (k, k)).copy_from(&a11);
        at.view_mut((0, k), (k, n - k)).copy_from(&a12);
        at.view_mut((k, k), (n - k, n - k)).copy_from(&a22);
        let mut bt = DMatrix::zeros(n, 1);
        bt.view_mut((0, 0), (k, 1)).copy_from(&b1m);
        let qo = t.qr().q();
        let a = &qo * at * qo.transpose();
        let b = &qo * bt;
        prop_assert_eq!(controllability_rank(&a, &b).unwrap(), k);
        prop_assert_eq!(observability_rank(&a.transpose(), &b.transpose()).unwrap(), k);
    }

    #[test]
    fn c2d_scalar_formula(a in -3.0..3.0f64, b in -2.0..2.0f64, dt in 1e-3..1.0f64) {
        let d = c2d_zoh(&m(1, 1, &[a]), &m(1, 1, &[b]), dt).unwrap();
        let ad = (a * dt).exp();
        let bd = if a.abs() < 1e-12 { b * dt } else { (a * dt).exp_m1() / a * b };
        prop_assert!(close(d.ad[(0, 0)], ad, 1e-12, 1e-15));
        prop_assert!((d.bd[(0, 0)] - bd).abs() <= 1e-12 * bd.abs().max(1e-300) + 1e-15);
    }

    #[test]
    fn c2d_double_integrator_and_semigroup(dt in 1e-4..10.0f64, (a, b) in (2usize..=5, 1usize..=2).prop_flat_map(|(n, m)| (mat(n, n, -1.0, 1.0), mat(n, m, -1.0, 1.0)))) {
        let d = c2d_zoh(&m(2, 2, &[0., 1., 0., 0.]), &m(2, 1, &[0., 1.]), dt).unwrap();
        assert_mat_close(&d.ad, &m(2, 2, &[1., dt, 0., 1.]), 1e-12, 1e-14);
        assert_mat_close(&d.bd, &m(2, 1, &[dt * dt / 2.0, dt]), 1e-12, 1e-14);
        // Two steps of dt/2 equal one step of dt.
        let h = c2d_zoh(&a, &b, dt / 2.0).unwrap();
        let f = c2d_zoh(&a, &b, dt).unwrap();
        let ad2 = &h.ad * &h.ad;
        let bd2 = &h.ad * &h.bd + &h.bd;
        prop_assert!((&f.ad - ad2).norm() <= 1e-10 * f.ad.norm());
        prop_assert!((&f.bd - bd2).norm() <= 1e-10 * f.bd.norm().max(1e-300));
    }

    #[test]
    fn eigenvalues_trace_and_determinant(a in (1usize..=7).prop_flat_map(|n| mat(n, n, -3.0, 3.0))) {
        let ev = eigenvalues(&a).unwrap();
        prop_assert_eq!(ev.len(), a.nrows());
        let sum: Complex<f64> = ev.iter().sum();
        let prod: Complex<f64> = ev.iter().product();
        let scale = a.norm().max(1.0);
        prop_assert!((sum.re - a.trace()).abs() <= 1e-10 * scale * a.nrows() as f64);
        prop_assert!(sum.im.abs() <= 1e-10 * scale * a.nrows() as f64);
        let det = a.determinant();
        prop_assert!((prod.re - det).abs() <= 1e-9 * scale.powi(a.nrows() as i32));
        prop_assert!(ev.windows(2).all(|w| (w[0].re, w[0].im) <= (w[1].re, w[1].im)));
    }
}

/// Deterministic xorshift generator for the batch test below.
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

/// Over 400 random controllable problems (n = 2..6, m = 1..3, mixed real/complex poles), at
/// least 97% are placed; every returned gain was verified inside `place`, and is re-checked.
#[test]
fn placement_success_rate() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let (mut tried, mut ok, mut multi_fail) = (0, 0, 0);
    while tried < 400 {
        let n = 2 + (rng.next() * 5.0) as usize;
        let m = 1 + (rng.next() * 3.0) as usize;
        let (a, b) = (rng.mat(n, n), rng.mat(n, m));
        if controllability_rank(&a, &b).unwrap() < n {
            continue;
        }
        let pairs = (rng.next() * (n / 2 + 1) as f64) as usize;
        let mut poles = Vec::new();
        for i in 0..pairs {
            poles.push(Pole::Pair {
                re: -(1.0 + 1.3 * i as f64 + 0.5 * rng.next()),
                im: 0.5 + rng.next(),
            });
        }
        for i in 0..(n - 2 * pairs) {
            poles.push(Pole::Real(-(0.7 + 1.1 * i as f64 + 0.5 * rng.next())));
        }
        tried += 1;
        match place(&a, &b, &poles) {
            Ok(k) => {
                ok += 1;
                let ev = eigenvalues(&(&a - &b * &k)).unwrap();
                assert_eigs_match(&ev, &expand_poles(&poles).unwrap(), 1e-5, 1.0);
            }
            Err(DesignError::NoConvergence { .. }) if m == 1 => {}
            Err(DesignError::NoConvergence { .. }) => multi_fail += 1,
            Err(e) => panic!("unexpected {e:?}"),
        }
    }
    println!("placed {ok}/{tried}, multi-input failures {multi_fail}");
    assert!(ok * 100 >= 97 * tried, "{ok}/{tried} placed");
    assert!(multi_fail <= 2, "{multi_fail} multi-input failures");
}
