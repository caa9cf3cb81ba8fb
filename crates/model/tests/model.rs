//! The model against `model.md`'s numbers, its own finite differences and its equilibrium.

use approx::assert_relative_eq;
use heli_model::{
    Geometry, MotorVolts, Params, Plant, Preset, State, Thrust, idx, rk4_step, rk4_step_with,
};

fn report_plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

#[test]
fn derived_constants_match_the_reference_page() {
    let d = *report_plant().derived();
    let k_f = report_plant().params().k_f;
    // Printed to six significant digits in model.md; compare at that precision.
    assert_relative_eq!(k_f, 0.136827, max_relative = 5e-6);
    assert_relative_eq!(d.j_p, 0.0441, max_relative = 1e-12);
    assert_relative_eq!(d.j_e, 1.033536, max_relative = 1e-12);
    assert_relative_eq!(d.j_lambda, 1.077636, max_relative = 1e-12);
    assert_relative_eq!(d.l2, -0.659232, max_relative = 1e-12);
    assert_relative_eq!(d.v_s_star, 7.3, max_relative = 1e-12);
    // Full-precision values from design-cases.md (independent tools).
    assert_relative_eq!(d.k1, 0.5429638854296397, max_relative = 1e-12);
    assert_relative_eq!(d.k2, 0.08737552772681133, max_relative = 1e-12);
    assert_relative_eq!(d.k3, -0.6117390287629593, max_relative = 1e-12);
    assert!(
        d.l4 < 0.0 && d.k3 < 0.0,
        "positive pitch must drive travel negative"
    );
}

#[test]
fn k3_does_not_depend_on_the_hover_voltage() {
    for v in [6.5, 7.3, 9.0] {
        let plant =
            Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(v)).unwrap());
        assert_relative_eq!(
            plant.derived().k3,
            -0.6117390287629593,
            max_relative = 1e-12
        );
    }
    let case2 =
        Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(6.5)).unwrap());
    assert_relative_eq!(case2.derived().k1, 0.60979020979021, max_relative = 1e-12);
    assert_relative_eq!(case2.derived().k2, 0.098129438831650, max_relative = 1e-12);
}

#[test]
fn motor_constant_and_hover_voltage_are_two_views_of_one_number() {
    let from_v = report_plant();
    let from_k = Plant::new(
        Params::new(
            Preset::Heli3To10.geometry(),
            Thrust::MotorConstant(from_v.params().k_f),
        )
        .unwrap(),
    );
    assert_relative_eq!(from_k.derived().v_s_star, 7.3, max_relative = 1e-12);
}

#[test]
fn presets_differ_where_the_init_files_do() {
    let a = Preset::Heli3To10.geometry();
    let b = Preset::Heli1To2.geometry();
    assert_eq!((a.l_c, a.m_p), (0.46, 0.72));
    assert_eq!((b.l_c, b.m_p), (0.40, 0.65));
    assert_eq!(Preset::from_name("heli-1-2"), Some(Preset::Heli1To2));
    assert_eq!(Preset::from_name("heli-11"), None);
}

#[test]
fn unphysical_parameters_are_refused_by_name() {
    let mut g = Preset::Heli3To10.geometry();
    g.m_c = -1.0;
    assert_eq!(
        Params::new(g, Thrust::HoverVoltage(7.3))
            .unwrap_err()
            .parameter,
        "m_c"
    );
    let g = Preset::Heli3To10.geometry();
    assert_eq!(
        Params::new(g, Thrust::MotorConstant(f64::NAN))
            .unwrap_err()
            .parameter,
        "k_f"
    );
    assert_eq!(
        Params::new(g, Thrust::HoverVoltage(0.0))
            .unwrap_err()
            .parameter,
        "v_s_star"
    );
    let heavy = Geometry { m_c: 5.0, ..g };
    assert!(Params::new(heavy, Thrust::HoverVoltage(7.3)).is_err());
}

#[test]
fn the_equilibrium_is_a_fixed_point() {
    let plant = report_plant();
    let (x0, u0) = plant.equilibrium();
    assert_eq!(u0.diff(), 0.0);
    let dx = plant.derivative(&x0, u0);
    assert!(dx.amax() < 1e-15, "derivative at equilibrium: {dx}");
    let mut x = x0;
    for _ in 0..1000 {
        x = rk4_step(&plant, &x, u0, 0.001);
    }
    assert!(x.amax() < 1e-12, "drifted from equilibrium: {x}");
}

