//! Flight statistics accumulated record by record: the numbers `heli sim`, `heli run` and the
//! log tools summarise a flight with. The true state is used where the record has it (the
//! simulated rig), the estimate otherwise.

use serde::Serialize;

use crate::{TickRecord, Tracking, flags, tracking};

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

/// Accumulates records (allocates as it grows: not for the real-time thread).
#[derive(Debug, Clone)]
pub struct FlightStats {
    t: Vec<f64>,
    ref_p: Vec<f64>,
    ref_e_dot: Vec<f64>,
    ref_lambda_dot: Vec<f64>,
    p: Vec<f64>,
    e: Vec<f64>,
    e_dot: Vec<f64>,
    lambda_dot: Vec<f64>,
    saturated: u64,
    non_finite: u64,
    last: [f64; 6],
    diverged: bool,
    dt_s: f64,
}

impl Default for FlightStats {
    fn default() -> Self {
        Self::with_capacity(0)
    }
}

impl FlightStats {
    /// Room for `n` records.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            t: Vec::with_capacity(n),
            ref_p: Vec::with_capacity(n),
            ref_e_dot: Vec::with_capacity(n),
            ref_lambda_dot: Vec::with_capacity(n),
            p: Vec::with_capacity(n),
            e: Vec::with_capacity(n),
            e_dot: Vec::with_capacity(n),
            lambda_dot: Vec::with_capacity(n),
            saturated: 0,
            non_finite: 0,
            last: [f64::NAN; 6],
            diverged: false,
            dt_s: 0.0,
        }
    }

    /// Adds one record.
    pub fn push(&mut self, r: &TickRecord) {
        let x = if r.truth.iter().all(|v| v.is_finite()) {
            r.truth
        } else {
            r.estimate
        };
        if let Some(&t_prev) = self.t.last() {
            self.dt_s = r.time_s - t_prev;
        }
        self.t.push(r.time_s);
        self.ref_p.push(r.reference[0]);
        self.ref_e_dot.push(r.reference[1]);
        self.ref_lambda_dot.push(r.reference[3]);
        self.p.push(x[0]);
        self.e.push(x[2]);
        self.e_dot.push(x[3]);
        self.lambda_dot.push(x[5]);
        if r.flags & flags::SATURATED != 0 {
            self.saturated += 1;
        }
        if r.flags & flags::NON_FINITE != 0 {
            self.non_finite += 1;
        }
        if !x.iter().all(|v| v.is_finite()) || x[2].abs() > 1.5 {
            self.diverged = true;
        }
        self.last = x;
    }

    /// Records so far.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether no record came.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The statistics. `pitch_steps`: whether the pitch reference is scripted (steps are
    /// analysed) or a loop's output (`pd-travel`: rms only).
    pub fn finish(&self, pitch_steps: bool) -> FlightMetrics {
        let ticks = self.t.len() as u64;
        let ratio = |a: u64| {
            if ticks == 0 {
                0.0
            } else {
                a as f64 / ticks as f64
            }
        };
        let level = self.e.iter().position(|e| e.abs() < 0.05);
        FlightMetrics {
            tracking: TrackingSummary {
                pitch: tracking(
                    &self.t,
                    &self.ref_p,
                    &self.p,
                    if pitch_steps { 0.01 } else { f64::INFINITY },
                ),
                elevation_rate: tracking(&self.t, &self.ref_e_dot, &self.e_dot, 0.01),
                travel_rate: tracking(&self.t, &self.ref_lambda_dot, &self.lambda_dot, 0.01),
            },
            max_abs_pitch: self.p.iter().fold(0.0, |m, v| m.max(v.abs())),
            max_abs_elevation: self.e.iter().fold(0.0, |m, v| m.max(v.abs())),
            max_abs_elevation_after_level: level.map_or(f64::NAN, |i| {
                let from = self.t[i] + 1.0;
                self.t
                    .iter()
                    .zip(&self.e)
                    .filter(|(t, _)| **t >= from)
                    .fold(0.0, |m, (_, e)| m.max(e.abs()))
            }),
            level_at_s: level.map_or(f64::NAN, |i| self.t[i]),
            max_elevation_drift: self.drift(),
            saturated_fraction: ratio(self.saturated),
            non_finite_fraction: ratio(self.non_finite),
            final_state: self.last,
            diverged: self.diverged,
        }
    }

    fn drift(&self) -> f64 {
        let Some(&e0) = self.e.first() else {
            return 0.0;
        };
        let mut commanded = e0;
        let mut worst = 0.0f64;
        for (e, r) in self.e.iter().zip(&self.ref_e_dot) {
            worst = worst.max((e - commanded).abs());
            if r.is_finite() {
                commanded += r * self.dt_s;
            }
        }
        worst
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
