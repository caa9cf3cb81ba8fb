//! `ImuPort` against `ImuEmulator` (or a hand-played board) over a Unix socket pair, in
//! lockstep with a synthetic clock.

mod common;

use std::io::{Read, Write};

use common::{Bench, socket_pair};
use heli_emulators::{ImuFaults, SimImuSettings};
use heli_hal::ErrorKind;
use heli_hal_imu::{IMU_REPLY_LEN, ImuPort, ImuReading, ImuSettings, imu_reading};
use heli_model::{State, idx};
use heli_protocol::imu::{accel_attitude, encode_imu, euler_rates, remap_to_heli};

fn reading(ax: f32) -> ImuReading {
    ImuReading {
        accel: [ax, 0.5, -0.25],
        gyro: [0.01, -0.02, 0.03],
        mag: [20.0, -5.0, 40.0],
        temperature: 30.0,
    }
}

#[test]
fn request_answer_and_fresh_flag() {
    let mut b = Bench::quiet();
    // First poll: nothing yet, one request out.
    assert_eq!(b.tick().unwrap(), None);
    assert_eq!(b.port.stats().requests, 1);
    assert!(b.port.outstanding_since_ns().is_some());
    // The board answers on its next step; the host sees it at once, fresh.
    let s = b.tick().unwrap().expect("a reply");
    assert!(s.fresh);
    assert_eq!(Some(imu_reading(&s)), b.emu.last_reply_sent());
    assert_eq!(b.port.last_reading(), b.emu.last_reply_sent());
    assert!(b.port.outstanding_since_ns().is_none());
    // Until the next reply: the same reading, not fresh.
    for _ in 0..8 {
        let again = b.tick().unwrap().unwrap();
        assert!(!again.fresh);
        assert_eq!(imu_reading(&again), imu_reading(&s));
    }
    let st = b.port.stats();
    assert_eq!((st.replies, st.timeouts, st.bad_replies), (1, 0, 0));
}

#[test]
fn requests_go_out_at_the_request_rate() {
    let mut b = Bench::quiet();
    let samples = b.run(1000); // one second at 1 kHz, 100 Hz requests
    let fresh: Vec<usize> = samples
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_some_and(|s| s.fresh))
        .map(|(k, _)| k)
        .collect();
    assert_eq!(fresh.len(), 100, "{fresh:?}");
    // Requested at ticks 0, 10, 20, ..., answered one tick later.
    assert!(
        fresh.iter().enumerate().all(|(i, &k)| k == 10 * i + 1),
        "{fresh:?}"
    );
    let st = b.port.stats();
    assert_eq!((st.requests, st.replies, st.timeouts), (100, 100, 0));
    assert_eq!(b.emu.stats().replies, 100);
}

#[test]
fn the_emulator_answers_no_faster_than_its_rate() {
    // The host asks at 1 kHz, the board can give 200 Hz: requests wait for the board (one
    // outstanding at a time), nothing times out.
    let mut b = Bench::new(
        ImuSettings {
            request_hz: 1000.0,
            ..ImuSettings::default()
        },
        common::emulator_settings(),
        ImuFaults::default(),
    );
    b.run(1000);
    let st = b.port.stats();
    assert!((195..=201).contains(&st.replies), "{st:?}");
    assert_eq!((st.timeouts, st.bad_replies), (0, 0), "{st:?}");
    assert_eq!(st.requests, st.replies + 1);
}

#[test]
fn truncated_replies_time_out_and_the_next_request_resynchronises() {
    let mut b = Bench::new(
        ImuSettings::default(),
        common::emulator_settings(),
        ImuFaults {
            truncate_every_n: Some(3),
            ..ImuFaults::default()
        },
    );
    let mut good = 0;
    for _ in 0..3000 {
        if let Some(s) = b.tick().unwrap()
            && s.fresh
        {
            // Every reading that gets through is exactly one the board sent in full.
            assert_eq!(Some(imu_reading(&s)), b.emu.last_reply_sent());
            good += 1;
        }
    }
    let (st, em) = (b.port.stats(), b.emu.stats());
    assert!(em.truncated > 50, "{em:?}");
    assert_eq!(st.bad_replies, 0, "{st:?}");
    assert_eq!(st.replies, em.replies);
    assert_eq!(st.replies, good);
    // Every truncated reply is one timeout, except possibly the last one still pending.
    assert!(
        st.timeouts + 1 >= em.truncated && st.timeouts <= em.truncated,
        "{st:?} {em:?}"
    );
}

