//! The supervised period: what `heli sim` (lockstep, on a virtual clock) and the daemon (in
//! real time) both fly, tick for tick.
//!
//! One [`SupervisedLoop::step`]: sense (read, convert, estimate, over as many periods as have
//! passed), supervise (arming, envelope, failsafes; the rig's own arming follows the
//! supervisor), choose the references (the supervisor's while it holds or lands, else the
//! joystick's when one flies, else the scenario's), act (control, mix, write), and fill the
//! record and the log event of a state change. The caller only keeps time: it says how many
//! loop periods passed since the previous step, passes what it measured of the world (stop
//! requests, the joystick, missed deadlines in a row, the simulated rig's true state), and
//! ends its loop when the outcome says the run is over.

use heli_control::{ElevationRef, References};
use heli_hal::{JoystickSample, Rig};
use heli_scenario::{Scenario, ScenarioCursor};
use heli_telemetry::{Event, EventKind, TickInputs, TickRecord, flags, input_flags};

use crate::supervisor::{Supervisor, SupervisorInputs, SupervisorState, Transition, Trigger};
use crate::{ControlLoop, Sensed, StageClock};

/// Most transitions a run keeps for its summary (a run has a handful); the log has them all.
pub const MAX_TRANSITIONS: usize = 64;

/// A state change with its loop time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedTransition {
    /// Loop time, s.
    pub time_s: f64,
    /// The change.
    pub transition: Transition,
}

/// Where the references come from when the supervisor does not set them.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceSource {
    /// The scripted references, used whenever no joystick sample is there.
    pub scenario: Scenario,
    /// How the joystick's shaped axes become references: `[x, y]` full scales, `x` the pitch
    /// (rad) or travel-rate (rad/s) reference, `y` the elevation rate (rad/s).
    pub joystick_scale: [f64; 2],
}

/// The joystick as the caller saw it this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JoystickInput {
    /// The newest shaped sample, if one ever came.
    pub sample: Option<JoystickSample>,
    /// How long since that sample (since the start if none came), s.
    pub silence_s: f64,
}

/// What the caller tells one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInputs {
    /// Loop periods since the previous step: 1 on schedule, more when the loop woke late and
    /// skipped periods (ignored on the first step).
    pub periods: u32,
    /// Missed periods in a row (the periods consecutive late wake-ups skipped).
    pub overrun_streak: u32,
    /// The log could not be written.
    pub log_failed: bool,
    /// Stop requests so far (signals).
    pub stop_requests: u32,
    /// The joystick, when one is in use.
    pub joystick: Option<JoystickInput>,
    /// The true state at the read, where the rig is simulated.
    pub truth: Option<[f64; 6]>,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    /// The telemetry record (the caller adds its wake-up latency).
    pub record: TickRecord,
    /// The log event of this step's state change, if any (a fault names what the rig said).
    pub event: Option<Event>,
    /// The supervisor's state after the step.
    pub state: SupervisorState,
    /// The run is over: a fault, or landed after a stop or at the end of a bounded run (which
    /// idles out its remaining time first). The caller ends its loop.
    pub done: bool,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightOutcome {
    /// State changes in order (at most [`MAX_TRANSITIONS`]).
    pub transitions: Vec<TimedTransition>,
    /// The supervisor's final state.
    pub final_state: SupervisorState,
    /// The most severe reason the flight ended, if any.
    pub cause: Option<Trigger>,
    /// What the rig said when its error ended the flight.
    pub fault_detail: Option<&'static str>,
    /// The longest time the loop did not run (a wake-up's skipped periods), s.
    pub longest_stall_s: f64,
}

impl FlightOutcome {
    /// Whether a fault ended the flight (the motors were cut or a failsafe landed).
    pub fn is_fault(&self) -> bool {
        self.cause.is_some_and(Trigger::is_fault)
    }

    /// The reason the run ended, as logs and summaries name it.
    pub fn exit_reason(&self) -> &'static str {
        self.cause.map_or("stopped", Trigger::name)
    }
}

/// The control loop under its supervisor, with its references: everything a flight runs
/// with, built before the first tick. Stepping allocates nothing.
#[derive(Debug, Clone)]
pub struct SupervisedLoop {
    control: ControlLoop,
    supervisor: Supervisor,
    references: ReferenceSource,
    /// The scenario's references, looked up by a cursor that follows the loop's time.
    scenario: ScenarioCursor,
    duration_s: Option<f64>,
    /// Loop periods from the first step to the current one.
    period_index: u64,
    steps: u64,
    applied_v_s: f64,
    motor_at_max: bool,
    non_finite: bool,
    rig_armed: bool,
    fault_detail: Option<&'static str>,
    longest_stall_s: f64,
    transitions: Vec<TimedTransition>,
}

