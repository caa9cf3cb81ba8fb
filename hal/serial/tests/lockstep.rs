//! `SerialRig` against `EmulatedBoard` over a Unix socket pair, in lockstep (deterministic).

mod common;

use std::io::Write;

use common::{Bench, TICK_US, socket_pair};
use heli_emulators::{BoardFaults, EmulatedBoard};
use heli_hal::{ErrorKind, MotorVolts, Rig};
use heli_hal_serial::{SerialRig, SerialSettings};
use heli_protocol::{FaultCode, Message, encode};

fn bench(faults: BoardFaults) -> Bench {
    Bench::new(faults, SerialSettings::default())
}

#[test]
fn handshake_reports_firmware_and_configures_the_board() {
    let b = bench(BoardFaults::default());
    assert_eq!(&b.rig.firmware(), b"heli-emu");
    assert!(
        b.board
            .watchdog()
            .status()
            .contains(heli_protocol::StatusFlags::CONFIGURED)
    );
    assert!(!b.rig.is_lost());
}

#[test]
fn samples_arrive_and_counts_match_the_emulated_rig() {
    let mut b = bench(BoardFaults::default());
    b.rig.arm().unwrap();
    let first = b.tick().unwrap();
    for _ in 0..300 {
        b.rig.write_motors(MotorVolts::new(4.5, 2.5)).unwrap();
        let s = b.tick().unwrap();
        let sent = b.board.last_sample_sent().unwrap();
        assert_eq!(
            (s.counts.travel, s.counts.pitch, s.counts.elevation),
            (sent.travel, sent.pitch, sent.elevation)
        );
        // The ideal rig has no noise: its counts are those of its current state.
        let sim = b.board.sim();
        assert_eq!(s.counts, sim.ideal_counts(&sim.state()));
        assert!(s.imu.is_none());
    }
    let last = b.rig.read().unwrap();
    assert_ne!(first.counts, last.counts, "the plant should have moved");
    assert_ne!(last.counts.pitch, 0);
    let st = b.rig.stats();
    assert!(st.samples >= 301, "{st:?}");
    assert_eq!(
        (st.crc_errors, st.frame_errors, st.sequence_gaps),
        (0, 0, 0)
    );
}

#[test]
fn motor_commands_reach_the_emulator_with_seq_echo() {
    let mut b = bench(BoardFaults::default());
    // Not armed: ignored.
    b.rig.write_motors(MotorVolts::new(1.0, 1.0)).unwrap();
    b.tick().unwrap();
    assert_eq!(b.board.sim().commanded_motor_volts().front, 0.0);
    assert_eq!(b.board.stats().set_motors_ignored, 1);

    b.rig.arm().unwrap();
    b.rig.write_motors(MotorVolts::new(2.5, -0.1)).unwrap();
    b.tick().unwrap();
    let v = b.board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (2.5, -0.1));
    assert_eq!(b.rig.last_sample().unwrap().seq, b.rig.last_seq_sent());
    assert_eq!(b.rig.last_seq_sent(), 2);
    assert!(b.rig.last_status().unwrap().armed());

    // Saturating conversion to mV.
    b.rig.write_motors(MotorVolts::new(1.0e6, -1.0e6)).unwrap();
    b.tick().unwrap();
    let v = b.board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (32.767, -32.768));

    // A non-finite command is refused and 0 V is sent instead.
    let e = b
        .rig
        .write_motors(MotorVolts::new(f64::NAN, 1.0))
        .unwrap_err();
    assert_eq!(e.kind, ErrorKind::OutOfRange);
    b.tick().unwrap();
    let v = b.board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (0.0, 0.0));

    // stop_motors: 0 V and disarm.
    b.rig.write_motors(MotorVolts::new(3.0, 3.0)).unwrap();
    b.tick().unwrap();
    b.rig.stop_motors().unwrap();
    b.tick().unwrap();
    assert_eq!(b.board.sim().commanded_motor_volts().front, 0.0);
    assert!(!b.rig.last_status().unwrap().armed());
}

