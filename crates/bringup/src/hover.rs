//! The report's identification of the hover voltage `V_s_star`, as a pure state machine.
//!
//! [`HoverId`] raises `V_s` slowly with the pitch held level by a PD loop until the arm comes
//! up to level (`e = 0`), then holds it there with the elevation PID (whose integrator finds
//! the voltage exactly), averages `V_s` over a window once the arm is still, and lands by
//! walking the elevation reference down to the table. At `p = 0`, `e = 0`, at rest, the lift
//! balances the gravity torque: `K_f l_h V_s_star = g (2 m_p l_h - m_c l_c)`, which gives `K_f`.

use heli_control::{DerivativeFilter, Measurement, SettingsError};
use heli_hal::{MotorVolts, RigSample};
use heli_model::{Geometry, Params, Thrust};

use crate::Procedure;

/// How the identification flies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverIdSettings {
    /// Loop period, s.
    pub dt_s: f64,
    /// Pitch PD: `V_d = -k_pp p - k_pd p_dot`, V/rad and V s/rad.
    pub k_pp: f64,
    /// See `k_pp`.
    pub k_pd: f64,
    /// Elevation PID around the level voltage: V/rad, V/(rad s), V s/rad.
    pub k_ep: f64,
    /// See `k_ep`.
    pub k_ei: f64,
    /// See `k_ep`.
    pub k_ed: f64,
    /// `V_s` the ramp starts from, V (below lift-off).
    pub start_v_s: f64,
    /// Ramp rate of `V_s`, V/s.
    pub ramp_v_per_s: f64,
    /// Highest `V_s` the ramp may reach before giving up, V.
    pub max_v_s: f64,
    /// Motor limits, V per motor.
    pub motor_min_v: f64,
    /// See `motor_min_v`.
    pub motor_max_v: f64,
    /// "Still and level": `|e|` and `|e_dot|` within these, rad and rad/s...
    pub level_band_rad: f64,
    /// See `level_band_rad`.
    pub still_band_rad_per_s: f64,
    /// ... for this long before measuring, s.
    pub settle_s: f64,
    /// Averaging window of `V_s`, s.
    pub measure_s: f64,
    /// Elevation of the table, rad (the landing's end).
    pub table_elevation_rad: f64,
    /// Descent rate of the landing's reference, rad/s.
    pub descend_rad_per_s: f64,
    /// Motors ramp to 0 over this long after touching down, s.
    pub motor_ramp_s: f64,
    /// The whole identification's time limit, s.
    pub timeout_s: f64,
}

/// Where the identification is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoverPhase {
    /// Raising `V_s` toward lift-off and level.
    Ramp,
    /// Holding level, waiting for the arm to be still.
    Settle,
    /// Holding level, averaging `V_s`.
    Measure,
    /// Walking the elevation reference down to the table.
    Descend,
    /// Motors ramping to 0 on the table.
    Spindown,
    /// Motors at 0; [`HoverId::result`] tells how it went.
    Done,
}

impl HoverPhase {
    /// A lower-case name for messages.
    pub fn name(self) -> &'static str {
        match self {
            HoverPhase::Ramp => "ramp",
            HoverPhase::Settle => "settle",
            HoverPhase::Measure => "measure",
            HoverPhase::Descend => "descend",
            HoverPhase::Spindown => "spin-down",
            HoverPhase::Done => "done",
        }
    }
}

/// Why no `V_s_star` came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoverIdError {
    /// The ramp reached `max_v_s` and the arm never came level.
    NeverLevel,
    /// The arm did not settle within the time limit.
    NeverStill,
    /// Stopped from outside ([`HoverId::abort`]) before the measurement was complete.
    Aborted,
}

impl core::fmt::Display for HoverIdError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            HoverIdError::NeverLevel => {
                "the arm never came level before V_s reached its limit (motors, wiring, elevation offset?)"
            }
            HoverIdError::NeverStill => "the arm did not hold still at level within the time limit",
            HoverIdError::Aborted => "stopped before the measurement was complete",
        })
    }
}

/// The measured hover voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverResult {
    /// Mean `V_s` over the window, V.
    pub v_s_star: f64,
    /// Its standard deviation over the window, V.
    pub v_s_sd: f64,
    /// Mean elevation over the window, rad (near 0).
    pub mean_elevation_rad: f64,
    /// Samples averaged.
    pub samples: u64,
}

