//! IMU reply parsing, remap and attitude math.

use heli_protocol::imu::{
    AccelAttitude, HELI_FROM_BOARD, IMU_REPLY_LEN, IMU_REQUEST, ImuAssembler, ImuError, ImuReading,
    accel_attitude, encode_imu, euler_rates, parse_imu, remap_to_heli,
};
use proptest::prelude::*;
use std::f32::consts::FRAC_PI_2;

/// accel (0, 0, 9.81), gyro (0.1, -0.2, 0.3), mag (20, -5, 40), 25.5 degC, written out by hand.
const KNOWN: [u8; 40] = [
    0x00, 0x00, 0x00, 0x00, // 0.0
    0x00, 0x00, 0x00, 0x00, // 0.0
    0xc3, 0xf5, 0x1c, 0x41, // 9.81
    0xcd, 0xcc, 0xcc, 0x3d, // 0.1
    0xcd, 0xcc, 0x4c, 0xbe, // -0.2
    0x9a, 0x99, 0x99, 0x3e, // 0.3
    0x00, 0x00, 0xa0, 0x41, // 20.0
    0x00, 0x00, 0xa0, 0xc0, // -5.0
    0x00, 0x00, 0x20, 0x42, // 40.0
    0x00, 0x00, 0xcc, 0x41, // 25.5
];

fn known_reading() -> ImuReading {
    ImuReading {
        accel: [0.0, 0.0, 9.81],
        gyro: [0.1, -0.2, 0.3],
        mag: [20.0, -5.0, 40.0],
        temperature: 25.5,
    }
}

#[test]
fn parse_known_bytes() {
    assert_eq!(IMU_REQUEST, b'A');
    assert_eq!(parse_imu(&KNOWN), Ok(known_reading()));
    assert_eq!(encode_imu(&known_reading()), KNOWN);
}