#[test]
fn stalled_board_is_stale_after_n_reads() {
    let settings = SerialSettings {
        stale_after_ticks: 5,
        ..SerialSettings::default()
    };
    let mut b = Bench::new(
        BoardFaults {
            stall_after_s: Some(0.05),
            ..BoardFaults::default()
        },
        settings,
    );
    let mut seen = b.rig.stats().samples;
    let mut reads_without_new = 0;
    for _ in 0..200 {
        let r = b.tick();
        let now = b.rig.stats().samples;
        if now > seen {
            seen = now;
            reads_without_new = 0;
            assert!(r.is_ok(), "{r:?}");
        } else {
            reads_without_new += 1;
            if reads_without_new < 5 {
                assert!(
                    r.is_ok(),
                    "read {reads_without_new} after the last sample: {r:?}"
                );
            } else {
                assert_eq!(r.unwrap_err().kind, ErrorKind::Stale);
            }
        }
    }
    assert!(reads_without_new > 100, "the board should have stalled");
}

#[test]
fn first_read_before_any_sample_is_stale() {
    let (host, mut board) = socket_pair();
    let mut frame = [0u8; 32];
    let n = encode(
        &Message::HelloAck {
            protocol_version: 1,
            firmware: *b"scripted",
        },
        &mut frame,
    )
    .unwrap();
    board.write_all(&frame[..n]).unwrap();
    let mut rig = SerialRig::new(host, SerialSettings::default()).unwrap();
    assert_eq!(&rig.firmware(), b"scripted");
    assert_eq!(rig.read().unwrap_err().kind, ErrorKind::Stale);
}

#[test]
fn dropping_the_board_end_is_link_lost_within_one_read() {
    let mut b = bench(BoardFaults::default());
    for _ in 0..10 {
        b.tick().unwrap();
    }
    b.serve(); // unread bytes still in the socket
    drop(b.board_link.take());
    assert_eq!(b.rig.read().unwrap_err().kind, ErrorKind::LinkLost);
    assert!(b.rig.is_lost());
    // Sticky, for writes too.
    assert_eq!(
        b.rig.write_motors(MotorVolts::ZERO).unwrap_err().kind,
        ErrorKind::LinkLost
    );
    assert_eq!(b.rig.read().unwrap_err().kind, ErrorKind::LinkLost);
}

#[test]
fn write_to_a_closed_link_is_link_lost() {
    let mut b = bench(BoardFaults::default());
    b.tick().unwrap();
    drop(b.board_link.take());
    let e = b.rig.write_motors(MotorVolts::new(1.0, 1.0)).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
}

#[test]
fn corrupted_frames_are_crc_errors_and_the_link_recovers() {
    let mut b = bench(BoardFaults {
        corrupt_every_n: Some(3),
        ..BoardFaults::default()
    });
    // Count from an intact sample on: what the line held before the handshake's end is not
    // this link's (the host discards that backlog).
    tick_until_intact_sample(&mut b);
    let (bs0, st0) = (b.board.stats(), b.rig.stats());
    for _ in 0..300 {
        // stale_after_ticks (20) is far above one lost sample: every read succeeds.
        let s = b.tick().unwrap();
        let sent = b.board.last_sample_sent().unwrap();
        assert_eq!(s.counts.travel, sent.travel);
    }
    tick_until_intact_sample(&mut b);
    let bs = b.board.stats();
    let st = b.rig.stats();
    let corrupted = bs.samples_corrupted - bs0.samples_corrupted;
    assert!(corrupted >= 99, "{bs:?}");
    assert_eq!(st.crc_errors - st0.crc_errors, corrupted);
    assert_eq!(st.frame_errors, 0);
    assert_eq!(st.sequence_gaps - st0.sequence_gaps, corrupted);
    assert_eq!(
        st.samples - st0.samples,
        bs.samples_sent - bs0.samples_sent - corrupted
    );
}

