//! [`EmulatedCard`]: a Quanser Q8-USB played from the simulated plant, on the Unix socket the
//! stand-in HIL library (`libhil_standin.so`, crate `heli-hil-standin`) connects to.
//!
//! Two threads share the card under one mutex:
//! - the caller's thread (in [`EmulatedCard::serve`]) steps the card on its fixed grid
//!   (`k * step_period_us` of card time, on the program's [`Ticker`]): it advances the plant
//!   with the analog outputs in force, evaluates the watchdog, and takes the task's samples;
//! - a socket thread accepts hosts one after another and answers their requests
//!   ([`heli_quanser_wire`]).
//!
//! Card time is the time since `serve` began, and the plant advances on it whether or not
//! a host is connected. What happens on the grid does not depend on when the step thread
//! runs: a watchdog that expires at grid time `e` drives the expiration states into the plant
//! from `e` on, even if the step thread only catches up later.
//!
//! No allocation per step or per request (the task's FIFO is allocated when the task is
//! created, the frame buffers once per host).

use std::io::{self, Read, Write};
use std::os::unix::fs::FileTypeExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use heli_hal::{MotorVolts, Rig};
use heli_hal_sim::SimRig;
use heli_model::State;
use heli_quanser_wire::{
    self as wire, Channels, MAX_CHANNELS, MAX_FRAME, MAX_REPLY_COUNTS, Op, Reply, Request, Text,
    WireError, codes,
};
use heli_runtime::clock::{Clock, MonotonicClock};
use heli_runtime::ticker::Ticker;

/// The card type the emulated card answers to.
pub const CARD_TYPE: &str = "q8_usb";
/// Analog outputs (and encoder inputs) of a Q8-USB: channels `0..8`.
pub const CARD_CHANNELS: usize = 8;
/// Largest task FIFO, samples.
pub const MAX_TASK_BUFFER: u32 = 100_000;
/// The analog output range until the host sets one, V.
pub const DEFAULT_RANGE_V: f64 = 10.0;
/// Events kept between two steps; later ones are counted in [`CardStats::events_lost`].
const EVENT_QUEUE: usize = 64;
/// How often a blocked socket thread looks at the stop flag.
const POLL: Duration = Duration::from_millis(20);

/// Which card channels the rig is wired to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CardWiring {
    /// Encoder inputs of `[travel, pitch, elevation]`.
    pub encoder_channels: [u32; 3],
    /// Analog outputs of `[front, back]` motor.
    pub analog_channels: [u32; 2],
}

impl Default for CardWiring {
    /// The lab's wiring: encoders 0, 1, 2; outputs 0 (front), 1 (back).
    fn default() -> Self {
        Self {
            encoder_channels: [0, 1, 2],
            analog_channels: [0, 1],
        }
    }
}

/// Faults the card injects, timed from the host's first successful open.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CardFaults {
    /// Every `hil_open` is refused ([`codes::CARD_REFUSED`]).
    pub refuse_open: bool,
    /// This long after the first open the cable is "unplugged": every request (except
    /// close, including later opens) fails with [`codes::DEVICE_DISCONNECTED`], so nothing
    /// reloads the watchdog and it expires by itself, s.
    pub reads_fail_after_s: Option<f64>,
    /// The running watchdog expires this long after the first open even if reloaded, s.
    pub watchdog_expires_after_s: Option<f64>,
}

/// How the card is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CardSettings {
    /// The rig's wiring.
    pub wiring: CardWiring,
    /// Faults.
    pub faults: CardFaults,
    /// The card's step (plant, watchdog and sampling grid), µs (at least 1).
    pub step_period_us: u32,
}

impl Default for CardSettings {
    fn default() -> Self {
        Self {
            wiring: CardWiring::default(),
            faults: CardFaults::default(),
            step_period_us: 1000,
        }
    }
}

/// Something the card did, for a log line. `at_s` is card time (since `serve` began), s.
#[derive(Debug, Clone, Copy, PartialEq)]
// `Opened` carries its text inline (no allocation); events are few and copied rarely.
#[allow(clippy::large_enum_variant)]
pub enum CardEvent {
    /// A host connected to the socket.
    HostConnected {
        /// Card time, s.
        at_s: f64,
    },
    /// A host opened the card.
    Opened {
        /// Card time, s.
        at_s: f64,
        /// The card type it asked for.
        card_type: Text,
    },
    /// An open was refused ([`CardFaults::refuse_open`], or a wrong card type).
    OpenRefused {
        /// Card time, s.
        at_s: f64,
    },
    /// The host started the watchdog.
    WatchdogStarted {
        /// Card time, s.
        at_s: f64,
        /// Its timeout, s.
        timeout_s: f64,
    },
    /// The watchdog expired: the outputs went to their expiration states at `at_s`.
    WatchdogExpired {
        /// Grid time of the expiry, s.
        at_s: f64,
        /// From the last reload (or the start) to the expiry, ms: at most timeout + one
        /// step (less for a forced expiry).
        since_last_reload_ms: f64,
    },
    /// [`CardFaults::reads_fail_after_s`] began.
    ReadsFailing {
        /// Card time, s.
        at_s: f64,
    },
    /// The host sent something that is not a request of this wire, and was dropped.
    ProtocolError {
        /// Card time, s.
        at_s: f64,
        /// What was wrong.
        error: WireError,
    },
    /// The host closed the card.
    Closed {
        /// Card time, s.
        at_s: f64,
        /// The outputs it left, `[front, back]`, V.
        outputs_v: [f64; 2],
    },
    /// The host's connection ended (closed, killed, or dropped after a protocol error).
    HostDisconnected {
        /// Card time, s.
        at_s: f64,
        /// The outputs it left, `[front, back]`, V.
        outputs_v: [f64; 2],
    },
}

