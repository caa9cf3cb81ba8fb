//! The sections of a configuration file, with their defaults. Field docs give units and defaults;
//! `configs/*.toml` repeats them as comments.

use serde::{Deserialize, Serialize};

use crate::{Angle, PoleSpec};

/// The whole file. Every section may be left out.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfigFile {
    /// `[plant]`: the rig's parameters.
    pub plant: PlantSection,
    /// `[lqr]`: the 3-state LQR on `[p, p_dot, e_dot]`.
    pub lqr: LqrSection,
    /// `[lqr_i]`: the 5-state LQR with integral action.
    pub lqr_i: LqrISection,
    /// `[observer]`: the Luenberger observer.
    pub observer: ObserverSection,
    /// `[pd]`: the PD pitch controller and the given elevation PID.
    pub pd: PdSection,
    /// `[travel]`: the travel-rate P controller.
    pub travel: TravelSection,
}

/// `[plant]`. Unset numbers come from the preset; set exactly one of `k_f` and `v_s_star`
/// (neither: `v_s_star = 7.3`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSection {
    /// `"heli-3-10"` (default) or `"heli-1-2"`.
    pub preset: String,
    /// Elevation axis to counterweight, m (preset: 0.46 / 0.40).
    pub l_c: Option<f64>,
    /// Elevation axis to helicopter head, m (preset: 0.66).
    pub l_h: Option<f64>,
    /// Pitch axis to motor, m (preset: 0.175).
    pub l_p: Option<f64>,
    /// Counterweight, kg (preset: 1.92).
    pub m_c: Option<f64>,
    /// Each motor, kg (preset: 0.72 / 0.65).
    pub m_p: Option<f64>,
    /// Gravity, m/s^2 (preset: 9.81).
    pub g: Option<f64>,
    /// Measured motor force constant, N/V.
    pub k_f: Option<f64>,
    /// Measured hover voltage `V_s_star`, V (default 7.3 when `k_f` is not set).
    pub v_s_star: Option<f64>,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            preset: "heli-3-10".to_owned(),
            l_c: None,
            l_h: None,
            l_p: None,
            m_c: None,
            m_p: None,
            g: None,
            k_f: None,
            v_s_star: None,
        }
    }
}

/// `[lqr]`: diagonal weights on `x = [p, p_dot, e_dot]` and `u = [V_s_tilde, V_d]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrSection {
    /// State weights `[q_p, q_p_dot, q_e_dot]` (default `[10, 1, 1000]`, the report's eq. 43).
    pub q: [f64; 3],
    /// Input weights `[r_V_s, r_V_d]` (default `[1, 0.1]`).
    pub r: [f64; 2],
}

impl Default for LqrSection {
    fn default() -> Self {
        Self {
            q: [10.0, 1.0, 1000.0],
            r: [1.0, 0.1],
        }
    }
}

/// `[lqr_i]`: diagonal weights on `x = [p, p_dot, e_dot, gamma, zeta]` and `u`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrISection {
    /// State weights (default `[10, 1, 1000, 0.1, 0.8]`, the report's eq. 47).
    pub q: [f64; 5],
    /// Input weights (default `[0.5, 0.1]`).
    pub r: [f64; 2],
}

impl Default for LqrISection {
    fn default() -> Self {
        Self {
            q: [10.0, 1.0, 1000.0, 0.1, 0.8],
            r: [0.5, 0.1],
        }
    }
}

/// `[observer]`: which angles are measured and where the continuous-time poles of `A - L C` go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverSection {
    /// Measured angles, a subset of `"p"`, `"e"`, `"lambda"` (default all three).
    pub measured: Vec<Angle>,
    /// Six poles, rad/s: numbers or `[re, im]` pairs (default the report's eq. 52:
    /// `[-150, -155, -130, -135, -140, -145]`).
    pub poles: Vec<PoleSpec>,
}

impl Default for ObserverSection {
    fn default() -> Self {
        Self {
            measured: vec![Angle::P, Angle::E, Angle::Lambda],
            poles: [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]
                .into_iter()
                .map(PoleSpec::Real)
                .collect(),
        }
    }
}

/// `[pd]`: `V_d = k_pp (p_c - p) - k_pd p_dot`. Unset gains follow the report's tuned choice
/// `k_pp = 4 / K1`, `k_pd = 2 / K1` for the configured plant.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdSection {
    /// Proportional pitch gain, V/rad (default `4 / K1`, 7.367 on helicopters 3-10).
    pub k_pp: Option<f64>,
    /// Pitch-rate gain, V s/rad (default `2 / K1`, 3.683 on helicopters 3-10).
    pub k_pd: Option<f64>,
}

/// `[travel]`: `p_c = k_rp (lambda_dot_c - lambda_dot)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TravelSection {
    /// Travel-rate gain, rad per rad/s; must be negative (default -1.6, the report's choice).
    pub k_rp: f64,
}

impl Default for TravelSection {
    fn default() -> Self {
        Self { k_rp: -1.6 }
    }
}