/// Ticks until a tick delivers an intact sample, so that every lost one before it is a gap the
/// host can see.
fn tick_until_intact_sample(b: &mut Bench) {
    loop {
        let before = b.rig.stats().samples;
        b.tick().unwrap();
        if b.rig.stats().samples > before {
            return;
        }
    }
}

#[test]
fn dropped_frames_are_sequence_gaps() {
    let mut b = bench(BoardFaults {
        drop_every_n: Some(4),
        ..BoardFaults::default()
    });
    tick_until_intact_sample(&mut b);
    let (bs0, st0) = (b.board.stats(), b.rig.stats());
    for _ in 0..200 {
        b.tick().unwrap();
    }
    tick_until_intact_sample(&mut b);
    let bs = b.board.stats();
    let dropped = bs.samples_dropped - bs0.samples_dropped;
    assert!(dropped >= 50, "{bs:?}");
    assert_eq!(b.rig.stats().sequence_gaps - st0.sequence_gaps, dropped);
    assert_eq!(b.rig.stats().crc_errors, 0);
}

#[test]
fn line_garbage_never_panics_and_the_link_recovers() {
    let mut b = bench(BoardFaults::default());
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut garbage = [0u8; 97];
    for _ in 0..200 {
        for g in &mut garbage {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            // Plenty of zeros (frame ends) among random bytes.
            *g = if x.is_multiple_of(5) {
                0
            } else {
                (x >> 24) as u8
            };
        }
        b.board_link.as_mut().unwrap().write_all(&garbage).unwrap();
        // Samples interleaved with garbage: some survive, some are destroyed.
        let _ = b.tick();
    }
    let st = b.rig.stats();
    assert!(st.crc_errors + st.frame_errors > 100, "{st:?}");
    // Clean line again: fresh samples equal to what the board sends.
    for _ in 0..5 {
        b.tick().unwrap();
    }
    let before = b.rig.stats();
    for _ in 0..50 {
        let s = b.tick().unwrap();
        assert_eq!(s.counts.pitch, b.board.last_sample_sent().unwrap().pitch);
    }
    let after = b.rig.stats();
    assert_eq!(after.samples - before.samples, 50);
    assert_eq!(
        after.crc_errors + after.frame_errors,
        before.crc_errors + before.frame_errors
    );
}

#[test]
fn watchdog_zeroes_motors_and_sends_one_fault() {
    let mut b = bench(BoardFaults::default()); // Configure { watchdog_ms: 50 }
    b.rig.arm().unwrap();
    for _ in 0..100 {
        b.rig.write_motors(MotorVolts::new(3.0, 3.0)).unwrap();
        b.tick().unwrap();
    }
    assert_eq!(b.board.sim().commanded_motor_volts().front, 3.0);
    let last_feed = b.board.last_feed_us().unwrap();
    // The host stops sending SetMotors but keeps reading.
    let mut ticks = 0;
    while b.rig.last_fault().is_none() {
        // The sample that shows the trip can come in the same read as the Fault frame.
        let _ = b.tick();
        ticks += 1;
        let since = b.now_us - last_feed;
        if since <= 50_000 {
            assert_eq!(
                b.board.sim().commanded_motor_volts().front,
                3.0,
                "at {since} us"
            );
        }
        assert!(ticks < 200, "no Fault frame");
    }
    let tripped = b.board.tripped_at_us().unwrap();
    assert!(
        tripped - last_feed <= 50_000 + TICK_US,
        "{}",
        tripped - last_feed
    );
    let v = b.board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (0.0, 0.0));
    assert_eq!(b.rig.last_fault(), Some(FaultCode::Watchdog));
    // While the host thinks it is armed, a tripped board is an error of every read.
    b.tick().unwrap_err();
    let e = b.tick().unwrap_err();
    assert_eq!(e.kind, ErrorKind::WatchdogTripped, "{e}");
    assert!(b.rig.last_status().unwrap().watchdog_tripped());
    // Exactly one Fault frame, and late commands stay ignored.
    for _ in 0..100 {
        b.rig.write_motors(MotorVolts::new(3.0, 3.0)).unwrap();
        assert!(b.tick().is_err());
    }
    assert_eq!(b.rig.stats().faults, 1);
    assert_eq!(b.board.sim().commanded_motor_volts().front, 0.0);
    // Arm is the way back; samples from before the new arming do not count against it.
    b.rig.arm().unwrap();
    b.rig.write_motors(MotorVolts::new(2.0, 2.0)).unwrap();
    b.tick().unwrap();
    assert_eq!(b.board.sim().commanded_motor_volts().front, 2.0);
    b.tick().unwrap();
}

