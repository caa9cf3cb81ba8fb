//! Rig parameters, presets and the derived constants.

use std::fmt;

/// A named set of official parameters (the lab's init files).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// Helicopters 3 to 10: `l_c = 0.46 m`, `m_p = 0.72 kg`.
    Heli3To10,
    /// Helicopters 1 and 2: `l_c = 0.40 m`, `m_p = 0.65 kg`.
    Heli1To2,
}

impl Preset {
    /// Every preset, in the order the config lists them.
    pub const ALL: [Preset; 2] = [Preset::Heli3To10, Preset::Heli1To2];

    /// The name used in configs: `"heli-3-10"` or `"heli-1-2"`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Heli3To10 => "heli-3-10",
            Preset::Heli1To2 => "heli-1-2",
        }
    }

    /// Looks a preset up by its config name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The preset's geometry and masses.
    pub fn geometry(self) -> Geometry {
        let (l_c, m_p) = match self {
            Preset::Heli3To10 => (0.46, 0.72),
            Preset::Heli1To2 => (0.40, 0.65),
        };
        Geometry {
            g: 9.81,
            l_c,
            l_h: 0.66,
            l_p: 0.175,
            m_c: 1.92,
            m_p,
        }
    }
}

/// Geometry and masses of a rig (everything but the motor constant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Gravitational acceleration, m/s^2.
    pub g: f64,
    /// Elevation axis to counterweight, m.
    pub l_c: f64,
    /// Elevation axis to helicopter head, m.
    pub l_h: f64,
    /// Pitch axis to each motor, m.
    pub l_p: f64,
    /// Counterweight mass, kg.
    pub m_c: f64,
    /// Mass of each motor, kg.
    pub m_p: f64,
}

impl Geometry {
    /// Net gravity torque the motors must hold at `e = 0`, N m: `g (2 m_p l_h - m_c l_c)`.
    pub fn hover_torque_nm(&self) -> f64 {
        self.g * (2.0 * self.m_p * self.l_h - self.m_c * self.l_c)
    }
}

/// How the motor constant is known: measured directly, or from a measured hover voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Thrust {
    /// `K_f` in N/V.
    MotorConstant(f64),
    /// Measured `V_s_star` in V; `K_f = g (2 m_p l_h - m_c l_c) / (l_h V_s_star)`.
    HoverVoltage(f64),
}

/// A parameter that makes no physical sense.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelError {
    /// The parameter's name as in the config (`m_c`, `k_f`, ...).
    pub parameter: &'static str,
    /// What was wrong.
    pub reason: String,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.parameter, self.reason)
    }
}

impl std::error::Error for ModelError {}

/// Validated rig parameters (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Gravitational acceleration, m/s^2.
    pub g: f64,
    /// Elevation axis to counterweight, m.
    pub l_c: f64,
    /// Elevation axis to helicopter head, m.
    pub l_h: f64,
    /// Pitch axis to each motor, m.
    pub l_p: f64,
    /// Counterweight mass, kg.
    pub m_c: f64,
    /// Mass of each motor, kg.
    pub m_p: f64,
    /// Motor force constant, N/V.
    pub k_f: f64,
}

impl Params {
    /// Validates a geometry and a thrust measurement into parameters.
    ///
    /// # Errors
    /// A non-finite or non-positive length, mass, `g`, `k_f` or `v_s_star`, or a rig whose
    /// counterweight outweighs the head (`g (2 m_p l_h - m_c l_c) <= 0`: it cannot hover with
    /// positive thrust and the model's hover voltage is meaningless).
    pub fn new(geometry: Geometry, thrust: Thrust) -> Result<Self, ModelError> {
        let positive = |parameter: &'static str, value: f64, unit: &str| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ModelError {
                    parameter,
                    reason: format!("must be a positive number of {unit}, got {value}"),
                })
            }
        };
        positive("g", geometry.g, "m/s^2")?;
        positive("l_c", geometry.l_c, "m")?;
        positive("l_h", geometry.l_h, "m")?;
        positive("l_p", geometry.l_p, "m")?;
        positive("m_c", geometry.m_c, "kg")?;
        positive("m_p", geometry.m_p, "kg")?;
        let torque = geometry.hover_torque_nm();
        if torque <= 0.0 {
            return Err(ModelError {
                parameter: "m_c",
                reason: format!(
                    "the counterweight side outweighs the head (g (2 m_p l_h - m_c l_c) = {torque:.4} N m <= 0): the model needs a head-heavy arm"
                ),
            });
        }
        let k_f = match thrust {
            Thrust::MotorConstant(k_f) => {
                positive("k_f", k_f, "N/V")?;
                k_f
            }
            Thrust::HoverVoltage(v) => {
                positive("v_s_star", v, "V")?;
                torque / (geometry.l_h * v)
            }
        };
        Ok(Self {
            g: geometry.g,
            l_c: geometry.l_c,
            l_h: geometry.l_h,
            l_p: geometry.l_p,
            m_c: geometry.m_c,
            m_p: geometry.m_p,
            k_f,
        })
    }

    /// The geometry part of the parameters.
    pub fn geometry(&self) -> Geometry {
        Geometry {
            g: self.g,
            l_c: self.l_c,
            l_h: self.l_h,
            l_p: self.l_p,
            m_c: self.m_c,
            m_p: self.m_p,
        }
    }
}

/// Constants derived from [`Params`] (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// Pitch inertia `2 m_p l_p^2`, kg m^2.
    pub j_p: f64,
    /// Elevation inertia `m_c l_c^2 + 2 m_p l_h^2`, kg m^2.
    pub j_e: f64,
    /// Travel inertia `m_c l_c^2 + 2 m_p (l_h^2 + l_p^2)`, kg m^2.
    pub j_lambda: f64,
    /// `l_p K_f`, N m/V.
    pub l1: f64,
    /// `g (m_c l_c - 2 m_p l_h)`, N m (negative: the head is heavier).
    pub l2: f64,
    /// `l_h K_f`, N m/V.
    pub l3: f64,
    /// `-l_h K_f`, N m/V (positive pitch drives travel negative).
    pub l4: f64,
    /// Hover voltage `-L2 / L3`, V.
    pub v_s_star: f64,
    /// `L1 / J_p`, rad/s^2 per V.
    pub k1: f64,
    /// `L3 / J_e`, rad/s^2 per V.
    pub k2: f64,
    /// `L4 V_s_star / J_lambda`, rad/s^2 per rad (negative).
    pub k3: f64,
}

impl Derived {
    /// Computes the constants from parameters.
    pub fn from_params(p: &Params) -> Self {
        let j_p = 2.0 * p.m_p * p.l_p * p.l_p;
        let j_e = p.m_c * p.l_c * p.l_c + 2.0 * p.m_p * p.l_h * p.l_h;
        let j_lambda = p.m_c * p.l_c * p.l_c + 2.0 * p.m_p * (p.l_h * p.l_h + p.l_p * p.l_p);
        let l1 = p.l_p * p.k_f;
        let l2 = p.g * (p.m_c * p.l_c - 2.0 * p.m_p * p.l_h);
        let l3 = p.l_h * p.k_f;
        let l4 = -p.l_h * p.k_f;
        let v_s_star = -l2 / l3;
        Self {
            j_p,
            j_e,
            j_lambda,
            l1,
            l2,
            l3,
            l4,
            v_s_star,
            k1: l1 / j_p,
            k2: l3 / j_e,
            k3: l4 * v_s_star / j_lambda,
        }
    }
}