/// Why [`EmulatedCard::serve`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CardEnd {
    /// `stop` was set (a signal).
    Stopped,
    /// The duration was up.
    Duration,
}

impl CardEnd {
    /// A lower-case description.
    pub fn name(self) -> &'static str {
        match self {
            CardEnd::Stopped => "signal",
            CardEnd::Duration => "duration",
        }
    }
}

/// What the card did so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CardStats {
    /// Card steps taken.
    pub steps: u64,
    /// Hosts that connected.
    pub hosts: u64,
    /// Successful opens.
    pub opens: u64,
    /// Requests answered.
    pub requests: u64,
    /// Encoder reads (immediate and in `hil_read_write`) answered with counts.
    pub reads: u64,
    /// Analog writes applied.
    pub writes: u64,
    /// Writes refused because the watchdog had expired.
    pub writes_refused: u64,
    /// Reloads in time.
    pub reloads: u64,
    /// Watchdog expiries.
    pub expiries: u64,
    /// Hosts dropped for a protocol error.
    pub protocol_errors: u64,
    /// Task samples taken.
    pub task_samples: u64,
    /// Task FIFO overflows.
    pub task_overflows: u64,
    /// Events dropped because the queue was full.
    pub events_lost: u64,
    /// The outputs on the motors' channels now, `[front, back]`, V.
    pub outputs_v: [f64; 2],
    /// Whether the watchdog is expired (latched).
    pub watchdog_expired: bool,
    /// The plant's simulated time, s.
    pub plant_time_s: f64,
}

/// The card's encoder reader task.
#[derive(Debug)]
struct Task {
    channels: Channels,
    /// Ring of samples, `len() == capacity`.
    fifo: Vec<[i32; MAX_CHANNELS]>,
    head: usize,
    len: usize,
    running: bool,
    overflow: bool,
    period_ns: u64,
    next_sample_ns: u64,
    /// Samples still to take (`None`: until stopped).
    remaining: Option<u32>,
    frequency_hz: f64,
}

impl Task {
    fn push(&mut self, s: [i32; MAX_CHANNELS]) {
        let cap = self.fifo.len();
        if self.len >= cap {
            self.overflow = true;
            return;
        }
        if let Some(slot) = self.fifo.get_mut((self.head + self.len) % cap) {
            *slot = s;
            self.len += 1;
        }
    }