#[test]
fn handshake_refuses_a_version_mismatch() {
    let (host, mut board) = socket_pair();
    let mut frame = [0u8; 32];
    let n = encode(
        &Message::HelloAck {
            protocol_version: 2,
            firmware: *b"future!!",
        },
        &mut frame,
    )
    .unwrap();
    board.write_all(&frame[..n]).unwrap();
    let e = SerialRig::new(host, SerialSettings::default()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Protocol);

    let (host, mut board) = socket_pair();
    let n = encode(
        &Message::Fault {
            code: FaultCode::VersionMismatch,
        },
        &mut frame,
    )
    .unwrap();
    board.write_all(&frame[..n]).unwrap();
    let e = SerialRig::new(host, SerialSettings::default()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Protocol);
}

#[test]
fn handshake_times_out_without_an_answer() {
    let (host, _board) = socket_pair();
    let settings = SerialSettings {
        handshake_timeout: std::time::Duration::from_millis(30),
        ..SerialSettings::default()
    };
    let e = SerialRig::new(host, settings).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Timeout);
}

#[test]
fn small_read_budget_still_delivers_every_sample() {
    let settings = SerialSettings {
        max_read_bytes: 7,
        ..SerialSettings::default()
    };
    let mut b = Bench::new(BoardFaults::default(), settings);
    // What the handshake read depends on how the threads were scheduled: count from here.
    let before = b.rig.stats().samples;
    // 27 bytes per sample frame, 7 per read: the host falls behind but loses nothing.
    for _ in 0..40 {
        let _ = b.tick();
    }
    let st = b.rig.stats();
    assert_eq!(
        (st.crc_errors, st.frame_errors, st.sequence_gaps),
        (0, 0, 0)
    );
    // 40 reads of 7 bytes hold 10 frames of 27 bytes (11 with one begun before).
    let read = st.samples - before;
    assert!(
        (9..=11).contains(&read),
        "{read} samples in 40 reads: {st:?}"
    );
}

fn error_rate_after(faults: BoardFaults, ticks: usize) -> (f64, Bench) {
    let mut b = bench(faults);
    for _ in 0..ticks {
        b.tick().unwrap();
    }
    (b.rig.link_stats().unwrap().error_rate, b)
}

#[test]
fn link_error_rate_counts_bad_frames_and_lost_ones() {
    let (clean, _) = error_rate_after(BoardFaults::default(), 2000);
    assert_eq!(clean, 0.0);
    // A corrupted frame is a CRC error (and a gap in the board clock, which that error
    // explains: counted once).
    let (corrupt, b) = error_rate_after(
        BoardFaults {
            corrupt_every_n: Some(10),
            ..BoardFaults::default()
        },
        3000,
    );
    // 1 bad frame per 9 intact ones.
    assert!((corrupt - 0.1).abs() < 0.03, "corrupt 1 in 10: {corrupt}");
    assert!(b.rig.stats().crc_errors >= 290);
    let (dropped, _) = error_rate_after(
        BoardFaults {
            drop_every_n: Some(4),
            ..BoardFaults::default()
        },
        3000,
    );
    // A lost frame is a gap nothing explains: a bad outcome like a corrupted one.
    assert!((dropped - 0.25).abs() < 0.05, "drop 1 in 4: {dropped}");
    // Every second frame lost: far above any sane `rig.max_error_rate` (default 0.05).
    let (halved, b) = error_rate_after(
        BoardFaults {
            drop_every_n: Some(2),
            ..BoardFaults::default()
        },
        3000,
    );
    assert!((halved - 0.5).abs() < 0.05, "drop 1 in 2: {halved}");
    assert!(b.rig.stats().sequence_gaps >= 1400, "{:?}", b.rig.stats());
}

