//! Reference numbers for the helicopter models (MATLAB and an independent control library),
//! plus closed forms of the decoupled LQR problems.

// Reference values are copied verbatim from their sources.
#![allow(clippy::excessive_precision)]

mod common;
use common::*;
use heli_design::*;
use nalgebra::DMatrix;

const REL: f64 = 1e-9;
const ABS: f64 = 1e-9;

/// Analytic LQR gain of the 3-state model with diagonal weights.
fn k3_analytic(k1: f64, q: [f64; 3], r: [f64; 2]) -> DMatrix<f64> {
    let kpe = (q[2] / r[0]).sqrt();
    let kp = (q[0] / r[1]).sqrt();
    let kv = (q[1] / r[1] + 2.0 * kp / k1).sqrt();
    m(2, 3, &[0., 0., kpe, kp, kv, 0.])
}

#[test]
fn case1_lqr_matches_closed_form_and_reference() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let sol = lqr(&a, &b, &diag(&[10., 1., 1000.]), &diag(&[1., 0.1])).unwrap();
    let analytic = k3_analytic(C1_K1, [10., 1., 1000.], [1., 0.1]);
    assert_mat_close(&sol.k, &analytic, REL, ABS);
    let printed = m(2, 3, &[0., 0., 31.6227766017, 10., 6.8436001041, 0.]);
    assert_mat_close(&sol.k, &printed, REL, ABS);

    // Poles: printed reference and the closed forms of the two decoupled loops.
    let printed_poles = [
        c(-1.8579138514, 1.4063409881),
        c(-1.8579138514, -1.4063409881),
        c(-2.7630567938, 0.0),
    ];
    assert_eigs_match(&sol.poles, &printed_poles, REL, 1.0);
    let [p1, p2] = double_integrator_poles(C1_K1, analytic[(1, 0)], analytic[(1, 1)]);
    let exact = [p1, p2, c(-C1_K2 * analytic[(0, 2)], 0.0)];
    assert_eigs_match(&sol.poles, &exact, REL, 1e-12);
    // Sorted by (re, im).
    assert!(
        sol.poles
            .windows(2)
            .all(|w| (w[0].re, w[0].im) <= (w[1].re, w[1].im))
    );
}

#[test]
fn case1_feedforward() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    let k = lqr(&a, &b, &diag(&[10., 1., 1000.]), &diag(&[1., 0.1]))
        .unwrap()
        .k;
    let p = feedforward(&a, &b, &c3(), &k).unwrap();
    let want = m(2, 2, &[0., 1000f64.sqrt(), 10., 0.]);
    assert_mat_close(&p, &want, REL, ABS);
    assert_mat_close(&p, &m(2, 2, &[0., 31.6227766017, 10., 0.]), REL, ABS);
}

#[test]
fn case1_lqr_integral() {
    let (a, b) = (a5(), b5(C1_K1, C1_K2));
    let sol = lqr(
        &a,
        &b,
        &diag(&[10., 1., 1000., 0.1, 0.8]),
        &diag(&[0.5, 0.1]),
    )
    .unwrap();
    let printed = m(
        2,
        5,
        &[
            0.,
            0.,
            45.0439056958,
            0.,
            1.2649110641,
            10.6793297417,
            7.0240418664,
            0.,
            1.,
            0.,
        ],
    );
    assert_mat_close(&sol.k, &printed, REL, ABS);
    // Elevation loop (e_dot, zeta) is a double integrator: closed forms.
    let kz = (0.8f64 / 0.5).sqrt();
    let ke = (1000.0 / 0.5 + 2.0 * kz / C1_K2).sqrt();
    assert!(close(sol.k[(0, 4)], kz, REL, ABS));
    assert!(close(sol.k[(0, 2)], ke, REL, ABS));
    assert!(close(sol.k[(1, 3)], 1.0, REL, ABS)); // sqrt(q_gamma / r_2)
    let [e1, e2] = double_integrator_poles(C1_K2, kz, ke);
    let printed_poles = [
        c(-1.8568755729, 1.4067490828),
        c(-1.8568755729, -1.4067490828),
        c(-0.1000499173, 0.0),
    ];
    let mut all = printed_poles.to_vec();
    all.extend([e1, e2]);
    // -0.0282850123 is printed with 9 significant digits only: compare it via the closed form
    // (1e-9) and the printed value at its rounding precision.
    assert_eigs_match(&sol.poles, &all, REL, 1e-12);
    assert!((e2.re - -0.0282850123).abs() <= 5.1e-11, "{e2}");
    assert!((e1.re - -3.9074500188).abs() <= 5.1e-11, "{e1}");
}

