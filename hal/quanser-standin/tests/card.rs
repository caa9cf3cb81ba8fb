//! The stand-in HIL library against the emulated Q8-USB, through the exported C functions.

#![allow(unsafe_code)]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use common::*;
use heli_emulators::{CardEvent, CardFaults, CardSettings};
use heli_quanser_wire::codes;
use hil_standin as hil;

const WATCHDOG_S: f64 = 0.1;
/// Upper bound of the card's report of an expiry: the timeout plus one card step, ms.
const EXPIRY_BOUND_MS: f64 = WATCHDOG_S * 1e3 + STEP_S * 1e3 + 1e-6;
/// Both motors well above lift-off (`V_s_star cos(rest elevation)` = about 6.4 V summed).
const LIFT_V: f64 = 4.5;

fn expiries(events: &[CardEvent]) -> Vec<f64> {
    events
        .iter()
        .filter_map(|e| match e {
            CardEvent::WatchdogExpired {
                since_last_reload_ms,
                ..
            } => Some(*since_last_reload_ms),
            _ => None,
        })
        .collect()
}

#[test]
fn the_lab_init_sequence_then_a_second_of_read_write_lifts_the_arm() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, WATCHDOG_S).unwrap();
    // Counts were set to 0 at rest: the first read is 0 within the encoder noise.
    let first = read(card).unwrap();
    assert!(first.iter().all(|c| c.abs() <= 2), "{first:?}");
    let t0 = Instant::now();
    let mut last = first;
    while t0.elapsed() < Duration::from_secs(1) {
        last = read_write(card, [LIFT_V, LIFT_V]).unwrap();
        assert_eq!(reload(card), 1, "reloaded in time");
        std::thread::sleep(Duration::from_millis(2));
    }
    // Elevation counts go negative as the arm rises (the rig's sign).
    assert!(last[2] < -50, "the arm rose: {last:?}");
    let plant = bench.card.plant();
    let ideal = plant.ideal_counts(&plant.state());
    assert!(
        (ideal.elevation - last[2]).abs() < 60,
        "counts follow the plant: card {last:?}, plant {ideal:?}"
    );
    assert_eq!(bench.card.stats().outputs_v, [LIFT_V, LIFT_V]);
    close(card);
    let events = bench.finish();
    assert!(matches!(events[0], CardEvent::HostConnected { .. }));
    assert!(events.iter().any(
        |e| matches!(e, CardEvent::Opened { card_type, .. } if card_type.as_str() == "q8_usb")
    ));
    assert!(events.iter().any(|e| matches!(
        e,
        CardEvent::WatchdogStarted { timeout_s, .. } if *timeout_s == WATCHDOG_S
    )));
    assert!(events.iter().any(|e| matches!(
        e,
        CardEvent::Closed { outputs_v, .. } if *outputs_v == [0.0, 0.0]
    )));
    assert!(expiries(&events).is_empty(), "{events:?}");
}

#[test]
fn the_watchdog_expires_when_the_host_stops_reloading_and_blocks_writes_until_cleared() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, WATCHDOG_S).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        read_write(card, [LIFT_V, LIFT_V]).unwrap();
        assert_eq!(reload(card), 1);
        std::thread::sleep(Duration::from_millis(5));
    }
    // The host freezes.
    std::thread::sleep(Duration::from_millis(250));
    assert_eq!(is_expired(card), 1);
    assert_eq!(reload(card), 0, "too late");
    assert_eq!(write(card, [1.0, 1.0]), codes::WATCHDOG_EXPIRED);
    assert_eq!(read_write(card, [1.0, 1.0]), Err(codes::WATCHDOG_EXPIRED));
    // The card drives the expiration states (0 V) into the plant by itself.
    assert_eq!(bench.card.stats().outputs_v, [0.0, 0.0]);
    let cmd = bench.card.plant().commanded_motor_volts();
    assert_eq!((cmd.front, cmd.back), (0.0, 0.0));
    let e = expiries(&bench.events());
    assert_eq!(e.len(), 1);
    assert!(
        e[0] >= WATCHDOG_S * 1e3 && e[0] <= EXPIRY_BOUND_MS,
        "expired {} ms after the last reload",
        e[0]
    );
    assert!(message(codes::WATCHDOG_EXPIRED).contains("until it is cleared"));
    // Cleared: writes go through again.
    assert_eq!(clear(card), 0);
    assert_eq!(is_expired(card), 0);
    assert_eq!(write(card, [1.0, 1.0]), 0);
    assert_eq!(bench.card.stats().outputs_v, [1.0, 1.0]);
    close(card);
    bench.finish();
}

