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
/// `jump` is the smallest one-sample change of `r` that counts as a step.
pub fn tracking(t: &[f64], r: &[f64], y: &[f64], jump: f64) -> Tracking {
    let n = t.len().min(r.len()).min(y.len());
    let mut sum_sq = 0.0;
    let mut count = 0usize;
    for i in 0..n {
        let e = y[i] - r[i];
        if e.is_finite() {
            sum_sq += e * e;
            count += 1;
        }
    }
    let rms = if count > 0 {
        (sum_sq / count as f64).sqrt()
    } else {
        f64::NAN
    };
    let changes: Vec<usize> = (1..n).filter(|&i| (r[i] - r[i - 1]).abs() > jump).collect();
    let mut steps = Vec::new();
    for (k, &i0) in changes.iter().enumerate() {
        let (from, target) = (r[i0 - 1], r[i0]);
        // The step lasts while the reference holds its new value: until the next jump, or
        // until it drifts away (a loop took over the reference).
        let next = changes.get(k + 1).copied().unwrap_or(n);
        let end = (i0..next)
            .find(|&i| (r[i] - target).abs() > jump)
            .unwrap_or(next);
        let size = target - from;
        let t0 = t[i0];
        let t_end = if end < n {
            t[end]
        } else {
            t[n - 1] + (t[n - 1] - t[n.saturating_sub(2)])
        };
        let progress = |i: usize| (y[i] - from) / size;
        let t10 = (i0..end).find(|&i| progress(i) >= 0.1).map(|i| t[i]);
        let t90 = (i0..end).find(|&i| progress(i) >= 0.9).map(|i| t[i]);
        let rise_s = match (t10, t90) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        };
        let overshoot = (i0..end).map(|i| progress(i) - 1.0).fold(0.0f64, f64::max);
        let final_error = (i0..end)
            .filter(|&i| t[i] >= t_end - 1.0)
            .map(|i| (y[i] - target).abs())
            .fold(0.0f64, f64::max);
        steps.push(StepMetrics {
            t0,
            from,
            target,
            rise_s,
            overshoot,
            final_error,
            hold_s: t_end - t0,
        });
    }
    Tracking { rms, steps }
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
