//! The safety supervisor: what state the rig is in, what drives the motors, and which
//! failsafe wins when something goes wrong.
//!
//! States: `Disarmed` (motors 0) -> `Armed` -> `Flying` -> `Landing` -> `Disarmed`, and
//! `Fault` (latched, motors 0, until the daemon is restarted). Failsafe actions are ordered by
//! severity and the most severe active one wins: `Hold` (references to zero), `Land` (descend
//! with the elevation-angle loop at a controlled rate, then ramp the motors down; where the
//! estimates cannot be trusted, ramp `V_s` down open loop instead), `Cut` (0 V now, latched).
//!
//! Pure and deterministic like the rest of the engine: the caller passes the time, the
//! measurements and the events (signals, overrun streaks, the joystick's age). Nothing here
//! allocates after construction.

use heli_control::{ElevationRef, Measurement, References};
use heli_hal::ErrorKind;
use heli_model::{State, idx};

use crate::Drive;

/// Supervisor state; the code is what telemetry records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SupervisorState {
    /// Motors at 0 V, waiting to arm.
    #[default]
    Disarmed = 0,
    /// Armed: checks passed, motors still at 0 V for the arming delay.
    Armed = 1,
    /// The controller flies.
    Flying = 2,
    /// Coming down to the table, then ramping the motors to 0.
    Landing = 3,
    /// Latched fault: motors at 0 V until restart.
    Fault = 4,
}

impl SupervisorState {
    /// The name used in logs and status lines.
    pub fn name(self) -> &'static str {
        match self {
            SupervisorState::Disarmed => "disarmed",
            SupervisorState::Armed => "armed",
            SupervisorState::Flying => "flying",
            SupervisorState::Landing => "landing",
            SupervisorState::Fault => "fault",
        }
    }
    /// The code telemetry records.
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// A failsafe action; the order is the severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Failsafe {
    /// Nothing to do.
    None,
    /// References to zero.
    Hold,
    /// Land.
    Land,
    /// Motors at 0 V now; latched.
    Cut,
}

/// Why the supervisor acted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// The checks passed and the rig armed.
    Armed,
    /// The arming delay passed: flying.
    TakeOff,
    /// The rig reported an error (`Cut`).
    HalError,
    /// The rig's own watchdog stopped the motors (`Cut`).
    WatchdogTripped,
    /// The rig reports a fault of its own (`Cut`).
    DeviceFault,
    /// The rig's encoder interface reports an error (`Cut`).
    EncoderFault,
    /// The link to the rig was lost (`Cut`).
    LinkLost,
    /// The rig's sample was stale (`Cut`).
    StaleSample,
    /// An encoder moved farther in one tick than the rig can (`Cut`).
    EncoderJump,
    /// Pitch and travel disagree: travel accelerates as no measured pitch explains (a frozen
    /// pitch encoder) (`Cut`).
    EncoderImplausible,
    /// The controller produced a non-finite value (`Cut`).
    NonFinite,
    /// The flight envelope (pitch, elevation) was left (`Land`).
    Envelope,
    /// Too many missed deadlines in a row (`Land`).
    OverrunStreak,
    /// The loop woke so late that it skipped more than `stall_land_s` (`Land`), or more than
    /// `stall_cut_s` (`Cut`): the rig flew without control meanwhile.
    Stall,
    /// The log could not be written (`Land`, unless the settings say fly on).
    LogFailed,
    /// The joystick went quiet (`Hold`, then `Land`).
    JoystickLost,
    /// A stop was asked for (a signal) (`Land`).
    StopRequested,
    /// A second stop request: cut now (`Cut`).
    ForcedStop,
    /// The run's time is up: land so that it ends on time (`Land`).
    TimeUp,
    /// Too many bad frames on the rig's line (`Land`).
    LinkErrors,
    /// The joystick's land button (`Land`).
    LandButton,
    /// The joystick's emergency button (`Cut`).
    CutButton,
    /// The landing finished: motors at 0.
    Landed,
}

