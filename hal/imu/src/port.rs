//! The host side: [`ImuPort`].

use std::fmt;

use heli_hal::{ErrorKind, HalError, ImuSample};
use heli_hal_serial::Link;
use heli_protocol::imu::{IMU_REQUEST, ImuAssembler, ImuReading, imu_sample};

use heli_hal_serial::is_no_data;

/// Size of the fixed receive buffer; [`ImuSettings::max_read_bytes`] is clamped to it.
const RX_BUF_LEN: usize = 256;

/// Replies with an accelerometer axis beyond this are impossible (the MPU-9250's largest range
/// is ±16 g = ±157 m/s²) and are counted as bad, m/s².
pub const MAX_ABS_ACCEL_M_PER_S2: f32 = 200.0;
/// Replies with a gyro axis beyond this are impossible (largest range ±2000 °/s = ±34.9 rad/s),
/// rad/s.
pub const MAX_ABS_GYRO_RAD_PER_S: f32 = 40.0;
/// Replies with a magnetometer axis beyond this are impossible (range ±4800 µT), µT.
pub const MAX_ABS_MAG_UT: f32 = 5000.0;
/// Die temperatures outside this range are impossible (rated -40 to 85 °C), °C.
pub const TEMPERATURE_RANGE_C: (f32, f32) = (-60.0, 150.0);

/// Whether every value of a (finite) reply is within what the sensor can report. A reply
/// assembled from the tail of one answer and the head of the next is almost always caught.
#[must_use]
pub fn is_plausible(r: &ImuReading) -> bool {
    let within = |v: &[f32; 3], max: f32| v.iter().all(|x| x.abs() <= max);
    within(&r.accel, MAX_ABS_ACCEL_M_PER_S2)
        && within(&r.gyro, MAX_ABS_GYRO_RAD_PER_S)
        && within(&r.mag, MAX_ABS_MAG_UT)
        && (TEMPERATURE_RANGE_C.0..=TEMPERATURE_RANGE_C.1).contains(&r.temperature)
}

/// Host-side settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSettings {
    /// How often a reading is requested, Hz (`[imu] request_hz`; default 100). A request is
    /// sent only when none is outstanding. Non-positive or non-finite means the default.
    pub request_hz: f64,
    /// A request unanswered for this many request periods has timed out (0 counts as 1):
    /// the partial reply is dropped and a new request goes out. Default 3.
    pub reply_timeout_periods: u32,
    /// The reply timeout is at least this, ns (a 40-byte reply takes 3.5 ms at 115200 baud).
    /// Default 10 ms.
    pub min_reply_timeout_ns: u64,
    /// Most bytes drained from the link per [`ImuPort::poll`] (clamped to 1..=256).
    /// Default 256.
    pub max_read_bytes: usize,
}

impl Default for ImuSettings {
    fn default() -> Self {
        Self {
            request_hz: 100.0,
            reply_timeout_periods: 3,
            min_reply_timeout_ns: 10_000_000,
            max_read_bytes: RX_BUF_LEN,
        }
    }
}

impl ImuSettings {
    /// The request period, ns (at least 1).
    pub fn request_period_ns(&self) -> u64 {
        let hz = if self.request_hz.is_finite() && self.request_hz > 0.0 {
            self.request_hz
        } else {
            Self::default().request_hz
        };
        ((1e9 / hz).round() as u64).max(1)
    }

    /// The reply timeout, ns.
    pub fn reply_timeout_ns(&self) -> u64 {
        self.request_period_ns()
            .saturating_mul(u64::from(self.reply_timeout_periods.max(1)))
            .max(self.min_reply_timeout_ns)
    }
}

/// Counters, see [`ImuPort::stats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ImuStats {
    /// Requests (`'A'`) written.
    pub requests: u64,
    /// Good replies received.
    pub replies: u64,
    /// Requests that went unanswered for the reply timeout.
    pub timeouts: u64,
    /// Complete replies dropped: a non-finite value, or a value the sensor cannot report
    /// (see [`is_plausible`]).
    pub bad_replies: u64,
    /// Bytes received while no request was outstanding (dropped unread).
    pub discarded_bytes: u64,
}