/// The hover-voltage identification (see the module docs). Allocation-free.
#[derive(Debug, Clone)]
pub struct HoverId {
    s: HoverIdSettings,
    rates: DerivativeFilter,
    /// Slow rates (5 rad/s) for deciding the arm is still: encoder noise through the control
    /// filter is a few hundredths of a rad/s.
    slow: DerivativeFilter,
    phase: HoverPhase,
    time_s: f64,
    phase_since_s: f64,
    ramp_v_s: f64,
    level_v_s: f64,
    integral_v: f64,
    e_ref: f64,
    still_since_s: Option<f64>,
    sum: f64,
    sum_sq: f64,
    sum_e: f64,
    n: u64,
    spindown_from: (f64, f64),
    result: Option<Result<HoverResult, HoverIdError>>,
    last_v_s: f64,
    last_e: f64,
    started: bool,
}

impl HoverId {
    /// A new identification, in [`HoverPhase::Ramp`].
    ///
    /// # Errors
    /// A non-positive period.
    pub fn new(settings: HoverIdSettings) -> Result<Self, SettingsError> {
        Ok(Self {
            s: settings,
            rates: DerivativeFilter::new(
                DerivativeFilter::DEFAULT_CUTOFF_RAD_PER_S,
                settings.dt_s,
            )?,
            slow: DerivativeFilter::new(5.0, settings.dt_s)?,
            phase: HoverPhase::Ramp,
            time_s: 0.0,
            phase_since_s: 0.0,
            ramp_v_s: settings.start_v_s,
            level_v_s: 0.0,
            integral_v: 0.0,
            e_ref: 0.0,
            still_since_s: None,
            sum: 0.0,
            sum_sq: 0.0,
            sum_e: 0.0,
            n: 0,
            spindown_from: (0.0, 0.0),
            result: None,
            last_v_s: 0.0,
            last_e: f64::NAN,
            started: false,
        })
    }

    /// The phase.
    pub fn phase(&self) -> HoverPhase {
        self.phase
    }

    /// Time since the start, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The last `V_s` commanded, V.
    pub fn v_s(&self) -> f64 {
        self.last_v_s
    }

    /// The last measured elevation, rad.
    pub fn elevation_rad(&self) -> f64 {
        self.last_e
    }

    /// The outcome, once known (it is known before the landing ends).
    pub fn result(&self) -> Option<Result<HoverResult, HoverIdError>> {
        self.result
    }

    /// Land now (a stop request, a failsafe that still allows landing). Keeps a result
    /// already measured.
    pub fn abort(&mut self) {
        if self.result.is_none() {
            self.result = Some(Err(HoverIdError::Aborted));
        }
        if matches!(
            self.phase,
            HoverPhase::Ramp | HoverPhase::Settle | HoverPhase::Measure
        ) {
            self.start_descent(None);
        }
    }

    fn go(&mut self, phase: HoverPhase) {
        self.phase = phase;
        self.phase_since_s = self.time_s;
    }

    fn start_descent(&mut self, e: Option<f64>) {
        if let Some(e) = e {
            self.e_ref = e;
        }
        self.go(HoverPhase::Descend);
    }

