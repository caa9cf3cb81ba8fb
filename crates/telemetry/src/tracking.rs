//! Tracking metrics from time series: per-step rise time, overshoot and final error, rms.
//!
//! Steps are found in the reference signal itself: a change larger than a threshold from
//! one tick to the next is a step (scripted references jump; the elevation-angle loop's rate
//! command moves by at most its slew limit per tick and does not count). So the same code
//! serves `heli sim` and the analysis of any log.

use serde::Serialize;

/// One step of a reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepMetrics {
    /// When the reference changed, s.
    pub t0: f64,
    /// The reference before, in the signal's unit.
    pub from: f64,
    /// The new reference.
    pub target: f64,
    /// 10-90 % rise time, s (`None`: the response never reached 90 % before the next step).
    pub rise_s: Option<f64>,
    /// Largest excursion past the target, as a fraction of the step size (0 if none).
    pub overshoot: f64,
    /// Largest |error| over the last second before the next reference change (or the end).
    pub final_error: f64,
    /// How long the reference held, s.
    pub hold_s: f64,
}

/// Tracking of one signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tracking {
    /// Root-mean-square error over the run, in the signal's unit.
    pub rms: f64,
    /// Every step of the reference.
    pub steps: Vec<StepMetrics>,
}

impl Tracking {
    /// Human-readable lines: the rms and one line per step, indented for a summary.
    pub fn to_text(&self, name: &str, unit: &str) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        if self.rms.is_nan() && self.steps.is_empty() {
            let _ = writeln!(out, "  {name}: no reference");
            return out;
        }
        let _ = writeln!(out, "  {name}: rms error {:.4} {unit}", self.rms);
        for s in &self.steps {
            let rise = s.rise_s.map_or("   n/a".to_owned(), |r| format!("{r:6.3}"));
            let _ = writeln!(
                out,
                "    step at {:6.2} s  {:+.3} -> {:+.3} {unit}  rise {rise} s  overshoot {:5.1} %  final error {:.4} {unit}",
                s.t0,
                s.from,
                s.target,
                100.0 * s.overshoot,
                s.final_error
            );
        }
        out
    }
}

/// Analyses a sampled reference `r` and response `y` at times `t` (equal lengths).
/// `jump` is the smallest one-sample change of `r` that counts as a step. The same analysis
/// as [`TrackingAccumulator`], over slices.
pub fn tracking(t: &[f64], r: &[f64], y: &[f64], jump: f64) -> Tracking {
    let mut acc = TrackingAccumulator::new(jump);
    for ((&t, &r), &y) in t.iter().zip(r).zip(y) {
        acc.push(t, r, y);
    }
    acc.finish()
}

/// Only this much of a step's end decides its final error, s.
const FINAL_WINDOW_S: f64 = 1.0;

/// A step whose window is still open.
#[derive(Debug, Clone)]
struct OpenStep {
    t0: f64,
    from: f64,
    target: f64,
    t10: Option<f64>,
    t90: Option<f64>,
    overshoot: f64,
    /// `(t, |y - target|)` of the step's samples: at least its last [`FINAL_WINDOW_S`].
    recent: RecentErrors,
}

/// A step's `(t, |y - target|)` samples in a ring that keeps every sample of the last
/// [`FINAL_WINDOW_S`]: rather than overwrite one still inside it, the ring doubles. So its
/// size follows the sample rate (1,024 holds a second at 1 kHz), not the step's length, and a
/// sample is a store and one compare (a `VecDeque` window was popped and pushed every
/// sample). With times that only grow, it gives the same final error as any store of every
/// sample: the samples it let go are older than a second before a later sample, so before
/// the window of the step's end.
#[derive(Debug, Clone)]
struct RecentErrors {
    /// A power of two long; slot `pushed % len` is the next sample's.
    ring: Vec<(f64, f64)>,
    /// Samples of this step so far.
    pushed: usize,
}

impl RecentErrors {
    /// Enough for a second at 1 kHz.
    const FIRST_LEN: usize = 1024;

    fn new() -> Self {
        Self {
            ring: vec![(f64::NAN, 0.0); Self::FIRST_LEN],
            pushed: 0,
        }
    }

    /// Empty again, for the next step (the ring's memory kept).
    fn cleared(mut self) -> Self {
        self.pushed = 0;
        self
    }