#[test]
fn nan_and_inf_rejected() {
    for (i, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .into_iter()
        .cycle()
        .take(10)
        .enumerate()
    {
        let mut b = KNOWN;
        b[4 * i..4 * i + 4].copy_from_slice(&bad.to_le_bytes());
        assert_eq!(parse_imu(&b), Err(ImuError::NonFinite { index: i as u8 }));
    }
    // A signalling-NaN bit pattern too.
    let mut b = KNOWN;
    b[0..4].copy_from_slice(&0x7f80_0001u32.to_le_bytes());
    assert_eq!(parse_imu(&b), Err(ImuError::NonFinite { index: 0 }));
}

#[test]
fn assembler_collects_replies() {
    let mut asm = ImuAssembler::new();
    let mut wire = KNOWN.to_vec();
    wire.extend(KNOWN);
    wire.extend(&KNOWN[..7]);
    let mut got = Vec::new();
    asm.feed(&wire, |r| got.push(r));
    assert_eq!(got, vec![Ok(known_reading()), Ok(known_reading())]);
    assert_eq!(asm.pending(), 7);
    asm.reset();
    assert_eq!(asm.pending(), 0);
    let mut got = Vec::new();
    asm.feed(&KNOWN, |r| got.push(r));
    assert_eq!(got, vec![Ok(known_reading())]);
}

#[test]
fn remap_matches_matrix() {
    assert_eq!(remap_to_heli([1.0, 2.0, 3.0]), [3.0, 2.0, -1.0]);
    assert_eq!(
        HELI_FROM_BOARD,
        [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]
    );
    let h = known_reading().to_heli();
    assert_eq!(h.accel, [9.81, 0.0, -0.0]);
    assert_eq!(h.gyro, [0.3, -0.2, -0.1]);
}

#[test]
fn attitude_zero_vector_guard() {
    assert_eq!(accel_attitude([0.0, 0.0, 0.0]), None);
    assert_eq!(accel_attitude([1e-5, -1e-5, 0.0]), None);
    assert_eq!(accel_attitude([f32::NAN, 0.0, 9.8]), None);
    assert_eq!(accel_attitude([f32::INFINITY, 0.0, 9.8]), None);
    // a_z = 0 (pitch = ±90°) and a_y = a_z = 0 (elevation = ±90°) stay finite.
    let a = accel_attitude([0.0, 9.81, 0.0]).unwrap();
    assert!((a.pitch - FRAC_PI_2).abs() < 1e-6 && a.elevation == 0.0);
    let a = accel_attitude([-9.81, 0.0, 0.0]).unwrap();
    assert!(a.pitch == 0.0 && (a.elevation + FRAC_PI_2).abs() < 1e-6);
}

#[test]
fn attitude_matches_atan_formulas() {
    // Level: gravity reaction along -z (aerospace z down) gives pitch = elevation = 0.
    let a = accel_attitude([0.0, 0.0, -9.81]).unwrap();
    assert!(a.pitch.abs() < 1e-7 && a.elevation.abs() < 1e-7);
    for (ax, ay, az) in [
        (1.0f32, 2.0f32, -9.0f32),
        (-3.0, -1.0, 8.0),
        (0.5, 4.0, -2.0),
    ] {
        let a = accel_attitude([ax, ay, az]).unwrap();
        assert!((a.pitch - (ay / az).atan()).abs() < 1e-6, "{a:?}");
        assert!(
            (a.elevation - (ax / (ay * ay + az * az).sqrt()).atan()).abs() < 1e-6,
            "{a:?}"
        );
    }
    // Round trip from angles through the specific-force model.
    let (phi, theta) = (0.3f32, -0.4f32);
    let g = 9.81;
    let f = [
        g * theta.sin(),
        -g * phi.sin() * theta.cos(),
        -g * phi.cos() * theta.cos(),
    ];
    let AccelAttitude { pitch, elevation } = accel_attitude(f).unwrap();
    assert!((pitch - phi).abs() < 1e-5 && (elevation - theta).abs() < 1e-5);
}

#[test]
fn euler_rates_small_angle_and_singularity() {
    let r = euler_rates([0.1, 0.2, 0.3], 0.0, 0.0).unwrap();
    assert!(
        (r.pitch - 0.1).abs() < 1e-7
            && (r.elevation - 0.2).abs() < 1e-7
            && (r.travel - 0.3).abs() < 1e-7
    );
    let (phi, theta) = (0.2f32, 0.3f32);
    let r = euler_rates([0.1, 0.2, 0.3], phi, theta).unwrap();
    let k = 0.2 * phi.sin() + 0.3 * phi.cos();
    assert!((r.pitch - (0.1 + k * theta.tan())).abs() < 1e-6);
    assert!((r.elevation - (0.2 * phi.cos() - 0.3 * phi.sin())).abs() < 1e-6);
    assert!((r.travel - k / theta.cos()).abs() < 1e-6);
    assert_eq!(euler_rates([0.1, 0.2, 0.3], 0.0, FRAC_PI_2), None);
    assert_eq!(euler_rates([0.1, 0.2, 0.3], f32::NAN, 0.0), None);
    assert_eq!(euler_rates([f32::INFINITY, 0.0, 0.0], 0.0, 0.0), None);
}

proptest! {
    #[test]
    fn any_bytes_parse_without_panic(bytes in proptest::collection::vec(any::<u8>(), IMU_REPLY_LEN)) {
        let arr: [u8; IMU_REPLY_LEN] = bytes.try_into().unwrap();
        match parse_imu(&arr) {
            Ok(r) => {
                prop_assert_eq!(encode_imu(&r), arr);
                let h = r.to_heli();
                if let Some(a) = accel_attitude(h.accel) {
                    prop_assert!(a.pitch.is_finite() && a.elevation.is_finite());
                    prop_assert!(a.pitch.abs() <= FRAC_PI_2 + 1e-6 && a.elevation.abs() <= FRAC_PI_2 + 1e-6);
                    if let Some(e) = euler_rates(h.gyro, a.pitch, a.elevation) {
                        prop_assert!(e.pitch.is_finite() && e.elevation.is_finite() && e.travel.is_finite());
                    }
                }
            }
            Err(ImuError::NonFinite { index }) => prop_assert!(index < 10),
        }
    }
}
