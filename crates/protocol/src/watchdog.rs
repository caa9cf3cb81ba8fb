//! The board-side arming and watchdog rules, as a pure state machine (no clock: the caller
//! passes `now_us`, a monotonic microsecond time).
//!
//! Rules (the firmware and the emulated board both use this type, so they cannot differ):
//! - Power-up state is **Disarmed**; motors are 0.
//! - `Arm` (from any state) -> **Armed**; motors stay 0 until the first `SetMotors`; the watchdog
//!   starts counting from the `Arm`. `Arm` is the only way out of **Tripped**.
//! - `SetMotors` is applied only while Armed, and each applied one feeds the watchdog. In other
//!   states it is ignored (the motors stay 0).
//! - While Armed, if more than the timeout (`Configure.watchdog_ms`, default 50 ms; 0 means the
//!   default) passes without a `SetMotors`, the next [`BoardWatchdog::check`] (or the late
//!   `SetMotors` itself, which is then not applied) trips the watchdog: **Tripped**, motors 0,
//!   status `WATCHDOG_TRIPPED | FAULT`, and [`BoardWatchdog::take_fault`] yields
//!   `FaultCode::Watchdog` exactly once, for the single `Fault` frame to send.
//! - `Disarm` (from any state) -> **Disarmed**, motors 0 (also clears a trip).
//! - `Configure` may come at any time and takes effect at once.

use crate::message::{FaultCode, Message, SetMotors, StatusFlags};

/// Watchdog timeout used until a `Configure` says otherwise (and for `watchdog_ms = 0`).
pub const DEFAULT_WATCHDOG_MS: u16 = 50;

/// The board's arming state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WatchdogState {
    /// Not armed: motors 0, `SetMotors` ignored.
    Disarmed,
    /// Armed: `SetMotors` applied, watchdog running.
    Armed,
    /// The watchdog tripped: motors 0 until the next `Arm`.
    Tripped,
}

/// Arming state, watchdog and the motor command in force, for the board side.
#[derive(Debug, Clone)]
pub struct BoardWatchdog {
    timeout_us: u64,
    state: WatchdogState,
    last_feed_us: u64,
    motors_mv: (i16, i16),
    last_seq: u16,
    fault_pending: bool,
    configured: bool,
}

impl Default for BoardWatchdog {
    fn default() -> Self {
        Self::new()
    }
}

impl BoardWatchdog {
    /// Disarmed, default timeout.
    #[must_use]
    pub const fn new() -> Self {
        Self::with_timeout_ms(DEFAULT_WATCHDOG_MS)
    }

    /// Disarmed, with the given timeout (0 means [`DEFAULT_WATCHDOG_MS`]).
    #[must_use]
    pub const fn with_timeout_ms(watchdog_ms: u16) -> Self {
        Self {
            timeout_us: timeout_us(watchdog_ms),
            state: WatchdogState::Disarmed,
            last_feed_us: 0,
            motors_mv: (0, 0),
            last_seq: 0,
            fault_pending: false,
            configured: false,
        }
    }

    /// Applies a `Configure` (0 means [`DEFAULT_WATCHDOG_MS`]).
    pub fn configure(&mut self, watchdog_ms: u16) {
        self.timeout_us = timeout_us(watchdog_ms);
        self.configured = true;
    }

    /// The timeout in force, in microseconds.
    #[must_use]
    pub const fn timeout_us(&self) -> u64 {
        self.timeout_us
    }

    /// Applies an `Arm`: Armed, motors 0, watchdog fed at `now_us`, any trip cleared.
    pub fn arm(&mut self, now_us: u64) {
        self.state = WatchdogState::Armed;
        self.last_feed_us = now_us;
        self.motors_mv = (0, 0);
        self.fault_pending = false;
    }

    /// Applies a `Disarm`: Disarmed, motors 0.
    pub fn disarm(&mut self) {
        self.state = WatchdogState::Disarmed;
        self.motors_mv = (0, 0);
    }

    /// A `SetMotors` arrived at `now_us`: feeds the watchdog if Armed (and not already
    /// expired). Returns whether the command is to be applied.
    pub fn on_set_motors(&mut self, now_us: u64) -> bool {
        if self.check(now_us) != WatchdogState::Armed {
            return false;
        }
        self.last_feed_us = now_us;
        true
    }

    /// [`Self::on_set_motors`] and, if applied, latches the command's voltages and `seq`.
    pub fn apply_set_motors(&mut self, now_us: u64, cmd: &SetMotors) -> bool {
        let applied = self.on_set_motors(now_us);
        if applied {
            self.motors_mv = (cmd.front_mv, cmd.back_mv);
            self.last_seq = cmd.seq;
        }
        applied
    }

    /// Applies any host -> board message (`Configure`, `Arm`, `Disarm`, `SetMotors`; others are
    /// ignored). Returns false only for a `SetMotors` that was not applied.
    pub fn on_message(&mut self, now_us: u64, msg: &Message) -> bool {
        match msg {
            Message::Configure { watchdog_ms } => self.configure(*watchdog_ms),
            Message::Arm => self.arm(now_us),
            Message::Disarm => self.disarm(),
            Message::SetMotors(cmd) => return self.apply_set_motors(now_us, cmd),
            _ => {}
        }
        true
    }

    /// Advances the watchdog to `now_us` (call it every board tick) and returns the state.
    /// Trips when Armed and `now_us - last feed > timeout`. A clock going backwards never trips.
    pub fn check(&mut self, now_us: u64) -> WatchdogState {
        if self.state == WatchdogState::Armed
            && now_us.saturating_sub(self.last_feed_us) > self.timeout_us
        {
            self.state = WatchdogState::Tripped;
            self.motors_mv = (0, 0);
            self.fault_pending = true;
        }
        self.state
    }

