//! The Kalman filter with IMU measurements: without a new IMU sample it is the encoder-only
//! filter bit for bit, with one it corrects with the IMU gain; the IMU measurement from a
//! board-frame reading; no allocation.

mod common;

use common::{DT_S, kalman_gain, plant, spectral_radius, zoh};
use heli_control::{Estimator, ImuKalman, ImuMeasurement, LinearObserver, Measurement};
use heli_model::{State, idx};
use nalgebra::SMatrix;

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

const Q: [f64; 6] = [1e-8, 1e-4, 1e-8, 1e-5, 1e-8, 1e-5];

/// Steady-state gain for `[p, e, lambda, p_imu, e_imu, p_dot_imu, e_dot_imu]` by Riccati
/// iteration (encoder variance `r`, IMU variances `r_imu`).
fn imu_gain(ad: &SMatrix<f64, 6, 6>, r: f64, r_imu: [f64; 4]) -> SMatrix<f64, 6, 7> {
    let mut c = SMatrix::<f64, 7, 6>::zeros();
    for (row, state) in [
        idx::P,
        idx::E,
        idx::LAMBDA,
        idx::P,
        idx::E,
        idx::P_DOT,
        idx::E_DOT,
    ]
    .into_iter()
    .enumerate()
    {
        c[(row, state)] = 1.0;
    }
    let qm = SMatrix::<f64, 6, 6>::from_diagonal(&Q.into());
    let rm = SMatrix::<f64, 7, 7>::from_diagonal(
        &[r, r, r, r_imu[0], r_imu[1], r_imu[2], r_imu[3]].into(),
    );
    let mut p = SMatrix::<f64, 6, 6>::identity();
    let mut gain = SMatrix::<f64, 6, 7>::zeros();
    for _ in 0..200_000 {
        let s = c * p * c.transpose() + rm;
        gain = p * c.transpose() * s.try_inverse().unwrap();
        let next = ad * ((SMatrix::<f64, 6, 6>::identity() - gain * c) * p) * ad.transpose() + qm;
        let change = (next - p).abs().max();
        p = 0.5 * (next + next.transpose());
        if change < 1e-18 {
            break;
        }
    }
    gain
}

fn filters() -> (LinearObserver, ImuKalman) {
    let (ad, bd) = zoh(&plant(), DT_S);
    let l = kalman_gain(&ad, [true; 3], Q, 2e-6);
    let l_imu = imu_gain(&ad, 2e-6, [1e-4, 1e-4, 1e-4, 1e-4]);
    (
        LinearObserver::new(ad, bd, l, [true; 3]).unwrap(),
        ImuKalman::new(ad, bd, l, l_imu, [true; 3]).unwrap(),
    )
}

fn wiggle(k: u32) -> (Measurement, [f64; 2]) {
    let t = f64::from(k) * DT_S;
    (
        Measurement {
            p_rad: 0.1 * (3.0 * t).sin(),
            e_rad: 0.05 * (1.1 * t).cos(),
            lambda_rad: 0.3 * t,
        },
        [0.2 * (2.0 * t).sin(), 0.1 * (5.0 * t).cos()],
    )
}

#[test]
fn without_imu_samples_it_is_the_encoder_filter_bit_for_bit() {
    let (mut plain, mut with_imu) = filters();
    let start = Measurement {
        p_rad: 0.05,
        e_rad: -0.1,
        lambda_rad: 0.0,
    };
    plain.reset(&start);
    with_imu.reset(&start);
    for k in 0..3000 {
        let (m, u) = wiggle(k);
        assert_eq!(with_imu.update(&m, None, u), plain.update(&m, u));
    }
    assert_eq!(with_imu.imu_corrections(), 0);
    // Through the enum too.
    let (mut plain, with_imu) = filters();
    let mut est = Estimator::KalmanImu(with_imu);
    assert_eq!(est.name(), "kalman-imu");
    assert!(est.uses_imu() && !Estimator::Kalman(plain).uses_imu());
    for k in 0..100 {
        let (m, u) = wiggle(k);
        assert_eq!(est.update(&m, u), plain.update(&m, u));
    }
}

