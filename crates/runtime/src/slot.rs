//! Lock-free single-value hand-overs between threads, made of atomics only: the latest
//! joystick sample for the control thread, and the control thread's live status for the
//! housekeeping thread. A reader may see fields of two consecutive writes mixed; every field
//! is meaningful on its own, and the sequence number says whether anything new came.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use heli_hal::JoystickSample;

fn store_f64(a: &AtomicU64, v: f64) {
    a.store(v.to_bits(), Ordering::Relaxed);
}

fn load_f64(a: &AtomicU64) -> f64 {
    f64::from_bits(a.load(Ordering::Relaxed))
}

/// The latest joystick sample and when it came (loop clock, ns).
#[derive(Debug, Default)]
pub struct JoystickSlot {
    x: AtomicU64,
    y: AtomicU64,
    buttons: AtomicU32,
    at_ns: AtomicU64,
    seq: AtomicU64,
}

impl JoystickSlot {
    /// Publishes a sample read at `at_ns`.
    pub fn publish(&self, s: JoystickSample, at_ns: u64) {
        store_f64(&self.x, s.x);
        store_f64(&self.y, s.y);
        self.buttons.store(s.buttons, Ordering::Relaxed);
        self.at_ns.store(at_ns, Ordering::Relaxed);
        self.seq.fetch_add(1, Ordering::Release);
    }

    /// The latest sample and its time, or `None` before the first.
    pub fn latest(&self) -> Option<(JoystickSample, u64)> {
        if self.seq.load(Ordering::Acquire) == 0 {
            return None;
        }
        Some((
            JoystickSample {
                x: load_f64(&self.x),
                y: load_f64(&self.y),
                buttons: self.buttons.load(Ordering::Relaxed),
            },
            self.at_ns.load(Ordering::Relaxed),
        ))
    }
}

/// What the control thread publishes for status lines and the systemd watchdog.
#[derive(Debug, Default)]
pub struct StatusBoard {
    /// Ticks run: the heartbeat the watchdog checks.
    pub heartbeat: AtomicU64,
    state: AtomicU32,
    p: AtomicU64,
    e: AtomicU64,
    travel_rate: AtomicU64,
    latency_p99_us: AtomicU64,
    dropped: AtomicU64,
    missed: AtomicU64,
}

/// A copy of the status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Ticks run.
    pub ticks: u64,
    /// Supervisor state code.
    pub state: u8,
    /// Pitch estimate, rad.
    pub p: f64,
    /// Elevation estimate, rad.
    pub e: f64,
    /// Travel-rate estimate, rad/s.
    pub travel_rate: f64,
    /// Wake-up latency p99 over the last status window, us.
    pub latency_p99_us: f64,
    /// Records dropped so far.
    pub dropped: u64,
    /// Missed periods so far.
    pub missed: u64,
}

impl StatusBoard {
    /// Publishes the per-tick part.
    pub fn publish_tick(
        &self,
        state: u8,
        p: f64,
        e: f64,
        travel_rate: f64,
        dropped: u64,
        missed: u64,
    ) {
        self.state.store(u32::from(state), Ordering::Relaxed);
        store_f64(&self.p, p);
        store_f64(&self.e, e);
        store_f64(&self.travel_rate, travel_rate);
        self.dropped.store(dropped, Ordering::Relaxed);
        self.missed.store(missed, Ordering::Relaxed);
        self.heartbeat.fetch_add(1, Ordering::Release);
    }

    /// Publishes the latency of the last window.
    pub fn publish_latency(&self, p99_us: f64) {
        store_f64(&self.latency_p99_us, p99_us);
    }

    /// Reads the status.
    pub fn read(&self) -> Status {
        Status {
            ticks: self.heartbeat.load(Ordering::Acquire),
            state: u8::try_from(self.state.load(Ordering::Relaxed)).unwrap_or(u8::MAX),
            p: load_f64(&self.p),
            e: load_f64(&self.e),
            travel_rate: load_f64(&self.travel_rate),
            latency_p99_us: load_f64(&self.latency_p99_us),
            dropped: self.dropped.load(Ordering::Relaxed),
            missed: self.missed.load(Ordering::Relaxed),
        }
    }
}
