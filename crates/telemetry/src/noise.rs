//! What the motors see: the spread of the commanded voltages and how much they change from one
//! tick to the next (audible chatter on the rig, heat, voltage margin lost), from a log's ticks.

use serde::Serialize;

use crate::{TickRecord, flags};

/// The motors' noise over a stretch of ticks, the larger of the two motors' figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorNoise {
    /// Standard deviation of a motor's voltage, V.
    pub std_dev_v: f64,
    /// Rms of a motor's voltage change from one tick to the next, V.
    pub tick_to_tick_rms_v: f64,
    /// Fraction of the ticks on which a motor saturated.
    pub saturated_fraction: f64,
    /// Ticks measured.
    pub ticks: usize,
}

/// The noise of `V_f` and `V_b` over the ticks at or after `from_s` (s). `None` with fewer
/// than two such ticks.
pub fn motor_noise(ticks: &[TickRecord], from_s: f64) -> Option<MotorNoise> {
    let ticks: Vec<&TickRecord> = ticks.iter().filter(|t| t.time_s >= from_s).collect();
    if ticks.len() < 2 {
        return None;
    }
    let n = ticks.len() as f64;
    let stats = |v: &dyn Fn(&TickRecord) -> f64| {
        let mean = ticks.iter().map(|t| v(t)).sum::<f64>() / n;
        let var = ticks.iter().map(|t| (v(t) - mean).powi(2)).sum::<f64>() / n;
        let steps = ticks
            .windows(2)
            .map(|w| (v(w[1]) - v(w[0])).powi(2))
            .sum::<f64>()
            / (n - 1.0);
        (var.sqrt(), steps.sqrt())
    };
    let (sd_f, dd_f) = stats(&|t| t.v_f);
    let (sd_b, dd_b) = stats(&|t| t.v_b);
    let saturated = ticks
        .iter()
        .filter(|t| t.flags & flags::SATURATED != 0)
        .count() as f64;
    Some(MotorNoise {
        std_dev_v: sd_f.max(sd_b),
        tick_to_tick_rms_v: dd_f.max(dd_b),
        saturated_fraction: saturated / n,
        ticks: ticks.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(k: u64, v_f: f64, v_b: f64, saturated: bool) -> TickRecord {
        TickRecord {
            tick: k,
            time_s: k as f64 * 1e-3,
            v_f,
            v_b,
            flags: if saturated { flags::SATURATED } else { 0 },
            ..TickRecord::default()
        }
    }

    #[test]
    fn an_alternating_motor_has_its_spread_and_twice_it_from_tick_to_tick() {
        // V_f alternates 3.5, 3.7: sd 0.1, each step 0.2; V_b is steady.
        let ticks: Vec<_> = (0..1000)
            .map(|k| tick(k, if k % 2 == 0 { 3.5 } else { 3.7 }, 3.6, k % 100 == 0))
            .collect();
        let n = motor_noise(&ticks, 0.0).unwrap();
        assert!((n.std_dev_v - 0.1).abs() < 1e-12, "{n:?}");
        assert!((n.tick_to_tick_rms_v - 0.2).abs() < 1e-12, "{n:?}");
        assert!((n.saturated_fraction - 0.01).abs() < 1e-12, "{n:?}");
        // Only the ticks from 0.5 s count.
        assert_eq!(motor_noise(&ticks, 0.5).unwrap().ticks, 500);
        assert!(motor_noise(&ticks, 5.0).is_none());
    }
}
