//! Failure modes: typed errors, never panics or hangs.

mod common;
use common::*;
use heli_design::*;
use nalgebra::DMatrix;
use std::time::{Duration, Instant};

fn nan_in(mut a: DMatrix<f64>) -> DMatrix<f64> {
    a[(0, 0)] = f64::NAN;
    a
}

#[test]
fn nan_or_inf_inputs_return_non_finite() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let (q, r) = (diag(&[1., 1., 1.]), diag(&[1., 1.]));
    let bad = nan_in(a.clone());
    let is_nf = |e: DesignError| matches!(e, DesignError::NonFinite { .. });
    assert!(is_nf(eigenvalues(&bad).unwrap_err()));
    assert!(is_nf(care(&bad, &b, &q, &r).unwrap_err()));
    assert!(is_nf(lqr(&a, &nan_in(b.clone()), &q, &r).unwrap_err()));
    assert!(is_nf(care(&a, &b, &nan_in(q.clone()), &r).unwrap_err()));
    assert!(is_nf(dare(&a, &b, &q, &nan_in(r.clone())).unwrap_err()));
    assert!(is_nf(dlqr(&bad, &b, &q, &r).unwrap_err()));
    assert!(is_nf(
        kalman_gain_discrete(&bad, &c3(), &q, &r).unwrap_err()
    ));
    assert!(is_nf(
        place(
            &bad,
            &b,
            &[Pole::Real(-1.), Pole::Real(-2.), Pole::Real(-3.)]
        )
        .unwrap_err()
    ));
    assert!(is_nf(
        place_observer(
            &bad,
            &c3(),
            &[Pole::Real(-1.), Pole::Real(-2.), Pole::Real(-3.)]
        )
        .unwrap_err()
    ));
    assert!(is_nf(
        feedforward(&a, &b, &c3(), &nan_in(DMatrix::zeros(2, 3))).unwrap_err()
    ));
    assert!(is_nf(c2d_zoh(&bad, &b, 0.01).unwrap_err()));
    assert!(is_nf(c2d_zoh(&a, &b, f64::NAN).unwrap_err()));
    assert!(is_nf(controllability_rank(&bad, &b).unwrap_err()));
    assert!(is_nf(observability_matrix(&a, &nan_in(c3())).unwrap_err()));
    let mut inf = a.clone();
    inf[(1, 2)] = f64::INFINITY;
    assert!(is_nf(eigenvalues(&inf).unwrap_err()));
    assert_eq!(rank(&bad), 0);
}

#[test]
fn unstabilisable_care_returns_error_quickly() {
    let t = Instant::now();
    let one = m(1, 1, &[1.]);
    assert_eq!(
        care(&one, &m(1, 1, &[0.]), &one, &one).unwrap_err(),
        DesignError::NotStabilizable
    );
    assert_eq!(
        lqr(&one, &m(1, 1, &[0.]), &one, &one).unwrap_err(),
        DesignError::NotStabilizable
    );
    // Uncontrollable unstable mode in a larger system.
    let a = m(2, 2, &[1., 0., 0., -1.]);
    let b = m(2, 1, &[0., 1.]);
    assert_eq!(
        care(&a, &b, &diag(&[1., 1.]), &one).unwrap_err(),
        DesignError::NotStabilizable
    );
    // Uncontrollable marginal (integrator) mode, as the travel axis without pitch coupling.
    let mut a6z = a6(0.0);
    a6z[(5, 0)] = 0.0;
    let err = lqr(
        &a6z,
        &b6(C1_K1, C1_K2),
        &DMatrix::identity(6, 6),
        &diag(&[1., 1.]),
    )
    .unwrap_err();
    assert_eq!(err, DesignError::NotStabilizable);
    // Integrator invisible to Q: no stabilising solution either.
    let zero = m(1, 1, &[0.]);
    assert_eq!(
        care(&zero, &one, &zero, &one).unwrap_err(),
        DesignError::NotDetectable
    );
    // Discrete: unstable uncontrollable, and a unit-circle mode unseen by Q.
    assert_eq!(
        dare(&m(1, 1, &[2.]), &zero, &one, &one).unwrap_err(),
        DesignError::NotStabilizable
    );
    assert_eq!(
        dlqr(&one, &one, &zero, &one).unwrap_err(),
        DesignError::NotDetectable
    );
    assert!(t.elapsed() < Duration::from_secs(5));
}

