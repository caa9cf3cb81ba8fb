//! `EmulatedBoard::run` in its own thread at 1 kHz real time: over a Unix socket pair, and
//! over a real pseudo-terminal opened with `SerialRig::open`.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use common::{sim, socket_pair};
use heli_emulators::{BoardFaults, EmulatedBoard};
use heli_hal::{ErrorKind, MotorVolts, Rig};
use heli_hal_serial::{Link, SerialRig, SerialSettings};
use serialport::{SerialPort, TTYPort};

/// Starts the board on `link` in a thread; the handle returns the board and the link.
fn spawn_board<L: Link + Send + 'static>(
    mut link: L,
    stop: Arc<AtomicBool>,
) -> thread::JoinHandle<(EmulatedBoard, L, std::io::Result<()>)> {
    thread::spawn(move || {
        let mut board = EmulatedBoard::new(sim(), BoardFaults::default());
        let r = board.run(&mut link, &stop);
        (board, link, r)
    })
}

/// Arms and flies the rig at ~1 kHz for `dur` with a constant command; returns good reads.
fn fly<L: Link>(rig: &mut SerialRig<L>, dur: Duration) -> u32 {
    rig.arm().unwrap();
    let t0 = Instant::now();
    let mut ok = 0;
    while t0.elapsed() < dur {
        rig.write_motors(MotorVolts::new(2.0, 1.0)).unwrap();
        if rig.read().is_ok() {
            ok += 1;
        }
        thread::sleep(Duration::from_millis(1));
    }
    ok
}

#[test]
fn board_thread_over_unix_socket() {
    let (host, board_link) = socket_pair();
    let stop = Arc::new(AtomicBool::new(false));
    let h = spawn_board(board_link, stop.clone());
    let settings = SerialSettings {
        stale_after_ticks: 100,
        ..SerialSettings::default()
    };
    let mut rig = SerialRig::new(host, settings).unwrap();
    let ok = fly(&mut rig, Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let (board, board_link, r) = h.join().unwrap();
    r.unwrap();
    assert!(ok > 100, "{ok} good reads");
    let v = board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (2.0, 1.0));
    // The board stopped: draining the socket gives exactly its last sample.
    let s = rig.read().unwrap();
    let sent = board.last_sample_sent().unwrap();
    assert_eq!((s.counts.travel, s.counts.pitch), (sent.travel, sent.pitch));
    assert_eq!(rig.last_sample(), Some(sent));
    assert_eq!((rig.stats().crc_errors, rig.stats().frame_errors), (0, 0));
    // Then the board's end goes away.
    drop(board_link);
    assert_eq!(rig.read().unwrap_err().kind, ErrorKind::LinkLost);
}

#[test]
fn board_thread_over_a_pty_opened_by_path() {
    let (mut master, slave) = TTYPort::pair().expect("pseudo-terminal pair (/dev/ptmx)");
    master.set_timeout(Duration::ZERO).unwrap();
    // The pair's slave stays open (a pty hangs up when its last slave closes); it holds no
    // lock, so `SerialRig::open` can open the same device exclusively.
    let path = slave.name().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let h = spawn_board(master, stop.clone());
    let mut rig = SerialRig::open(&path, 115_200, SerialSettings::default()).unwrap();
    assert_eq!(&rig.firmware(), b"heli-emu");
    let ok = fly(&mut rig, Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    let (board, master, r) = h.join().unwrap();
    r.unwrap();
    assert!(ok > 100, "{ok} good reads");
    let v = board.sim().commanded_motor_volts();
    assert_eq!((v.front, v.back), (2.0, 1.0));
    assert_eq!((rig.stats().crc_errors, rig.stats().frame_errors), (0, 0));
    // The board side of the pty closes: the next read is LinkLost.
    drop(master);
    assert_eq!(rig.read().unwrap_err().kind, ErrorKind::LinkLost);
    drop(slave);
}

#[test]
fn open_of_a_missing_device_is_link_lost() {
    let e =
        SerialRig::open("/dev/heli-no-such-port", 115_200, SerialSettings::default()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
}