    #[inline]
    fn push(&mut self, t: f64, error: f64) {
        let mut slot = self.pushed & (self.ring.len() - 1);
        // The slot's sample (the oldest, once the ring is full) inside the window: keep it.
        if self.pushed >= self.ring.len() && self.ring[slot].0 >= t - FINAL_WINDOW_S {
            slot = self.grow();
        }
        self.ring[slot] = (t, error);
        self.pushed += 1;
    }

    /// Doubles the ring, the samples in order from slot 0; returns the next sample's slot.
    #[cold]
    #[inline(never)]
    fn grow(&mut self) -> usize {
        let len = self.ring.len();
        let oldest = self.pushed & (len - 1);
        self.ring.rotate_left(oldest);
        self.ring.resize(2 * len, (f64::NAN, 0.0));
        // Renumbered: the `len` samples are slots 0..len, and `pushed` counts on from there
        // modulo the new length.
        self.pushed = len;
        len
    }

    /// The largest error of the samples at `from` or later (0 if none).
    fn max_since(&self, from: f64) -> f64 {
        let kept = self.pushed.min(self.ring.len());
        let newest = self.pushed;
        (newest - kept..newest)
            .map(|k| self.ring[k & (self.ring.len() - 1)])
            .filter(|&(t, _)| t >= from)
            .fold(0.0f64, |m, (_, e)| m.max(e))
    }
}

impl OpenStep {
    fn observe(&mut self, t: f64, y: f64) {
        let progress = (y - self.from) / (self.target - self.from);
        if self.t10.is_none() && progress >= 0.1 {
            self.t10 = Some(t);
        }
        if self.t90.is_none() && progress >= 0.9 {
            self.t90 = Some(t);
        }
        // Never NaN (it starts at 0): `max`, by a compare.
        crate::stats::raise_to(&mut self.overshoot, progress - 1.0);
        self.recent.push(t, (y - self.target).abs());
    }

    /// The step's metrics, its window ending at `t_end` (the first sample after it).
    fn close(&self, t_end: f64) -> StepMetrics {
        StepMetrics {
            t0: self.t0,
            from: self.from,
            target: self.target,
            rise_s: match (self.t10, self.t90) {
                (Some(a), Some(b)) => Some(b - a),
                _ => None,
            },
            overshoot: self.overshoot,
            final_error: self.recent.max_since(t_end - FINAL_WINDOW_S),
            hold_s: t_end - self.t0,
        }
    }
}

/// Tracking of a signal against its reference, one sample at a time, in memory that does not
/// grow with the run (only with the number of steps): rms error, and per step (a change of the
/// reference larger than `jump` from one sample to the next) the 10-90 % rise time, the
/// overshoot and the final error (the largest error over the step's last second). A step
/// lasts while the reference holds its new value: until the next jump, or until it drifts
/// away (a loop took over the reference).
#[derive(Debug, Clone)]
pub struct TrackingAccumulator {
    jump: f64,
    sum_sq: f64,
    count: u64,
    previous: Option<(f64, f64)>,
    last_dt: f64,
    open: Option<OpenStep>,
    steps: Vec<StepMetrics>,
}

impl TrackingAccumulator {
    /// An empty analysis; `jump`: the smallest one-sample change of the reference that is a
    /// step (`f64::INFINITY`: rms only).
    pub fn new(jump: f64) -> Self {
        Self {
            jump,
            sum_sq: 0.0,
            count: 0,
            previous: None,
            last_dt: 0.0,
            open: None,
            steps: Vec::new(),
        }
    }

    /// The sample at time `t`: reference `r`, response `y`.
    #[inline]
    pub fn push(&mut self, t: f64, r: f64, y: f64) {
        let e = y - r;
        if e.is_finite() {
            self.sum_sq += e * e;
            self.count += 1;
        }
        if let Some((t_prev, r_prev)) = self.previous {
            self.last_dt = t - t_prev;
            let change = (r - r_prev).abs() > self.jump;
            let drifted = self
                .open
                .as_ref()
                .is_some_and(|step| (r - step.target).abs() > self.jump);
            if change || drifted {
                self.step_changed(t, r_prev, r, change);
            }
        }
        if let Some(step) = self.open.as_mut() {
            step.observe(t, y);
        }
        self.previous = Some((t, r));
    }