/// What a step was told and what the rig said, as the record keeps it for a replay, into
/// `r`: a default record's inputs (only what differs from the default is written).
#[inline]
fn record_inputs(r: &mut TickInputs, inputs: &StepInputs, sensed: &Sensed, link_error_rate: f64) {
    r.periods = inputs.periods;
    r.overrun_streak = inputs.overrun_streak;
    r.stop_requests = inputs.stop_requests;
    r.link_error_rate = link_error_rate;
    r.read_error = sensed.hal_error.map_or(0, |e| e.kind.code());
    if inputs.log_failed {
        r.flags |= input_flags::LOG_FAILED;
    }
    if let Some(j) = inputs.joystick {
        r.flags |= input_flags::JOYSTICK;
        r.joystick_silence_s = j.silence_s;
        if let Some(s) = j.sample {
            r.flags |= input_flags::JOYSTICK_SAMPLE;
            r.joystick_xy = [s.x, s.y];
            r.joystick_buttons = s.buttons;
        }
    }
    let (imu, board_elapsed_us) = &sensed.rig_extras;
    if let Some(imu) = imu {
        r.flags |= input_flags::IMU;
        if imu.fresh {
            r.flags |= input_flags::IMU_FRESH;
        }
        r.imu_accel_m_per_s2 = imu.accel_m_per_s2;
        r.imu_gyro_rad_per_s = imu.gyro_rad_per_s;
    }
    if let Some(us) = *board_elapsed_us {
        r.flags |= input_flags::BOARD_TIME;
        r.board_elapsed_us = us;
    }
}

impl SupervisedLoop {
    /// A flight of `control` under `supervisor` with `references`. A bounded run
    /// (`duration_s`) lands so that it is on the table when the time is up, and ends then.
    pub fn new(
        control: ControlLoop,
        supervisor: Supervisor,
        references: ReferenceSource,
        duration_s: Option<f64>,
    ) -> Self {
        Self {
            control,
            supervisor,
            scenario: ScenarioCursor::new(&references.scenario),
            references,
            duration_s,
            period_index: 0,
            steps: 0,
            applied_v_s: 0.0,
            motor_at_max: false,
            non_finite: false,
            rig_armed: false,
            fault_detail: None,
            longest_stall_s: 0.0,
            transitions: Vec::with_capacity(MAX_TRANSITIONS),
        }
    }

    /// The loop period, s.
    pub fn period_s(&self) -> f64 {
        self.control.period_s()
    }

    /// Loop time of the latest step (0 before the first), s.
    pub fn time_s(&self) -> f64 {
        // Through i64, the same number (the index is far below 2^63): x86-64 converts a
        // signed integer in one instruction, an unsigned one in a branch and several.
        self.period_index as i64 as f64 * self.control.period_s()
    }

    /// Steps run so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The control loop.
    pub fn control(&self) -> &ControlLoop {
        &self.control
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The references' source.
    pub fn references(&self) -> &ReferenceSource {
        &self.references
    }

    /// The run's length, s (`None`: until stopped).
    pub fn duration_s(&self) -> Option<f64> {
        self.duration_s
    }

    /// One period. `inputs.periods` periods have passed since the previous step (the first
    /// step is at time 0).
    pub fn step<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        inputs: &StepInputs,
        clock: &mut C,
    ) -> StepOutcome {
        let mut outcome = StepOutcome::default();
        self.step_into(rig, inputs, clock, &mut outcome);
        outcome
    }

