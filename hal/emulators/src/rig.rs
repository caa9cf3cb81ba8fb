//! [`EmulatedRig`]: the whole rig `heli emulate-rig` plays, the I/O board and (optionally)
//! the IMU, driven by one simulated plant on the program's ticker.

use std::io;
use std::sync::atomic::{AtomicU32, Ordering};

use heli_hal_serial::Link;
use heli_protocol::WatchdogState;
use heli_runtime::clock::Clock;
use heli_runtime::ticker::Ticker;

use crate::{BoardFaults, BoardStats, EmulatedBoard, EmulatorStats, ImuEmulator};

/// When the emulated rig's faults begin and what they are.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EmulatedRigSettings {
    /// The line faults (dropped and corrupted sample frames), from `faults_after_s` on.
    pub line_faults: BoardFaults,
    /// Line faults begin this long after the host's first frame, s.
    pub faults_after_s: f64,
    /// The board hangs this long after the host's first frame (no reads, writes or plant
    /// steps), s.
    pub stall_after_s: Option<f64>,
    /// The board hangs up (closes the line) this long after the host's first frame, s.
    pub hangup_after_s: Option<f64>,
}

/// Something the emulated rig did, for a log line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EmulatorEvent {
    /// The host's first frame came.
    HostConnected {
        /// s since the start.
        at_s: f64,
    },
    /// The line faults began.
    LineFaultsOn {
        /// s since the start.
        at_s: f64,
        /// The faults.
        faults: BoardFaults,
    },
    /// The host armed the board.
    Armed {
        /// s since the start.
        at_s: f64,
    },
    /// The host disarmed the board.
    Disarmed {
        /// s since the start.
        at_s: f64,
        /// The watchdog's state before.
        before: WatchdogState,
    },
    /// The board's watchdog cut the motors.
    WatchdogTripped {
        /// s since the start.
        at_s: f64,
        /// Since the last motor command, ms (NaN if none came).
        since_last_command_ms: f64,
    },
    /// The board hung (`stall_after_s`).
    Stalled {
        /// s since the start.
        at_s: f64,
    },
}

/// Why [`EmulatedRig::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmulatorEnd {
    /// `stop` was set (a signal).
    Stopped,
    /// The duration was up.
    Duration,
    /// The board hung up, as `hangup_after_s` said.
    HangUp,
}

impl EmulatorEnd {
    /// A lower-case description.
    pub fn name(self) -> &'static str {
        match self {
            EmulatorEnd::Stopped => "signal",
            EmulatorEnd::Duration => "duration",
            EmulatorEnd::HangUp => "hang-up (emulator.hangup_after_s)",
        }
    }
}

/// Which line failed.
#[derive(Debug)]
pub enum EmulatorError {
    /// The board's line.
    Board(io::Error),
    /// The IMU's line.
    Imu(io::Error),
}

impl std::fmt::Display for EmulatorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EmulatorError::Board(e) => write!(f, "the I/O board's line failed: {e}"),
            EmulatorError::Imu(e) => write!(f, "the IMU line failed: {e}"),
        }
    }
}

impl std::error::Error for EmulatorError {}

/// The I/O board and the IMU, emulated from one simulated plant.
#[derive(Debug)]
pub struct EmulatedRig {
    board: EmulatedBoard,
    imu: Option<ImuEmulator>,
    settings: EmulatedRigSettings,
}

impl EmulatedRig {
    /// The board (its sample period set), and the IMU if there is one; the line faults
    /// wait for `settings.faults_after_s`.
    pub fn new(
        mut board: EmulatedBoard,
        imu: Option<ImuEmulator>,
        settings: EmulatedRigSettings,
    ) -> Self {
        board.set_faults(BoardFaults::default());
        Self {
            board,
            imu,
            settings,
        }
    }

    /// The board.
    pub fn board(&self) -> &EmulatedBoard {
        &self.board
    }