impl Trigger {
    /// The name used in logs.
    pub fn name(self) -> &'static str {
        match self {
            Trigger::Armed => "armed",
            Trigger::TakeOff => "take-off",
            Trigger::HalError => "rig error",
            Trigger::WatchdogTripped => "rig watchdog tripped",
            Trigger::DeviceFault => "rig fault",
            Trigger::EncoderFault => "encoder fault",
            Trigger::LinkLost => "link lost",
            Trigger::StaleSample => "stale sample",
            Trigger::EncoderJump => "encoder jump",
            Trigger::EncoderImplausible => "encoders implausible (pitch vs travel)",
            Trigger::NonFinite => "non-finite control output",
            Trigger::Envelope => "flight envelope",
            Trigger::OverrunStreak => "overrun streak",
            Trigger::Stall => "loop stalled",
            Trigger::LogFailed => "log write failed",
            Trigger::JoystickLost => "joystick lost",
            Trigger::StopRequested => "stop requested",
            Trigger::ForcedStop => "second stop request",
            Trigger::TimeUp => "duration reached",
            Trigger::LinkErrors => "link error rate",
            Trigger::LandButton => "land button",
            Trigger::CutButton => "emergency button",
            Trigger::Landed => "landed",
        }
    }

    /// The trigger of a rig error of this kind (`Cut`).
    pub fn of_rig_error(kind: ErrorKind) -> Self {
        match kind {
            ErrorKind::LinkLost => Trigger::LinkLost,
            ErrorKind::Stale => Trigger::StaleSample,
            ErrorKind::WatchdogTripped => Trigger::WatchdogTripped,
            ErrorKind::DeviceFault => Trigger::DeviceFault,
            ErrorKind::EncoderFault => Trigger::EncoderFault,
            _ => Trigger::HalError,
        }
    }

    /// Whether this trigger is an error the rig reported (the log names what the rig said).
    pub fn is_rig_error(self) -> bool {
        matches!(
            self,
            Trigger::HalError
                | Trigger::LinkLost
                | Trigger::StaleSample
                | Trigger::WatchdogTripped
                | Trigger::DeviceFault
                | Trigger::EncoderFault
        )
    }

    /// Whether this trigger is a fault of the rig (as opposed to an operator's or the
    /// schedule's decision).
    pub fn is_fault(self) -> bool {
        !matches!(
            self,
            Trigger::Armed
                | Trigger::TakeOff
                | Trigger::StopRequested
                | Trigger::ForcedStop
                | Trigger::TimeUp
                | Trigger::LandButton
                | Trigger::CutButton
                | Trigger::Landed
                | Trigger::LogFailed
        )
    }

    /// Whether the run ends as soon as the supervisor is done with it (all but the
    /// schedule's own landing, after which a bounded run idles out its time).
    pub fn ends_the_run(self) -> bool {
        self != Trigger::TimeUp
    }
}

/// Thresholds and timings, from the config's `[supervisor]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorSettings {
    /// Loop period, s.
    pub dt_s: f64,
    /// Arm by itself once the checks pass (the simulated rig, scripted runs).
    pub auto_arm: bool,
    /// How long the encoders must be still and plausible before arming, s.
    pub arm_window_s: f64,
    /// Largest angle change over the arming window that still counts as at rest, rad.
    pub at_rest_motion_rad: f64,
    /// From armed to flying, s.
    pub arm_delay_s: f64,
    /// Fastest physically possible rate per axis `[travel, pitch, elevation]`, rad/s: a larger
    /// change in one tick is an encoder jump.
    pub max_rate_rad_per_s: [f64; 3],
    /// One encoder count `[travel, pitch, elevation]`, rad: the jump check allows two counts
    /// of quantisation on top of the fastest motion.
    pub count_rad: [f64; 3],
    /// Pitch envelope, rad.
    pub envelope_pitch_rad: f64,
    /// Highest allowed elevation, rad.
    pub envelope_elevation_max_rad: f64,
    /// Window of the pitch-travel consistency check, s.
    pub consistency_window_s: f64,
    /// Largest disagreement of travel rate with the measured pitch over the window, rad/s.
    pub consistency_threshold_rad_per_s: f64,
    /// `L4 / J_lambda` of the plant: travel acceleration per volt of `V_s` and unit
    /// `cos(e) sin(p)`, rad/s^2 per V.
    pub travel_accel_per_v: f64,
    /// Joystick silence before `Hold`, s.
    pub joystick_hold_after_s: f64,
    /// Joystick silence before `Land`, s.
    pub joystick_land_after_s: f64,
    /// Missed periods in a row (consecutive late wake-ups, counted in the periods they
    /// skipped) that make a fault (`Land`).
    pub overrun_streak_limit: u32,
    /// A wake-up that skipped more than this while the motors may run lands, s.
    pub stall_land_s: f64,
    /// A wake-up that skipped more than this while the motors may run cuts, s.
    pub stall_cut_s: f64,
    /// Land when the log cannot be written (else fly on without it).
    pub land_on_log_failure: bool,
    /// The table's elevation (where landing ends), rad.
    pub table_elevation_rad: f64,
    /// Descent rate while landing, rad/s.
    pub landing_rate_rad_per_s: f64,
    /// Touchdown: within this of the table and slower than `touchdown_rate`, rad.
    pub touchdown_margin_rad: f64,
    /// Touchdown rate bound, rad/s.
    pub touchdown_rate_rad_per_s: f64,
    /// Flying, an arm back on the table ([`TABLE_CONTACT_RAD`]) after it flew, with a motor at
    /// its upper bound for this long (added up), has lost its lift: land (the envelope), s.
    pub lift_lost_after_s: f64,
    /// Motor ramp to 0 after touchdown, s.
    pub motor_ramp_s: f64,
    /// Open-loop `V_s` ramp to 0 when the estimates cannot be trusted, s.
    pub blind_ramp_s: f64,
    /// Hover voltage, V (the open-loop ramp starts there at most).
    pub v_s_star_v: f64,
    /// Bad-frame fraction of the rig's line above which the rig lands, 0..1.
    pub max_link_error_rate: f64,
    /// Before the first arming, a rig error (a lost link, a stale sample) is waited out this
    /// long, s (the backend may be reconnecting; the motors are at 0 V); longer, it cuts.
    pub rig_wait_s: f64,
}