#[test]
fn kalman_on_undetectable_system_is_not_detectable() {
    // An unstable state that the measurement never sees.
    let ad = m(2, 2, &[1.2, 0., 0., 0.5]);
    let c = m(1, 2, &[0., 1.]);
    let err = kalman_gain_discrete(&ad, &c, &diag(&[1., 1.]), &m(1, 1, &[1.])).unwrap_err();
    assert_eq!(err, DesignError::NotDetectable);
}

#[test]
fn place_on_uncontrollable_system_is_an_error() {
    let a = m(2, 2, &[1., 0., 0., 2.]);
    let b = m(2, 1, &[1., 0.]);
    let err = place(&a, &b, &[Pole::Real(-1.), Pole::Real(-2.)]).unwrap_err();
    assert_eq!(err, DesignError::NotControllable { rank: 1, n: 2 });
    // The pitch-only subsystem of the 6-state model cannot move elevation.
    let err = place(
        &a6(C1_K3),
        &b6(C1_K1, 0.0),
        &(1..=6).map(|i| Pole::Real(-(i as f64))).collect::<Vec<_>>(),
    )
    .unwrap_err();
    assert_eq!(err, DesignError::NotControllable { rank: 4, n: 6 });
}

#[test]
fn bad_poles_are_rejected() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let bp = |e: DesignError| match e {
        DesignError::BadPole { index, .. } => index,
        other => panic!("expected BadPole, got {other:?}"),
    };
    // Pair without positive imaginary part.
    assert_eq!(
        bp(place(&a, &b, &[Pole::Real(-1.), Pole::Pair { re: -1., im: 0. }]).unwrap_err()),
        1
    );
    assert_eq!(
        bp(place(&a, &b, &[Pole::Pair { re: -1., im: -2. }, Pole::Real(-1.)]).unwrap_err()),
        0
    );
    // Wrong counts.
    assert_eq!(
        bp(place(&a, &b, &[Pole::Real(-1.), Pole::Real(-2.)]).unwrap_err()),
        2
    );
    assert_eq!(
        bp(place(
            &a,
            &b,
            &[
                Pole::Real(-1.),
                Pole::Real(-2.),
                Pole::Pair { re: -1., im: 1. }
            ]
        )
        .unwrap_err()),
        2
    );
    assert_eq!(bp(place(&a, &b, &[]).unwrap_err()), 0);
    // Non-finite.
    assert_eq!(
        bp(place(
            &a,
            &b,
            &[Pole::Real(f64::NAN), Pole::Real(-2.), Pole::Real(-3.)]
        )
        .unwrap_err()),
        0
    );
    assert_eq!(
        bp(expand_poles(&[Pole::Pair {
            re: -1.,
            im: f64::INFINITY
        }])
        .unwrap_err()),
        0
    );
    // Multiplicity above rank(B) (= 2 here, 1 for a single input).
    assert_eq!(bp(place(&a, &b, &[Pole::Real(-2.); 3]).unwrap_err()), 2);
    let di = m(2, 2, &[0., 1., 0., 0.]);
    assert_eq!(
        bp(place(
            &di,
            &m(2, 1, &[0., 1.]),
            &[Pole::Real(-1.), Pole::Real(-1.)]
        )
        .unwrap_err()),
        1
    );
    // Observer: same checks on the dual.
    assert_eq!(
        bp(place_observer(&a, &c3(), &[Pole::Real(-1.)]).unwrap_err()),
        1
    );
}

#[test]
fn expand_poles_order() {
    let e = expand_poles(&[Pole::Real(-1.), Pole::Pair { re: -2., im: 3. }]).unwrap();
    assert_eq!(e, vec![c(-1., 0.), c(-2., 3.), c(-2., -3.)]);
    assert_eq!(Pole::Pair { re: 0., im: 1. }.count(), 2);
}

