//! [`ImuEmulator`]: the lab's Arduino IMU played from a plant state, with the simulated
//! rig's sensor model ([`imu_from_state`]) and its settings ([`SimImuSettings`]: here
//! `rate_hz` is the most readings per second the board gives).

use std::io;

use heli_hal_serial::Link;
use heli_hal_sim::{Rng, SimImuSettings, imu_from_state};
use heli_model::State;
use heli_protocol::imu::{IMU_REPLY_LEN, IMU_REQUEST, ImuReading, encode_imu};

use heli_hal_serial::is_no_data;

/// Requests the emulator queues at most (the Arduino's serial receive buffer is 64 bytes);
/// further ones are dropped and counted.
const MAX_PENDING: u32 = 64;

/// Faults the emulated Arduino injects, per answer (the n-th answer, counting from 1, is hit
/// when n is a multiple). `None` and `Some(0)` are off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ImuFaults {
    /// The request is consumed but not answered (the host times out).
    pub ignore_every_n: Option<u32>,
    /// Only the first half of the reply is sent (the host times out and resynchronises).
    pub truncate_every_n: Option<u32>,
    /// The reply's accel x is NaN (the host rejects it).
    pub non_finite_every_n: Option<u32>,
}

/// What the emulated Arduino did so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct EmulatorStats {
    /// `'A'` bytes received.
    pub requests: u64,
    /// Requests dropped because 64 were already queued (the Arduino's receive buffer).
    pub requests_dropped: u64,
    /// Other bytes received (ignored, as the sketch does).
    pub other_bytes: u64,
    /// Answers written in full (including non-finite ones).
    pub replies: u64,
    /// Requests left unanswered by [`ImuFaults::ignore_every_n`].
    pub ignored: u64,
    /// Replies cut short by [`ImuFaults::truncate_every_n`].
    pub truncated: u64,
    /// Replies made non-finite by [`ImuFaults::non_finite_every_n`].
    pub non_finite: u64,
    /// Replies lost (or cut short) because the link would block.
    pub overruns: u64,
}

/// The Arduino with the MPU-9250, emulated: it answers each `'A'` with one reading of the
/// plant state given to [`ImuEmulator::serve`] (see [`imu_from_state`]: gravity and body
/// rates in the board frame, arm accelerations ignored), with seeded noise.
///
/// Each [`ImuEmulator::serve`] at a monotonic `now_us`:
/// 1. reads what the host sent and queues one answer per `'A'`;
/// 2. if an answer is queued and the board is ready (at least `1 / rate_hz` since its previous
///    answer), writes one reply of `state`, with the faults of [`ImuFaults`] applied.
///
/// Call it at least at the rate the host requests (e.g. from the I/O-board emulator's 1 kHz
/// loop, with that board's `sim().state()`). No allocation per call.
#[derive(Debug, Clone)]
pub struct ImuEmulator {
    settings: SimImuSettings,
    faults: ImuFaults,
    rng: Rng,
    rx_buf: [u8; 64],
    pending: u32,
    ready_at_us: u64,
    answer_index: u64,
    last_reply: Option<ImuReading>,
    stats: EmulatorStats,
}

impl ImuEmulator {
    /// An emulator without faults.
    #[must_use]
    pub fn new(settings: SimImuSettings) -> Self {
        Self {
            settings,
            faults: ImuFaults::default(),
            rng: Rng::new(settings.seed),
            rx_buf: [0; 64],
            pending: 0,
            ready_at_us: 0,
            answer_index: 0,
            last_reply: None,
            stats: EmulatorStats::default(),
        }
    }

    /// Sets the faults to inject.
    #[must_use]
    pub fn with_faults(mut self, faults: ImuFaults) -> Self {
        self.faults = faults;
        self
    }

    /// The settings.
    pub fn settings(&self) -> &SimImuSettings {
        &self.settings
    }

    /// Counters.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// Requests received and not yet answered.
    pub fn pending_requests(&self) -> u32 {
        self.pending
    }

    /// The last reading written in full (as sent, faults included).
    pub fn last_reply_sent(&self) -> Option<ImuReading> {
        self.last_reply
    }

    /// The minimum spacing of answers, µs (0: none).
    fn period_us(&self) -> u64 {
        let hz = self.settings.rate_hz;
        if hz.is_finite() && hz > 0.0 {
            (1e6 / hz).round() as u64
        } else {
            0
        }
    }

    /// One board step at `now_us` with the plant at `state` (see the type docs).
    ///
    /// # Errors
    /// `UnexpectedEof` when the host closed the link, or the link's read/write error
    /// (e.g. `BrokenPipe`). A write that would block loses the reply (counted as an overrun).
    pub fn serve<L: Link + ?Sized>(
        &mut self,
        link: &mut L,
        now_us: u64,
        state: &State,
    ) -> io::Result<()> {
        loop {
            match link.read(&mut self.rx_buf) {
                Ok(0) => return Err(io::ErrorKind::UnexpectedEof.into()),
                Ok(n) => {
                    for i in 0..n {
                        if self.rx_buf[i] == IMU_REQUEST {
                            self.stats.requests += 1;
                            if self.pending < MAX_PENDING {
                                self.pending += 1;
                            } else {
                                self.stats.requests_dropped += 1;
                            }
                        } else {
                            self.stats.other_bytes += 1;
                        }
                    }
                }
                Err(e) if is_no_data(e.kind()) => break,
                Err(e) => return Err(e),
            }
        }
        if self.pending == 0 || now_us < self.ready_at_us {
            return Ok(());
        }
        self.pending -= 1;
        self.ready_at_us = now_us.saturating_add(self.period_us());
        self.answer_index += 1;
        let s = self.settings;
        let mut reading = imu_from_state(
            state,
            s.accel_noise_m_per_s2,
            s.gyro_noise_rad_per_s,
            &mut self.rng,
        );
        let hits = |n: Option<u32>| {
            n.is_some_and(|n| n > 0 && self.answer_index.is_multiple_of(u64::from(n)))
        };
        if hits(self.faults.ignore_every_n) {
            self.stats.ignored += 1;
            return Ok(());
        }
        let non_finite = hits(self.faults.non_finite_every_n);
        if non_finite {
            reading.accel[0] = f32::NAN;
        }
        let bytes = encode_imu(&reading);
        let truncate = hits(self.faults.truncate_every_n);
        let len = if truncate {
            IMU_REPLY_LEN / 2
        } else {
            IMU_REPLY_LEN
        };
        match link.write_all(&bytes[..len]) {
            Ok(()) if truncate => self.stats.truncated += 1,
            Ok(()) => {
                self.stats.replies += 1;
                if non_finite {
                    self.stats.non_finite += 1;
                }
                self.last_reply = Some(reading);
            }
            Err(e) if is_no_data(e.kind()) => self.stats.overruns += 1,
            Err(e) => return Err(e),
        }
        Ok(())
    }
}