/// The flight envelope: the pitch and elevation the rig may fly in. The supervisor lands
/// outside it; bring-up cuts the motors outside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest `|pitch|`, rad.
    pub pitch_rad: f64,
    /// Highest elevation, rad.
    pub elevation_max_rad: f64,
}

impl Envelope {
    /// Whether the measured angles are inside (a NaN is not).
    pub fn contains(&self, m: &Measurement) -> bool {
        m.p_rad.abs() <= self.pitch_rad && m.e_rad <= self.elevation_max_rad
    }
}

impl SupervisorSettings {
    /// The flight envelope of these settings.
    pub fn envelope(&self) -> Envelope {
        Envelope {
            pitch_rad: self.envelope_pitch_rad,
            elevation_max_rad: self.envelope_elevation_max_rad,
        }
    }

    /// Whether an arm at elevation `e_rad` is off the table (farther from it than
    /// [`TABLE_CONTACT_RAD`]).
    pub fn off_the_table(&self, e_rad: f64) -> bool {
        e_rad - self.table_elevation_rad > TABLE_CONTACT_RAD
    }

    /// Time a landing from elevation `e_rad` needs, s: the descent, settling, the ramp.
    pub fn landing_time_s(&self, e_rad: f64) -> f64 {
        let descent = (e_rad - self.table_elevation_rad).max(0.0) / self.landing_rate_rad_per_s;
        // The elevation-angle loop trails its target by about a second; touchdown then waits
        // for the arm to settle. Generous: a bounded run idles out what is left.
        descent + 2.5 + self.motor_ramp_s
    }
}

/// What the supervisor is told each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorInputs {
    /// Loop time, s.
    pub time_s: f64,
    /// Time since the previous tick, s: one period, more when the loop woke late and skipped
    /// periods (the rig moved for all of it).
    pub elapsed_s: f64,
    /// This tick's measured angles (NaN when the read failed).
    pub measured: Measurement,
    /// The state estimate.
    pub estimate: State,
    /// The rig's error this tick, if any.
    pub hal_error: Option<ErrorKind>,
    /// Whether the last control output was non-finite.
    pub non_finite: bool,
    /// `V_s` actually applied last tick, V.
    pub applied_v_s: f64,
    /// A motor was at its upper bound last tick (`[control] motor_max_v`).
    pub motor_at_max: bool,
    /// Missed periods in a row (the periods consecutive late wake-ups skipped).
    pub overrun_streak: u32,
    /// The log could not be written.
    pub log_failed: bool,
    /// Stop requests so far (signals).
    pub stop_requests: u32,
    /// How long since the joystick's last sample, s (`None`: no joystick in use).
    pub joystick_silence_s: Option<f64>,
    /// The joystick's logical buttons held now ([`heli_hal::buttons`]), 0 without a joystick.
    pub buttons: u32,
    /// The rig's bad-frame fraction ([`heli_hal::LinkStats::error_rate`]), 0 without a line.
    pub link_error_rate: f64,
    /// Time left in a bounded run, s (`None`: runs until stopped).
    pub remaining_s: Option<f64>,
}

/// A state change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// Before.
    pub from: SupervisorState,
    /// After.
    pub to: SupervisorState,
    /// Why.
    pub trigger: Trigger,
}

/// The supervisor's decision for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The state after this tick's checks.
    pub state: SupervisorState,
    /// What drives the motors.
    pub drive: Drive,
    /// References to use instead of the scenario's or the joystick's (`Hold`, landing).
    pub references: Option<References>,
    /// The state change this tick, if any.
    pub transition: Option<Transition>,
}

/// Fixed-capacity ring of recent values (allocated once).
#[derive(Debug, Clone)]
struct Window {
    values: Box<[f64]>,
    next: usize,
    filled: bool,
}