#[test]
fn case2_lqr_and_feedforward() {
    let (a, b) = (a3(), b3(C2_K1, C2_K2));
    let sol = lqr(&a, &b, &diag(&[60., 10., 80.]), &diag(&[1., 1.])).unwrap();
    let printed = m(
        2,
        3,
        &[
            0.,
            0.,
            8.94427190999916,
            7.7459666924148314,
            5.9502394466801425,
            0.,
        ],
    );
    assert_mat_close(&sol.k, &printed, REL, ABS);
    assert_mat_close(
        &sol.k,
        &k3_analytic(C2_K1, [60., 10., 80.], [1., 1.]),
        REL,
        ABS,
    );
    let p = feedforward(&a, &b, &c3(), &sol.k).unwrap();
    assert_mat_close(
        &p,
        &m(2, 2, &[0., 8.94427190999916, 7.7459666924148314, 0.]),
        REL,
        ABS,
    );
}

#[test]
fn ranks_of_the_models() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    assert_eq!(controllability_rank(&a, &b).unwrap(), 3);
    assert_eq!(rank(&controllability_matrix(&a, &b).unwrap()), 3);
    let a = a6(C1_K3);
    assert_eq!(controllability_rank(&a, &b6(C1_K1, C1_K2)).unwrap(), 6);
    for (states, want) in [(&[0usize, 2, 4][..], 6), (&[2, 4][..], 6), (&[0, 2][..], 4)] {
        let cm = select(states, 6);
        assert_eq!(observability_rank(&a, &cm).unwrap(), want, "{states:?}");
        assert_eq!(
            rank(&observability_matrix(&a, &cm).unwrap()),
            want,
            "{states:?}"
        );
    }
}

fn observer_case(states: &[usize], poles: &[f64]) {
    let a = a6(C1_K3);
    let cm = select(states, 6);
    let spec: Vec<Pole> = poles.iter().map(|&p| Pole::Real(p)).collect();
    let l = place_observer(&a, &cm, &spec).unwrap();
    assert_eq!(l.shape(), (6, states.len()));
    let ev = eigenvalues(&(&a - &l * &cm)).unwrap();
    let want: Vec<_> = poles.iter().map(|&p| c(p, 0.0)).collect();
    assert_eigs_match(&ev, &want, 1e-6, 1e-3);
}

#[test]
fn observer_full_outputs() {
    observer_case(&[0, 2, 4], &[-150., -155., -130., -135., -140., -145.]);
}

#[test]
fn observer_elevation_travel_outputs() {
    observer_case(&[2, 4], &[-130., -150., -100., -60., -7., -0.5]);
}

#[test]
fn observer_pitch_elevation_is_unobservable() {
    let poles: Vec<Pole> = (1..=6).map(|i| Pole::Real(-(i as f64))).collect();
    let err = place_observer(&a6(C1_K3), &select(&[0, 2], 6), &poles).unwrap_err();
    assert_eq!(err, DesignError::NotObservable { rank: 4, n: 6 });
}

#[test]
fn place_on_the_3_state_model() {
    let (a, b) = (a3(), b3(C1_K1, C1_K2));
    for poles in [
        vec![Pole::Pair { re: -2.0, im: 1.5 }, Pole::Real(-3.0)],
        vec![Pole::Real(-2.0), Pole::Real(-2.0), Pole::Real(-3.0)], // repeated, <= rank(B)
        vec![Pole::Real(-1.0), Pole::Real(-5.0), Pole::Real(-20.0)],
    ] {
        let k = place(&a, &b, &poles).unwrap();
        let ev = eigenvalues(&(&a - &b * &k)).unwrap();
        assert_eigs_match(&ev, &expand_poles(&poles).unwrap(), 1e-6, 1e-3);
    }
}

#[test]
fn lqr_gain_places_its_own_poles() {
    // Cross-check place against lqr: placing the LQR poles gives a gain with the same spectrum.
    let (a, b) = (a5(), b5(C1_K1, C1_K2));
    let sol = lqr(
        &a,
        &b,
        &diag(&[10., 1., 1000., 0.1, 0.8]),
        &diag(&[0.5, 0.1]),
    )
    .unwrap();
    let spec: Vec<Pole> = sol
        .poles
        .iter()
        .filter(|z| z.im >= 0.0)
        .map(|z| {
            if z.im > 0.0 {
                Pole::Pair { re: z.re, im: z.im }
            } else {
                Pole::Real(z.re)
            }
        })
        .collect();
    let k = place(&a, &b, &spec).unwrap();
    let ev = eigenvalues(&(&a - &b * &k)).unwrap();
    assert_eigs_match(&ev, &sol.poles, 1e-6, 1e-3);
}