    /// The reference jumped (`change`: a new step from `r_prev` to `r` at `t`) or drifted
    /// from the open step's target: the open step closes. Out of line (a step is rare).
    #[inline(never)]
    fn step_changed(&mut self, t: f64, r_prev: f64, r: f64, change: bool) {
        let mut recent = None;
        if let Some(step) = self.open.take() {
            self.steps.push(step.close(t));
            recent = Some(step.recent.cleared());
        }
        if change {
            self.open = Some(OpenStep {
                t0: t,
                from: r_prev,
                target: r,
                t10: None,
                t90: None,
                overshoot: 0.0,
                recent: recent.unwrap_or_else(RecentErrors::new),
            });
        }
    }

    /// The analysis of the samples so far (a step still open ends one sample period after
    /// the last sample).
    pub fn finish(&self) -> Tracking {
        let mut steps = self.steps.clone();
        if let (Some(step), Some((t_last, _))) = (&self.open, self.previous) {
            steps.push(step.close(t_last + self.last_dt));
        }
        Tracking {
            rms: self.rms(),
            steps,
        }
    }

    /// The rms alone, no step analysed: what an accumulator with an infinite `jump` would
    /// finish with (the rms does not depend on `jump`).
    pub fn finish_rms(&self) -> Tracking {
        Tracking {
            rms: self.rms(),
            steps: Vec::new(),
        }
    }

    fn rms(&self) -> f64 {
        if self.count > 0 {
            (self.sum_sq / self.count as f64).sqrt()
        } else {
            f64::NAN
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_first_order_step_has_its_textbook_numbers() {
        // y = 1 - exp(-t/tau) from t0 = 1 s: 10-90 % rise = tau ln 9, no overshoot.
        let tau = 0.5;
        let dt = 1e-3;
        let t: Vec<f64> = (0..6000).map(|i| i as f64 * dt).collect();
        let r: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 1.0 { 2.0 } else { 0.0 })
            .collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t >= 1.0 {
                    2.0 * (1.0 - (-(t - 1.0) / tau).exp())
                } else {
                    0.0
                }
            })
            .collect();
        let m = tracking(&t, &r, &y, 0.01);
        assert_eq!(m.steps.len(), 1);
        let s = m.steps[0];
        assert!((s.t0 - 1.0).abs() < 1e-9);
        assert!((s.rise_s.unwrap() - tau * 9f64.ln()).abs() < 2e-3, "{s:?}");
        assert_eq!(s.overshoot, 0.0);
        // Last second before the end (t = 5..6 s): error 2 exp(-8) at most.
        assert!(
            (s.final_error - 2.0 * (-8.0f64).exp()).abs() < 1e-4,
            "{s:?}"
        );
    }

    #[test]
    fn overshoot_is_a_fraction_of_the_step_both_ways() {
        let t: Vec<f64> = (0..5).map(f64::from).collect();
        let r = [0.0, -1.0, -1.0, -1.0, -1.0];
        let y = [0.0, -0.5, -1.2, -1.0, -1.0];
        let m = tracking(&t, &r, &y, 0.01);
        assert!((m.steps[0].overshoot - 0.2).abs() < 1e-12);
    }

    #[test]
    fn slow_ramps_are_not_steps() {
        let t: Vec<f64> = (0..1000).map(|i| f64::from(i) * 1e-3).collect();
        let r: Vec<f64> = t.iter().map(|&t| t * 0.5).collect();
        assert!(tracking(&t, &r, &r, 0.01).steps.is_empty());
    }
}

#[cfg(test)]
mod window_tests {
    use super::*;

    #[test]
    fn a_step_ends_where_its_reference_stops_holding() {
        let t: Vec<f64> = (0..4000).map(|i| f64::from(i) * 1e-3).collect();
        // 0 -> 1 at 1 s, held to 2 s, then a slow ramp (a loop's command) to the end.
        let r: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    0.0
                } else if t < 2.0 {
                    1.0
                } else {
                    1.0 - 0.5 * (t - 2.0)
                }
            })
            .collect();
        let y = r.clone();
        let m = tracking(&t, &r, &y, 0.01);
        assert_eq!(m.steps.len(), 1);
        assert!((m.steps[0].hold_s - 1.02).abs() < 0.01, "{:?}", m.steps[0]);
        assert!(m.steps[0].final_error < 0.011, "{:?}", m.steps[0]);
    }
}

#[cfg(test)]
mod recent_errors_tests {
    use super::*;

