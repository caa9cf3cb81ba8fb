//! Shared bench: an `EmulatedCard` serving a socket in a fresh temporary directory on its
//! own thread, and safe wrappers around the stand-in's exported functions.

#![allow(dead_code)]
#![allow(unsafe_code)]

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use heli_emulators::{CardEnd, CardEvent, CardSettings, EmulatedCard};
use heli_hal_sim::{SimRig, SimSettings, Start};
use heli_model::{Params, Plant, Preset, Thrust};
use hil_standin as hil;
use hil_standin::{t_card, t_error, t_task};

/// The lab's channels.
pub const ENCODERS: [u32; 3] = [0, 1, 2];
pub const MOTORS: [u32; 2] = [0, 1];
pub const ALL_OUTPUTS: [u32; 8] = [0, 1, 2, 3, 4, 5, 6, 7];
/// The card's step, s.
pub const STEP_S: f64 = 1e-3;

pub fn plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

/// The realistic rig resting on the table.
pub fn sim() -> SimRig {
    SimRig::new(
        plant(),
        SimSettings {
            start: Start::Rest,
            ..SimSettings::default()
        },
    )
}

static DIRS: AtomicUsize = AtomicUsize::new(0);

/// A card serving a socket on a thread.
pub struct Bench {
    pub dir: PathBuf,
    pub path: PathBuf,
    pub card: Arc<EmulatedCard>,
    pub stop: Arc<AtomicU32>,
    pub events: Arc<Mutex<Vec<CardEvent>>>,
    thread: Option<JoinHandle<std::io::Result<CardEnd>>>,
}

impl Bench {
    pub fn start(settings: CardSettings) -> Bench {
        Self::start_with(sim(), settings)
    }