impl Window {
    fn new(len: usize) -> Self {
        Self {
            values: vec![0.0; len.max(1)].into_boxed_slice(),
            next: 0,
            filled: false,
        }
    }
    /// Pushes a value and returns the one it replaces (the value `len` ticks ago), if full.
    fn push(&mut self, v: f64) -> Option<f64> {
        let old = self.filled.then(|| self.values[self.next]);
        self.values[self.next] = v;
        self.next += 1;
        if self.next == self.values.len() {
            self.next = 0;
            self.filled = true;
        }
        old
    }
    fn clear(&mut self) {
        self.next = 0;
        self.filled = false;
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum LandingPhase {
    /// Descending with the elevation-angle loop toward the table.
    Descend { target_rad: f64 },
    /// On the table: ramping the motors down from `since_s`.
    Ramp { since_s: f64 },
    /// Estimates untrusted: `V_s` ramps down open loop from `v_s` at `since_s`.
    Blind { since_s: f64, v_s: f64 },
}

/// `sin p` and `cos e` of the measured pitch and elevation, kept with the angles they are
/// of: encoder angles come in counts (about 1.5 mrad), so from one tick to the next they
/// often read the same, and then the values are reused. The same numbers as evaluating
/// [`heli_model::sin_cos`] every tick.
#[derive(Debug, Clone, Copy)]
struct MeasuredTrig {
    p_bits: u64,
    sin_p: f64,
    e_bits: u64,
    cos_e: f64,
}

impl MeasuredTrig {
    fn new() -> Self {
        let (sin_0, cos_0) = heli_model::sin_cos(0.0);
        Self {
            p_bits: 0.0f64.to_bits(),
            sin_p: sin_0,
            e_bits: 0.0f64.to_bits(),
            cos_e: cos_0,
        }
    }

    /// `(sin p, cos e)`.
    #[inline]
    fn of(&mut self, p_rad: f64, e_rad: f64) -> (f64, f64) {
        if p_rad.to_bits() != self.p_bits {
            self.p_bits = p_rad.to_bits();
            self.sin_p = heli_model::sin_cos(p_rad).0;
        }
        if e_rad.to_bits() != self.e_bits {
            self.e_bits = e_rad.to_bits();
            self.cos_e = heli_model::sin_cos(e_rad).1;
        }
        (self.sin_p, self.cos_e)
    }
}

/// The supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    settings: SupervisorSettings,
    state: SupervisorState,
    /// Why the flight ended or is ending (the most severe cause).
    cause: Option<Trigger>,
    since_s: f64,
    rest_start: Option<(f64, Measurement)>,
    landing: LandingPhase,
    last_measured: Option<Measurement>,
    /// `lambda_dot_hat - integral of modelled travel acceleration`, over the window.
    consistency: Window,
    modelled_travel_rate: f64,
    /// The check's `sin p` and `cos e` of the measured angles, kept with the angles.
    measured_trig: MeasuredTrig,
    /// The consistency residual of the previous tick, and whether that tick was late.
    last_residual: Option<f64>,
    late_before: bool,
    /// The landing in progress keeps the pitch-travel check (its trigger was not a
    /// failsafe's).
    landing_checked: bool,
    stop_requests_seen: u32,
    /// Since when a rig error has been waited out while disarmed.
    rig_error_since_s: Option<f64>,
    /// Flying, the arm has been off the table ([`TABLE_CONTACT_RAD`]) since take-off.
    airborne: bool,
    /// Time on the table with a motor at its upper bound since the arm last flew, s.
    lift_short_s: f64,
    /// The encoder-jump check's fastest rates in the measurement's order `[p, e, lambda]`,
    /// rad/s (from the settings' `[travel, pitch, elevation]`).
    jump_rate_rad_per_s: [f64; 3],
    /// The check's allowance for quantisation, two counts per `[p, e, lambda]`, rad.
    jump_slack_rad: [f64; 3],
    /// The largest change in one period, `rate dt + slack` per `[p, e, lambda]`, rad (the
    /// common case, computed once).
    jump_one_period_rad: [f64; 3],
    /// A tick later than this after the previous one skipped periods (three or more: a
    /// stall, not jitter), s: 3.5 periods.
    late_after_s: f64,
}

/// An arm this close to the table's elevation (the encoders' zero at rest), rad, rests on it:
/// 6.5 counts of a 4096-count elevation encoder. A rig hovering low is above it.
pub const TABLE_CONTACT_RAD: f64 = 0.01;

/// Makes `f` with trigger `t` the worst failsafe unless one at least as severe came first.
/// Out of line and cold: a tick raises none (inlined, every check became a conditional
/// move of the worst's two halves, both sides evaluated; out of line, a check is a compare
/// and a branch).
#[cold]
#[inline(never)]
fn worsen(worst: &mut (Failsafe, Option<Trigger>), f: Failsafe, t: Trigger) {
    if f > worst.0 {
        *worst = (f, Some(t));
    }
}

/// The part of the consistency threshold a late tick's jump of the residual is taken for
/// the estimate's noise (not carried into the model).
const CARRY_NOISE_FRACTION: f64 = 0.25;

impl Supervisor {
    /// A supervisor in flight from the first tick: the rig starts in the air (a simulated
    /// rig at the equilibrium), so there is nothing to arm.
    pub fn in_flight(settings: SupervisorSettings) -> Self {
        Self {
            state: SupervisorState::Flying,
            ..Self::new(settings)
        }
    }