    /// A small deterministic sequence in [0, 1).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn the_ring_keeps_the_window_at_any_sample_rate() {
        // Sample rates from 100 Hz to 10 kHz (the ring doubles past 1,024 a second), gaps,
        // steps of a few seconds: the largest error over the last second before
        // any end at or after the last sample is every sample's, bit for bit.
        let mut seed = 7;
        for &rate_hz in &[100.0, 1000.0, 4000.0, 10_000.0] {
            let mut ring = RecentErrors::new();
            let mut all: Vec<(f64, f64)> = Vec::new();
            let mut t = 0.0;
            for step in 0..4 {
                if step > 0 {
                    ring = ring.cleared();
                    all.clear();
                }
                let n = (2.5 * rate_hz) as usize + step * 37;
                for _ in 0..n {
                    // Mostly the rate, now and then a gap of up to 50 periods.
                    let gap = if lcg(&mut seed) < 0.01 { 50.0 } else { 1.0 };
                    t += gap * lcg(&mut seed).mul_add(0.2, 0.9) / rate_hz;
                    let e = if lcg(&mut seed) < 0.001 {
                        f64::NAN
                    } else {
                        lcg(&mut seed)
                    };
                    ring.push(t, e);
                    all.push((t, e));
                    // Every sample's push, every 61st sample's window (and the step's last).
                    if !all.len().is_multiple_of(61) && all.len() != n {
                        continue;
                    }
                    for end in [t, t + 0.5 / rate_hz, t + 1e-3] {
                        let from = end - FINAL_WINDOW_S;
                        // The times grow: from the newest back to the first one before `from`.
                        let want = all
                            .iter()
                            .rev()
                            .take_while(|&&(ts, _)| ts >= from)
                            .fold(0.0f64, |m, &(_, e)| m.max(e));
                        assert_eq!(
                            ring.max_since(from).to_bits(),
                            want.to_bits(),
                            "{rate_hz} Hz, step {step}, t {t}"
                        );
                    }
                }
            }
            // At 4 and 10 kHz (the gaps lower the mean rate by a third) a second no longer
            // fits the first ring: it grew, and the comparisons above held across it.
            let grown = ring.ring.len() > RecentErrors::FIRST_LEN;
            assert_eq!(grown, rate_hz > 2000.0, "{rate_hz} Hz: {}", ring.ring.len());
        }
    }

    #[test]
    fn a_step_at_4_khz_keeps_its_last_second() {
        // 4 kHz, a step held 3 s: the error's largest value comes 0.9 s before the end, so a
        // ring that had kept 1,024 samples (0.26 s) would miss it.
        let dt = 1.0 / 4000.0;
        let t: Vec<f64> = (0..20_000).map(|i| f64::from(i) * dt).collect();
        let r: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 1.0 { 1.0 } else { 0.0 })
            .collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    0.0
                } else if (4.1..4.1 + dt).contains(&t) {
                    1.25
                } else {
                    1.0
                }
            })
            .collect();
        let m = tracking(&t, &r, &y, 0.01);
        assert_eq!(m.steps.len(), 1);
        assert_eq!(m.steps[0].final_error, 0.25, "{:?}", m.steps[0]);
    }
}

#[cfg(test)]
mod rms_tests {
    use super::*;

    #[test]
    fn the_rms_alone_is_an_infinite_jumps_analysis() {
        // Steps, a ramp, non-finite samples: the rms does not depend on `jump`.
        let t: Vec<f64> = (0..3000).map(|i| f64::from(i) * 1e-3).collect();
        let r: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    0.0
                } else if t < 2.0 {
                    0.4
                } else {
                    0.4 - t
                }
            })
            .collect();
        let y: Vec<f64> = t
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                if i % 97 == 0 {
                    f64::NAN
                } else {
                    (3.0 * t).sin()
                }
            })
            .collect();
        let mut stepped = TrackingAccumulator::new(0.01);
        let mut infinite = TrackingAccumulator::new(f64::INFINITY);
        for i in 0..t.len() {
            stepped.push(t[i], r[i], y[i]);
            infinite.push(t[i], r[i], y[i]);
        }
        assert!(!stepped.finish().steps.is_empty());
        assert_eq!(stepped.finish_rms(), infinite.finish());
        assert_eq!(
            stepped.finish_rms().rms.to_bits(),
            stepped.finish().rms.to_bits()
        );
        assert!(TrackingAccumulator::new(0.01).finish_rms().rms.is_nan());
    }
}