    /// One tick with the measured angles (rad, offsets applied); returns the motor voltages.
    pub fn step(&mut self, measured: &Measurement) -> MotorVolts {
        let s = self.s;
        self.last_e = measured.e_rad;
        if !self.started {
            self.rates.reset(measured);
            self.slow.reset(measured);
            self.started = true;
        } else {
            self.time_s += s.dt_s;
        }
        let x = self.rates.update(measured);
        let e_dot_slow = self.slow.update(measured)[3];
        let (p, p_dot, e, e_dot) = (x[0], x[1], x[2], x[3]);
        if self.time_s > s.timeout_s
            && matches!(
                self.phase,
                HoverPhase::Ramp | HoverPhase::Settle | HoverPhase::Measure
            )
        {
            self.result.get_or_insert(Err(HoverIdError::NeverStill));
            self.start_descent(Some(e));
        }
        let v_d = -s.k_pp * p - s.k_pd * p_dot;
        let hold = |this: &mut Self, e_ref: f64| {
            let err = e_ref - e;
            this.integral_v += s.k_ei * err * s.dt_s;
            this.level_v_s + s.k_ep * err - s.k_ed * e_dot + this.integral_v
        };
        let v_s = match self.phase {
            HoverPhase::Ramp => {
                self.ramp_v_s += s.ramp_v_per_s * s.dt_s;
                if e >= 0.0 {
                    // Level: from here the PID holds it, starting from the voltage that got it
                    // there.
                    self.level_v_s = self.ramp_v_s;
                    self.integral_v = 0.0;
                    self.go(HoverPhase::Settle);
                } else if self.ramp_v_s >= s.max_v_s {
                    self.result = Some(Err(HoverIdError::NeverLevel));
                    self.start_descent(Some(e));
                }
                self.ramp_v_s.min(s.max_v_s)
            }
            HoverPhase::Settle | HoverPhase::Measure => {
                let v_s = hold(self, 0.0);
                let still =
                    e.abs() <= s.level_band_rad && e_dot_slow.abs() <= s.still_band_rad_per_s;
                if self.phase == HoverPhase::Settle {
                    if still {
                        let since = *self.still_since_s.get_or_insert(self.time_s);
                        if self.time_s - since >= s.settle_s {
                            self.go(HoverPhase::Measure);
                        }
                    } else {
                        self.still_since_s = None;
                    }
                } else {
                    self.sum += v_s;
                    self.sum_sq += v_s * v_s;
                    self.sum_e += e;
                    self.n += 1;
                    if self.time_s - self.phase_since_s >= s.measure_s {
                        let n = self.n as f64;
                        let mean = self.sum / n;
                        self.result = Some(Ok(HoverResult {
                            v_s_star: mean,
                            v_s_sd: (self.sum_sq / n - mean * mean).max(0.0).sqrt(),
                            mean_elevation_rad: self.sum_e / n,
                            samples: self.n,
                        }));
                        self.start_descent(Some(0.0));
                    }
                }
                v_s
            }
            HoverPhase::Descend => {
                self.e_ref -= s.descend_rad_per_s * s.dt_s;
                let v_s = hold(self, self.e_ref.max(s.table_elevation_rad));
                if e <= s.table_elevation_rad + 0.03 || self.e_ref < s.table_elevation_rad - 0.2 {
                    self.spindown_from = (v_s, v_d);
                    self.go(HoverPhase::Spindown);
                }
                v_s
            }
            HoverPhase::Spindown => {
                let k = 1.0 - (self.time_s - self.phase_since_s) / s.motor_ramp_s.max(s.dt_s);
                if k <= 0.0 {
                    self.go(HoverPhase::Done);
                    0.0
                } else {
                    self.spindown_from.0 * k
                }
            }
            HoverPhase::Done => 0.0,
        };
        let v_d = match self.phase {
            HoverPhase::Spindown | HoverPhase::Done => {
                let k = 1.0 - (self.time_s - self.phase_since_s) / s.motor_ramp_s.max(s.dt_s);
                if self.phase == HoverPhase::Done {
                    0.0
                } else {
                    self.spindown_from.1 * k.max(0.0)
                }
            }
            _ => v_d,
        };
        let v_s = v_s.clamp(0.0, s.max_v_s);
        self.last_v_s = v_s;
        let clamp = |v: f64| v.clamp(s.motor_min_v, s.motor_max_v);
        MotorVolts {
            front: clamp((v_s + v_d) / 2.0),
            back: clamp((v_s - v_d) / 2.0),
        }
    }
}

impl HoverResult {
    /// The motor constant `K_f` this hover voltage gives on `geometry`, N/V: the model's own
    /// `K_f = g (2 m_p l_h - m_c l_c) / (l_h V_s_star)` (`None` for an unphysical one).
    pub fn motor_constant_n_per_v(&self, geometry: Geometry) -> Option<f64> {
        Params::new(geometry, Thrust::HoverVoltage(self.v_s_star))
            .ok()
            .map(|p| p.k_f)
    }
}

impl Procedure for HoverId {
    fn moves_motors(&self) -> bool {
        true
    }

    fn step(
        &mut self,
        _t_s: f64,
        _sample: &RigSample,
        measured: &Measurement,
    ) -> Option<MotorVolts> {
        if self.phase == HoverPhase::Done {
            return None;
        }
        Some(HoverId::step(self, measured))
    }

    fn stop(&mut self) -> bool {
        // Land: the identification walks the arm down to the table.
        self.abort();
        true
    }
}