    /// A disarmed supervisor.
    pub fn new(settings: SupervisorSettings) -> Self {
        let window_ticks = (settings.consistency_window_s / settings.dt_s)
            .round()
            .max(1.0) as usize;
        let jump_rate_rad_per_s = [
            settings.max_rate_rad_per_s[1],
            settings.max_rate_rad_per_s[2],
            settings.max_rate_rad_per_s[0],
        ];
        let jump_slack_rad = [
            2.0 * settings.count_rad[1],
            2.0 * settings.count_rad[2],
            2.0 * settings.count_rad[0],
        ];
        Self {
            settings,
            state: SupervisorState::Disarmed,
            cause: None,
            since_s: 0.0,
            rest_start: None,
            landing: LandingPhase::Descend { target_rad: 0.0 },
            last_measured: None,
            consistency: Window::new(window_ticks),
            modelled_travel_rate: 0.0,
            measured_trig: MeasuredTrig::new(),
            last_residual: None,
            late_before: false,
            landing_checked: false,
            stop_requests_seen: 0,
            rig_error_since_s: None,
            airborne: false,
            lift_short_s: 0.0,
            jump_rate_rad_per_s,
            jump_slack_rad,
            jump_one_period_rad: std::array::from_fn(|k| {
                jump_rate_rad_per_s[k] * settings.dt_s + jump_slack_rad[k]
            }),
            late_after_s: 3.5 * settings.dt_s,
        }
    }

    /// The current state.
    pub fn state(&self) -> SupervisorState {
        self.state
    }

    /// The most severe reason the flight ended or is ending, if any.
    pub fn cause(&self) -> Option<Trigger> {
        self.cause
    }

    /// The settings.
    pub fn settings(&self) -> &SupervisorSettings {
        &self.settings
    }

    /// Whether the run is over: landed after a stop, the time up or a fault, or latched in
    /// `Fault`.
    pub fn finished(&self) -> bool {
        self.state == SupervisorState::Fault
            || (self.state == SupervisorState::Disarmed && self.cause.is_some())
    }

    fn go(&mut self, to: SupervisorState, trigger: Trigger, time_s: f64) -> Transition {
        let t = Transition {
            from: self.state,
            to,
            trigger,
        };
        self.state = to;
        self.since_s = time_s;
        t
    }

    fn note_cause(&mut self, trigger: Trigger) {
        // Keep the first fault; a fault outranks an operator's or the schedule's reason.
        match self.cause {
            Some(c) if c.is_fault() => {}
            Some(_) if !trigger.is_fault() => {}
            _ => self.cause = Some(trigger),
        }
    }

    /// The active failsafe and its trigger, most severe first.
    /// `elapsed`: `i.elapsed_s` at least one period.
    fn failsafe(&mut self, i: &SupervisorInputs, elapsed: f64) -> (Failsafe, Option<Trigger>) {
        let s = &self.settings;
        let mut worst = (Failsafe::None, None);
        let mut raise = |f: Failsafe, t: Trigger| worsen(&mut worst, f, t);
        if let Some(kind) = i.hal_error {
            raise(Failsafe::Cut, Trigger::of_rig_error(kind));
        }
        if i.non_finite {
            raise(Failsafe::Cut, Trigger::NonFinite);
        }
        if i.stop_requests >= 2 {
            raise(Failsafe::Cut, Trigger::ForcedStop);
        } else if i.stop_requests == 1 {
            raise(Failsafe::Land, Trigger::StopRequested);
        }
        if i.hal_error.is_none() {
            let m = i.measured.as_array();
            if let Some(last) = self.last_measured {
                let before = last.as_array();
                let (rates, slack) = (&self.jump_rate_rad_per_s, &self.jump_slack_rad);
                let one_period = elapsed == s.dt_s;
                let jumped = (0..3).any(|k| {
                    let limit = if one_period {
                        self.jump_one_period_rad[k]
                    } else {
                        rates[k] * elapsed + slack[k]
                    };
                    (m[k] - before[k]).abs() > limit || !m[k].is_finite()
                });
                if jumped {
                    raise(Failsafe::Cut, Trigger::EncoderJump);
                }
            }
            if !s.envelope().contains(&i.measured) {
                raise(Failsafe::Land, Trigger::Envelope);
            }
            // The table is the envelope's floor: an arm that flew and came back down onto the
            // table, where a motor is at its upper bound, has lost its lift (a motor lost
            // thrust, or the rig cannot hold what it is asked). Land it once its ticks at the
            // bound there add up to `lift_lost_after_s` (added up, not in a row: on the table
            // the command dithers about the bound). A descent the references ask for does not
            // end so: its motors are not at their bound.
            if self.state == SupervisorState::Flying {
                if s.off_the_table(i.measured.e_rad) {
                    self.airborne = true;
                    self.lift_short_s = 0.0;
                } else if self.airborne && i.motor_at_max {
                    self.lift_short_s += elapsed;
                    if self.lift_short_s >= s.lift_lost_after_s {
                        raise(Failsafe::Land, Trigger::Envelope);
                    }
                }
            }
        }
        if i.link_error_rate > s.max_link_error_rate {
            raise(Failsafe::Land, Trigger::LinkErrors);
        }
        if i.buttons & heli_hal::buttons::CUT != 0 {
            raise(Failsafe::Cut, Trigger::CutButton);
        } else if i.buttons & heli_hal::buttons::LAND != 0 {
            raise(Failsafe::Land, Trigger::LandButton);
        }
        if i.overrun_streak >= s.overrun_streak_limit {
            raise(Failsafe::Land, Trigger::OverrunStreak);
        }
        // Time the loop did not run: the rig flew on the last command meanwhile. It matters
        // only while the motors may run (a slow start before arming does not).
        let stalled_s = i.elapsed_s - s.dt_s;
        if self.state != SupervisorState::Disarmed {
            if stalled_s > s.stall_cut_s {
                raise(Failsafe::Cut, Trigger::Stall);
            } else if stalled_s > s.stall_land_s {
                raise(Failsafe::Land, Trigger::Stall);
            }
        }
        if i.log_failed && s.land_on_log_failure {
            raise(Failsafe::Land, Trigger::LogFailed);
        }
        if let Some(silence) = i.joystick_silence_s {
            if silence > s.joystick_land_after_s {
                raise(Failsafe::Land, Trigger::JoystickLost);
            } else if silence > s.joystick_hold_after_s {
                raise(Failsafe::Hold, Trigger::JoystickLost);
            }
        }
        if let Some(left) = i.remaining_s
            && left <= s.landing_time_s(i.estimate[idx::E])
        {
            raise(Failsafe::Land, Trigger::TimeUp);
        }
        worst
    }

