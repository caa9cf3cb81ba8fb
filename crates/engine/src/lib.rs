//! One control period, used unchanged by `heli sim` (lockstep on a virtual clock) and by the
//! real-time daemon.
//!
//! - [`ControlLoop`]: read the rig, convert counts to radians, estimate, control, mix and
//!   saturate, write the motors, and fill a telemetry record ([`ControlLoop::sense`] and
//!   [`ControlLoop::act`]; [`ControlLoop::tick`] is the two without a supervisor).
//! - [`supervisor::Supervisor`]: arming, the failsafes, landing.
//! - [`SupervisedLoop`]: the period both `heli sim` and the daemon fly: sense, supervise
//!   (the board's arming follows), choose the references (the supervisor's, the joystick's
//!   or the scenario's), act, record. Only the clock and the threads differ between the two,
//!   and both are outside this crate: the caller says how many periods passed and passes a
//!   [`StageClock`] for the per-stage compute times.
//!
//! Everything is built from domain settings before the first tick (the assembly crate turns
//! a configuration into them); a step allocates nothing, blocks only as long as the rig's
//! `read` and `write_motors` do, and logs nothing.

#![deny(unsafe_code)]

pub mod supervised;
pub mod supervisor;

pub use supervised::{
    FlightOutcome, JoystickInput, MAX_TRANSITIONS, ReferenceSource, StepInputs, StepOutcome,
    SupervisedLoop, TimedTransition,
};

use heli_control::{ControlOutput, Controller, Estimator, ImuMeasurement, Measurement, References};
use heli_hal::{EncoderCounts, HalError, ImuSample, Rig, RigSample};
use heli_model::State;
use heli_telemetry::{TickRecord, flags};

/// Counts to radians, in one place: `angle = sign * counts * 2 pi / counts_per_rev + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderConversion {
    /// rad per count (sign included) for `[travel, pitch, elevation]`.
    pub rad_per_count: [f64; 3],
    /// Offsets added after scaling, rad, for `[travel, pitch, elevation]`.
    pub offset_rad: [f64; 3],
}

impl EncoderConversion {
    /// Counts per revolution `[travel, pitch, elevation]`, their signs (+1 or -1) and the
    /// offsets added after scaling (rad; travel has none).
    pub fn new(counts_per_rev: [u32; 3], sign: [i8; 3], offset_rad: [f64; 3]) -> Self {
        let scale = |i: usize| {
            f64::from(sign[i]) * std::f64::consts::TAU / f64::from(counts_per_rev[i].max(1))
        };
        Self {
            rad_per_count: [scale(0), scale(1), scale(2)],
            offset_rad,
        }
    }

    /// The measured angles of a set of counts.
    pub fn measure(&self, c: EncoderCounts) -> Measurement {
        let angle =
            |i: usize, counts: i32| f64::from(counts) * self.rad_per_count[i] + self.offset_rad[i];
        Measurement {
            lambda_rad: angle(0, c.travel),
            p_rad: angle(1, c.pitch),
            e_rad: angle(2, c.elevation),
        }
    }
}

/// A source of timestamps for the per-stage compute times, ns. The real-time loop passes
/// the monotonic clock; lockstep simulation passes [`NoClock`] so logs stay deterministic.
pub trait StageClock {
    /// Nanoseconds from an arbitrary origin.
    fn now_ns(&mut self) -> u64;
}

/// A clock that always says 0: no stage timings (deterministic logs).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoClock;

impl StageClock for NoClock {
    fn now_ns(&mut self) -> u64 {
        0
    }
}

/// What the first half of a period found: the measurement and the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensed {
    /// Raw counts (zero when the read failed).
    pub counts: EncoderCounts,
    /// Measured angles (NaN when the read failed).
    pub measured: Measurement,
    /// The state estimate (the previous one when the read failed).
    pub estimate: State,
    /// The rig's error, if the read failed.
    pub hal_error: Option<HalError>,
    /// The read's IMU reading and the rig's own sample time (µs), as the rig gave them (for
    /// the record; `None` when the read failed).
    pub rig_extras: (Option<ImuSample>, Option<u32>),
    /// `[read, estimate]` compute times, ns.
    pub stage_ns: [u32; 2],
    /// Clock reading when sensing ended, ns.
    pub started_ns: u64,
}

