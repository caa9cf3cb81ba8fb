//! Flight statistics accumulated record by record: the numbers `heli sim`, `heli run` and the
//! log tools summarise a flight with. The true state is used where the record has it (the
//! simulated rig), the estimate otherwise.

use serde::Serialize;

use crate::{TickRecord, Tracking, TrackingAccumulator, flags};

/// Tracking of the two references the lab's controllers follow.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingSummary {
    /// Pitch, rad.
    pub pitch: Tracking,
    /// Elevation rate, rad/s.
    pub elevation_rate: Tracking,
    /// Travel rate, rad/s (the reference only `pd-travel` follows).
    pub travel_rate: Tracking,
}

/// A flight's statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightMetrics {
    /// Tracking (true state, or estimate, against the references used).
    pub tracking: TrackingSummary,
    /// Largest |pitch|, rad.
    pub max_abs_pitch: f64,
    /// Largest |elevation|, rad (a run from the table starts at about 0.5).
    pub max_abs_elevation: f64,
    /// Largest |elevation| from one second after the arm first came within 0.05 rad of level,
    /// rad (NaN if it never got there).
    pub max_abs_elevation_after_level: f64,
    /// When the arm first came within 0.05 rad of level, s (NaN if never).
    pub level_at_s: f64,
    /// Largest |e(t) - e(0) - integral of e_dot_c|, rad: how far the elevation strays from
    /// where the commanded rates put it (a rate controller's drift).
    pub max_elevation_drift: f64,
    /// Fraction of ticks with a motor in saturation.
    pub saturated_fraction: f64,
    /// Fraction of ticks with a non-finite controller output (0 V sent).
    pub non_finite_fraction: f64,
    /// State at the end `[p, p_dot, e, e_dot, lambda, lambda_dot]`.
    pub final_state: [f64; 6],
    /// Whether the state became non-finite or left the mechanical range.
    pub diverged: bool,
}

impl FlightMetrics {
    /// `final state: p ... rad, ...` on one line, for text summaries.
    pub fn final_state_text(&self) -> String {
        let x = self.final_state;
        format!(
            "final state: p {:+.4} rad, p_dot {:+.4} rad/s, e {:+.4} rad, e_dot {:+.4} rad/s, lambda {:+.3} rad, lambda_dot {:+.4} rad/s",
            x[0], x[1], x[2], x[3], x[4], x[5]
        )
    }
}

/// Accumulates records into a run's [`FlightMetrics`], in memory that does not grow with the
/// run (only with the number of reference steps): a run of any length, a service that runs
/// for days. Not for the real-time thread (a step's window allocates a little).
#[derive(Debug, Clone)]
pub struct FlightStats {
    /// Pitch, its steps analysed (without them, for `pd-travel` whose pitch reference is a
    /// loop's output, the same rms).
    pitch: TrackingAccumulator,
    elevation_rate: TrackingAccumulator,
    travel_rate: TrackingAccumulator,
    ticks: u64,
    max_abs_pitch: f64,
    max_abs_elevation: f64,
    /// When the arm first came within 0.05 rad of level, s.
    level_at_s: Option<f64>,
    max_abs_elevation_after_level: f64,
    /// The first elevation, and the elevation the commanded rates put the arm at since.
    commanded_e: Option<f64>,
    max_drift: f64,
    /// The previous record's time and elevation-rate reference.
    previous: Option<(f64, f64)>,
    saturated: u64,
    non_finite: u64,
    last: [f64; 6],
    diverged: bool,
}

impl Default for FlightStats {
    fn default() -> Self {
        Self::new()
    }
}

/// `*max = max.max(v)` for a running maximum that is never NaN (it starts at 0 and only
/// takes larger values): the same number (a NaN `v` is passed over, as `max` passes it
/// over), in a compare instead of `max`'s NaN handling.
#[inline(always)]
pub(crate) fn raise_to(max: &mut f64, v: f64) {
    if v > *max {
        *max = v;
    }
}

/// A reference step at least this large from one tick to the next is a step.
const STEP_JUMP: f64 = 0.01;