    /// Pitch-travel consistency while flying: travel's acceleration must be what the measured
    /// pitch and elevation and the applied `V_s` give (`lambda_ddot = L4/J_lambda V_s cos e
    /// sin p`). A frozen pitch encoder breaks it within the window.
    /// `elapsed`: `i.elapsed_s` at least one period.
    fn consistent(&mut self, i: &SupervisorInputs, elapsed: f64) -> bool {
        let s = &self.settings;
        // The polynomial sin/cos on the rig's angles (libm's beyond), as the plant and the
        // estimator evaluate them.
        let (sin_p, cos_e) = self.measured_trig.of(i.measured.p_rad, i.measured.e_rad);
        let a = s.travel_accel_per_v * i.applied_v_s * cos_e * sin_p;
        if !a.is_finite() {
            return true;
        }
        self.modelled_travel_rate += a * elapsed;
        let mut residual = i.estimate[idx::LAMBDA_DOT] - self.modelled_travel_rate;
        // A tick that skipped periods (three or more: a stall, not jitter) and the one after
        // it, which may read what the stall held back, step the estimator through periods it
        // did not see: a jump of the estimate then is the stall's, not evidence against the
        // encoders. It is carried into the model, so the residual goes on from where it was;
        // the other ticks alone can break the check. Only the part of the jump beyond the
        // estimate's tick-to-tick noise is carried: carrying the noise too would add it up
        // into the model, one random step per late tick, and a busy machine's many late
        // ticks would walk the residual past the threshold with nothing wrong.
        let late = i.elapsed_s > self.late_after_s;
        if (late || self.late_before)
            && let Some(before) = self.last_residual
        {
            let jump = residual - before;
            let noise_band = CARRY_NOISE_FRACTION * s.consistency_threshold_rad_per_s;
            let carried = jump.signum() * (jump.abs() - noise_band).max(0.0);
            self.modelled_travel_rate += carried;
            residual -= carried;
        }
        self.late_before = late;
        self.last_residual = Some(residual);
        match self.consistency.push(residual) {
            Some(old) => (residual - old).abs() <= s.consistency_threshold_rad_per_s,
            None => true,
        }
    }

    /// The pitch-travel check from scratch: its model starts at the estimated travel rate.
    fn restart_consistency(&mut self, i: &SupervisorInputs) {
        self.consistency.clear();
        self.modelled_travel_rate = i.estimate[idx::LAMBDA_DOT];
        self.last_residual = None;
    }