/// What one tick did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The telemetry record (truth and wake-up latency are the caller's to fill).
    pub record: TickRecord,
    /// The control output (motors as written).
    pub output: ControlOutput,
    /// The rig's error, if its read or write failed (the motors were then stopped).
    pub hal_error: Option<HalError>,
}

/// What drives the motors this tick (the supervisor decides).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Run the controller and write its output.
    Fly,
    /// Run the controller and write its output scaled by the factor (0..1): the motors
    /// ramping down after touchdown.
    Scaled(f64),
    /// Write these `V_s`, `V_d` (V), mixed and saturated, without the controller: a landing
    /// ramp when the estimates cannot be trusted.
    Open {
        /// Sum voltage, V.
        v_s: f64,
        /// Difference voltage, V.
        v_d: f64,
    },
    /// Estimate and record, but write 0 V and keep the controller reset.
    Idle,
}

/// The whole per-tick pipeline with its state.
#[derive(Debug, Clone)]
pub struct ControlLoop {
    conversion: EncoderConversion,
    estimator: Estimator,
    controller: Controller,
    dt_s: f64,
    v_s_star_v: f64,
    applied_u: [f64; 2],
    tick: u64,
    started: bool,
    was_flying: bool,
    last_measured: Measurement,
}

impl ControlLoop {
    /// The loop from its parts, built before the first tick: the counts-to-radians
    /// conversion, the estimator and the controller (whose settings give the loop period and
    /// the hover voltage).
    pub fn new(
        conversion: EncoderConversion,
        estimator: Estimator,
        controller: Controller,
    ) -> Self {
        let settings = controller.config();
        Self {
            conversion,
            estimator,
            dt_s: settings.dt_s,
            v_s_star_v: settings.v_s_star_v,
            controller,
            applied_u: [0.0; 2],
            tick: 0,
            started: false,
            was_flying: false,
            last_measured: Measurement::default(),
        }
    }

    /// The loop period, s.
    pub fn period_s(&self) -> f64 {
        self.dt_s
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// The current state estimate.
    pub fn estimate(&self) -> State {
        self.estimator.estimate()
    }

    /// The controller (mode, integrators).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The conversion from counts.
    pub fn conversion(&self) -> &EncoderConversion {
        &self.conversion
    }

    /// One control period at loop time `time_s` with references `refs`: [`ControlLoop::sense`]
    /// then [`ControlLoop::act`].
    ///
    /// On a rig error the motors are stopped (best effort), the record carries
    /// [`flags::HAL_ERROR`] and the error is returned in the outcome; the estimator is not
    /// updated that tick. A non-finite control output has already become 0 V in the
    /// controller's mixer and is flagged [`flags::NON_FINITE`].
    pub fn tick<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        refs: &References,
        time_s: f64,
        drive: Drive,
        clock: &mut C,
    ) -> TickOutcome {
        let sensed = self.sense(rig, clock);
        self.act(rig, &sensed, refs, time_s, drive, clock)
    }

    /// The first half of a period: read the rig, convert, estimate. The real-time loop runs
    /// the supervisor on what this returns before [`ControlLoop::act`].
    pub fn sense<R: Rig + ?Sized, C: StageClock>(&mut self, rig: &mut R, clock: &mut C) -> Sensed {
        self.sense_over(rig, clock, 1)
    }