#[test]
fn reconnect_is_refused_while_armed_and_works_while_disarmed() {
    let mut b = bench(BoardFaults::default());
    for _ in 0..5 {
        b.tick().unwrap();
    }
    b.rig.set_armed(true).unwrap();
    assert!(b.rig.is_armed());
    let (spare, _other) = common::socket_pair();
    let e = b.rig.reconnect(spare).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Other);
    // The board goes away; the host sees the loss, disarms, and a new board is accepted.
    b.board_link = None;
    assert_eq!(b.rig.read().unwrap_err().kind, ErrorKind::LinkLost);
    b.rig.set_armed(false).unwrap_err();
    assert!(!b.rig.is_armed());
    let (host, mut board_link) = common::socket_pair();
    let mut board = EmulatedBoard::new(common::sim(), BoardFaults::default());
    let mut now_us = b.now_us;
    std::thread::scope(|s| {
        let h = s.spawn(|| b.rig.reconnect(host));
        while !h.is_finished() {
            now_us += 1000;
            board.serve(&mut board_link, now_us).unwrap();
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        h.join().unwrap()
    })
    .unwrap();
    assert_eq!(b.rig.stats().reconnects, 1);
    assert!(!b.rig.is_lost());
    for _ in 0..3 {
        now_us += 1000;
        board.serve(&mut board_link, now_us).unwrap();
    }
    assert!(b.rig.read().is_ok());
}

#[test]
fn an_emulated_board_served_late_catches_up_on_its_own_clock() {
    let mut b = bench(BoardFaults::default());
    for _ in 0..5 {
        b.tick().unwrap();
    }
    let before = b.rig.stats();
    // The emulator (a process) was not scheduled for 7 periods: a real board would have
    // sampled all along, and so does this one, at its own times.
    b.now_us += 6 * TICK_US;
    let s = b.tick().unwrap();
    let after = b.rig.stats();
    assert_eq!(after.sequence_gaps, before.sequence_gaps, "{after:?}");
    assert_eq!(after.samples - before.samples, 7, "{after:?}");
    // The read says the newest sample covers the 7 periods since the previous one.
    assert_eq!(s.board_elapsed_us, Some(7 * 1000));
    for _ in 0..5 {
        b.tick().unwrap();
    }
    assert_eq!(b.rig.stats().sequence_gaps, 0);
}

#[test]
fn an_emulated_board_woken_with_jitter_stamps_its_own_grid() {
    let mut b = bench(BoardFaults::default());
    for _ in 0..5 {
        b.tick().unwrap();
    }
    let before = b.rig.stats();
    // The emulator (a process on a busy machine) wakes anywhere within a period late: a real
    // board samples on its clock, so no sample may read as lost. A stamp taken at the wake
    // time would give 1000 + 900 us beside 100 us, which reads as a lost sample.
    let jitter_us = [900, 0, 950, 10, 500, 999, 0, 0, 700, 30];
    let mut board_times = Vec::new();
    for round in 0..20 {
        let j = jitter_us[round % jitter_us.len()];
        b.now_us += TICK_US;
        let link = b.board_link.as_mut().unwrap();
        b.board.serve(link, b.now_us + j).unwrap();
        b.rig.read().unwrap();
        board_times.push(b.board.last_sample_sent().unwrap().board_time_us);
    }
    let after = b.rig.stats();
    assert_eq!(after.sequence_gaps, before.sequence_gaps, "{after:?}");
    assert_eq!(after.samples - before.samples, 20, "{after:?}");
    assert!(
        board_times.iter().all(|t| u64::from(*t) % TICK_US == 0),
        "{board_times:?}"
    );
    assert!(
        board_times.windows(2).all(|w| w[1] - w[0] == 1000),
        "{board_times:?}"
    );
}
