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

/// Mixer from `(V_s, V_d)` to per-motor voltages, with per-motor saturation:
/// `V_f = (V_s + V_d)/2`, `V_b = (V_s - V_d)/2`, each clamped to `[min_v, max_v]`.
///
/// Any non-finite `V_s`, `V_d` or motor value gives both motors 0 V and the `non_finite` flag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    /// Lower bound per motor, V.
    pub min_v: f64,
    /// Upper bound per motor, V.
    pub max_v: f64,
}

impl Default for Mixer {
    /// `[-5, 5]` V per motor (the lab's DAC saturation blocks).
    fn default() -> Self {
        Self {
            min_v: -5.0,
            max_v: 5.0,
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
    pub fn blocks(&self, delta_v_s: f64, delta_v_d: f64) -> bool {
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
        let m = Self { min_v, max_v };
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

    fn clip(&self, v: f64) -> (f64, Saturation) {
        if v > self.max_v {
            (self.max_v, Saturation::High)
        } else if v < self.min_v {
            (self.min_v, Saturation::Low)
        } else {
            (v, Saturation::None)
        }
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
        let (front, front_sat) = self.clip(raw.front);
        let (back, back_sat) = self.clip(raw.back);
        Mixed {
            motors: MotorVolts { front, back },
            front: front_sat,
            back: back_sat,
            non_finite: false,
        }
    }
}
