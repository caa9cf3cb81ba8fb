//! [`MotorCheck`]: short low-voltage pulses per motor, to check wiring and direction.

use heli_control::Measurement;
use heli_hal::{MotorVolts, RigSample};

use crate::Procedure;

/// A motor of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotorName {
    /// The front motor: alone, it pitches the head front up (`p` grows).
    Front,
    /// The back motor: alone, it pitches the head front down.
    Back,
}

impl MotorName {
    /// `"front"` or `"back"`.
    pub fn name(self) -> &'static str {
        match self {
            MotorName::Front => "front",
            MotorName::Back => "back",
        }
    }

    /// The sign of the pitch change a correctly wired motor gives.
    fn pitch_sign(self) -> f64 {
        match self {
            MotorName::Front => 1.0,
            MotorName::Back => -1.0,
        }
    }
}

/// What one pulse showed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PulseVerdict {
    /// The pitch moved the way this motor should move it.
    Right,
    /// The pitch moved the other way: wires swapped, propeller reversed, or a wrong pitch
    /// encoder sign.
    Wrong,
    /// Too little motion to tell (expected at low voltage with the head on the table).
    TooLittle,
}

/// One pulse's motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseResult {
    /// Which motor.
    pub motor: MotorName,
    /// The largest pitch change from rest (by magnitude, with its sign), rad.
    pub pitch_change_rad: f64,
    /// The largest elevation rise from rest, rad.
    pub elevation_rise_rad: f64,
    /// What it says.
    pub verdict: PulseVerdict,
}

/// Pitch change below which a pulse cannot tell the direction, rad.
const TOO_LITTLE_RAD: f64 = 0.01;

/// Four pulses (front, back, front, back), each motor alone at `volts` for `pulse_s`, then
/// `pause_s` at 0 V, judging each by the pitch it moved.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorCheck {
    volts: f64,
    pulse_s: f64,
    pause_s: f64,
    rest: Option<Measurement>,
    results: [Option<PulseResult>; 4],
    /// `(pitch max, pitch min, elevation max)` changes of the pulse under way.
    current: (f64, f64, f64),
}

const ORDER: [MotorName; 4] = [
    MotorName::Front,
    MotorName::Back,
    MotorName::Front,
    MotorName::Back,
];

impl MotorCheck {
    /// Pulses at `volts` (V) for `pulse_s`, each followed by `pause_s` (s).
    pub fn new(volts: f64, pulse_s: f64, pause_s: f64) -> Self {
        Self {
            volts,
            pulse_s,
            pause_s,
            rest: None,
            results: [None; 4],
            current: (0.0, 0.0, 0.0),
        }
    }

    /// The pulses' voltage, V.
    pub fn volts(&self) -> f64 {
        self.volts
    }

    /// Each pulse's length, s.
    pub fn pulse_s(&self) -> f64 {
        self.pulse_s
    }

    /// The pulse under way at `t_s` (its index and motor), if any.
    pub fn pulse_at(&self, t_s: f64) -> Option<(usize, MotorName)> {
        let k = (t_s / (self.pulse_s + self.pause_s)).floor();
        (k >= 0.0 && k < ORDER.len() as f64).then(|| (k as usize, ORDER[k as usize]))
    }

    /// The pulses judged so far, in order.
    pub fn results(&self) -> impl Iterator<Item = &PulseResult> {
        self.results.iter().flatten()
    }

    /// The motors that moved the pitch the wrong way.
    pub fn wrong(&self) -> impl Iterator<Item = MotorName> + '_ {
        self.results()
            .filter(|r| r.verdict == PulseVerdict::Wrong)
            .map(|r| r.motor)
    }

    fn judge(&mut self, k: usize) {
        let motor = ORDER[k];
        let (dp_max, dp_min, de_max) = self.current;
        let dp = if dp_max >= -dp_min { dp_max } else { dp_min };
        let verdict = if dp.abs() < TOO_LITTLE_RAD {
            PulseVerdict::TooLittle
        } else if dp.signum() == motor.pitch_sign() {
            PulseVerdict::Right
        } else {
            PulseVerdict::Wrong
        };
        self.results[k] = Some(PulseResult {
            motor,
            pitch_change_rad: dp,
            elevation_rise_rad: de_max,
            verdict,
        });
        self.current = (0.0, 0.0, 0.0);
    }
}

impl Procedure for MotorCheck {
    fn moves_motors(&self) -> bool {
        true
    }

    fn step(&mut self, t_s: f64, _sample: &RigSample, m: &Measurement) -> Option<MotorVolts> {
        let rest = *self.rest.get_or_insert(*m);
        let cycle = self.pulse_s + self.pause_s;
        // Judge every pulse whose pause has ended.
        for k in 0..ORDER.len() {
            if self.results[k].is_none() && t_s >= (k + 1) as f64 * cycle {
                self.judge(k);
            }
        }
        let (k, motor) = self.pulse_at(t_s)?;
        let (dp_max, dp_min, de_max) = &mut self.current;
        *dp_max = dp_max.max(m.p_rad - rest.p_rad);
        *dp_min = dp_min.min(m.p_rad - rest.p_rad);
        *de_max = de_max.max(m.e_rad - rest.e_rad);
        let on = t_s - k as f64 * cycle < self.pulse_s;
        Some(match (on, motor) {
            (false, _) => MotorVolts::ZERO,
            (true, MotorName::Front) => MotorVolts::new(self.volts, 0.0),
            (true, MotorName::Back) => MotorVolts::new(0.0, self.volts),
        })
    }

    fn stop(&mut self) -> bool {
        false
    }
}