    /// One tick: checks, state machine, what drives the motors.
    pub fn step(&mut self, i: &SupervisorInputs) -> Decision {
        // The time the rig moved for, at least one period (the checks' and the model's).
        let elapsed = i.elapsed_s.max(self.settings.dt_s);
        let (failsafe, trigger) = self.failsafe(i, elapsed);
        let mut transition = None;
        let flying = matches!(
            self.state,
            SupervisorState::Flying | SupervisorState::Landing
        );
        let mut failsafe = failsafe;
        let mut trigger = trigger;
        // The check runs while flying and while a sound rig's landing descends (a frozen
        // pitch encoder does not stop mattering when the run's time is up: CI once landed one
        // uncut, the pitch running into its stop). Its model is free travel: the table's
        // contact, not the pitch, decides travel on the table, so it does not run with the
        // arm on the table (`TABLE_CONTACT_RAD`) while flying (a rig short of lift may sink
        // onto it), nor below the touchdown margin while landing. It starts again from the
        // estimate when the arm lifts off.
        let above_table = self.settings.off_the_table(i.measured.e_rad);
        let airborne_landing = self.state == SupervisorState::Landing
            && self.landing_checked
            && matches!(self.landing, LandingPhase::Descend { .. })
            && i.measured.e_rad - self.settings.table_elevation_rad
                > self.settings.touchdown_margin_rad;
        if flying
            && above_table
            && (self.state == SupervisorState::Flying || airborne_landing)
            && failsafe < Failsafe::Cut
            && !self.consistent(i, elapsed)
        {
            failsafe = Failsafe::Cut;
            trigger = Some(Trigger::EncoderImplausible);
        } else if self.state == SupervisorState::Flying && !above_table {
            self.restart_consistency(i);
        }
        // Disarmed and never flown, the motors are at 0 V: a rig error is waited out (the
        // backend may be reconnecting) for `rig_wait_s`, and a rig that comes back has to be
        // still again before it arms.
        let rig_trigger = trigger.is_some_and(Trigger::is_rig_error);
        if self.state == SupervisorState::Disarmed
            && self.cause.is_none()
            && failsafe == Failsafe::Cut
            && rig_trigger
        {
            let since = *self.rig_error_since_s.get_or_insert(i.time_s);
            if i.time_s - since < self.settings.rig_wait_s {
                failsafe = Failsafe::Hold;
                self.last_measured = None;
                self.rest_start = None;
            }
        } else if i.hal_error.is_none() {
            self.rig_error_since_s = None;
        }
        if i.hal_error.is_none() && i.measured.as_array().iter().all(|v| v.is_finite()) {
            self.last_measured = Some(i.measured);
        }
        if i.stop_requests > self.stop_requests_seen {
            self.stop_requests_seen = i.stop_requests;
        }

        // Cut wins from any state but Fault.
        if failsafe == Failsafe::Cut && self.state != SupervisorState::Fault {
            let t = trigger.unwrap_or(Trigger::HalError);
            self.note_cause(t);
            transition = Some(self.go(SupervisorState::Fault, t, i.time_s));
        }

        match self.state {
            SupervisorState::Fault => {}
            SupervisorState::Disarmed => {
                // The still window is tracked every tick, so that an arm button pressed on a
                // rig that has been still arms at once.
                let at_rest = self.at_rest(i);
                if self.cause.is_none()
                    && (self.settings.auto_arm || i.buttons & heli_hal::buttons::ARM != 0)
                    && failsafe == Failsafe::None
                    && at_rest
                {
                    transition = Some(self.go(SupervisorState::Armed, Trigger::Armed, i.time_s));
                } else if failsafe >= Failsafe::Land && self.cause.is_none() {
                    // Asked to stop before flying: done.
                    if let Some(t) = trigger {
                        self.note_cause(t);
                    }
                }
            }
            SupervisorState::Armed => {
                if failsafe >= Failsafe::Land {
                    if let Some(t) = trigger {
                        self.note_cause(t);
                        transition = Some(self.go(SupervisorState::Disarmed, t, i.time_s));
                    }
                } else if i.time_s - self.since_s >= self.settings.arm_delay_s {
                    self.restart_consistency(i);
                    self.airborne = false;
                    self.lift_short_s = 0.0;
                    transition = Some(self.go(SupervisorState::Flying, Trigger::TakeOff, i.time_s));
                }
            }
            SupervisorState::Flying => {
                if failsafe == Failsafe::Land
                    && let Some(t) = trigger
                {
                    self.note_cause(t);
                    self.landing = self.landing_start(i);
                    // A landing of a sound rig (time up, a signal, the operator) keeps the
                    // pitch-travel check; one from a failsafe does not: after a thrust loss
                    // or on a noisy line its model no longer holds, and a false "frozen
                    // encoder" would cut the motors in the air instead of landing.
                    self.landing_checked = matches!(
                        t,
                        Trigger::TimeUp
                            | Trigger::StopRequested
                            | Trigger::LandButton
                            | Trigger::JoystickLost
                            | Trigger::LogFailed
                    );
                    transition = Some(self.go(SupervisorState::Landing, t, i.time_s));
                }
            }
            SupervisorState::Landing => {
                if self.landing_step(i) {
                    transition =
                        Some(self.go(SupervisorState::Disarmed, Trigger::Landed, i.time_s));
                }
            }
        }

        let (drive, references) = self.output(i, failsafe);
        Decision {
            state: self.state,
            drive,
            references,
            transition,
        }
    }