    /// The board's counters.
    pub fn board_stats(&self) -> BoardStats {
        self.board.stats()
    }

    /// The IMU's counters, if there is one.
    pub fn imu_stats(&self) -> Option<EmulatorStats> {
        self.imu.as_ref().map(ImuEmulator::stats)
    }

    /// Serves the host on `line` (and the IMU on `imu_line`) at every tick of `ticker` until
    /// `stop` counts a request, `duration_s` has passed or the board hangs up, telling `on_event` what
    /// happens.
    ///
    /// # Errors
    /// A line failed (the host closed it, or an I/O error).
    pub fn run<L, I, C>(
        &mut self,
        line: &mut L,
        mut imu_line: Option<&mut I>,
        ticker: &mut Ticker<C>,
        duration_s: Option<f64>,
        stop: &AtomicU32,
        on_event: &mut dyn FnMut(EmulatorEvent),
    ) -> Result<EmulatorEnd, EmulatorError>
    where
        L: Link + ?Sized,
        I: Link + ?Sized,
        C: Clock,
    {
        let s = self.settings;
        let mut host_since_us: Option<u64> = None;
        let mut faults_on = false;
        let mut stalled = false;
        let mut state = self.board.watchdog().state();
        let mut tripped_seen = None;
        loop {
            let wake = ticker.wait();
            if stop.load(Ordering::Relaxed) > 0 {
                return Ok(EmulatorEnd::Stopped);
            }
            let now_us = (wake.wake_ns - ticker.start_ns()) / 1000;
            let at_s = now_us as f64 * 1e-6;
            if duration_s.is_some_and(|d| at_s >= d) {
                return Ok(EmulatorEnd::Duration);
            }
            let since_host_s = host_since_us.map(|t| (now_us - t) as f64 * 1e-6);
            if !faults_on && since_host_s.is_some_and(|h| h >= s.faults_after_s) {
                self.board.set_faults(s.line_faults);
                faults_on = true;
                if s.line_faults != BoardFaults::default() {
                    on_event(EmulatorEvent::LineFaultsOn {
                        at_s,
                        faults: s.line_faults,
                    });
                }
            }
            let after = |limit: Option<f64>| since_host_s.zip(limit).is_some_and(|(h, l)| h >= l);
            if after(s.hangup_after_s) {
                return Ok(EmulatorEnd::HangUp);
            }
            if after(s.stall_after_s) {
                if !stalled {
                    on_event(EmulatorEvent::Stalled { at_s });
                    stalled = true;
                }
                continue;
            }
            self.board
                .serve(line, now_us)
                .map_err(EmulatorError::Board)?;
            if host_since_us.is_none() && self.board.stats().frames_received > 0 {
                host_since_us = Some(now_us);
                on_event(EmulatorEvent::HostConnected { at_s });
            }
            let now_state = self.board.watchdog().state();
            if now_state != state {
                match now_state {
                    WatchdogState::Armed => on_event(EmulatorEvent::Armed { at_s }),
                    WatchdogState::Disarmed => on_event(EmulatorEvent::Disarmed {
                        at_s,
                        before: state,
                    }),
                    WatchdogState::Tripped => {}
                }
                state = now_state;
            }
            if let Some(tripped) = self.board.tripped_at_us()
                && tripped_seen != Some(tripped)
            {
                tripped_seen = Some(tripped);
                on_event(EmulatorEvent::WatchdogTripped {
                    at_s: tripped as f64 * 1e-6,
                    since_last_command_ms: self
                        .board
                        .last_feed_us()
                        .map_or(f64::NAN, |f| (tripped - f) as f64 / 1000.0),
                });
            }
            if let (Some(emulator), Some(imu_line)) = (self.imu.as_mut(), imu_line.as_deref_mut()) {
                let plant = self.board.sim().state();
                emulator
                    .serve(imu_line, now_us, &plant)
                    .map_err(EmulatorError::Imu)?;
            }
        }
    }
}
