//! `ImuPort::open` on a real pseudo-terminal, with the emulator in its own thread at 1 kHz
//! real time on the other end.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use heli_emulators::{ImuEmulator, SimImuSettings};
use heli_hal::ErrorKind;
use heli_hal_imu::{ImuPort, ImuSettings, imu_reading};
use heli_model::{State, idx};
use heli_protocol::imu::accel_attitude;
use serialport::{SerialPort, TTYPort};

#[test]
fn emulator_thread_over_a_pty_opened_by_path() {
    let (mut master, slave) = TTYPort::pair().expect("pseudo-terminal pair (/dev/ptmx)");
    master.set_timeout(Duration::ZERO).unwrap();
    // The pair's slave stays open (a pty hangs up when its last slave closes).
    let path = slave.name().unwrap();
    let x = State::new(0.15, 0.0, -0.2, 0.0, 0.0, 0.0);
    let stop = Arc::new(AtomicBool::new(false));
    let h = {
        let stop = stop.clone();
        thread::spawn(move || {
            let mut emu = ImuEmulator::new(SimImuSettings {
                rate_hz: 200.0,
                seed: 3,
                ..SimImuSettings::default()
            });
            let t0 = Instant::now();
            let mut r = Ok(());
            while !stop.load(Ordering::Relaxed) && r.is_ok() {
                let now_us = u64::try_from(t0.elapsed().as_micros()).unwrap();
                r = emu.serve(&mut master, now_us, &x);
                thread::sleep(Duration::from_millis(1));
            }
            (emu, master, r)
        })
    };
    let mut port = ImuPort::open(&path, 115_200, ImuSettings::default()).unwrap();
    let t0 = Instant::now();
    let (mut fresh, mut worst_p, mut worst_e) = (0u32, 0.0f64, 0.0f64);
    while t0.elapsed() < Duration::from_millis(400) {
        let now_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap();
        if let Some(s) = port.poll(now_ns).unwrap()
            && s.fresh
        {
            fresh += 1;
            let att = accel_attitude(imu_reading(&s).to_heli().accel).unwrap();
            worst_p = worst_p.max((f64::from(att.pitch) - x[idx::P]).abs());
            worst_e = worst_e.max((f64::from(att.elevation) - x[idx::E]).abs());
        }
        thread::sleep(Duration::from_millis(1));
    }
    stop.store(true, Ordering::Relaxed);
    let (emu, master, r) = h.join().unwrap();
    r.unwrap();
    let st = port.stats();
    // 100 Hz for 0.4 s: about 40 (a loaded machine may lose a few to timeouts).
    assert!(fresh >= 20, "{fresh} fresh readings, {st:?}");
    assert_eq!(st.bad_replies, 0, "{st:?}");
    assert!(emu.stats().replies >= u64::from(fresh));
    // 5 sigma of 0.05 m/s^2 / g.
    assert!(worst_p < 0.026 && worst_e < 0.026, "{worst_p} {worst_e}");
    // The board side of the pty closes: the next poll is LinkLost.
    drop(master);
    let e = port.poll(u64::MAX / 2).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
    drop(slave);
}

#[test]
fn open_of_a_missing_device_is_link_lost() {
    let e = ImuPort::open("/dev/heli-no-such-imu", 115_200, ImuSettings::default()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::LinkLost);
}