    /// The state as of the last call (without advancing the clock).
    #[must_use]
    pub const fn state(&self) -> WatchdogState {
        self.state
    }

    /// The motor voltages to drive, in mV: the last applied command while Armed, else `(0, 0)`.
    #[must_use]
    pub const fn motors_mv(&self) -> (i16, i16) {
        match self.state {
            WatchdogState::Armed => self.motors_mv,
            _ => (0, 0),
        }
    }

    /// `seq` of the last applied `SetMotors` (0 before the first), for `Sample.seq`.
    #[must_use]
    pub const fn last_seq(&self) -> u16 {
        self.last_seq
    }

    /// `Some(FaultCode::Watchdog)` once after each trip (send one `Fault` frame), then `None`.
    pub fn take_fault(&mut self) -> Option<FaultCode> {
        core::mem::take(&mut self.fault_pending).then_some(FaultCode::Watchdog)
    }

    /// The status bits this state implies (`ARMED`, `MOTORS_ENABLED`, `WATCHDOG_TRIPPED`,
    /// `FAULT`, `CONFIGURED`); the firmware ORs in its own (e.g. `ENCODER_ERROR`).
    #[must_use]
    pub fn status(&self) -> StatusFlags {
        let mut s = StatusFlags::empty();
        match self.state {
            WatchdogState::Armed => s |= StatusFlags::ARMED | StatusFlags::MOTORS_ENABLED,
            WatchdogState::Tripped => s |= StatusFlags::WATCHDOG_TRIPPED | StatusFlags::FAULT,
            WatchdogState::Disarmed => {}
        }
        s.set(StatusFlags::CONFIGURED, self.configured);
        s
    }
}

const fn timeout_us(watchdog_ms: u16) -> u64 {
    let ms = if watchdog_ms == 0 {
        DEFAULT_WATCHDOG_MS
    } else {
        watchdog_ms
    };
    ms as u64 * 1000
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u16, f: i16, b: i16) -> SetMotors {
        SetMotors {
            seq,
            front_mv: f,
            back_mv: b,
        }
    }

    #[test]
    fn set_motors_ignored_until_armed() {
        let mut w = BoardWatchdog::new();
        assert!(!w.apply_set_motors(1_000, &cmd(1, 1000, 1000)));
        assert_eq!(w.motors_mv(), (0, 0));
        assert_eq!(w.status(), StatusFlags::empty());
        w.arm(2_000);
        assert_eq!(w.motors_mv(), (0, 0));
        assert!(w.apply_set_motors(3_000, &cmd(2, 1500, -200)));
        assert_eq!(w.motors_mv(), (1500, -200));
        assert_eq!(w.last_seq(), 2);
        assert!(w.status().armed() && w.status().motors_enabled());
        w.disarm();
        assert_eq!(w.motors_mv(), (0, 0));
        assert_eq!(w.state(), WatchdogState::Disarmed);
    }

    #[test]
    fn watchdog_trips_after_timeout_and_latches_until_arm() {
        let mut w = BoardWatchdog::new();
        w.arm(0);
        assert!(w.apply_set_motors(10_000, &cmd(1, 2000, 2000)));
        assert_eq!(w.check(60_000), WatchdogState::Armed); // exactly 50 ms: not yet
        assert_eq!(w.take_fault(), None);
        assert_eq!(w.check(60_001), WatchdogState::Tripped);
        assert_eq!(w.motors_mv(), (0, 0));
        assert!(w.status().watchdog_tripped() && w.status().fault() && !w.status().armed());
        assert_eq!(w.take_fault(), Some(FaultCode::Watchdog));
        assert_eq!(w.take_fault(), None);
        // Further commands do nothing and do not re-send the fault.
        assert!(!w.apply_set_motors(60_002, &cmd(2, 2000, 2000)));
        assert_eq!(w.check(1_000_000), WatchdogState::Tripped);
        assert_eq!(w.take_fault(), None);
        assert_eq!(w.motors_mv(), (0, 0));
        // Only Arm recovers.
        w.arm(1_000_000);
        assert_eq!(w.state(), WatchdogState::Armed);
        assert!(w.apply_set_motors(1_010_000, &cmd(3, 100, 100)));
        assert_eq!(w.motors_mv(), (100, 100));
    }

    #[test]
    fn late_set_motors_trips_instead_of_rescuing() {
        let mut w = BoardWatchdog::new();
        w.arm(0);
        assert!(!w.on_set_motors(50_001));
        assert_eq!(w.state(), WatchdogState::Tripped);
        assert_eq!(w.take_fault(), Some(FaultCode::Watchdog));
    }

    #[test]
    fn configure_changes_timeout_zero_means_default() {
        let mut w = BoardWatchdog::new();
        assert!(w.on_message(0, &Message::Configure { watchdog_ms: 10 }));
        assert!(w.status().contains(StatusFlags::CONFIGURED));
        w.on_message(0, &Message::Arm);
        assert_eq!(w.check(10_001), WatchdogState::Tripped);
        w.configure(0);
        assert_eq!(w.timeout_us(), 50_000);
    }

    #[test]
    fn backwards_clock_never_trips() {
        let mut w = BoardWatchdog::new();
        w.arm(1_000_000);
        assert_eq!(w.check(0), WatchdogState::Armed);
    }
}