fn finite_difference(
    plant: &Plant,
    x: &State,
    v_s: f64,
    v_d: f64,
) -> (nalgebra::SMatrix<f64, 6, 6>, nalgebra::SMatrix<f64, 6, 2>) {
    let f =
        |x: &State, v_s: f64, v_d: f64| plant.derivative(x, MotorVolts::from_sum_diff(v_s, v_d));
    let h = 1e-6;
    let mut a = nalgebra::SMatrix::<f64, 6, 6>::zeros();
    for j in 0..6 {
        let mut xp = *x;
        let mut xm = *x;
        xp[j] += h;
        xm[j] -= h;
        a.set_column(j, &((f(&xp, v_s, v_d) - f(&xm, v_s, v_d)) / (2.0 * h)));
    }
    let mut b = nalgebra::SMatrix::<f64, 6, 2>::zeros();
    b.set_column(0, &((f(x, v_s + h, v_d) - f(x, v_s - h, v_d)) / (2.0 * h)));
    b.set_column(1, &((f(x, v_s, v_d + h) - f(x, v_s, v_d - h)) / (2.0 * h)));
    (a, b)
}

#[test]
fn analytic_jacobian_equals_finite_differences() {
    let plant = report_plant();
    let points = [
        (State::zeros(), 7.3, 0.0),
        (State::new(0.3, 0.1, -0.2, 0.05, 1.0, -0.3), 8.0, 0.5),
        (State::new(-0.5, -1.0, 0.4, -0.2, -4.0, 0.7), 5.5, -1.2),
        (State::new(0.55, 0.0, -0.52, 0.0, 12.0, 0.0), 0.0, 3.0),
    ];
    for (x, v_s, v_d) in points {
        let (a, b) = plant.jacobian(&x, v_s, v_d);
        let (a_fd, b_fd) = finite_difference(&plant, &x, v_s, v_d);
        // Central differences with h = 1e-6 on O(1) trig terms: truncation ~1e-12, rounding ~1e-10.
        assert!((a - a_fd).amax() < 1e-8, "A at {x}: analytic {a} fd {a_fd}");
        assert!((b - b_fd).amax() < 1e-8, "B at {x}: analytic {b} fd {b_fd}");
    }
}

#[test]
fn linearisation_has_the_report_structure() {
    let plant = report_plant();
    let d = *plant.derived();
    let lin = plant.linearize();
    let mut a = nalgebra::SMatrix::<f64, 6, 6>::zeros();
    a[(0, 1)] = 1.0;
    a[(2, 3)] = 1.0;
    a[(4, 5)] = 1.0;
    a[(5, 0)] = d.k3;
    let mut b = nalgebra::SMatrix::<f64, 6, 2>::zeros();
    b[(1, 1)] = d.k1;
    b[(3, 0)] = d.k2;
    assert!((lin.a - a).amax() < 1e-15, "{}", lin.a);
    assert!((lin.b - b).amax() < 1e-15, "{}", lin.b);

    let m = plant.controller_model();
    assert_eq!(
        m.a,
        nalgebra::matrix![0.0, 1.0, 0.0; 0.0, 0.0, 0.0; 0.0, 0.0, 0.0]
    );
    assert_eq!(m.b, nalgebra::matrix![0.0, 0.0; 0.0, d.k1; d.k2, 0.0]);
    let i = plant.integral_model();
    // gamma_dot = p - p_c, zeta_dot = e_dot - e_dot_c.
    assert_eq!(i.a[(3, idx::P)], 1.0);
    assert_eq!(i.a[(4, 2)], 1.0);
    assert_eq!(i.f[(3, 0)], -1.0);
    assert_eq!(i.f[(4, 1)], -1.0);
    assert_eq!(i.b.fixed_view::<2, 2>(3, 0).amax(), 0.0);
}

#[test]
fn rk4_is_fourth_order() {
    let plant = report_plant();
    let x0 = State::new(0.2, 0.0, -0.3, 0.1, 0.0, 0.0);
    let u = MotorVolts::from_sum_diff(8.0, 0.4);
    let run = |dt: f64| {
        let n = (1.0 / dt).round() as usize;
        (0..n).fold(x0, |x, _| rk4_step(&plant, &x, u, dt))
    };
    let reference = run(1e-4);
    let e1 = (run(0.02) - reference).amax();
    let e2 = (run(0.01) - reference).amax();
    let order = (e1 / e2).log2();
    assert!(
        (3.5..4.5).contains(&order),
        "observed order {order} (errors {e1:e}, {e2:e})"
    );
}