/// The Arduino IMU over a [`Link`], polled without blocking.
///
/// Each [`ImuPort::poll`] at a monotonic `now_ns` (the caller's clock):
/// 1. drains the available bytes (at most [`ImuSettings::max_read_bytes`]) into the reply
///    assembler; bytes that come while no request is outstanding are discarded;
/// 2. a completed reply answers the outstanding request: a good one becomes the newest
///    reading, a non-finite or impossible one is counted ([`ImuStats::bad_replies`]) and
///    dropped;
/// 3. a request outstanding for [`ImuSettings::reply_timeout_ns`] times out: counted, its
///    partial reply dropped (the assembler resynchronises on the next request);
/// 4. with no request outstanding and the next request due (every
///    [`ImuSettings::request_period_ns`]), it writes `'A'` and resets the assembler.
///
/// It returns the newest reading as a HAL [`ImuSample`], `fresh` if it arrived since the
/// previous poll, or `None` before the first. End of stream or a read or write error is
/// [`ErrorKind::LinkLost`], for this and every later call. No allocation after construction.
pub struct ImuPort<L: Link> {
    link: L,
    settings: ImuSettings,
    period_ns: u64,
    timeout_ns: u64,
    assembler: ImuAssembler,
    rx_buf: [u8; RX_BUF_LEN],
    outstanding_since_ns: Option<u64>,
    next_request_ns: u64,
    newest: Option<ImuReading>,
    fresh: bool,
    consecutive_timeouts: u32,
    lost: bool,
    stats: ImuStats,
}

impl<L: Link> fmt::Debug for ImuPort<L> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ImuPort")
            .field("settings", &self.settings)
            .field("stats", &self.stats)
            .field("newest", &self.newest)
            .field("outstanding_since_ns", &self.outstanding_since_ns)
            .field("lost", &self.lost)
            .finish_non_exhaustive()
    }
}

#[cfg(unix)]
impl ImuPort<serialport::TTYPort> {
    /// Opens the serial port at `path` (8N1, no flow control, `baud`, zero timeout: a read
    /// with no data returns at once), drops what is in its input buffer, and polls it as
    /// [`ImuPort::new`]. Nothing is sent until the first [`ImuPort::poll`]. (A board that resets
    /// when the port opens answers its first requests late: they time out and are repeated.)
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] if the device does not exist, [`ErrorKind::Io`] if it cannot be
    /// opened or configured.
    pub fn open(path: &str, baud: u32, settings: ImuSettings) -> Result<Self, HalError> {
        use serialport::SerialPort;
        let port = heli_hal_serial::open_port(
            path,
            baud,
            "IMU serial device not found",
            "cannot open the IMU serial port",
        )?;
        // Best effort: stale bytes would only be discarded by the first poll anyway.
        let _ = port.clear(serialport::ClearBuffer::Input);
        Ok(Self::new(port, settings))
    }
}

impl<L: Link> ImuPort<L> {
    /// Polls the board on `link` (which should not block: a read with no data should fail
    /// with `WouldBlock` or `TimedOut`). Nothing is sent until the first [`ImuPort::poll`],
    /// which sends the first request.
    pub fn new(link: L, settings: ImuSettings) -> Self {
        Self {
            link,
            settings,
            period_ns: settings.request_period_ns(),
            timeout_ns: settings.reply_timeout_ns(),
            assembler: ImuAssembler::new(),
            rx_buf: [0; RX_BUF_LEN],
            outstanding_since_ns: None,
            next_request_ns: 0,
            newest: None,
            fresh: false,
            consecutive_timeouts: 0,
            lost: false,
            stats: ImuStats::default(),
        }
    }