#[test]
fn a_forced_expiry_comes_even_while_the_host_reloads() {
    let settings = CardSettings {
        faults: CardFaults {
            watchdog_expires_after_s: Some(0.3),
            ..CardFaults::default()
        },
        ..CardSettings::default()
    };
    let bench = Bench::start(settings);
    let t0 = Instant::now();
    let card = open_at(&bench.path).unwrap();
    init(card, WATCHDOG_S).unwrap();
    let mut refused_at = None;
    while t0.elapsed() < Duration::from_secs(1) {
        if reload(card) == 0 {
            refused_at = Some(t0.elapsed());
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let at = refused_at.expect("the watchdog expired");
    assert!(
        at >= Duration::from_millis(295) && at < Duration::from_millis(500),
        "{at:?}"
    );
    let e = expiries(&bench.events());
    assert!(e.len() == 1 && e[0] < WATCHDOG_S * 1e3, "{e:?}");
    // SAFETY: a live handle, not used afterwards.
    assert_eq!(unsafe { hil::hil_close(card) }, 0);
    bench.finish();
}

#[test]
fn the_task_samples_on_the_card_clock_at_1000_hz() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, 1.0).unwrap();
    assert_eq!(write(card, [LIFT_V, LIFT_V]), 0);
    let task = task_create(card, 1000, &ENCODERS).unwrap();
    assert_eq!(task_start(task, 5, 1000.0, u32::MAX), codes::NOT_SUPPORTED);
    assert_eq!(
        task_start(task, hil::HARDWARE_CLOCK_0, 2000.0, u32::MAX),
        codes::NOT_SUPPORTED,
        "faster than the card's step"
    );
    let t0 = Instant::now();
    assert_eq!(task_start(task, hil::HARDWARE_CLOCK_0, 1000.0, u32::MAX), 0);
    const N: usize = 500;
    let mut samples = vec![[0i32; 3]; N];
    for s in &mut samples {
        let mut buf = [0i32; 3];
        assert_eq!(task_read(task, 1, &mut buf), 1);
        *s = buf;
        if s[0] == i32::MIN {
            unreachable!();
        }
        assert_eq!(reload(card), 1);
    }
    // Blocking reads of single samples pace the host at the card's rate.
    let took = t0.elapsed().as_secs_f64();
    assert!(
        took > N as f64 * 1e-3 - 0.03 && took < N as f64 * 1e-3 + 0.15,
        "{N} samples at 1000 Hz took {took} s"
    );
    // Consecutive samples 1 ms apart: the rising arm moves at most a few counts per sample
    // (about 1 rad/s at most = 0.65 counts/ms), and it does move.
    for w in samples.windows(2) {
        assert!((w[1][2] - w[0][2]).abs() <= 4, "{:?}", w);
    }
    assert!(samples[N - 1][2] < samples[0][2] - 10, "the arm rose");
    // A burst: several samples at once, in FIFO order.
    std::thread::sleep(Duration::from_millis(20));
    let mut many = [0i32; 30];
    assert_eq!(task_read(task, 10, &mut many), 10);
    task_end(task);
    close(card);
    bench.finish();
}