#[test]
fn dimension_mismatches() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let (q, r) = (diag(&[1., 1., 1.]), diag(&[1., 1.]));
    let dm = |e: DesignError| matches!(e, DesignError::DimensionMismatch { .. });
    assert!(dm(lqr(&a, &m(2, 2, &[1., 0., 0., 1.]), &q, &r).unwrap_err()));
    assert!(dm(lqr(&a, &b, &diag(&[1., 1.]), &r).unwrap_err()));
    assert!(dm(lqr(&a, &b, &q, &diag(&[1.])).unwrap_err()));
    assert!(dm(care(&m(2, 3, &[0.; 6]), &b, &q, &r).unwrap_err()));
    assert!(dm(dare(&DMatrix::zeros(0, 0), &b, &q, &r).unwrap_err()));
    assert!(dm(eigenvalues(&DMatrix::zeros(0, 0)).unwrap_err()));
    assert!(dm(eigenvalues(&m(1, 2, &[1., 2.])).unwrap_err()));
    assert!(dm(feedforward(
        &a,
        &b,
        &m(1, 3, &[1., 0., 0.]),
        &DMatrix::zeros(2, 3)
    )
    .unwrap_err()));
    assert!(dm(
        feedforward(&a, &b, &c3(), &DMatrix::zeros(3, 2)).unwrap_err()
    ));
    assert!(dm(c2d_zoh(&a, &m(2, 1, &[0., 1.]), 0.1).unwrap_err()));
    assert!(dm(
        kalman_gain_discrete(&a, &c3(), &q, &diag(&[1.])).unwrap_err()
    ));
    assert!(dm(
        controllability_matrix(&a, &DMatrix::zeros(3, 0)).unwrap_err()
    ));
    assert!(dm(observability_rank(&a, &m(1, 2, &[1., 0.])).unwrap_err()));
    assert!(dm(place_observer(
        &a,
        &m(1, 2, &[1., 0.]),
        &[Pole::Real(-1.)]
    )
    .unwrap_err()));
}

#[test]
fn weight_checks() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let q = diag(&[1., 1., 1.]);
    let mut qa = q.clone();
    qa[(0, 1)] = 0.5;
    assert_eq!(
        care(&a, &b, &qa, &diag(&[1., 1.])).unwrap_err(),
        DesignError::NotSymmetric { what: "q" }
    );
    assert_eq!(
        care(&a, &b, &diag(&[1., -1., 1.]), &diag(&[1., 1.])).unwrap_err(),
        DesignError::NotPositiveDefinite { what: "q" }
    );
    assert_eq!(
        care(&a, &b, &q, &diag(&[1., 0.])).unwrap_err(),
        DesignError::NotPositiveDefinite { what: "r" }
    );
    assert_eq!(
        dare(&a, &b, &q, &diag(&[1., -1.])).unwrap_err(),
        DesignError::NotPositiveDefinite { what: "r" }
    );
    assert_eq!(
        kalman_gain_discrete(&a, &c3(), &q, &m(2, 2, &[1., 2., 0., 1.])).unwrap_err(),
        DesignError::NotSymmetric { what: "r_v" }
    );
}

#[test]
fn feedforward_singular() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let err = feedforward(&a, &b, &c3(), &DMatrix::zeros(2, 3)).unwrap_err();
    assert_eq!(err, DesignError::Singular { what: "B K - A" });
    // y = [p_dot, p]: C (BK − A)⁻¹ B is singular (no DC path to p_dot).
    let k = lqr(&a, &b, &diag(&[10., 1., 1000.]), &diag(&[1., 0.1]))
        .unwrap()
        .k;
    let c = m(2, 3, &[0., 1., 0., 1., 0., 0.]);
    assert_eq!(
        feedforward(&a, &b, &c, &k).unwrap_err(),
        DesignError::Singular {
            what: "C (B K - A)^-1 B"
        }
    );
}

#[test]
fn c2d_bad_sample_times() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    assert_eq!(
        c2d_zoh(&a, &b, 0.0).unwrap_err(),
        DesignError::NotPositive { what: "dt_s" }
    );
    assert_eq!(
        c2d_zoh(&a, &b, -0.01).unwrap_err(),
        DesignError::NotPositive { what: "dt_s" }
    );
    assert!(matches!(
        c2d_zoh(&a, &b, f64::INFINITY).unwrap_err(),
        DesignError::NonFinite { .. }
    ));
    assert!(matches!(
        c2d_zoh(&a, &b, 1e300).unwrap_err(),
        DesignError::NonFinite { .. }
    ));
    // Fast unstable dynamics overflow the exponential: an error, not inf in the result.
    assert!(matches!(
        c2d_zoh(&m(1, 1, &[1e4]), &m(1, 1, &[1.]), 1.0).unwrap_err(),
        DesignError::NonFinite { .. }
    ));
}

#[test]
fn c2d_of_the_3_state_model() {
    // p, p_dot are a double integrator driven by K1·V_d; e_dot is an integrator of K2·V_s.
    let dt = 0.002;
    let d = c2d_zoh(&a3(), &b3(C1_K1, C1_K2), dt).unwrap();
    assert_mat_close(
        &d.ad,
        &m(3, 3, &[1., dt, 0., 0., 1., 0., 0., 0., 1.]),
        1e-12,
        1e-15,
    );
    let bd = m(
        3,
        2,
        &[0., C1_K1 * dt * dt / 2.0, 0., C1_K1 * dt, C1_K2 * dt, 0.],
    );
    assert_mat_close(&d.bd, &bd, 1e-12, 1e-15);
}