    fn pop(&mut self) -> Option<[i32; MAX_CHANNELS]> {
        if self.len == 0 {
            return None;
        }
        let s = self.fifo.get(self.head).copied();
        self.head = (self.head + 1) % self.fifo.len();
        self.len -= 1;
        s
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Watchdog {
    running: bool,
    timeout_ns: u64,
    last_reload_ns: u64,
    /// Grid time of the latched expiry.
    expired_at_ns: Option<u64>,
}

/// Everything both threads touch.
#[derive(Debug)]
struct Shared {
    plant: SimRig,
    /// Grid time of the last step, ns.
    grid_ns: u64,
    open: bool,
    first_open_ns: Option<u64>,
    failing: bool,
    outputs_v: [f64; CARD_CHANNELS],
    ranges_v: [(f64, f64); CARD_CHANNELS],
    expiration_v: [f64; CARD_CHANNELS],
    /// Card count = plant count - offset (wrapping, like a counter).
    offsets: [i32; CARD_CHANNELS],
    /// Last good plant counts `[travel, pitch, elevation]`.
    plant_counts: [i32; 3],
    watchdog: Watchdog,
    task: Option<Task>,
    events: [Option<CardEvent>; EVENT_QUEUE],
    n_events: usize,
    stats: CardStats,
}

/// A Q8-USB in front of a [`SimRig`], served on a Unix socket. See the module docs.
#[derive(Debug)]
pub struct EmulatedCard {
    shared: Mutex<Shared>,
    cond: Condvar,
    settings: CardSettings,
    /// A `serve` is running (a second one is refused).
    serving: AtomicBool,
}

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

fn ns_of(s: f64) -> u64 {
    // `as` saturates; negative and NaN give 0.
    (s * 1e9).round() as u64
}

impl Shared {
    fn push_event(&mut self, e: CardEvent) {
        if let Some(slot) = self.events.get_mut(self.n_events) {
            *slot = Some(e);
            self.n_events += 1;
        } else {
            self.stats.events_lost += 1;
        }
    }

    fn effective_outputs(&self, t_ns: u64) -> [f64; CARD_CHANNELS] {
        match self.watchdog.expired_at_ns {
            Some(e) if t_ns >= e => self.expiration_v,
            _ => self.outputs_v,
        }
    }

    fn motor_outputs(&self, t_ns: u64, w: &CardWiring) -> [f64; 2] {
        let o = self.effective_outputs(t_ns);
        w.analog_channels
            .map(|c| o.get(c as usize).copied().unwrap_or(0.0))
    }

    fn clamp(&self, ch: u32, v: f64) -> f64 {
        let (lo, hi) = self.ranges_v[ch as usize % CARD_CHANNELS];
        v.clamp(lo, hi)
    }

    /// Reads the plant (drawing its noise) and remembers the counts.
    fn read_plant(&mut self) -> [i32; 3] {
        if let Ok(s) = self.plant.read() {
            self.plant_counts = [s.counts.travel, s.counts.pitch, s.counts.elevation];
        }
        self.plant_counts
    }

    fn card_count(&self, plant: &[i32; 3], ch: u32, w: &CardWiring) -> i32 {
        let raw = w
            .encoder_channels
            .iter()
            .position(|&c| c == ch)
            .and_then(|axis| plant.get(axis).copied())
            .unwrap_or(0);
        raw.wrapping_sub(self.offsets[ch as usize % CARD_CHANNELS])
    }

    /// Latches the watchdog's expiry if its grid time has come by `now_ns`.
    fn check_watchdog(&mut self, now_ns: u64, step_ns: u64, faults: &CardFaults) {
        let wd = self.watchdog;
        if !wd.running || wd.expired_at_ns.is_some() {
            return;
        }
        let mut deadline = wd.last_reload_ns.saturating_add(wd.timeout_ns);
        if let (Some(f), Some(open)) = (faults.watchdog_expires_after_s, self.first_open_ns) {
            deadline = deadline.min(open.saturating_add(ns_of(f)));
        }
        let expiry = deadline.div_ceil(step_ns).saturating_mul(step_ns);
        if now_ns >= expiry {
            self.watchdog.expired_at_ns = Some(expiry);
            self.stats.expiries += 1;
            self.push_event(CardEvent::WatchdogExpired {
                at_s: secs(expiry),
                since_last_reload_ms: expiry.saturating_sub(wd.last_reload_ns) as f64 * 1e-6,
            });
        }
    }

    fn check_failing(&mut self, now_ns: u64, faults: &CardFaults) {
        if self.failing {
            return;
        }
        if let (Some(f), Some(open)) = (faults.reads_fail_after_s, self.first_open_ns) {
            let at = open.saturating_add(ns_of(f));
            if now_ns >= at {
                self.failing = true;
                self.push_event(CardEvent::ReadsFailing { at_s: secs(at) });
            }
        }
    }
}

fn valid_channels(c: &Channels) -> bool {
    c.as_slice().iter().all(|&ch| (ch as usize) < CARD_CHANNELS)
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Removes the socket file when `serve` ends.
struct SocketFile(PathBuf);

impl Drop for SocketFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Binds `path`, replacing a stale socket but nothing else (and not a live card).
fn bind(path: &Path) -> io::Result<UnixListener> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => {
            if UnixStream::connect(path).is_ok() {
                return Err(io::Error::new(
                    io::ErrorKind::AddrInUse,
                    format!("{}: another card is serving there", path.display()),
                ));
            }
            std::fs::remove_file(path)?;
        }
        Ok(_) => {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!(
                    "{}: exists and is not a socket; not replacing it",
                    path.display()
                ),
            ));
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    UnixListener::bind(path)
}

enum Fill {
    Done,
    Eof,
    Stop,
}

/// Fills `buf` from `s`, looking at the stop flags between read timeouts.
fn fill(s: &mut UnixStream, buf: &mut [u8], quit: &dyn Fn() -> bool) -> io::Result<Fill> {
    let mut pos = 0;
    while pos < buf.len() {
        match s.read(&mut buf[pos..]) {
            Ok(0) => return Ok(Fill::Eof),
            Ok(n) => pos += n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) =>
            {
                if quit() {
                    return Ok(Fill::Stop);
                }
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Fill::Done)
}

impl EmulatedCard {
    /// A closed card in front of `plant`: outputs 0 V with ranges +-10 V, watchdog stopped,
    /// no task.
    pub fn new(plant: SimRig, mut settings: CardSettings) -> Self {
        settings.step_period_us = settings.step_period_us.max(1);
        Self {
            shared: Mutex::new(Shared {
                plant,
                grid_ns: 0,
                open: false,
                first_open_ns: None,
                failing: false,
                outputs_v: [0.0; CARD_CHANNELS],
                ranges_v: [(-DEFAULT_RANGE_V, DEFAULT_RANGE_V); CARD_CHANNELS],
                expiration_v: [0.0; CARD_CHANNELS],
                offsets: [0; CARD_CHANNELS],
                plant_counts: [0; 3],
                watchdog: Watchdog {
                    running: false,
                    timeout_ns: 0,
                    last_reload_ns: 0,
                    expired_at_ns: None,
                },
                task: None,
                events: [None; EVENT_QUEUE],
                n_events: 0,
                stats: CardStats::default(),
            }),
            cond: Condvar::new(),
            settings,
            serving: AtomicBool::new(false),
        }
    }

    /// The settings (with `step_period_us >= 1`).
    pub fn settings(&self) -> &CardSettings {
        &self.settings
    }

    /// Counters and the outputs in force.
    pub fn stats(&self) -> CardStats {
        let s = lock(&self.shared);
        let mut st = s.stats;
        st.outputs_v = s.motor_outputs(s.grid_ns, &self.settings.wiring);
        st.watchdog_expired = s.watchdog.expired_at_ns.is_some();
        st.plant_time_s = s.plant.time_s();
        st
    }

    /// A copy of the plant as it is now (e.g. to check its state in a test).
    pub fn plant(&self) -> SimRig {
        lock(&self.shared).plant.clone()
    }

    fn step_ns(&self) -> u64 {
        u64::from(self.settings.step_period_us) * 1000
    }

    /// Binds `socket_path` (removing a stale socket there, refusing to replace anything that
    /// is not a socket or a socket a live card serves) and serves hosts there one after
    /// another, while the plant advances in real time on the card's step grid, until `stop`
    /// is set (> 0, e.g. by a signal handler) or `duration_s` of card time has passed. The
    /// socket file is removed at the end. `on_event` is called on this thread.
    ///
    /// Card time starts at 0 on every call; the plant and the outputs carry over, the
    /// watchdog, the task and the fault timers do not.
    ///
    /// Takes `&self` so that another thread can watch [`EmulatedCard::stats`] meanwhile.
    ///
    /// # Errors
    /// The socket could not be bound, or this card is already serving (`ResourceBusy`).
    pub fn serve(
        &self,
        socket_path: &Path,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(CardEvent),
    ) -> io::Result<CardEnd> {
        self.serve_with(socket_path, duration_s, stop, on_event, &mut |_, _| {})
    }

    /// [`EmulatedCard::serve`], calling `on_step` after every wake-up of the step thread with
    /// the card time (µs) and the plant's state: what plays the rig's other sensors from the
    /// same plant (the lab's IMU on its own line).
    ///
    /// # Errors
    /// As [`EmulatedCard::serve`].
    pub fn serve_with(
        &self,
        socket_path: &Path,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(CardEvent),
        on_step: &mut dyn FnMut(u64, &State),
    ) -> io::Result<CardEnd> {
        if self.serving.swap(true, Ordering::AcqRel) {
            return Err(io::Error::new(
                io::ErrorKind::ResourceBusy,
                "this emulated card is already serving",
            ));
        }
        let end = self.serve_once(socket_path, duration_s, stop, on_event, on_step);
        self.serving.store(false, Ordering::Release);
        end
    }

    fn serve_once(
        &self,
        socket_path: &Path,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(CardEvent),
        on_step: &mut dyn FnMut(u64, &State),
    ) -> io::Result<CardEnd> {
        let listener = bind(socket_path)?;
        let _file = SocketFile(socket_path.to_path_buf());
        listener.set_nonblocking(true)?;
        {
            let mut s = lock(&self.shared);
            s.grid_ns = 0;
            s.open = false;
            s.first_open_ns = None;
            s.failing = false;
            s.task = None;
            s.watchdog.running = false;
            s.watchdog.expired_at_ns = None;
        }
        let mut ticker = Ticker::new(MonotonicClock, self.step_ns());
        let start_ns = ticker.start_ns();
        let done = AtomicBool::new(false);
        let this = self;
        let end = std::thread::scope(|scope| {
            let socket = std::thread::Builder::new()
                .name("card-socket".into())
                .spawn_scoped(scope, || this.accept_loop(&listener, start_ns, stop, &done));
            socket?;
            let end = this.step_loop(&mut ticker, duration_s, stop, on_event, on_step);
            done.store(true, Ordering::Relaxed);
            this.cond.notify_all();
            Ok(end)
        });
        // Events from the socket thread's last moments.
        self.drain_events(on_event);
        end
    }

    fn drain_events(&self, on_event: &mut dyn FnMut(CardEvent)) {
        let mut out = [None; EVENT_QUEUE];
        let n = {
            let mut s = lock(&self.shared);
            let n = s.n_events;
            out[..n].copy_from_slice(&s.events[..n]);
            s.n_events = 0;
            n
        };
        for e in out[..n].iter().flatten() {
            on_event(*e);
        }
    }

    fn step_loop(
        &self,
        ticker: &mut Ticker<MonotonicClock>,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(CardEvent),
        on_step: &mut dyn FnMut(u64, &State),
    ) -> CardEnd {
        let step_ns = self.step_ns();
        let mut last = 0u64;
        loop {
            let wake = ticker.wait();
            if stop.load(Ordering::Relaxed) > 0 {
                return CardEnd::Stopped;
            }
            let (sampled, state) = {
                let mut shared = lock(&self.shared);
                let sampled = self.steps_to(&mut shared, last, wake.index);
                (sampled, shared.plant.state())
            };
            last = last.max(wake.index);
            if sampled {
                self.cond.notify_all();
            }
            on_step(last * step_ns / 1000, &state);
            self.drain_events(on_event);
            if duration_s.is_some_and(|d| secs(last * step_ns) >= d) {
                return CardEnd::Duration;
            }
        }
    }

    /// Runs the grid steps `last + 1 ..= index` (several after a late wake-up, each as it
    /// would have run on time): the plant advances over each step with the outputs in
    /// force at its start, then the watchdog, the faults and the task look at its end.
    /// Returns whether the task took a sample.
    fn steps_to(&self, s: &mut Shared, last: u64, index: u64) -> bool {
        let step_ns = self.step_ns();
        let step_s = secs(step_ns);
        let wiring = self.settings.wiring;
        let faults = self.settings.faults;
        let mut sampled = false;
        for k in last + 1..=index {
            let t = k * step_ns;
            let [front, back] = s.motor_outputs(t - step_ns, &wiring);
            let _ = s.plant.write_motors(MotorVolts { front, back });
            s.plant.advance(step_s);
            s.grid_ns = t;
            s.stats.steps += 1;
            s.check_watchdog(t, step_ns, &faults);
            s.check_failing(t, &faults);
            sampled |= self.sample_task(s, t, &wiring);
        }
        sampled
    }

    /// Takes the task's sample due at grid time `t`, if any.
    fn sample_task(&self, s: &mut Shared, t: u64, wiring: &CardWiring) -> bool {
        let due = s
            .task
            .as_ref()
            .is_some_and(|k| k.running && t >= k.next_sample_ns);
        if !due {
            return false;
        }
        let plant = s.read_plant();
        let mut sample = [0i32; MAX_CHANNELS];
        if let Some(task) = s.task.as_ref() {
            for (slot, &ch) in sample.iter_mut().zip(task.channels.as_slice()) {
                *slot = s.card_count(&plant, ch, wiring);
            }
        }
        let Some(task) = s.task.as_mut() else {
            return false;
        };
        let had_overflow = task.overflow;
        task.push(sample);
        task.next_sample_ns = task.next_sample_ns.saturating_add(task.period_ns);
        if let Some(r) = task.remaining.as_mut() {
            *r = r.saturating_sub(1);
            if *r == 0 {
                task.running = false;
            }
        }
        let overflowed = !had_overflow && task.overflow;
        s.stats.task_samples += 1;
        if overflowed {
            s.stats.task_overflows += 1;
        }
        true
    }

    fn now_ns(start_ns: u64) -> u64 {
        MonotonicClock.now_ns().saturating_sub(start_ns)
    }

    fn accept_loop(
        &self,
        listener: &UnixListener,
        start_ns: u64,
        stop: &AtomicU32,
        done: &AtomicBool,
    ) {
        let quit = || done.load(Ordering::Relaxed) || stop.load(Ordering::Relaxed) > 0;
        // Allocated once for all hosts.
        let mut rx = Box::new([0u8; MAX_FRAME]);
        let mut tx = Box::new([0u8; MAX_FRAME]);
        let mut reply = Box::new(Reply::default());
        while !quit() {
            match listener.accept() {
                Ok((stream, _)) => {
                    self.serve_host(stream, start_ns, &quit, &mut rx, &mut tx, &mut reply);
                }
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }

    fn serve_host(
        &self,
        mut stream: UnixStream,
        start_ns: u64,
        quit: &dyn Fn() -> bool,
        rx: &mut [u8; MAX_FRAME],
        tx: &mut [u8; MAX_FRAME],
        reply: &mut Reply,
    ) {
        let wiring = self.settings.wiring;
        {
            let mut s = lock(&self.shared);
            s.stats.hosts += 1;
            s.push_event(CardEvent::HostConnected {
                at_s: secs(Self::now_ns(start_ns)),
            });
        }
        let setup = stream
            .set_nonblocking(false)
            .and_then(|()| stream.set_read_timeout(Some(POLL)));
        if setup.is_ok() {
            self.session(&mut stream, start_ns, quit, rx, tx, reply);
        }
        let mut s = lock(&self.shared);
        let now = Self::now_ns(start_ns);
        let outputs_v = s.motor_outputs(now, &wiring);
        s.open = false;
        s.task = None;
        s.push_event(CardEvent::HostDisconnected {
            at_s: secs(now),
            outputs_v,
        });
    }

    /// Answers one host's requests until it goes (or sends garbage).
    fn session(
        &self,
        stream: &mut UnixStream,
        start_ns: u64,
        quit: &dyn Fn() -> bool,
        rx: &mut [u8; MAX_FRAME],
        tx: &mut [u8; MAX_FRAME],
        reply: &mut Reply,
    ) {
        loop {
            match fill(stream, &mut rx[..wire::HEADER_LEN], quit) {
                Ok(Fill::Done) => {}
                Ok(Fill::Eof | Fill::Stop) | Err(_) => return,
            }
            let header = match wire::decode_header(&rx[..wire::HEADER_LEN]) {
                Ok(h) => h,
                Err(error) => return self.protocol_error(start_ns, error),
            };
            let len = header.frame_len();
            match fill(stream, &mut rx[wire::HEADER_LEN..len], quit) {
                Ok(Fill::Done) => {}
                Ok(Fill::Eof | Fill::Stop) | Err(_) => return,
            }
            let (seq, req) = match wire::decode_request(&rx[..len]) {
                Ok(r) => r,
                Err(error) => return self.protocol_error(start_ns, error),
            };
            self.handle(&req, start_ns, quit, reply);
            let Ok(n) = wire::encode_reply(req.op(), seq, reply, tx) else {
                return;
            };
            if stream.write_all(&tx[..n]).is_err() {
                return;
            }
        }
    }

    fn protocol_error(&self, start_ns: u64, error: WireError) {
        let mut s = lock(&self.shared);
        s.stats.protocol_errors += 1;
        s.push_event(CardEvent::ProtocolError {
            at_s: secs(Self::now_ns(start_ns)),
            error,
        });
    }

    /// Answers one request into `reply`.
    fn handle(&self, req: &Request, start_ns: u64, quit: &dyn Fn() -> bool, reply: &mut Reply) {
        let step_ns = self.step_ns();
        let wiring = self.settings.wiring;
        let faults = self.settings.faults;
        let mut s = lock(&self.shared);
        let now = Self::now_ns(start_ns);
        s.stats.requests += 1;
        s.check_watchdog(now, step_ns, &faults);
        s.check_failing(now, &faults);
        *reply = Reply::new(0);
        let op = req.op();
        if s.failing && op != Op::Close {
            reply.result = codes::DEVICE_DISCONNECTED;
            return;
        }
        if !s.open && !matches!(op, Op::Open | Op::Close) {
            reply.result = codes::NOT_OPEN;
            return;
        }
        let expired = s.watchdog.expired_at_ns.is_some();
        reply.result = match *req {
            Request::Open { card_type } => {
                if faults.refuse_open {
                    s.push_event(CardEvent::OpenRefused { at_s: secs(now) });
                    codes::CARD_REFUSED
                } else if card_type.as_str() != CARD_TYPE {
                    s.push_event(CardEvent::OpenRefused { at_s: secs(now) });
                    codes::WRONG_CARD_TYPE
                } else {
                    // A new session: the outputs stay where the last host (or the
                    // watchdog) left them; the watchdog and any task start afresh.
                    s.outputs_v = s.effective_outputs(now);
                    s.watchdog.running = false;
                    s.watchdog.expired_at_ns = None;
                    s.task = None;
                    s.open = true;
                    s.first_open_ns.get_or_insert(now);
                    s.stats.opens += 1;
                    s.push_event(CardEvent::Opened {
                        at_s: secs(now),
                        card_type,
                    });
                    0
                }
            }
            Request::SetCardSpecificOptions { .. } => 0,
            Request::SetAnalogOutputRanges {
                channels,
                min_v,
                max_v,
            } => {
                let ok = valid_channels(&channels)
                    && min_v
                        .iter()
                        .zip(&max_v)
                        .take(channels.len())
                        .all(|(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi);
                if ok {
                    for (i, &ch) in channels.as_slice().iter().enumerate() {
                        s.ranges_v[ch as usize] = (min_v[i], max_v[i]);
                        let v = s.clamp(ch, s.outputs_v[ch as usize]);
                        s.outputs_v[ch as usize] = v;
                    }
                    0
                } else {
                    codes::INVALID_ARGUMENT
                }
            }
            Request::SetEncoderQuadratureMode { channels, modes } => {
                if !valid_channels(&channels) {
                    codes::INVALID_ARGUMENT
                } else if modes[..channels.len()].iter().any(|&m| m != 4) {
                    codes::NOT_SUPPORTED
                } else {
                    0
                }
            }
            Request::SetEncoderCounts { channels, counts } => {
                if valid_channels(&channels) {
                    let plant = s.read_plant();
                    for (i, &ch) in channels.as_slice().iter().enumerate() {
                        let raw = s
                            .card_count(&plant, ch, &wiring)
                            .wrapping_add(s.offsets[ch as usize]);
                        s.offsets[ch as usize] = raw.wrapping_sub(counts[i]);
                    }
                    0
                } else {
                    codes::INVALID_ARGUMENT
                }
            }
            Request::ReadEncoder { channels } => {
                if valid_channels(&channels) {
                    self.read_into(&mut s, &channels, reply);
                    0
                } else {
                    codes::INVALID_ARGUMENT
                }
            }
            Request::WriteAnalog { channels, volts } => {
                Self::write(&mut s, &channels, &volts, expired)
            }
            Request::ReadWrite {
                encoders,
                analog,
                volts,
            } => {
                if valid_channels(&encoders) && valid_channels(&analog) {
                    let r = Self::write_check(&analog, &volts, expired);
                    if r < 0 {
                        if r == codes::WATCHDOG_EXPIRED {
                            s.stats.writes_refused += 1;
                        }
                        r
                    } else {
                        self.read_into(&mut s, &encoders, reply);
                        Self::write(&mut s, &analog, &volts, expired)
                    }
                } else {
                    codes::INVALID_ARGUMENT
                }
            }
            Request::WatchdogSetAnalogExpirationState { channels, volts } => {
                if valid_channels(&channels)
                    && volts[..channels.len()].iter().all(|v| v.is_finite())
                {
                    for (i, &ch) in channels.as_slice().iter().enumerate() {
                        s.expiration_v[ch as usize] = s.clamp(ch, volts[i]);
                    }
                    0
                } else {
                    codes::INVALID_ARGUMENT
                }
            }
            Request::WatchdogStart { timeout_s } => {
                if !(timeout_s.is_finite() && timeout_s > 0.0) {
                    codes::INVALID_ARGUMENT
                } else if expired {
                    codes::WATCHDOG_EXPIRED
                } else {
                    s.watchdog.running = true;
                    s.watchdog.timeout_ns = ns_of(timeout_s).max(1);
                    s.watchdog.last_reload_ns = now;
                    s.push_event(CardEvent::WatchdogStarted {
                        at_s: secs(now),
                        timeout_s,
                    });
                    0
                }
            }
            Request::WatchdogReload => {
                if expired {
                    0
                } else {
                    if s.watchdog.running {
                        s.watchdog.last_reload_ns = now;
                        s.stats.reloads += 1;
                    }
                    1
                }
            }
            Request::WatchdogIsExpired => i32::from(expired),
            Request::WatchdogClear => {
                if expired {
                    // The card holds the expiration states until the host writes again;
                    // the watchdog stays stopped until started again.
                    s.outputs_v = s.expiration_v;
                    s.watchdog.expired_at_ns = None;
                    s.watchdog.running = false;
                }
                0
            }
            Request::WatchdogStop => {
                s.watchdog.running = false;
                0
            }
            Request::TaskCreateEncoderReader {
                samples_in_buffer,
                channels,
            } => {
                if s.task.is_some() {
                    codes::NOT_SUPPORTED
                } else if channels.is_empty()
                    || !valid_channels(&channels)
                    || samples_in_buffer == 0
                    || samples_in_buffer > MAX_TASK_BUFFER
                {
                    codes::INVALID_ARGUMENT
                } else {
                    s.task = Some(Task {
                        channels,
                        fifo: vec![[0; MAX_CHANNELS]; samples_in_buffer as usize],
                        head: 0,
                        len: 0,
                        running: false,
                        overflow: false,
                        period_ns: step_ns,
                        next_sample_ns: 0,
                        remaining: None,
                        frequency_hz: 0.0,
                    });
                    0
                }
            }
            Request::TaskStart {
                clock,
                frequency_hz,
                num_samples,
            } => {
                let fastest_hz = 1e9 / step_ns as f64;
                match s.task.as_mut() {
                    None => codes::INVALID_ARGUMENT,
                    Some(_) if !(frequency_hz.is_finite() && frequency_hz > 0.0) => {
                        codes::INVALID_ARGUMENT
                    }
                    Some(_) if num_samples == 0 => codes::INVALID_ARGUMENT,
                    Some(_) if clock != 0 && clock != -1 => codes::NOT_SUPPORTED,
                    Some(_) if frequency_hz > fastest_hz * (1.0 + 1e-9) => codes::NOT_SUPPORTED,
                    Some(task) => {
                        task.period_ns = ns_of(1.0 / frequency_hz).max(step_ns);
                        task.next_sample_ns = now.div_ceil(step_ns) * step_ns;
                        task.remaining = (num_samples != u32::MAX).then_some(num_samples);
                        task.running = true;
                        task.overflow = false;
                        task.head = 0;
                        task.len = 0;
                        task.frequency_hz = frequency_hz;
                        0
                    }
                }
            }
            Request::TaskReadEncoder { num_samples } => {
                drop(s);
                return self.task_read(num_samples, start_ns, quit, reply);
            }
            Request::TaskStop => {
                if let Some(t) = s.task.as_mut() {
                    t.running = false;
                }
                0
            }
            Request::TaskDelete => {
                s.task = None;
                0
            }
            Request::Close => {
                if s.open {
                    let outputs_v = s.motor_outputs(now, &wiring);
                    s.open = false;
                    s.task = None;
                    s.push_event(CardEvent::Closed {
                        at_s: secs(now),
                        outputs_v,
                    });
                }
                0
            }
        };
    }

    fn read_into(&self, s: &mut Shared, channels: &Channels, reply: &mut Reply) {
        let plant = s.read_plant();
        reply.clear_counts();
        for &ch in channels.as_slice() {
            let _ = reply.push(s.card_count(&plant, ch, &self.settings.wiring));
        }
        s.stats.reads += 1;
    }

    fn write_check(channels: &Channels, volts: &[f64; MAX_CHANNELS], expired: bool) -> i32 {
        if !valid_channels(channels) || volts[..channels.len()].iter().any(|v| !v.is_finite()) {
            codes::INVALID_ARGUMENT
        } else if expired && !channels.is_empty() {
            codes::WATCHDOG_EXPIRED
        } else {
            0
        }
    }

    fn write(
        s: &mut Shared,
        channels: &Channels,
        volts: &[f64; MAX_CHANNELS],
        expired: bool,
    ) -> i32 {
        let r = Self::write_check(channels, volts, expired);
        if r == codes::WATCHDOG_EXPIRED {
            s.stats.writes_refused += 1;
        }
        if r < 0 {
            return r;
        }
        for (i, &ch) in channels.as_slice().iter().enumerate() {
            s.outputs_v[ch as usize] = s.clamp(ch, volts[i]);
        }
        s.stats.writes += 1;
        0
    }

    /// Waits for `n` samples of the task (releasing the lock), at most 1 s + n / f.
    fn task_read(&self, n: u32, start_ns: u64, quit: &dyn Fn() -> bool, reply: &mut Reply) {
        let faults = self.settings.faults;
        let step_ns = self.step_ns();
        let mut s = lock(&self.shared);
        let (ch, cap, f_hz) = match s.task.as_ref() {
            Some(t) => (t.channels.len(), t.fifo.len(), t.frequency_hz),
            None => {
                reply.result = codes::TASK_NOT_STARTED;
                return;
            }
        };
        let n = n as usize;
        if n == 0 || n > cap || n.saturating_mul(ch) > MAX_REPLY_COUNTS {
            reply.result = codes::INVALID_ARGUMENT;
            return;
        }
        let limit_ns = Self::now_ns(start_ns)
            .saturating_add(1_000_000_000)
            .saturating_add(ns_of(n as f64 / f_hz.max(1e-9)));
        loop {
            let now = Self::now_ns(start_ns);
            s.check_failing(now, &faults);
            s.check_watchdog(now, step_ns, &faults);
            if s.failing {
                reply.result = codes::DEVICE_DISCONNECTED;
                return;
            }
            let Some(task) = s.task.as_mut() else {
                reply.result = codes::TASK_NOT_STARTED;
                return;
            };
            if task.overflow {
                task.overflow = false;
                reply.result = codes::BUFFER_OVERFLOW;
                return;
            }
            if task.len >= n {
                reply.clear_counts();
                for _ in 0..n {
                    if let Some(sample) = task.pop() {
                        for &c in &sample[..ch] {
                            let _ = reply.push(c);
                        }
                    }
                }
                reply.result = n as i32;
                return;
            }
            if !task.running {
                reply.result = codes::TASK_NOT_STARTED;
                return;
            }
            if now >= limit_ns {
                reply.result = codes::TIMEOUT;
                return;
            }
            if quit() {
                reply.result = codes::DEVICE_DISCONNECTED;
                return;
            }
            let wait = Duration::from_nanos((limit_ns - now).min(POLL.as_nanos() as u64));
            s = self
                .cond
                .wait_timeout(s, wait)
                .map_or_else(|e| e.into_inner().0, |(g, _)| g);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heli_hal_sim::{SimSettings, Start};
    use heli_model::{Params, Plant, Preset, Thrust};

    fn sim() -> SimRig {
        let plant = Plant::new(
            Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap(),
        );
        SimRig::new(
            plant,
            SimSettings {
                start: Start::Hover,
                ..SimSettings::default()
            },
        )
    }

    #[test]
    fn a_late_step_thread_still_cuts_the_motors_at_the_expiry_grid_time() {
        let card = EmulatedCard::new(sim(), CardSettings::default());
        {
            let mut s = lock(&card.shared);
            s.outputs_v[0] = 3.0;
            s.outputs_v[1] = 3.5;
            s.watchdog = Watchdog {
                running: true,
                timeout_ns: 100_000_000,
                last_reload_ns: 0,
                expired_at_ns: None,
            };
            // One wake-up 300 ms late: all 300 steps at once.
            card.steps_to(&mut s, 0, 300);
            assert_eq!(s.watchdog.expired_at_ns, Some(100_000_000));
            assert_eq!(
                s.motor_outputs(s.grid_ns, &card.settings.wiring),
                [0.0, 0.0]
            );
        }
        // The same plant on time: 3 / 3.5 V for 100 ms, then 0 V.
        let mut reference = sim();
        for k in 0..300 {
            let v = if k < 100 { (3.0, 3.5) } else { (0.0, 0.0) };
            reference
                .write_motors(MotorVolts {
                    front: v.0,
                    back: v.1,
                })
                .unwrap();
            reference.advance(1e-3);
        }
        assert_eq!(card.plant().state(), reference.state());
        let e = lock(&card.shared).events[0];
        assert_eq!(
            e,
            Some(CardEvent::WatchdogExpired {
                at_s: 0.1,
                since_last_reload_ms: 100.0
            })
        );
    }

    #[test]
    fn the_expiry_lands_on_the_first_grid_point_at_or_after_the_deadline() {
        let card = EmulatedCard::new(sim(), CardSettings::default());
        let mut s = lock(&card.shared);
        s.watchdog = Watchdog {
            running: true,
            timeout_ns: 100_000_000,
            last_reload_ns: 2_400_000,
            expired_at_ns: None,
        };
        let faults = CardFaults::default();
        s.check_watchdog(102_399_999, 1_000_000, &faults);
        assert_eq!(s.watchdog.expired_at_ns, None);
        s.check_watchdog(103_000_000, 1_000_000, &faults);
        assert_eq!(s.watchdog.expired_at_ns, Some(103_000_000));
        let Some(CardEvent::WatchdogExpired {
            since_last_reload_ms,
            ..
        }) = s.events[0]
        else {
            panic!("{:?}", s.events[0]);
        };
        assert!(since_last_reload_ms > 100.0 && since_last_reload_ms <= 101.0);
    }
}