#[test]
fn a_new_imu_sample_corrects_with_the_imu_gain() {
    let (mut plain, mut with_imu) = filters();
    let m = Measurement::default();
    let imu = ImuMeasurement {
        p_rad: 0.0,
        e_rad: 0.0,
        p_dot_rad_per_s: 0.4,
        e_dot_rad_per_s: -0.2,
    };
    let x_plain = plain.update(&m, [0.0; 2]);
    let x_imu = with_imu.update(&m, Some(&imu), [0.0; 2]);
    assert_eq!(with_imu.imu_corrections(), 1);
    // The rates move toward the gyro's by the gain's rate entries.
    let l = with_imu.imu_gain();
    let dp = x_imu[idx::P_DOT] - x_plain[idx::P_DOT];
    assert!((dp - l[(idx::P_DOT, 5)] * 0.4 - l[(idx::P_DOT, 6)] * -0.2).abs() < 1e-12);
    assert!(dp > 0.0 && x_imu[idx::E_DOT] < x_plain[idx::E_DOT]);
    // The IMU tick's error dynamics are stable, and faster than the encoders' alone.
    let rho_imu = spectral_radius(&with_imu.imu_error_dynamics());
    let rho = spectral_radius(&with_imu.encoder_observer().error_dynamics());
    assert!(rho_imu < 1.0 && rho_imu <= rho + 1e-12, "{rho_imu} {rho}");
    // A non-finite IMU measurement is dropped (encoders only) and counted.
    let (mut plain, mut with_imu) = filters();
    let bad = ImuMeasurement {
        e_rad: f64::NAN,
        ..imu
    };
    assert_eq!(
        with_imu.update(&m, Some(&bad), [0.0; 2]),
        plain.update(&m, [0.0; 2])
    );
    assert_eq!(
        (with_imu.imu_corrections(), with_imu.rejected_samples()),
        (0, 1)
    );
}

#[test]
fn unmeasured_encoder_columns_are_zeroed_and_bad_gains_refused() {
    let (ad, bd) = zoh(&plant(), DT_S);
    let l = kalman_gain(&ad, [false, true, true], Q, 2e-6);
    let l_imu = SMatrix::<f64, 6, 7>::repeat(0.01);
    let k = ImuKalman::new(ad, bd, l, l_imu, [false, true, true]).unwrap();
    assert_eq!(k.imu_gain().column(0).amax(), 0.0);
    assert_eq!(k.imu_gain().column(3).amax(), 0.01);
    let mut nan = l_imu;
    nan[(2, 4)] = f64::NAN;
    assert!(ImuKalman::new(ad, bd, l, nan, [true; 3]).is_err());
    assert!(ImuKalman::new(ad, bd, l, l_imu, [false; 3]).is_err());
}

/// Board-frame accel and gyro of a state, by the conventions of `heli_protocol::imu`
/// (helicopter frame `a = g (sin e, -sin p cos e, -cos p cos e)`, board `= M^T` heli).
fn board(x: &State) -> ([f32; 3], [f32; 3]) {
    let (p, e) = (x[idx::P], x[idx::E]);
    let (pd, ed, ld) = (x[idx::P_DOT], x[idx::E_DOT], x[idx::LAMBDA_DOT]);
    let g = 9.81;
    let a = [g * e.sin(), -g * p.sin() * e.cos(), -g * p.cos() * e.cos()];
    let w = [
        pd - ld * e.sin(),
        ed * p.cos() + ld * p.sin() * e.cos(),
        -ed * p.sin() + ld * p.cos() * e.cos(),
    ];
    let to_board = |v: [f64; 3]| [-v[2] as f32, v[1] as f32, v[0] as f32];
    (to_board(a), to_board(w))
}

#[test]
fn the_imu_measurement_of_a_board_reading() {
    let x = State::new(0.25, -0.4, -0.15, 0.3, 2.0, 0.7);
    let (accel, gyro) = board(&x);
    for attitude in [None, Some((0.25, -0.15))] {
        let m = ImuMeasurement::from_board(accel, gyro, attitude).unwrap();
        let want = ImuMeasurement::from_state(&x).as_array();
        for (got, want) in m.as_array().iter().zip(want) {
            assert!((got - want).abs() < 1e-5, "{m:?} {attitude:?}");
        }
    }
    // No gravity, a singular attitude, or a non-finite value: no measurement.
    assert!(ImuMeasurement::from_board([0.0; 3], gyro, None).is_none());
    assert!(ImuMeasurement::from_board(accel, [f32::NAN, 0.0, 0.0], None).is_none());
    assert!(
        ImuMeasurement::from_board(accel, gyro, Some((0.0, std::f64::consts::FRAC_PI_2))).is_none()
    );
    assert!(ImuMeasurement::from_board(accel, gyro, Some((f64::NAN, 0.0))).is_none());
}

#[test]
fn imu_updates_do_not_allocate() {
    let (_, mut k) = filters();
    let mut est = Estimator::KalmanImu(k);
    let ((), n) = heli_alloc_counter::allocations_in(|| {
        for i in 0..2000 {
            let (m, u) = wiggle(i);
            let (accel, gyro) = board(&State::new(m.p_rad, 0.1, m.e_rad, 0.0, 0.0, 0.0));
            let imu = (i % 10 == 0)
                .then(|| ImuMeasurement::from_board(accel, gyro, Some((m.p_rad, m.e_rad))))
                .flatten();
            std::hint::black_box(est.update_with_imu(&m, imu.as_ref(), u));
        }
    });
    assert_eq!(n, 0);
    let Estimator::KalmanImu(done) = est else {
        unreachable!()
    };
    k = done;
    assert_eq!(k.imu_corrections(), 200);
}