#[test]
fn unanswered_requests_time_out_after_three_periods() {
    let mut b = Bench::new(
        ImuSettings::default(),
        common::emulator_settings(),
        ImuFaults {
            ignore_every_n: Some(1),
            ..ImuFaults::default()
        },
    );
    b.run(31);
    // Requests at 0 and 30 ms (timeout 30 ms); nothing ever answered.
    let st = b.port.stats();
    assert_eq!((st.requests, st.timeouts, st.replies), (2, 1, 0), "{st:?}");
    assert_eq!(b.port.consecutive_timeouts(), 1);
    assert_eq!(b.tick().unwrap(), None);
}

#[test]
fn a_request_timeout_is_at_least_the_minimum() {
    let s = ImuSettings {
        request_hz: 1000.0,
        ..ImuSettings::default()
    };
    assert_eq!(s.request_period_ns(), 1_000_000);
    assert_eq!(s.reply_timeout_ns(), 10_000_000);
    assert_eq!(ImuSettings::default().reply_timeout_ns(), 30_000_000);
    let bad = ImuSettings {
        request_hz: f64::NAN,
        reply_timeout_periods: 0,
        min_reply_timeout_ns: 0,
        ..ImuSettings::default()
    };
    assert_eq!(bad.request_period_ns(), 10_000_000);
    assert_eq!(bad.reply_timeout_ns(), 10_000_000);
}

#[test]
fn non_finite_replies_are_counted_and_dropped() {
    let mut b = Bench::new(
        ImuSettings::default(),
        common::emulator_settings(),
        ImuFaults {
            non_finite_every_n: Some(4),
            ..ImuFaults::default()
        },
    );
    let mut fresh = 0;
    for s in b.run(2000).into_iter().flatten() {
        assert!(s.accel_m_per_s2.iter().all(|a| a.is_finite()));
        fresh += u64::from(s.fresh);
    }
    let (st, em) = (b.port.stats(), b.emu.stats());
    assert_eq!(em.non_finite, 50);
    assert_eq!(st.bad_replies, 50);
    assert_eq!(st.replies, 150);
    assert_eq!(fresh, 150);
    assert_eq!(st.timeouts, 0, "a bad reply still answers the request");
}

#[test]
fn impossible_values_are_rejected_and_stray_bytes_discarded() {
    let (host, mut board) = socket_pair();
    let mut port = ImuPort::new(host, ImuSettings::default());
    // Bytes before any request are not a reply.
    board.write_all(&[0x55; 17]).unwrap();
    assert_eq!(port.poll(0).unwrap(), None);
    assert_eq!(port.stats().discarded_bytes, 17);
    let mut req = [0u8; 8];
    assert_eq!(board.read(&mut req).unwrap(), 1);
    assert_eq!(req[0], b'A');
    // An accel of 1e6 m/s^2 is not something an MPU-9250 can say.
    board.write_all(&encode_imu(&reading(1.0e6))).unwrap();
    assert_eq!(port.poll(1_000_000).unwrap(), None);
    assert_eq!(port.stats().bad_replies, 1);
    // The next request (due at 10 ms) gets a good one, delivered in two pieces.
    assert_eq!(port.poll(10_000_000).unwrap(), None);
    assert_eq!(board.read(&mut req).unwrap(), 1);
    let good = encode_imu(&reading(9.0));
    board.write_all(&good[..13]).unwrap();
    assert_eq!(port.poll(11_000_000).unwrap(), None);
    board.write_all(&good[13..]).unwrap();
    let s = port.poll(12_000_000).unwrap().unwrap();
    assert!(s.fresh);
    assert_eq!(imu_reading(&s), reading(9.0));
    // A second reply nobody asked for is dropped.
    board.write_all(&encode_imu(&reading(3.0))).unwrap();
    let s = port.poll(13_000_000).unwrap().unwrap();
    assert!(!s.fresh);
    assert_eq!(imu_reading(&s), reading(9.0));
    assert_eq!(port.stats().discarded_bytes, 17 + IMU_REPLY_LEN as u64);
}