    /// [`ControlLoop::sense`] after `periods` loop periods since the last tick (more than one
    /// when the loop woke late and skipped periods): the estimator is stepped once per period,
    /// through measurements interpolated between the last and this one, so that its model
    /// (discretised at one period) stays in step with the rig, which moved for all of them.
    #[inline(always)]
    pub fn sense_over<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        clock: &mut C,
        periods: u32,
    ) -> Sensed {
        let t0 = clock.now_ns();
        let sample = rig.read();
        let t1 = clock.now_ns();
        match sample {
            Ok(sample) => {
                let measured = self.conversion.measure(sample.counts);
                if !self.started {
                    self.estimator.reset(&measured);
                    self.started = true;
                    self.last_measured = measured;
                }
                // How many loop periods the sample covers: all of them for a rig that samples
                // at the read (the simulated one); for a board that stamps its samples, the
                // board time since the previous one (0: no new sample), at most the loop's.
                let host_periods = periods.max(1);
                let sample_periods = sample.board_elapsed_us.map_or(host_periods, |us| {
                    let p = (f64::from(us) * 1e-6 / self.dt_s).round();
                    (p.clamp(0.0, f64::from(host_periods))) as u32
                });
                // (The estimate read only without a correction: the correction returns it.)
                let mut estimate = if sample_periods > 0 {
                    self.correct(&sample, measured, sample_periods)
                } else {
                    self.estimator.estimate()
                };
                // Nothing new: the model alone, for every period since the last tick. A
                // sample older than this tick (the board's clock says it was taken periods
                // ago): corrected at its time above, then predicted on to now.
                for _ in sample_periods..host_periods {
                    estimate = self.estimator.predict_only(self.applied_u);
                }
                let t2 = clock.now_ns();
                Sensed {
                    counts: sample.counts,
                    measured,
                    estimate,
                    hal_error: None,
                    rig_extras: (sample.imu, sample.board_elapsed_us),
                    stage_ns: [elapsed(t0, t1), elapsed(t1, t2)],
                    started_ns: t2,
                }
            }
            Err(e) => Sensed {
                counts: EncoderCounts::default(),
                measured: Measurement {
                    p_rad: f64::NAN,
                    e_rad: f64::NAN,
                    lambda_rad: f64::NAN,
                },
                estimate: self.estimator.estimate(),
                hal_error: Some(e),
                rig_extras: (None, None),
                stage_ns: [elapsed(t0, t1), 0],
                started_ns: t1,
            },
        }
    }

    /// Corrects the estimator with `measured`, a sample covering `sample_periods` (at least 1)
    /// loop periods since the previous one: the periods before it with angles interpolated
    /// between the two samples, then the sample itself (and the IMU on it, if fresh).
    #[inline]
    fn correct(&mut self, sample: &RigSample, measured: Measurement, sample_periods: u32) -> State {
        let skipped = sample_periods - 1;
        if skipped > 0 {
            let (a, b) = (self.last_measured.as_array(), measured.as_array());
            for j in 1..=skipped {
                let w = f64::from(j) / f64::from(skipped + 1);
                let between = Measurement {
                    p_rad: a[0] + w * (b[0] - a[0]),
                    e_rad: a[1] + w * (b[1] - a[1]),
                    lambda_rad: a[2] + w * (b[2] - a[2]),
                };
                self.estimator.update(&between, self.applied_u);
            }
        }
        self.last_measured = measured;
        // The IMU corrects only on a new sample, on this tick (not on the skipped ones).
        let imu = if self.estimator.uses_imu() {
            sample
                .imu
                .and_then(|s| imu_measurement(&s, &self.estimator.estimate()))
        } else {
            None
        };
        self.estimator
            .update_with_imu(&measured, imu.as_ref(), self.applied_u)
    }

    /// The second half: control (as `drive` says), mix, write the motors, fill the record.
    pub fn act<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        sensed: &Sensed,
        refs: &References,
        time_s: f64,
        drive: Drive,
        clock: &mut C,
    ) -> TickOutcome {
        let mut record = TickRecord::default();
        let (output, hal_error) =
            self.act_into(rig, sensed, refs, time_s, drive, clock, &mut record);
        TickOutcome {
            record,
            output,
            hal_error,
        }
    }

    /// [`ControlLoop::act`] with the record filled in place: `record` is a default
    /// [`TickRecord`] (only what differs from it is written), in the caller's outcome, so that
    /// the record is not copied on the way out. Returns the control output and the rig's
    /// error, as [`TickOutcome`] has them.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn act_into<R: Rig + ?Sized, C: StageClock>(
        &mut self,
        rig: &mut R,
        sensed: &Sensed,
        refs: &References,
        time_s: f64,
        drive: Drive,
        clock: &mut C,
        record: &mut TickRecord,
    ) -> (ControlOutput, Option<HalError>) {
        record.tick = self.tick;
        record.time_s = time_s;
        self.tick += 1;
        if let Some(e) = sensed.hal_error {
            record.timing_ns[1] = sensed.stage_ns[0];
            self.fail(rig, record);
            return (ControlOutput::default(), Some(e));
        }
        let mut x_hat = sensed.estimate;
        // Control time runs from the end of sensing: in the daemon it includes the supervisor.
        let t2 = sensed.started_ns;
        let flying = matches!(drive, Drive::Fly | Drive::Scaled(_));
        if flying && !self.was_flying {
            // The estimator and the integrators start from where the helicopter is: while
            // the motors were off the observer's model (linearised at hover) did not hold.
            // (Lockstep simulation flies from its first tick, where the estimator was just
            // reset from the same measurement.)
            self.estimator.reset(&sensed.measured);
            x_hat = self.estimator.estimate();
            self.controller.reset(&x_hat);
        }
        self.was_flying = flying;
        let bias = self.estimator.input_bias_v();
        // The estimator's own trigonometry of its estimate, where it keeps it (evaluated once).
        let trig = self.estimator.attitude_trig(&x_hat);
        let output = match drive {
            Drive::Fly => self.controller.step_with_trig(&x_hat, trig, refs, bias),
            Drive::Scaled(factor) => {
                let mut out = self.controller.step_with_trig(&x_hat, trig, refs, bias);
                let factor = if factor.is_finite() {
                    factor.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                out.motors.front *= factor;
                out.motors.back *= factor;
                self.applied_from_motors(&mut out);
                out
            }
            Drive::Open { v_s, v_d } => {
                let mixed = self.controller.config().mixer.mix(v_s, v_d);
                let mut out = ControlOutput {
                    v_s,
                    v_d,
                    motors: mixed.motors,
                    saturated: mixed.saturated(),
                    non_finite: mixed.non_finite,
                    ..ControlOutput::default()
                };
                self.applied_from_motors(&mut out);
                out
            }
            Drive::Idle => ControlOutput {
                applied_v_s_tilde: -self.v_s_star_v,
                ..ControlOutput::default()
            },
        };
        let t3 = clock.now_ns();
        let motors = output.motors;
        let written = rig.write_motors(motors);
        let t4 = clock.now_ns();
        self.applied_u = output.applied_u();
        let c = sensed.counts;
        record.counts = [c.travel, c.pitch, c.elevation];
        record.measured = sensed.measured.as_array();
        record.estimate.copy_from_slice(x_hat.as_slice());
        record.reference = [
            output.pitch_ref_rad,
            output.elevation_rate_ref_rad_per_s,
            output.elevation_ref_rad.unwrap_or(f64::NAN),
            refs.travel_rate_rad_per_s,
        ];
        record.integrators = output.integrators;
        record.v_s = output.v_s;
        record.v_d = output.v_d;
        record.v_f = motors.front;
        record.v_b = motors.back;
        if output.saturated {
            record.flags |= flags::SATURATED;
        }
        if output.non_finite {
            record.flags |= flags::NON_FINITE;
        }
        if flying && matches!(refs.elevation, heli_control::ElevationRef::Angle(_)) {
            record.flags |= flags::ELEVATION_HOLD;
        }
        record.timing_ns = [
            0,
            sensed.stage_ns[0],
            sensed.stage_ns[1],
            elapsed(t2, t3),
            elapsed(t3, t4),
        ];
        match written {
            Ok(()) => (output, None),
            Err(e) => {
                self.fail(rig, record);
                (ControlOutput::default(), Some(e))
            }
        }
    }

    fn applied_from_motors(&self, out: &mut ControlOutput) {
        out.applied_v_s_tilde = out.motors.front + out.motors.back - self.v_s_star_v;
        out.applied_v_d = out.motors.front - out.motors.back;
    }

    /// The rig failed: motors stopped (best effort), the record flagged; the outcome's
    /// output is then the default one.
    #[inline(never)]
    fn fail<R: Rig + ?Sized>(&mut self, rig: &mut R, record: &mut TickRecord) {
        // Best effort: the link may be the thing that failed.
        let _ = rig.stop_motors();
        self.applied_u = [-self.v_s_star_v, 0.0];
        record.flags |= flags::HAL_ERROR;
        record
            .estimate
            .copy_from_slice(self.estimator.estimate().as_slice());
        record.v_f = 0.0;
        record.v_b = 0.0;
    }
}

/// The estimator's IMU measurement of a sample: `None` unless the sample is fresh (a repeated
/// one is no new data) and gives an attitude. The Euler-rate transform uses the previous
/// estimate's pitch and elevation (less noisy than the accelerometer's).
fn imu_measurement(s: &ImuSample, previous: &State) -> Option<ImuMeasurement> {
    if !s.fresh {
        return None;
    }
    let attitude = (previous[heli_model::idx::P], previous[heli_model::idx::E]);
    ImuMeasurement::from_board(s.accel_m_per_s2, s.gyro_rad_per_s, Some(attitude))
}

fn elapsed(from: u64, to: u64) -> u32 {
    u32::try_from(to.saturating_sub(from)).unwrap_or(u32::MAX)
}