#[test]
fn scalar_closed_forms_for_discrete_designs() {
    // dlqr: x⁺ = a x + b u, X = a²X − a²b²X²/(r + b²X) + q.
    let (a, b, q, r) = (1.1f64, 0.5f64, 2.0f64, 0.3f64);
    let sol = dlqr(
        &m(1, 1, &[a]),
        &m(1, 1, &[b]),
        &m(1, 1, &[q]),
        &m(1, 1, &[r]),
    )
    .unwrap();
    // b²X² + (r − a²r − q b²) X − q r = 0.
    let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
    let x = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
    assert!(close(sol.x[(0, 0)], x, 1e-12, 0.0));
    assert!(close(
        sol.k[(0, 0)],
        b * x * a / (r + b * b * x),
        1e-12,
        0.0
    ));
    // Kalman: P = a²P − a²P²/(P + rv) + qw,  L = P/(P + rv).
    let (qw, rv) = (0.2f64, 0.05f64);
    let kf = kalman_gain_discrete(
        &m(1, 1, &[a]),
        &m(1, 1, &[1.]),
        &m(1, 1, &[qw]),
        &m(1, 1, &[rv]),
    )
    .unwrap();
    let (qa, qb, qc) = (1.0, rv - a * a * rv - qw, -qw * rv);
    let p = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
    assert!(close(kf.p_prior[(0, 0)], p, 1e-12, 0.0));
    assert!(close(kf.l[(0, 0)], p / (p + rv), 1e-12, 0.0));
}

#[test]
fn eigenvalues_special_matrices() {
    // Cyclic permutations stall unshifted QR: the fallback must still find the roots of unity.
    let p3 = m(3, 3, &[0., 0., 1., 1., 0., 0., 0., 1., 0.]);
    let ev = eigenvalues(&p3).unwrap();
    let s = 3f64.sqrt() / 2.0;
    assert_eigs_match(&ev, &[c(1., 0.), c(-0.5, s), c(-0.5, -s)], 1e-12, 1.0);
    let mut p6 = DMatrix::zeros(6, 6);
    for i in 0..6 {
        p6[((i + 1) % 6, i)] = 1.0;
    }
    let ev = eigenvalues(&p6).unwrap();
    let want: Vec<_> = (0..6)
        .map(|k| {
            let t = std::f64::consts::PI * k as f64 / 3.0;
            c(t.cos(), t.sin())
        })
        .collect();
    assert_eigs_match(&ev, &want, 1e-10, 1.0);
    assert_eq!(eigenvalues(&m(1, 1, &[4.])).unwrap(), vec![c(4., 0.)]);
    assert_eq!(
        eigenvalues(&DMatrix::zeros(3, 3)).unwrap(),
        vec![c(0., 0.); 3]
    );
}

#[test]
fn rank_tolerance() {
    assert_eq!(rank(&DMatrix::zeros(3, 2)), 0);
    assert_eq!(rank(&DMatrix::zeros(0, 4)), 0);
    assert_eq!(rank(&m(2, 3, &[1., 2., 3., 2., 4., 6.])), 1);
    // A relative perturbation of 1e-17 is below max(m, n)·ε·σ_max, 1e-10 is not.
    assert_eq!(rank(&m(2, 2, &[1., 1., 1., 1. + 1e-17])), 1);
    assert_eq!(rank(&m(2, 2, &[1., 1., 1., 1. + 1e-10])), 2);
    assert_eq!(rank(&DMatrix::identity(5, 5)), 5);
}

#[test]
fn errors_display_as_sentences() {
    let all = [
        DesignError::DimensionMismatch {
            what: "b",
            expected: (3, 2),
            found: (2, 2),
        },
        DesignError::NotStabilizable,
        DesignError::NotDetectable,
        DesignError::NotControllable { rank: 1, n: 2 },
        DesignError::NotObservable { rank: 4, n: 6 },
        DesignError::NotPositiveDefinite { what: "r" },
        DesignError::NotSymmetric { what: "q" },
        DesignError::NoConvergence {
            what: "care",
            iterations: 100,
            residual: 1e-3,
        },
        DesignError::BadPole {
            index: 1,
            reason: "why",
        },
        DesignError::Singular { what: "x" },
        DesignError::NonFinite { what: "a" },
        DesignError::NotPositive { what: "dt_s" },
    ];
    for e in all {
        let s = e.to_string();
        assert!(s.len() > 10 && !s.ends_with('.'), "{s}");
        let _: &dyn std::error::Error = &e;
    }
}