#[test]
fn link_loss_is_reported_and_stays() {
    let mut b = Bench::quiet();
    b.run(5);
    drop(b.board_link.take());
    let e = b.port.poll(b.now_us * 1000).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
    assert!(b.port.is_lost());
    assert_eq!(
        b.port.poll(b.now_us * 1000 + 1).unwrap_err().kind,
        ErrorKind::LinkLost
    );
}

#[test]
fn a_failed_request_write_is_link_loss() {
    let (host, board) = socket_pair();
    // Close only the board's reading direction: the host's write fails (EPIPE) while its
    // read still finds no data.
    board.shutdown(std::net::Shutdown::Read).unwrap();
    let mut port = ImuPort::new(host, ImuSettings::default());
    let e = port.poll(0).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
    assert!(e.detail.contains("write"), "{e}");
    assert!(port.is_lost());
    drop(board);
}

#[test]
fn the_attitude_from_the_emulator_is_the_state_within_noise() {
    let settings = SimImuSettings {
        seed: 7,
        ..common::emulator_settings()
    };
    let mut b = Bench::new(ImuSettings::default(), settings, Default::default());
    let x: State = b.state;
    let (mut n, mut sum_p, mut sum_e, mut sum_pd, mut sum_ed) = (0.0, 0.0, 0.0, 0.0, 0.0);
    // Angle noise ~ accel noise / g = 0.05 / 9.81 = 5.1 mrad; rate noise ~ 5 mrad/s.
    let (angle_sigma, rate_sigma) = (0.05 / 9.81, 0.005 * 1.5);
    for s in b.run(5000).into_iter().flatten().filter(|s| s.fresh) {
        let h = imu_reading(&s).to_heli();
        let att = accel_attitude(h.accel).unwrap();
        let rates = euler_rates(h.gyro, att.pitch, att.elevation).unwrap();
        let (p, e) = (f64::from(att.pitch), f64::from(att.elevation));
        let (pd, ed) = (f64::from(rates.pitch), f64::from(rates.elevation));
        assert!((p - x[idx::P]).abs() < 5.0 * angle_sigma, "p {p}");
        assert!((e - x[idx::E]).abs() < 5.0 * angle_sigma, "e {e}");
        assert!((pd - x[idx::P_DOT]).abs() < 5.0 * rate_sigma, "p_dot {pd}");
        assert!((ed - x[idx::E_DOT]).abs() < 5.0 * rate_sigma, "e_dot {ed}");
        n += 1.0;
        sum_p += p;
        sum_e += e;
        sum_pd += pd;
        sum_ed += ed;
    }
    assert_eq!(n, 500.0);
    // Means within 4 standard errors.
    let se = |sigma: f64| 4.0 * sigma / f64::sqrt(n);
    assert!((sum_p / n - x[idx::P]).abs() < se(angle_sigma));
    assert!((sum_e / n - x[idx::E]).abs() < se(angle_sigma));
    assert!((sum_pd / n - x[idx::P_DOT]).abs() < se(rate_sigma));
    assert!((sum_ed / n - x[idx::E_DOT]).abs() < se(rate_sigma));
}

#[test]
fn without_noise_the_emulator_is_exact() {
    let mut b = Bench::quiet();
    b.state = State::new(-0.3, 0.8, 0.25, 0.2, 0.0, -0.6);
    let s = b.run(3).into_iter().flatten().find(|s| s.fresh).unwrap();
    let h = imu_reading(&s).to_heli();
    let att = accel_attitude(remap_to_heli(s.accel_m_per_s2)).unwrap();
    assert!((f64::from(att.pitch) + 0.3).abs() < 2e-6);
    assert!((f64::from(att.elevation) - 0.25).abs() < 2e-6);
    let r = euler_rates(h.gyro, -0.3, 0.25).unwrap();
    assert!((f64::from(r.pitch) - 0.8).abs() < 2e-6);
    assert!((f64::from(r.elevation) - 0.2).abs() < 2e-6);
    assert!((f64::from(r.travel) + 0.6).abs() < 2e-6);
}