    /// [`SupervisedLoop::step`] into the caller's `outcome`, every field of which it writes:
    /// a loop that keeps one outcome for all its ticks gets the record without a copy of it
    /// (returned by value, it was copied out, 64 instructions a tick).
    pub fn step_into<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        inputs: &StepInputs,
        clock: &mut C,
        outcome: &mut StepOutcome,
    ) {
        let periods = if self.steps == 0 {
            1
        } else {
            inputs.periods.max(1)
        };
        if self.steps > 0 {
            self.period_index += u64::from(periods);
        }
        let dt_s = self.control.period_s();
        let time_s = self.time_s();
        self.longest_stall_s = self.longest_stall_s.max(f64::from(periods - 1) * dt_s);
        let sensed = self.control.sense_over(rig, clock, periods);
        let joystick_sample = inputs.joystick.and_then(|j| j.sample);
        let link_error_rate = rig.link_stats().map_or(0.0, |l| l.error_rate);
        let decision = self.supervisor.step(&SupervisorInputs {
            time_s,
            elapsed_s: f64::from(periods) * dt_s,
            measured: sensed.measured,
            estimate: sensed.estimate,
            hal_error: sensed.hal_error.map(|e| e.kind),
            non_finite: self.non_finite,
            applied_v_s: self.applied_v_s,
            motor_at_max: self.motor_at_max,
            overrun_streak: inputs.overrun_streak,
            log_failed: inputs.log_failed,
            stop_requests: inputs.stop_requests,
            joystick_silence_s: inputs.joystick.map(|j| j.silence_s),
            buttons: joystick_sample.map_or(0, |j| j.buttons),
            link_error_rate,
            remaining_s: self.duration_s.map(|d| d - time_s),
        });
        let armed = matches!(
            decision.state,
            SupervisorState::Armed | SupervisorState::Flying | SupervisorState::Landing
        );
        if armed != self.rig_armed {
            // The board's own arming (and its watchdog) follows the supervisor. A refusal
            // shows as the next read's error; nothing to do here.
            let _ = rig.set_armed(armed);
            self.rig_armed = armed;
        }
        let tick = self.control.ticks();
        let event = decision.transition.map(|transition| {
            if self.transitions.len() < MAX_TRANSITIONS {
                self.transitions
                    .push(TimedTransition { time_s, transition });
            }
            let fault = transition.to == SupervisorState::Fault;
            let detail = match (fault, sensed.hal_error) {
                // A rig error says what the backend saw ("the board's watchdog cut the
                // motors"), not only that there was one.
                (true, Some(e)) if transition.trigger.is_rig_error() => {
                    self.fault_detail = Some(e.detail);
                    e.detail
                }
                (true, _) => transition.trigger.name(),
                (false, _) => transition.to.name(),
            };
            Event {
                tick,
                time_s,
                kind: if fault {
                    EventKind::Fault
                } else {
                    EventKind::Transition
                },
                detail,
                value: f64::from(transition.to.code()),
            }
        });
        let refs = decision
            .references
            .unwrap_or_else(|| match joystick_sample {
                Some(j) => {
                    let [x_scale, y_scale] = self.references.joystick_scale;
                    References {
                        pitch_rad: j.x * x_scale,
                        travel_rate_rad_per_s: j.x * x_scale,
                        elevation: ElevationRef::Rate(j.y * y_scale),
                        joystick_xy: [j.x, j.y],
                    }
                }
                None => self.scenario.references_at(time_s),
            });
        // The record is filled in place, in the caller's outcome (no copies of it).
        *outcome = StepOutcome {
            record: TickRecord::default(),
            event,
            state: decision.state,
            done: false,
        };
        let record = &mut outcome.record;
        let (output, hal_error) =
            self.control
                .act_into(rig, &sensed, &refs, time_s, decision.drive, clock, record);
        self.applied_v_s = record.v_f + record.v_b;
        let max_v = self.control.controller().config().mixer.max_v;
        self.motor_at_max = record.v_f >= max_v || record.v_b >= max_v;
        self.non_finite = output.non_finite;
        record.state = decision.state.code();
        if periods > 1 {
            record.flags |= flags::DEADLINE_MISSED;
        }
        if let Some(truth) = inputs.truth {
            record.truth = truth;
        }
        record_inputs(&mut record.inputs, inputs, &sensed, link_error_rate);
        if sensed.hal_error.is_none()
            && let Some(e) = hal_error
        {
            record.inputs.write_error = e.kind.code();
        }
        self.steps += 1;
        outcome.done = self.run_over(time_s);
    }

    /// Whether the run ends after the step at `time_s`, once the supervisor is done with
    /// it (landed, or latched in `Fault`): at once, but after the landing a bounded run makes
    /// for its own end, which idles out what is left of its time (motors at 0, so that it
    /// lasts what was asked).
    fn run_over(&self, time_s: f64) -> bool {
        if !self.supervisor.finished() {
            return false;
        }
        let dt_s = self.control.period_s();
        let now = self.supervisor.state() == SupervisorState::Fault
            || self.supervisor.cause().is_none_or(Trigger::ends_the_run);
        let time_up = self
            .duration_s
            .is_none_or(|d| time_s + dt_s >= d - 0.5 * dt_s);
        now || time_up
    }

    /// The log event that ends a run, at the period after the last step: its detail is the
    /// supervisor's cause, or `without_cause` (a simulation's "duration reached", the
    /// daemon's "stopped"); its value the longest stall of the run, s.
    pub fn end_event(&self, without_cause: &'static str) -> Event {
        Event {
            tick: self.control.ticks(),
            time_s: if self.steps == 0 {
                0.0
            } else {
                self.time_s() + self.control.period_s()
            },
            kind: EventKind::End,
            detail: self.supervisor.cause().map_or(without_cause, Trigger::name),
            value: self.longest_stall_s,
        }
    }

    /// How the run ended: transitions, final state, cause (allocates nothing).
    pub fn into_outcome(self) -> FlightOutcome {
        FlightOutcome {
            final_state: self.supervisor.state(),
            cause: self.supervisor.cause(),
            fault_detail: self.fault_detail,
            longest_stall_s: self.longest_stall_s,
            transitions: self.transitions,
        }
    }

    /// How the run ended so far: transitions, final state, cause. Allocates (a copy of the
    /// transitions): for after the run.
    pub fn outcome(&self) -> FlightOutcome {
        FlightOutcome {
            transitions: self.transitions.clone(),
            final_state: self.supervisor.state(),
            cause: self.supervisor.cause(),
            fault_detail: self.fault_detail,
            longest_stall_s: self.longest_stall_s,
        }
    }
}