    fn at_rest(&mut self, i: &SupervisorInputs) -> bool {
        if i.hal_error.is_some() || !i.measured.as_array().iter().all(|v| v.is_finite()) {
            self.rest_start = None;
            return false;
        }
        let s = self.settings;
        let plausible =
            s.envelope().contains(&i.measured) && i.measured.e_rad >= s.table_elevation_rad - 0.2;
        if !plausible {
            self.rest_start = None;
            return false;
        }
        match self.rest_start {
            None => {
                self.rest_start = Some((i.time_s, i.measured));
                s.arm_window_s <= 0.0
            }
            Some((since, at)) => {
                let moved = at
                    .as_array()
                    .iter()
                    .zip(i.measured.as_array())
                    .any(|(a, b)| (a - b).abs() > s.at_rest_motion_rad);
                if moved {
                    self.rest_start = Some((i.time_s, i.measured));
                    false
                } else {
                    i.time_s - since >= s.arm_window_s
                }
            }
        }
    }

    fn landing_start(&self, i: &SupervisorInputs) -> LandingPhase {
        let e = i.estimate[idx::E];
        if i.estimate.iter().all(|v| v.is_finite()) && e.is_finite() {
            LandingPhase::Descend {
                target_rad: e.max(self.settings.table_elevation_rad),
            }
        } else {
            LandingPhase::Blind {
                since_s: i.time_s,
                v_s: i.applied_v_s.clamp(0.0, self.settings.v_s_star_v),
            }
        }
    }

    /// Advances the landing; true once the motors are down.
    fn landing_step(&mut self, i: &SupervisorInputs) -> bool {
        let s = self.settings;
        match self.landing {
            LandingPhase::Descend { target_rad } => {
                let target =
                    (target_rad - s.landing_rate_rad_per_s * s.dt_s).max(s.table_elevation_rad);
                self.landing = LandingPhase::Descend { target_rad: target };
                let e = i.measured.e_rad;
                let near = e.is_finite() && e - s.table_elevation_rad <= s.touchdown_margin_rad;
                if near && i.estimate[idx::E_DOT].abs() <= s.touchdown_rate_rad_per_s {
                    self.landing = LandingPhase::Ramp { since_s: i.time_s };
                }
                false
            }
            LandingPhase::Ramp { since_s } => i.time_s - since_s >= s.motor_ramp_s,
            LandingPhase::Blind { since_s, .. } => i.time_s - since_s >= s.blind_ramp_s,
        }
    }

    fn output(&self, i: &SupervisorInputs, failsafe: Failsafe) -> (Drive, Option<References>) {
        let s = &self.settings;
        match self.state {
            SupervisorState::Disarmed | SupervisorState::Armed | SupervisorState::Fault => {
                (Drive::Idle, None)
            }
            SupervisorState::Flying => {
                if failsafe == Failsafe::Hold {
                    (
                        Drive::Fly,
                        Some(References {
                            elevation: ElevationRef::Rate(0.0),
                            ..References::default()
                        }),
                    )
                } else {
                    (Drive::Fly, None)
                }
            }
            SupervisorState::Landing => {
                let level_pitch = References {
                    elevation: ElevationRef::Angle(s.table_elevation_rad),
                    ..References::default()
                };
                match self.landing {
                    LandingPhase::Descend { target_rad } => (
                        Drive::Fly,
                        Some(References {
                            elevation: ElevationRef::Angle(target_rad),
                            ..References::default()
                        }),
                    ),
                    LandingPhase::Ramp { since_s } => {
                        let left = 1.0 - (i.time_s - since_s) / s.motor_ramp_s;
                        (Drive::Scaled(left.clamp(0.0, 1.0)), Some(level_pitch))
                    }
                    LandingPhase::Blind { since_s, v_s } => {
                        let left = 1.0 - (i.time_s - since_s) / s.blind_ramp_s;
                        (
                            Drive::Open {
                                v_s: v_s * left.clamp(0.0, 1.0),
                                v_d: 0.0,
                            },
                            None,
                        )
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::MeasuredTrig;

    #[test]
    fn the_kept_trigonometry_is_the_evaluated_one_bit_for_bit() {
        // Encoder-like angles (counts of 2 pi / 4096, repeating, stepping, jumping), the
        // signed zeros, angles beyond the polynomials' range and NaN.
        let count = std::f64::consts::TAU / 4096.0;
        let mut angles: Vec<(f64, f64)> = Vec::new();
        for k in -400i32..400 {
            let p = f64::from(k / 3) * count;
            let e = f64::from(-(k / 7)) * count - 0.5;
            angles.push((p, e));
            angles.push((p, e));
        }
        for v in [
            0.0,
            -0.0,
            0.0,
            1.2,
            -3.0,
            100.0,
            f64::NAN,
            f64::INFINITY,
            -0.0,
        ] {
            angles.push((v, v));
            angles.push((v, 0.1));
            angles.push((0.1, v));
        }
        let mut kept = MeasuredTrig::new();
        for (p, e) in angles {
            let (sin_p, cos_e) = kept.of(p, e);
            assert_eq!(
                sin_p.to_bits(),
                heli_model::sin_cos(p).0.to_bits(),
                "sin {p}"
            );
            assert_eq!(
                cos_e.to_bits(),
                heli_model::sin_cos(e).1.to_bits(),
                "cos {e}"
            );
        }
    }
}