#[test]
fn the_polynomial_sine_and_cosine_are_within_two_ulps_of_libm() {
    let ulps = |a: f64, b: f64| {
        if a == b {
            0.0
        } else {
            (a - b).abs() / (f64::EPSILON * a.abs().max(b.abs()).max(f64::MIN_POSITIVE))
        }
    };
    let mut worst: f64 = 0.0;
    let n = 200_000;
    for k in 0..=n {
        let x = -1.0 + 2.0 * f64::from(k) / f64::from(n);
        let (s, c) = heli_model::sin_cos(x);
        let (s0, c0) = x.sin_cos();
        // Near 0 the sine's relative error is measured against x (its size there).
        worst = worst.max(ulps(s, s0).min((s - s0).abs() / (f64::EPSILON * x.abs().max(1e-300))));
        worst = worst.max(ulps(c, c0));
    }
    assert!(worst <= 2.0, "{worst} ulps");
    // Tiny angles, the boundary, and beyond it libm itself.
    for x in [0.0, -0.0, 1e-300, 1e-9, 1.0, -1.0, 1.0 + 1e-15, 3.0, -100.0] {
        let (s, c) = heli_model::sin_cos(x);
        let (s0, c0) = x.sin_cos();
        assert!(
            ulps(s, s0) <= 2.0 && ulps(c, c0) <= 2.0,
            "{x}: {s} {c} against {s0} {c0}"
        );
    }
    let (s, c) = heli_model::sin_cos(f64::NAN);
    assert!(s.is_nan() && c.is_nan());
    assert!(heli_model::sin_cos(f64::INFINITY).0.is_nan());
}

#[test]
fn the_derivative_is_the_written_equations() {
    // docs/model.md's equations with libm's sine and cosine and the divisions as written.
    let plant = report_plant();
    let (p, d) = (plant.params(), plant.derived());
    for (pitch, elevation, front, back) in [
        (0.0, 0.0, 0.5, 0.5),
        (0.3, -0.4, 0.7, 0.2),
        (-0.56, 0.576, 1.2, 0.0),
        (0.9, -0.95, -0.1, 0.8),
        (2.0, 1.7, 0.4, 0.6),
    ] {
        let x = State::new(pitch, 0.1, elevation, -0.2, 1.0, 0.3);
        let got = plant.derivative_from_lift(&x, front, back);
        let (sin_p, cos_p) = pitch.sin_cos();
        let cos_e = elevation.cos();
        let sum = front + back;
        let want = State::new(
            0.1,
            p.l_p * (front - back) / d.j_p,
            -0.2,
            (d.l2 * cos_e + p.l_h * sum * cos_p) / d.j_e,
            0.3,
            -p.l_h * sum * cos_e * sin_p / d.j_lambda,
        );
        for i in 0..6 {
            // Relative to the terms, not their sum: at hover gravity and lift nearly cancel.
            let scale = want[i].abs().max(1.0);
            assert!(
                (got[i] - want[i]).abs() <= 1e-14 * scale,
                "{pitch} {elevation}: state {i}: {} against {}",
                got[i],
                want[i]
            );
        }
    }
}

#[test]
fn the_held_rk4_step_is_the_generic_step_to_a_few_ulps() {
    // `rk4_step_held` reaches its stages' sines and cosines by angle addition from the step's
    // start (a series for short offsets, the polynomials beyond); the generic step evaluates
    // them at every stage. They must agree to rounding, on slow and fast motion (offsets
    // beyond the series' reach) and across the polynomials' range.
    let plant = report_plant();
    let held = plant.held_lift(2.1, 1.7);
    let damping = 0.3;
    let generic = |x: &State, h: f64| {
        rk4_step_with(x, h, |s| {
            let mut d = plant.derivative_held(s, &held);
            d[idx::LAMBDA_DOT] -= damping * s[idx::LAMBDA_DOT];
            d
        })
    };
    let mut worst: f64 = 0.0;
    let mut cases = 0;
    for &p in &[-0.7, -0.3, -0.01, 0.0, 0.05, 0.3, 0.56, 0.9] {
        for &e in &[-0.5, -0.1, 0.0, 0.2, 0.58, 1.0] {
            for &rate in &[0.0, 0.3, -2.0, 8.0, -25.0] {
                for &h in &[1e-3, 2.5e-4, 4e-3] {
                    let x = State::new(p, rate, e, -0.7 * rate, 0.4, 1.5);
                    let a = plant.rk4_step_held(&x, h, &held, damping);
                    let b = generic(&x, h);
                    for i in 0..6 {
                        let scale = x[i].abs().max(1.0);
                        worst = worst.max((a[i] - b[i]).abs() / (scale * f64::EPSILON));
                    }
                    cases += 1;
                }
            }
        }
    }
    assert_eq!(cases, 720);
    assert!(worst <= 2.0, "{worst} ulps");
}