#[test]
fn a_full_task_fifo_reports_an_overflow_once() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, 1.0).unwrap();
    let task = task_create(card, 20, &ENCODERS).unwrap();
    assert_eq!(task_start(task, hil::SYSTEM_CLOCK_1, 1000.0, u32::MAX), 0);
    std::thread::sleep(Duration::from_millis(100));
    let mut buf = [0i32; 3];
    assert_eq!(task_read(task, 1, &mut buf), codes::BUFFER_OVERFLOW);
    assert_eq!(task_read(task, 1, &mut buf), 1);
    let mut big = [0i32; 3 * 21];
    assert_eq!(
        task_read(task, 21, &mut big),
        codes::INVALID_ARGUMENT,
        "over the FIFO"
    );
    assert_eq!(bench.card.stats().task_overflows, 1);
    task_end(task);
    close(card);
    bench.finish();
}

#[test]
fn reads_fail_after_the_fault_time_and_the_watchdog_then_expires_by_itself() {
    let settings = CardSettings {
        faults: CardFaults {
            reads_fail_after_s: Some(0.3),
            ..CardFaults::default()
        },
        ..CardSettings::default()
    };
    let bench = Bench::start(settings);
    let t0 = Instant::now();
    let card = open_at(&bench.path).unwrap();
    init(card, WATCHDOG_S).unwrap();
    let mut failed = None;
    while t0.elapsed() < Duration::from_secs(1) {
        // The fault time can fall between the write and the reload: whichever call comes
        // after it is the one that fails.
        let outcome = read_write(card, [LIFT_V, LIFT_V]).and_then(|_| match reload(card) {
            1 => Ok(()),
            e => Err(e),
        });
        if let Err(e) = outcome {
            failed = Some((t0.elapsed(), e));
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (at, e) = failed.expect("reads failed");
    assert_eq!(e, codes::DEVICE_DISCONNECTED);
    assert!(
        at >= Duration::from_millis(295) && at < Duration::from_millis(500),
        "{at:?}"
    );
    assert_eq!(reload(card), codes::DEVICE_DISCONNECTED);
    assert_eq!(read(card), Err(codes::DEVICE_DISCONNECTED));
    assert!(message(e).contains("disconnected"));
    // Nothing reaches the card: its watchdog expires by itself.
    let expired = bench.wait_event(Duration::from_secs(1), |e| {
        matches!(e, CardEvent::WatchdogExpired { .. })
    });
    let CardEvent::WatchdogExpired {
        since_last_reload_ms,
        ..
    } = expired
    else {
        unreachable!()
    };
    assert!(since_last_reload_ms <= EXPIRY_BOUND_MS);
    assert_eq!(bench.card.stats().outputs_v, [0.0, 0.0]);
    let failing: Vec<_> = bench
        .events()
        .into_iter()
        .filter(|e| matches!(e, CardEvent::ReadsFailing { .. }))
        .collect();
    assert_eq!(failing.len(), 1, "reported once");
    // SAFETY: a live handle, not used afterwards.
    assert_eq!(unsafe { hil::hil_close(card) }, 0);
    bench.finish();
}

#[test]
fn a_card_that_refuses_to_open_gives_no_handle() {
    let settings = CardSettings {
        faults: CardFaults {
            refuse_open: true,
            ..CardFaults::default()
        },
        ..CardSettings::default()
    };
    let bench = Bench::start(settings);
    assert_eq!(open_at(&bench.path).err(), Some(codes::CARD_REFUSED));
    assert!(message(codes::CARD_REFUSED).contains("refused"));
    bench.wait_event(Duration::from_secs(1), |e| {
        matches!(e, CardEvent::OpenRefused { .. })
    });
    bench.finish();
}

#[test]
fn no_card_at_the_path_is_card_not_found() {
    let path = std::env::temp_dir().join(format!("heli-no-card-{}", std::process::id()));
    assert_eq!(open_at(&path).err(), Some(codes::CARD_NOT_FOUND));
}

#[test]
fn bad_arguments_are_refused_without_touching_the_card() {
    let bench = Bench::start(CardSettings::default());
    let card = open_at(&bench.path).unwrap();
    init(card, 1.0).unwrap();
    let ch = [0u32; 17];
    let v = [0.0f64; 17];
    let mut c = [0i32; 17];
    let null = std::ptr::null();
    // SAFETY: every pointer is null or an array at least as long as the count given.
    unsafe {
        assert_eq!(
            hil::hil_write_analog(std::ptr::null_mut(), ch.as_ptr(), 1, v.as_ptr()),
            codes::INVALID_ARGUMENT
        );
        assert_eq!(
            hil::hil_write_analog(card, ch.as_ptr(), 17, v.as_ptr()),
            codes::INVALID_ARGUMENT
        );
        assert_eq!(
            hil::hil_write_analog(card, ch.as_ptr(), 1, null),
            codes::INVALID_ARGUMENT
        );
        assert_eq!(
            hil::hil_read_encoder(card, ch.as_ptr(), 1, std::ptr::null_mut()),
            codes::INVALID_ARGUMENT
        );
        let nan = [f64::NAN];
        assert_eq!(
            hil::hil_write_analog(card, ch.as_ptr(), 1, nan.as_ptr()),
            codes::INVALID_ARGUMENT
        );
        let nine = [9u32];
        assert_eq!(
            hil::hil_read_encoder(card, nine.as_ptr(), 1, c.as_mut_ptr()),
            codes::INVALID_ARGUMENT,
            "no channel 9"
        );
        let mode = [2];
        assert_eq!(
            hil::hil_set_encoder_quadrature_mode(card, ch.as_ptr(), 1, mode.as_ptr()),
            codes::NOT_SUPPORTED
        );
        // A digital output in hil_read_write.
        let d = [1 as std::ffi::c_char];
        let n = std::ptr::null();
        let r = hil::hil_read_write(
            card,
            n,
            0,
            ENCODERS.as_ptr(),
            3,
            n,
            0,
            n,
            0,
            n,
            0,
            n,
            0,
            ch.as_ptr(),
            1,
            n,
            0,
            std::ptr::null_mut(),
            c.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            null,
            null,
            d.as_ptr(),
            null,
        );
        assert_eq!(r, codes::NOT_SUPPORTED);
        // Error text, truncated to the buffer with its NUL.
        let mut small = [0x55u8; 5];
        assert_eq!(
            hil::msg_get_error_messageA(null.cast(), codes::TIMEOUT, small.as_mut_ptr().cast(), 5),
            0
        );
        assert_eq!(&small, b"time\0");
        assert_eq!(
            hil::msg_get_error_messageA(null.cast(), codes::TIMEOUT, small.as_mut_ptr().cast(), 0),
            codes::INVALID_ARGUMENT
        );
        let mut t = std::ptr::null_mut();
        assert_eq!(
            hil::hil_task_create_encoder_reader(card, 10, ch.as_ptr(), 0, &mut t),
            codes::INVALID_ARGUMENT
        );
        assert!(t.is_null());
    }
    // The card is fine afterwards.
    assert!(read_write(card, [0.0, 0.0]).is_ok());
    close(card);
    assert_eq!(bench.card.stats().protocol_errors, 0);
    bench.finish();
}

#[test]
fn a_garbage_peer_is_dropped_and_the_card_serves_the_next_host() {
    let bench = Bench::start(CardSettings::default());
    let mut peer = UnixStream::connect(&bench.path).unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    peer.write_all(b"GET / HTTP/1.1\r\nHost: q8\r\n\r\n")
        .unwrap();
    let mut buf = [0u8; 64];
    // Closed with unread bytes: EOF or a reset, never an answer.
    assert_eq!(
        peer.read(&mut buf).unwrap_or(0),
        0,
        "dropped without an answer"
    );
    // A valid header with a channel list over the bound.
    let mut peer = UnixStream::connect(&bench.path).unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    peer.write_all(&[b'Q', b'W', heli_quanser_wire::VERSION, 6, 0, 0, 1, 0, 200])
        .unwrap();
    assert_eq!(peer.read(&mut buf).unwrap_or(0), 0);
    // A peer that connects and says nothing, then goes.
    drop(UnixStream::connect(&bench.path).unwrap());
    let card = open_at(&bench.path).unwrap();
    init(card, 1.0).unwrap();
    assert!(read_write(card, [0.0, 0.0]).is_ok());
    close(card);
    assert_eq!(bench.card.stats().protocol_errors, 2);
    let events = bench.finish();
    assert_eq!(
        events
            .iter()
            .filter(|e| matches!(e, CardEvent::ProtocolError { .. }))
            .count(),
        2
    );
}

/// The host of `a_killed_host_leaves_the_card_running_and_the_next_host_opens`, in a child
/// process (runs only with `HELI_CARD_CHILD` set).
#[test]
#[ignore = "a child process of another test"]
fn child_host() {
    let Ok(path) = std::env::var("HELI_CARD_CHILD") else {
        return;
    };
    let card = open_at(std::path::Path::new(&path)).unwrap();
    init(card, WATCHDOG_S).unwrap();
    let t0 = Instant::now();
    let mut ready = false;
    while t0.elapsed() < Duration::from_secs(20) {
        read_write(card, [3.0, 3.0]).unwrap();
        assert_eq!(reload(card), 1);
        if !ready && t0.elapsed() > Duration::from_millis(100) {
            println!("ready");
            std::io::stdout().flush().unwrap();
            ready = true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_killed_host_leaves_the_card_running_and_the_next_host_opens() {
    let bench = Bench::start(CardSettings::default());
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "child_host",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("HELI_CARD_CHILD", &bench.path)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    loop {
        let line = lines.next().expect("the child host got ready").unwrap();
        // The harness may have written "test child_host ... " on the same line.
        if line.trim_end().ends_with("ready") {
            break;
        }
    }
    assert_eq!(bench.card.stats().outputs_v, [3.0, 3.0]);
    child.kill().unwrap();
    child.wait().unwrap();
    let gone = bench.wait_event(Duration::from_secs(1), |e| {
        matches!(e, CardEvent::HostDisconnected { .. })
    });
    assert!(
        matches!(gone, CardEvent::HostDisconnected { outputs_v, .. } if outputs_v == [3.0, 3.0]),
        "outputs stay where the host left them: {gone:?}"
    );
    // The card's watchdog acts.
    bench.wait_event(Duration::from_secs(1), |e| {
        matches!(e, CardEvent::WatchdogExpired { .. })
    });
    let e = expiries(&bench.events());
    assert!(e[0] >= WATCHDOG_S * 1e3 && e[0] <= EXPIRY_BOUND_MS, "{e:?}");
    assert_eq!(bench.card.stats().outputs_v, [0.0, 0.0]);
    // The plant keeps running without a host.
    let (w1, t1) = (Instant::now(), bench.card.stats().plant_time_s);
    std::thread::sleep(Duration::from_millis(100));
    let (w2, t2) = (Instant::now(), bench.card.stats().plant_time_s);
    let wall = (w2 - w1).as_secs_f64();
    assert!(
        (t2 - t1 - wall).abs() < 0.03,
        "plant advanced {} s in {wall} s",
        t2 - t1
    );
    // The next host (bring-up, then the run).
    let card = open_at(&bench.path).unwrap();
    init(card, WATCHDOG_S).unwrap();
    assert!(read_write(card, [1.0, 1.0]).is_ok());
    assert_eq!(reload(card), 1);
    close(card);
    let stats = bench.card.stats();
    assert_eq!((stats.hosts, stats.opens), (2, 2));
    bench.finish();
}

#[test]
fn serve_refuses_to_replace_a_file_and_replaces_a_stale_socket() {
    let dir = std::env::temp_dir().join(format!("heli-card-file-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("not-a-socket");
    std::fs::write(&file, b"keep me").unwrap();
    let card = heli_emulators::EmulatedCard::new(sim(), CardSettings::default());
    let stop = std::sync::atomic::AtomicU32::new(0);
    let err = card
        .serve(&file, Some(0.05), &stop, &mut |_| {})
        .unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::AlreadyExists);
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    // A stale socket (bound, nobody listening any more) is replaced.
    let stale = dir.join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    assert!(stale.exists());
    let end = card.serve(&stale, Some(0.05), &stop, &mut |_| {}).unwrap();
    assert_eq!(end, heli_emulators::CardEnd::Duration);
    assert!(!stale.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