    /// One non-blocking poll at `now_ns` (see the type docs).
    ///
    /// # Errors
    /// [`ErrorKind::LinkLost`] on end of stream or a read or write error, and on every call
    /// after one.
    pub fn poll(&mut self, now_ns: u64) -> Result<Option<ImuSample>, HalError> {
        if self.lost {
            return Err(HalError::new(ErrorKind::LinkLost, "IMU link was lost"));
        }
        self.drain()?;
        if let Some(since) = self.outstanding_since_ns
            && now_ns.saturating_sub(since) >= self.timeout_ns
        {
            self.stats.timeouts += 1;
            self.consecutive_timeouts = self.consecutive_timeouts.saturating_add(1);
            self.outstanding_since_ns = None;
            self.assembler.reset();
        }
        if self.outstanding_since_ns.is_none() && now_ns >= self.next_request_ns {
            self.request(now_ns)?;
        }
        let fresh = std::mem::take(&mut self.fresh);
        Ok(self.newest.map(|r| imu_sample(&r, fresh)))
    }

    /// Counters so far.
    pub fn stats(&self) -> ImuStats {
        self.stats
    }

    /// The newest good reply.
    pub fn last_reading(&self) -> Option<ImuReading> {
        self.newest
    }

    /// Timeouts since the last good reply (0 while the board answers).
    pub fn consecutive_timeouts(&self) -> u32 {
        self.consecutive_timeouts
    }

    /// When the outstanding request was sent, ns, if one is.
    pub fn outstanding_since_ns(&self) -> Option<u64> {
        self.outstanding_since_ns
    }

    /// Whether the link has been lost (every poll now fails with [`ErrorKind::LinkLost`]).
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// The settings.
    pub fn settings(&self) -> &ImuSettings {
        &self.settings
    }

    /// The link, e.g. to change port settings.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    fn lose(&mut self, detail: &'static str) -> HalError {
        self.lost = true;
        HalError::new(ErrorKind::LinkLost, detail)
    }

    fn drain(&mut self) -> Result<(), HalError> {
        let budget = self.settings.max_read_bytes.clamp(1, RX_BUF_LEN);
        let mut total = 0;
        while total < budget {
            let want = budget - total;
            match self.link.read(&mut self.rx_buf[..want]) {
                Ok(0) => return Err(self.lose("IMU link closed (end of stream)")),
                Ok(n) => {
                    for i in 0..n {
                        let b = self.rx_buf[i];
                        self.on_byte(b);
                    }
                    total += n;
                }
                Err(e) if is_no_data(e.kind()) => break,
                Err(_) => return Err(self.lose("IMU serial read failed")),
            }
        }
        Ok(())
    }

    fn on_byte(&mut self, b: u8) {
        if self.outstanding_since_ns.is_none() {
            self.stats.discarded_bytes += 1;
            return;
        }
        let Some(reply) = self.assembler.push(b) else {
            return;
        };
        // A complete reply answers the request, good or bad.
        self.outstanding_since_ns = None;
        match reply {
            Ok(r) if is_plausible(&r) => {
                self.newest = Some(r);
                self.fresh = true;
                self.stats.replies += 1;
                self.consecutive_timeouts = 0;
            }
            _ => self.stats.bad_replies += 1,
        }
    }

    fn request(&mut self, now_ns: u64) -> Result<(), HalError> {
        match self.link.write(&[IMU_REQUEST]) {
            Ok(1..) => {
                self.stats.requests += 1;
                self.assembler.reset();
                self.outstanding_since_ns = Some(now_ns);
                let next = self.next_request_ns.saturating_add(self.period_ns);
                self.next_request_ns = if next > now_ns {
                    next
                } else {
                    now_ns.saturating_add(self.period_ns)
                };
                Ok(())
            }
            // No room right now: try again on the next poll.
            Ok(0) => Ok(()),
            Err(e) if is_no_data(e.kind()) => Ok(()),
            Err(_) => Err(self.lose("IMU serial write failed (broken pipe or hang-up)")),
        }
    }
}
