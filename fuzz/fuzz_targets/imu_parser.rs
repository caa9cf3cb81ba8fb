//! Any byte stream through the IMU assembler and the attitude math: no panic, finite outputs.
#![no_main]

use heli_protocol::imu::{ImuAssembler, accel_attitude, encode_imu, euler_rates, parse_imu};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut asm = ImuAssembler::new();
    asm.feed(data, |r| {
        let Ok(reading) = r else { return };
        let bytes = encode_imu(&reading);
        assert_eq!(parse_imu(&bytes), Ok(reading));
        let h = reading.to_heli();
        if let Some(a) = accel_attitude(h.accel) {
            assert!(a.pitch.is_finite() && a.elevation.is_finite());
            if let Some(e) = euler_rates(h.gyro, a.pitch, a.elevation) {
                assert!(e.pitch.is_finite() && e.elevation.is_finite() && e.travel.is_finite());
            }
        }
    });
    // Raw float triples straight into the math, including NaN/inf bit patterns.
    for c in data.chunks_exact(24) {
        let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
        let accel = [f(0), f(4), f(8)];
        let gyro = [f(12), f(16), f(20)];
        if let Some(a) = accel_attitude(accel) {
            assert!(a.pitch.is_finite() && a.elevation.is_finite());
        }
        if let Some(e) = euler_rates(gyro, accel[0], accel[1]) {
            assert!(e.pitch.is_finite() && e.elevation.is_finite() && e.travel.is_finite());
        }
    }
});
