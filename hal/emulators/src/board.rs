//! The board side: [`EmulatedBoard`], the I/O board played by the simulated rig.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};

use heli_hal::{EncoderCounts, MotorVolts, Rig};
use heli_hal_sim::SimRig;
use heli_protocol::{
    BoardWatchdog, DefaultFrameDecoder, FIRMWARE_ID_LEN, FaultCode, MAX_FRAME_LEN, MAX_RAW_LEN,
    Message, PROTOCOL_VERSION, Sample, StatusFlags, cobs, encode, encode_raw,
};

use heli_hal_serial::{Link, is_no_data};
use heli_runtime::clock::MonotonicClock;
use heli_runtime::ticker::Ticker;

/// Default period of the emulated board's `Sample` stream (and of [`EmulatedBoard::run`]), µs.
pub const DEFAULT_SAMPLE_PERIOD_US: u32 = 1000;

/// Most samples one [`EmulatedBoard::serve`] takes to catch up with the board's clock.
const MAX_CATCH_UP: u32 = 100;

/// The firmware id the emulated board reports in `HelloAck`.
const FIRMWARE: [u8; FIRMWARE_ID_LEN] = *b"heli-emu";

/// Line and board faults the emulator injects. They affect `Sample` frames only (the
/// handshake and `Fault` frames always go through). `Some(0)` counts as off.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoardFaults {
    /// Every n-th `Sample` frame is not sent (a lost frame).
    pub drop_every_n: Option<u32>,
    /// Every n-th `Sample` frame has one bit flipped before stuffing (the host sees a CRC
    /// error).
    pub corrupt_every_n: Option<u32>,
    /// From this many seconds after the first [`EmulatedBoard::serve`] the board hangs: it
    /// neither reads, writes nor advances the plant.
    pub stall_after_s: Option<f64>,
}

/// What the emulated board did so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BoardStats {
    /// Intact frames received from the host.
    pub frames_received: u64,
    /// Frames from the host that did not decode, or board -> host types.
    pub frame_errors: u64,
    /// `Sample` frames written (including corrupted ones).
    pub samples_sent: u64,
    /// `Sample` frames dropped by [`BoardFaults::drop_every_n`].
    pub samples_dropped: u64,
    /// `Sample` frames corrupted by [`BoardFaults::corrupt_every_n`].
    pub samples_corrupted: u64,
    /// Frames lost because the link would block (the host does not read).
    pub frames_overrun: u64,
    /// `Fault` frames sent.
    pub faults_sent: u64,
    /// `SetMotors` applied.
    pub set_motors_applied: u64,
    /// `SetMotors` ignored (not armed, or late).
    pub set_motors_ignored: u64,
}

/// The I/O board, emulated: a [`SimRig`] behind the board protocol.
///
/// Each [`EmulatedBoard::serve`] call, at a monotonic time `now_us`:
/// 1. advances the plant by the time since the previous call (with the motor command in force),
///    sending on the way the samples the board's clock was due to take since (a call that
///    comes whole periods late catches up, at most 100 samples, each at its own time);
/// 2. reads and decodes what the host sent: `Hello` is answered with `HelloAck` (or
///    `Fault { VersionMismatch }`), `Configure`/`Arm`/`Disarm`/`SetMotors` go to the
///    [`BoardWatchdog`];
/// 3. checks the watchdog, sends its `Fault` frame once after a trip, and writes the
///    watchdog's motor voltages to the [`SimRig`] (0 V unless armed);
/// 4. once per sample period, sends a `Sample` (echoed `seq`, board time since the first call,
///    counts from [`SimRig::read`], the watchdog's status bits).
///
/// No allocation per call.
#[derive(Debug)]
pub struct EmulatedBoard {
    sim: SimRig,
    faults: BoardFaults,
    watchdog: BoardWatchdog,
    decoder: DefaultFrameDecoder,
    rx_buf: [u8; 256],
    period_us: u64,
    start_us: Option<u64>,
    last_us: Option<u64>,
    next_sample_us: u64,
    sample_index: u64,
    last_counts: EncoderCounts,
    last_sent: Option<Sample>,
    pending_reply: Option<Message>,
    last_feed_us: Option<u64>,
    tripped_at_us: Option<u64>,
    stats: BoardStats,
}