    pub fn start_with(plant: SimRig, settings: CardSettings) -> Bench {
        let dir = std::env::temp_dir().join(format!(
            "heli-card-{}-{}",
            std::process::id(),
            DIRS.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("q8.sock");
        let card = Arc::new(EmulatedCard::new(plant, settings));
        let stop = Arc::new(AtomicU32::new(0));
        let events = Arc::new(Mutex::new(Vec::new()));
        let thread = {
            let (card, stop, events, path) = (
                Arc::clone(&card),
                Arc::clone(&stop),
                Arc::clone(&events),
                path.clone(),
            );
            std::thread::spawn(move || {
                card.serve(&path, Some(60.0), &stop, &mut |e| {
                    events.lock().unwrap().push(e);
                })
            })
        };
        let t0 = Instant::now();
        while !path.exists() {
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "the card never bound"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
        Bench {
            dir,
            path,
            card,
            stop,
            events,
            thread: Some(thread),
        }
    }

    pub fn events(&self) -> Vec<CardEvent> {
        self.events.lock().unwrap().clone()
    }

    /// Waits (up to `timeout`) for an event matching `f`.
    pub fn wait_event(&self, timeout: Duration, f: impl Fn(&CardEvent) -> bool) -> CardEvent {
        let t0 = Instant::now();
        loop {
            if let Some(e) = self.events().into_iter().find(|e| f(e)) {
                return e;
            }
            assert!(
                t0.elapsed() < timeout,
                "no such event within {timeout:?}: {:?}",
                self.events()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Stops the card; checks it ended on the stop and removed its socket.
    pub fn finish(mut self) -> Vec<CardEvent> {
        self.stop.store(1, Ordering::Relaxed);
        let end = self.thread.take().unwrap().join().unwrap().unwrap();
        assert_eq!(end, CardEnd::Stopped);
        assert!(!self.path.exists(), "the socket file is removed at the end");
        self.events()
    }

    pub fn c_path(&self) -> CString {
        CString::new(self.path.as_os_str().as_bytes()).unwrap()
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        self.stop.store(1, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn check(r: t_error) -> Result<t_error, String> {
    if r < 0 {
        Err(format!("error {r}: {}", message(r)))
    } else {
        Ok(r)
    }
}

pub fn message(code: t_error) -> String {
    let mut buf = [0u8; 256];
    // SAFETY: a writable buffer of the length given; a null locale is allowed.
    let r = unsafe {
        hil::msg_get_error_messageA(std::ptr::null(), code, buf.as_mut_ptr().cast(), buf.len())
    };
    assert_eq!(r, 0);
    let n = buf.iter().position(|&b| b == 0).unwrap();
    String::from_utf8(buf[..n].to_vec()).unwrap()
}

pub fn open_at(path: &Path) -> Result<t_card, t_error> {
    let ty = CString::new("q8_usb").unwrap();
    let id = CString::new(path.as_os_str().as_bytes()).unwrap();
    let mut card: t_card = std::ptr::null_mut();
    // SAFETY: NUL-terminated strings and a writable handle.
    let r = unsafe { hil::hil_open(ty.as_ptr(), id.as_ptr(), &mut card) };
    if r < 0 {
        assert!(card.is_null(), "no handle on failure");
        Err(r)
    } else {
        assert!(!card.is_null());
        Ok(card)
    }
}

/// The lab model's "HIL Initialize", with a watchdog of `watchdog_s`.
pub fn init(card: t_card, watchdog_s: f64) -> Result<(), t_error> {
    let opts = b"update_rate=normal";
    let mins = [-10.0; 8];
    let maxs = [10.0; 8];
    let zeros = [0.0; 8];
    let modes = [hil::ENCODER_QUADRATURE_4X; 3];
    let counts = [0i32; 3];
    // SAFETY: a live handle and arrays as long as the counts given.
    unsafe {
        let steps = [
            hil::hil_set_card_specific_options(card, opts.as_ptr().cast(), opts.len()),
            hil::hil_set_analog_output_ranges(
                card,
                ALL_OUTPUTS.as_ptr(),
                8,
                mins.as_ptr(),
                maxs.as_ptr(),
            ),
            hil::hil_write_analog(card, ALL_OUTPUTS.as_ptr(), 8, zeros.as_ptr()),
            hil::hil_watchdog_set_analog_expiration_state(
                card,
                ALL_OUTPUTS.as_ptr(),
                8,
                zeros.as_ptr(),
            ),
            hil::hil_set_encoder_quadrature_mode(card, ENCODERS.as_ptr(), 3, modes.as_ptr()),
            hil::hil_set_encoder_counts(card, ENCODERS.as_ptr(), 3, counts.as_ptr()),
            hil::hil_watchdog_start(card, watchdog_s),
        ];
        for r in steps {
            if r < 0 {
                return Err(r);
            }
        }
    }
    Ok(())
}

/// One `hil_read_write` of the three encoders and the two motors.
pub fn read_write(card: t_card, volts: [f64; 2]) -> Result<[i32; 3], t_error> {
    let mut counts = [0i32; 3];
    let n = std::ptr::null();
    // SAFETY: a live handle; every used list and buffer as long as its count, unused
    // groups NULL, 0.
    let r = unsafe {
        hil::hil_read_write(
            card,
            n,
            0,
            ENCODERS.as_ptr(),
            3,
            n,
            0,
            n,
            0,
            MOTORS.as_ptr(),
            2,
            n,
            0,
            n,
            0,
            n,
            0,
            std::ptr::null_mut(),
            counts.as_mut_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            volts.as_ptr(),
            std::ptr::null(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if r < 0 { Err(r) } else { Ok(counts) }
}

pub fn write(card: t_card, volts: [f64; 2]) -> t_error {
    // SAFETY: a live handle and two-element arrays.
    unsafe { hil::hil_write_analog(card, MOTORS.as_ptr(), 2, volts.as_ptr()) }
}

pub fn read(card: t_card) -> Result<[i32; 3], t_error> {
    let mut c = [0i32; 3];
    // SAFETY: a live handle and three-element arrays.
    let r = unsafe { hil::hil_read_encoder(card, ENCODERS.as_ptr(), 3, c.as_mut_ptr()) };
    if r < 0 { Err(r) } else { Ok(c) }
}

#[cfg(not(feature = "without-watchdog-reload"))]
pub fn reload(card: t_card) -> t_error {
    // SAFETY: a live handle.
    unsafe { hil::hil_watchdog_reload(card) }
}

pub fn is_expired(card: t_card) -> t_error {
    // SAFETY: a live handle.
    unsafe { hil::hil_watchdog_is_expired(card) }
}

pub fn clear(card: t_card) -> t_error {
    // SAFETY: a live handle.
    unsafe { hil::hil_watchdog_clear(card) }
}

/// Writes 0 V and closes.
pub fn close(card: t_card) {
    assert_eq!(write(card, [0.0, 0.0]), 0);
    // SAFETY: a live handle, not used afterwards.
    assert_eq!(unsafe { hil::hil_close(card) }, 0);
}

pub fn task_create(card: t_card, buffer: u32, channels: &[u32]) -> Result<t_task, t_error> {
    let mut task: t_task = std::ptr::null_mut();
    // SAFETY: a live handle, a list as long as given, a writable task handle.
    let r = unsafe {
        hil::hil_task_create_encoder_reader(
            card,
            buffer,
            channels.as_ptr(),
            channels.len() as u32,
            &mut task,
        )
    };
    if r < 0 { Err(r) } else { Ok(task) }
}

pub fn task_start(task: t_task, clock: i32, hz: f64, n: u32) -> t_error {
    // SAFETY: a live task handle.
    unsafe { hil::hil_task_start(task, clock, hz, n) }
}

pub fn task_read(task: t_task, n: u32, out: &mut [i32]) -> t_error {
    assert!(out.len() >= n as usize * 3);
    // SAFETY: a live task handle and a buffer of at least n x 3 counts.
    unsafe { hil::hil_task_read_encoder(task, n, out.as_mut_ptr()) }
}

pub fn task_end(task: t_task) {
    // SAFETY: a live task handle, not used after delete.
    unsafe {
        assert_eq!(hil::hil_task_stop(task), 0);
        assert_eq!(hil::hil_task_delete(task), 0);
    }
}