impl FlightStats {
    /// No record yet.
    pub fn new() -> Self {
        Self {
            pitch: TrackingAccumulator::new(STEP_JUMP),
            elevation_rate: TrackingAccumulator::new(STEP_JUMP),
            travel_rate: TrackingAccumulator::new(STEP_JUMP),
            ticks: 0,
            max_abs_pitch: 0.0,
            max_abs_elevation: 0.0,
            level_at_s: None,
            max_abs_elevation_after_level: 0.0,
            commanded_e: None,
            max_drift: 0.0,
            previous: None,
            saturated: 0,
            non_finite: 0,
            last: [f64::NAN; 6],
            diverged: false,
        }
    }

    /// Adds one record.
    pub fn push(&mut self, r: &TickRecord) {
        let truth_known = r.truth.iter().all(|v| v.is_finite());
        let x = if truth_known { &r.truth } else { &r.estimate };
        let t = r.time_s;
        let (p, e, e_dot, lambda_dot) = (x[0], x[2], x[3], x[5]);
        self.pitch.push(t, r.reference[0], p);
        self.elevation_rate.push(t, r.reference[1], e_dot);
        self.travel_rate.push(t, r.reference[3], lambda_dot);
        self.ticks += 1;
        raise_to(&mut self.max_abs_pitch, p.abs());
        raise_to(&mut self.max_abs_elevation, e.abs());
        if self.level_at_s.is_none() && e.abs() < 0.05 {
            self.level_at_s = Some(t);
        }
        if self.level_at_s.is_some_and(|at| t >= at + 1.0) {
            raise_to(&mut self.max_abs_elevation_after_level, e.abs());
        }
        // Drift: how far the elevation strays from where the commanded rates, integrated over
        // the time they held, put it.
        let commanded = self.commanded_e.get_or_insert(e);
        if let Some((t_prev, rate_prev)) = self.previous
            && rate_prev.is_finite()
        {
            *commanded += rate_prev * (t - t_prev);
        }
        raise_to(&mut self.max_drift, (e - *commanded).abs());
        self.previous = Some((t, r.reference[1]));
        if r.flags & flags::SATURATED != 0 {
            self.saturated += 1;
        }
        if r.flags & flags::NON_FINITE != 0 {
            self.non_finite += 1;
        }
        if !(truth_known || x.iter().all(|v| v.is_finite())) || e.abs() > 1.5 {
            self.diverged = true;
        }
        self.last = *x;
    }

    /// Records so far.
    pub fn len(&self) -> u64 {
        self.ticks
    }

    /// Whether no record came.
    pub fn is_empty(&self) -> bool {
        self.ticks == 0
    }

    /// The statistics. `pitch_steps`: whether the pitch reference is scripted (steps are
    /// analysed) or a loop's output (`pd-travel`: rms only).
    pub fn finish(&self, pitch_steps: bool) -> FlightMetrics {
        let ratio = |a: u64| {
            if self.ticks == 0 {
                0.0
            } else {
                a as f64 / self.ticks as f64
            }
        };
        FlightMetrics {
            tracking: TrackingSummary {
                pitch: if pitch_steps {
                    self.pitch.finish()
                } else {
                    self.pitch.finish_rms()
                },
                elevation_rate: self.elevation_rate.finish(),
                travel_rate: self.travel_rate.finish(),
            },
            max_abs_pitch: self.max_abs_pitch,
            max_abs_elevation: self.max_abs_elevation,
            max_abs_elevation_after_level: self
                .level_at_s
                .map_or(f64::NAN, |_| self.max_abs_elevation_after_level),
            level_at_s: self.level_at_s.unwrap_or(f64::NAN),
            max_elevation_drift: self.max_drift,
            saturated_fraction: ratio(self.saturated),
            non_finite_fraction: ratio(self.non_finite),
            final_state: self.last,
            diverged: self.diverged,
        }
    }
}

/// Order statistics of a duration, microseconds: what the daemon's histograms and the log
/// summary report for wake-up latency and compute times.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Smallest value, us.
    pub min: f64,
    /// Median, us.
    pub p50: f64,
    /// 99th percentile, us.
    pub p99: f64,
    /// 99.9th percentile, us.
    pub p999: f64,
    /// Largest value, us.
    pub max: f64,
    /// Values behind it.
    pub samples: u64,
}