impl EmulatedBoard {
    /// A disarmed board (default watchdog 50 ms) in front of `sim`, sampling every
    /// [`DEFAULT_SAMPLE_PERIOD_US`].
    pub fn new(sim: SimRig, faults: BoardFaults) -> Self {
        Self {
            sim,
            faults,
            watchdog: BoardWatchdog::new(),
            decoder: DefaultFrameDecoder::new(),
            rx_buf: [0; 256],
            period_us: u64::from(DEFAULT_SAMPLE_PERIOD_US),
            start_us: None,
            last_us: None,
            next_sample_us: 0,
            sample_index: 0,
            last_counts: EncoderCounts::default(),
            last_sent: None,
            pending_reply: None,
            last_feed_us: None,
            tripped_at_us: None,
            stats: BoardStats::default(),
        }
    }

    /// Replaces the line faults from now on (e.g. to start them mid-flight).
    pub fn set_faults(&mut self, faults: BoardFaults) {
        self.faults = faults;
    }

    /// The line faults in force.
    pub fn faults(&self) -> BoardFaults {
        self.faults
    }

    /// Sets the sample period, µs (at least 1).
    #[must_use]
    pub fn with_sample_period_us(mut self, period_us: u32) -> Self {
        self.period_us = u64::from(period_us.max(1));
        self
    }

    /// The period of the `Sample` stream, µs.
    pub fn sample_period_us(&self) -> u32 {
        u32::try_from(self.period_us).unwrap_or(u32::MAX)
    }

    /// The simulated rig.
    pub fn sim(&self) -> &SimRig {
        &self.sim
    }

    /// The simulated rig, mutably (e.g. to set its state).
    pub fn sim_mut(&mut self) -> &mut SimRig {
        &mut self.sim
    }

    /// The board's arming/watchdog state machine.
    pub fn watchdog(&self) -> &BoardWatchdog {
        &self.watchdog
    }

    /// Counters.
    pub fn stats(&self) -> BoardStats {
        self.stats
    }

    /// The last `Sample` actually written to the link.
    pub fn last_sample_sent(&self) -> Option<Sample> {
        self.last_sent
    }

    /// `now_us` of the last applied `SetMotors`.
    pub fn last_feed_us(&self) -> Option<u64> {
        self.last_feed_us
    }

    /// `now_us` of the last watchdog trip.
    pub fn tripped_at_us(&self) -> Option<u64> {
        self.tripped_at_us
    }

    /// One board tick at `now_us` (see the type docs).
    ///
    /// # Errors
    /// `UnexpectedEof` when the host closed the link, or the link's read/write error
    /// (e.g. `BrokenPipe`). A write that would block drops the frame (counted as an overrun).
    pub fn serve<L: Link + ?Sized>(&mut self, link: &mut L, now_us: u64) -> io::Result<()> {
        let start = *self.start_us.get_or_insert(now_us);
        if let Some(stall_s) = self.faults.stall_after_s
            && now_us.saturating_sub(start) as f64 >= stall_s * 1e6
        {
            return Ok(());
        }
        let mut last = *self.last_us.get_or_insert(now_us);
        // Samples the board's own clock took while this emulator, a process, was not
        // scheduled: taken now, each at its time with the plant where it was then, so that a
        // late emulator does not look like a line that loses frames (a board samples on its
        // own clock). At most a tenth of a second of them: longer, the board itself stalled.
        let mut due = self.next_sample_us.max(start);
        let mut caught_up = 0;
        while due + self.period_us <= now_us && caught_up < MAX_CATCH_UP {
            if due > last {
                self.sim.advance((due - last) as f64 * 1e-6);
                last = due;
            }
            self.send_sample(link, due, start)?;
            due += self.period_us;
            caught_up += 1;
        }
        self.next_sample_us = due;
        if now_us > last {
            self.sim.advance((now_us - last) as f64 * 1e-6);
        }
        self.last_us = Some(now_us.max(last));

        loop {
            match link.read(&mut self.rx_buf) {
                Ok(0) => return Err(io::ErrorKind::UnexpectedEof.into()),
                Ok(n) => {
                    for i in 0..n {
                        let b = self.rx_buf[i];
                        if let Some(frame) = self.decoder.push(b) {
                            match frame {
                                Ok(msg) => self.on_message(now_us, &msg),
                                Err(_) => self.stats.frame_errors += 1,
                            }
                        }
                    }
                }
                Err(e) if is_no_data(e.kind()) => break,
                Err(e) => return Err(e),
            }
        }
        if let Some(reply) = self.pending_reply.take() {
            self.write(link, &reply, false)?;
        }

        self.watchdog.check(now_us);
        if let Some(code) = self.watchdog.take_fault() {
            self.tripped_at_us = Some(now_us);
            self.write(link, &Message::Fault { code }, false)?;
            self.stats.faults_sent += 1;
        }
        let (front_mv, back_mv) = self.watchdog.motors_mv();
        // Always finite, so never refused.
        let _ = self.sim.write_motors(MotorVolts::new(
            f64::from(front_mv) / 1000.0,
            f64::from(back_mv) / 1000.0,
        ));

        let due = self.next_sample_us.max(start);
        if now_us >= due {
            // Stamped on the board's own sample grid, not at this call's (jittery) time: a
            // stamp taken late would read as a lost sample beside an on-time one. After a
            // catch-up cut short the grid resumes at the last point before now (the board
            // itself stalled; the host sees the gap).
            let on_grid = due + (now_us - due) / self.period_us * self.period_us;
            self.send_sample(link, on_grid, start)?;
            self.next_sample_us = on_grid + self.period_us;
        }
        Ok(())
    }

