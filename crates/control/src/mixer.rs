//! Motor mixing and saturation.

use heli_model::MotorVolts;

use crate::error::{SettingsError, finite};

/// Whether a motor voltage was clipped, and at which bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Saturation {
    /// Within the bounds.
    #[default]
    None,
    /// Clipped at the lower bound (the command asked for less).
    Low,
    /// Clipped at the upper bound (the command asked for more).
    High,
}

impl Saturation {
    /// `true` when clipped.
    pub fn is_saturated(self) -> bool {
        self != Saturation::None
    }

    /// `true` if a change `delta` of the commanded voltage would push further into this
    /// saturation (or `delta` is not finite).
    pub fn blocks(self, delta: f64) -> bool {
        match self {
            Saturation::None => !delta.is_finite(),
            Saturation::Low => delta < 0.0 || delta.is_nan(),
            Saturation::High => delta > 0.0 || delta.is_nan(),
        }
    }
}

/// What gives way when a command does not fit within the motors' bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SaturationPriority {
    /// Each motor clamped on its own (the lab's saturation blocks): a clipped motor changes
    /// `V_d` as well as `V_s`, so a rig near its limit loses the pitch with the lift.
    #[default]
    PerMotor,
    /// The pitch first: `V_d` is kept (bounded only by the motors' range) and `V_s` moves
    /// into the range where both motors fit. A rig short of lift sinks level instead of
    /// tumbling.
    Pitch,
}

/// Mixer from `(V_s, V_d)` to per-motor voltages: `V_f = (V_s + V_d)/2`,
/// `V_b = (V_s - V_d)/2`, each within `[min_v, max_v]`, saturated as `priority` says.
///
/// Any non-finite `V_s`, `V_d` or motor value gives both motors 0 V and the `non_finite` flag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    /// Lower bound per motor, V.
    pub min_v: f64,
    /// Upper bound per motor, V.
    pub max_v: f64,
    /// What gives way when the command does not fit.
    pub priority: SaturationPriority,
}

impl Default for Mixer {
    /// `[-5, 5]` V per motor (the lab's DAC saturation blocks), clamped per motor.
    fn default() -> Self {
        Self {
            min_v: -5.0,
            max_v: 5.0,
            priority: SaturationPriority::PerMotor,
        }
    }
}

/// The mixer's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mixed {
    /// The voltages to apply (after saturation, or 0 V on a fault), V.
    pub motors: MotorVolts,
    /// Front motor clipping.
    pub front: Saturation,
    /// Back motor clipping.
    pub back: Saturation,
    /// With [`SaturationPriority::Pitch`]: `V_s` moved to fit (`None` when per motor).
    pub sum: Saturation,
    /// With [`SaturationPriority::Pitch`]: `V_d` beyond the motors' range, clipped (`None`
    /// when per motor).
    pub diff: Saturation,
    /// A non-finite input or intermediate value: motors are 0 V.
    pub non_finite: bool,
}

impl Mixed {
    /// `true` if either motor was clipped.
    pub fn saturated(&self) -> bool {
        self.front.is_saturated() || self.back.is_saturated()
    }

    /// `true` if a change `(delta_v_s, delta_v_d)` of the command would push a clipped motor
    /// further into its saturation (or the state is a fault).
    ///
    /// With the pitch first, the sum and the difference saturate on their own: a change of
    /// `V_d` within the motors' range is applied (it moves `V_s`, not the pitch), so only the
    /// saturated one of the two blocks.
    pub fn blocks(&self, delta_v_s: f64, delta_v_d: f64) -> bool {
        if self.sum.is_saturated() || self.diff.is_saturated() {
            return self.non_finite || self.sum.blocks(delta_v_s) || self.diff.blocks(delta_v_d);
        }
        self.non_finite
            || self.front.blocks(0.5 * (delta_v_s + delta_v_d))
            || self.back.blocks(0.5 * (delta_v_s - delta_v_d))
    }
}

impl Mixer {
    /// A mixer with bounds `min_v < max_v` (V).
    ///
    /// # Errors
    /// Non-finite bounds or `min_v >= max_v`.
    pub fn new(min_v: f64, max_v: f64) -> Result<Self, SettingsError> {
        let m = Self {
            min_v,
            max_v,
            priority: SaturationPriority::PerMotor,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks the bounds.
    ///
    /// # Errors
    /// Non-finite bounds or `min_v >= max_v`.
    pub fn validate(&self) -> Result<(), SettingsError> {
        finite("mixer.min_v", self.min_v)?;
        finite("mixer.max_v", self.max_v)?;
        if self.min_v >= self.max_v {
            return Err(SettingsError::new(
                "mixer.max_v",
                "must be greater than min_v",
            ));
        }
        Ok(())
    }

    /// The same bounds with another priority.
    pub fn with_priority(self, priority: SaturationPriority) -> Self {
        Self { priority, ..self }
    }

    fn clip(&self, v: f64) -> (f64, Saturation) {
        clip(v, self.min_v, self.max_v)
    }

    /// Mixes `V_s` and `V_d` (V) into saturated motor voltages.
    pub fn mix(&self, v_s: f64, v_d: f64) -> Mixed {
        let raw = MotorVolts::from_sum_diff(v_s, v_d);
        if !(v_s.is_finite() && v_d.is_finite() && raw.front.is_finite() && raw.back.is_finite()) {
            return Mixed {
                non_finite: true,
                ..Mixed::default()
            };
        }
        let (front_sat, back_sat) = (self.clip(raw.front).1, self.clip(raw.back).1);
        let (fitted, sum, diff) = match self.priority {
            SaturationPriority::PerMotor => (raw, Saturation::None, Saturation::None),
            SaturationPriority::Pitch => {
                // |V_d| up to the motors' range; then V_s within
                // [2 min_v + |V_d|, 2 max_v - |V_d|], where both motors fit.
                let range = self.max_v - self.min_v;
                let (v_d, diff) = clip(v_d, -range, range);
                let (v_s, sum) = clip(
                    v_s,
                    2.0 * self.min_v + v_d.abs(),
                    2.0 * self.max_v - v_d.abs(),
                );
                (MotorVolts::from_sum_diff(v_s, v_d), sum, diff)
            }
        };
        // Per motor: the clamp itself; with the pitch first, rounding may have put a motor
        // an ulp outside.
        Mixed {
            motors: MotorVolts {
                front: self.clip(fitted.front).0,
                back: self.clip(fitted.back).0,
            },
            front: front_sat,
            back: back_sat,
            sum,
            diff,
            non_finite: false,
        }
    }
}

fn clip(v: f64, lo: f64, hi: f64) -> (f64, Saturation) {
    if v > hi {
        (hi, Saturation::High)
    } else if v < lo {
        (lo, Saturation::Low)
    } else {
        (v, Saturation::None)
    }
}