    /// Calls [`EmulatedBoard::serve`] every sample period (real time, on the program's
    /// ticker from the call) until `stop` is set or the link fails.
    ///
    /// # Errors
    /// As for [`EmulatedBoard::serve`].
    pub fn run<L: Link + ?Sized>(&mut self, link: &mut L, stop: &AtomicBool) -> io::Result<()> {
        let mut ticker = Ticker::new(MonotonicClock, self.period_us.saturating_mul(1000));
        while !stop.load(Ordering::Relaxed) {
            let wake = ticker.wait();
            self.serve(link, (wake.wake_ns - ticker.start_ns()) / 1000)?;
        }
        Ok(())
    }

    fn on_message(&mut self, now_us: u64, msg: &Message) {
        match msg {
            Message::Hello { protocol_version } => {
                self.stats.frames_received += 1;
                self.pending_reply = Some(if *protocol_version == PROTOCOL_VERSION {
                    Message::HelloAck {
                        protocol_version: PROTOCOL_VERSION,
                        firmware: FIRMWARE,
                    }
                } else {
                    Message::Fault {
                        code: FaultCode::VersionMismatch,
                    }
                });
            }
            Message::Configure { .. } | Message::Arm | Message::Disarm => {
                self.stats.frames_received += 1;
                self.watchdog.on_message(now_us, msg);
            }
            Message::SetMotors(_) => {
                self.stats.frames_received += 1;
                if self.watchdog.on_message(now_us, msg) {
                    self.stats.set_motors_applied += 1;
                    self.last_feed_us = Some(now_us);
                } else {
                    self.stats.set_motors_ignored += 1;
                }
            }
            _ => self.stats.frame_errors += 1,
        }
    }

    fn send_sample<L: Link + ?Sized>(
        &mut self,
        link: &mut L,
        now_us: u64,
        start: u64,
    ) -> io::Result<()> {
        let mut status = self.watchdog.status();
        match self.sim.read() {
            Ok(s) => self.last_counts = s.counts,
            Err(_) => status |= StatusFlags::ENCODER_ERROR,
        }
        let sample = Sample {
            seq: self.watchdog.last_seq(),
            // Wraps after about 71.6 minutes, as on the real board.
            board_time_us: (now_us - start) as u32,
            travel: self.last_counts.travel,
            pitch: self.last_counts.pitch,
            elevation: self.last_counts.elevation,
            status,
        };
        self.sample_index += 1;
        let hits = |n: Option<u32>| {
            n.is_some_and(|n| n > 0 && self.sample_index.is_multiple_of(u64::from(n)))
        };
        if hits(self.faults.drop_every_n) {
            self.stats.samples_dropped += 1;
            return Ok(());
        }
        let corrupt = hits(self.faults.corrupt_every_n);
        if self.write(link, &Message::Sample(sample), corrupt)? {
            self.stats.samples_sent += 1;
            if corrupt {
                self.stats.samples_corrupted += 1;
            } else {
                self.last_sent = Some(sample);
            }
        }
        Ok(())
    }

    /// Writes one frame (with a leading `0x00`). Returns whether it was written.
    fn write<L: Link + ?Sized>(
        &mut self,
        link: &mut L,
        msg: &Message,
        corrupt: bool,
    ) -> io::Result<bool> {
        let mut frame = [0u8; MAX_FRAME_LEN + 1];
        let n = if corrupt {
            let mut raw = [0u8; MAX_RAW_LEN];
            let len = encode_raw(msg, &mut raw);
            raw[len / 2] ^= 0x10;
            let Some(m) = cobs::encode(&raw[..len], &mut frame[1..]) else {
                return Ok(false);
            };
            frame[1 + m] = 0;
            m + 1
        } else {
            match encode(msg, &mut frame[1..]) {
                Ok(n) => n,
                Err(_) => return Ok(false),
            }
        };
        match link.write_all(&frame[..=n]) {
            Ok(()) => Ok(true),
            Err(e) if is_no_data(e.kind()) => {
                self.stats.frames_overrun += 1;
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }
}
