//! `heli sim --family N`: the robustness check. The `steps` scenario flown in lockstep on N
//! simulated rigs drawn within stated tolerances of the configuration's plant, in parallel;
//! the controller and the estimator are the ones the configuration designs from its nominal
//! plant, for every rig (as on the lab's rigs: one tuning, many helicopters).
//!
//! Each rig is drawn from its own generator, seeded by the family's seed and the rig's
//! index, so a rig's parameters and its flight do not depend on how many rigs are drawn or
//! on how many workers fly them.
//!
//! What is drawn ([`Tolerances::STATED`]):
//! - the masses and lengths (`m_c`, `m_p`, `l_c`, `l_h`, `l_p`) each uniform within +-5 % of
//!   the nominal, redrawn until the rig's balance (the gravity torque the motors hold at
//!   level, `g (2 m_p l_h - m_c l_c)`) is within +-5 % of the nominal's. Without that the
//!   +-5 % would move the hover voltage by tens of per cent (the balance is the small
//!   difference of two large moments; about one rig in ten would be counterweight-heavy and
//!   never leave the table), while the lab measures it (`[plant] v_s_star`);
//! - `K_f` uniform within +-15 %: the rig's motor constant as the lab identifies it, from the
//!   hover voltage with the two motors together;
//! - one motor (either, evenly) weaker than the other by 0 to 15 %, the two thrust factors
//!   averaging 1 around that `K_f` (in place of `[sim] thrust_front/thrust_back`);
//! - the motor lag uniform in 0.02..0.05 s and the encoder noise in 0.1..0.5 counts rms (in
//!   place of `[sim] motor_time_constant_s` and `encoder_noise_counts`);
//! - the noise seed.
//!
//! The rest of `[sim]` (the table, the stops, the sub-steps, any injected faults) is the
//! configuration's.
//!
//! A rig *diverged* when its flight's metrics say so (the state became non-finite or left
//! the mechanical range). It *left the envelope* when the supervisor did anything but fly the
//! whole scenario (any state change, a final state other than flying, a non-zero exit) or the
//! true pitch or elevation went beyond `[supervisor] envelope_pitch_rad` or
//! `envelope_elevation_max_rad`.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use heli_hal_sim::{Rng, SimRig};
use heli_model::{Geometry, Params, Plant, Thrust};
use heli_scenario::Scenario;
use heli_sim::{FlightMetrics, Tracking};
use serde::Serialize;
use serde::ser::SerializeMap;

use crate::report::Ending;
use crate::rig::{Purpose, sim_rig_of, starts_in_flight};
use crate::{Failure, Preflight, settings};

/// How far a drawn rig may be from the nominal one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerances {
    /// Each mass and length (`m_c`, `m_p`, `l_c`, `l_h`, `l_p`) within +- this fraction of
    /// the nominal.
    pub masses_and_lengths: f64,
    /// The balance `g (2 m_p l_h - m_c l_c)` within +- this fraction of the nominal's (the
    /// masses and lengths are redrawn until it is).
    pub balance: f64,
    /// `K_f` within +- this fraction of the nominal.
    pub k_f: f64,
    /// One motor's thrust factor is lower than the other's by up to this fraction (the two
    /// average 1).
    pub motor_mismatch: f64,
    /// The motor lag's range, s.
    pub motor_lag_s: [f64; 2],
    /// The encoder noise's range, counts rms.
    pub encoder_noise_counts: [f64; 2],
}

impl Tolerances {
    /// The tolerances: masses and lengths +-5 % (balance +-5 %), `K_f` +-15 %, motor
    /// mismatch up to 15 %, motor lag 0.02..0.05 s, encoder noise 0.1..0.5 counts rms.
    pub const STATED: Self = Self {
        masses_and_lengths: 0.05,
        balance: 0.05,
        k_f: 0.15,
        motor_mismatch: 0.15,
        motor_lag_s: [0.02, 0.05],
        encoder_noise_counts: [0.1, 0.5],
    };

    /// One line for a summary.
    pub fn to_text(&self) -> String {
        format!(
            "masses and lengths +-{:.0} % each (redrawn until the balance g (2 m_p l_h - m_c l_c) is within +-{:.0} %), K_f +-{:.0} % (the pair's), one motor (either) weaker than the other by 0-{:.0} % (thrust factors averaging 1), motor lag {:.3}-{:.3} s, encoder noise {:.2}-{:.2} counts rms, each rig its own noise seed",
            100.0 * self.masses_and_lengths,
            100.0 * self.balance,
            100.0 * self.k_f,
            100.0 * self.motor_mismatch,
            self.motor_lag_s[0],
            self.motor_lag_s[1],
            self.encoder_noise_counts[0],
            self.encoder_noise_counts[1],
        )
    }
}

/// A rig of the family: the true plant and the realism of the simulated rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DrawnRig {
    /// Its index in the family (0-based).
    pub index: usize,
    /// Counterweight, kg.
    pub m_c: f64,
    /// Each motor, kg.
    pub m_p: f64,
    /// Elevation axis to counterweight, m.
    pub l_c: f64,
    /// Elevation axis to head, m.
    pub l_h: f64,
    /// Pitch axis to motor, m.
    pub l_p: f64,
    /// Motor force constant, N/V.
    pub k_f: f64,
    /// Its hover voltage `V_s_star`, V (follows from the above).
    pub v_s_star: f64,
    /// Front motor thrust factor.
    pub thrust_front: f64,
    /// Back motor thrust factor.
    pub thrust_back: f64,
    /// Motor lag, s.
    pub motor_time_constant_s: f64,
    /// Encoder noise, counts rms.
    pub encoder_noise_counts: f64,
    /// Noise seed.
    pub seed: u64,
}

impl DrawnRig {
    /// The rig's parameters on one line.
    pub fn to_text(&self) -> String {
        format!(
            "m_c {:.4} kg, m_p {:.4} kg, l_c {:.4} m, l_h {:.4} m, l_p {:.4} m, K_f {:.4} N/V (V_s_star {:.2} V), thrust front {:.3} back {:.3}, lag {:.3} s, noise {:.2} counts, seed {}",
            self.m_c,
            self.m_p,
            self.l_c,
            self.l_h,
            self.l_p,
            self.k_f,
            self.v_s_star,
            self.thrust_front,
            self.thrust_back,
            self.motor_time_constant_s,
            self.encoder_noise_counts,
            self.seed
        )
    }

    /// The weaker motor's voltage that holds pitch `pitch_rad` at level elevation, V: the
    /// nonlinear model's equilibrium `V_s_star / cos p` shared so that both motors give the
    /// same thrust (no pitch torque). Above the motors' bound the rig cannot hold that pitch
    /// without sinking, whatever the controller does.
    pub fn hold_v(&self, pitch_rad: f64) -> f64 {
        self.v_s_star / (2.0 * self.thrust_front.min(self.thrust_back) * pitch_rad.cos())
    }

    /// The rig's plant.
    ///
    /// # Errors
    /// Exit 2 when the parameters make no physical sense (naming the parameter).
    pub fn plant(&self, g: f64) -> Result<Plant, Failure> {
        let geometry = Geometry {
            g,
            l_c: self.l_c,
            l_h: self.l_h,
            l_p: self.l_p,
            m_c: self.m_c,
            m_p: self.m_p,
        };
        Params::new(geometry, Thrust::MotorConstant(self.k_f))
            .map(Plant::new)
            .map_err(|e| Failure::usage(format!("rig {}: {e}", self.index)))
    }
}

/// Draws before giving up on the balance (a rig whose balance is a tiny difference of its
/// moments): far more than the stated tolerances need (about one draw in twenty passes).
const MAX_BALANCE_DRAWS: u32 = 1_000_000;

/// The generator of rig `index` of the family seeded `seed`.
fn rig_rng(seed: u64, index: usize) -> Rng {
    Rng::new(
        seed ^ (index as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15),
    )
}

/// Draws rig `index` of the family seeded `seed` around `nominal`.
///
/// # Errors
/// Exit 2 when no rig within the tolerances has the balance they ask for.
pub fn draw(
    nominal: &Params,
    tolerances: &Tolerances,
    seed: u64,
    index: usize,
) -> Result<DrawnRig, Failure> {
    let mut rng = rig_rng(seed, index);
    let nominal_geometry = nominal.geometry();
    let balance = nominal_geometry.hover_torque_nm();
    let geometry = (0..MAX_BALANCE_DRAWS)
        .map(|_| {
            let mut within = |value: f64| {
                value * (1.0 + tolerances.masses_and_lengths * (2.0 * rng.uniform() - 1.0))
            };
            Geometry {
                g: nominal_geometry.g,
                m_c: within(nominal_geometry.m_c),
                m_p: within(nominal_geometry.m_p),
                l_c: within(nominal_geometry.l_c),
                l_h: within(nominal_geometry.l_h),
                l_p: within(nominal_geometry.l_p),
            }
        })
        .find(|g| (g.hover_torque_nm() / balance - 1.0).abs() <= tolerances.balance)
        .ok_or_else(|| {
            Failure::usage(format!(
                "--family: no rig with masses and lengths within +-{:.0} % has a balance within +-{:.0} % of the nominal's ({balance:.4} N m) in {MAX_BALANCE_DRAWS} draws",
                100.0 * tolerances.masses_and_lengths,
                100.0 * tolerances.balance
            ))
        })?;
    let k_f = nominal.k_f * (1.0 + tolerances.k_f * (2.0 * rng.uniform() - 1.0));
    let front_weaker = rng.uniform() < 0.5;
    let (weaker, stronger) = motor_pair(tolerances.motor_mismatch * rng.uniform());
    let (thrust_front, thrust_back) = if front_weaker {
        (weaker, stronger)
    } else {
        (stronger, weaker)
    };
    let [lag_lo, lag_hi] = tolerances.motor_lag_s;
    let motor_time_constant_s = lag_lo + (lag_hi - lag_lo) * rng.uniform();
    let [noise_lo, noise_hi] = tolerances.encoder_noise_counts;
    let encoder_noise_counts = noise_lo + (noise_hi - noise_lo) * rng.uniform();
    let noise_seed = rng.next_u64();
    let mut rig = DrawnRig {
        index,
        m_c: geometry.m_c,
        m_p: geometry.m_p,
        l_c: geometry.l_c,
        l_h: geometry.l_h,
        l_p: geometry.l_p,
        k_f,
        v_s_star: 0.0,
        thrust_front,
        thrust_back,
        motor_time_constant_s,
        encoder_noise_counts,
        seed: noise_seed,
    };
    rig.v_s_star = rig.plant(geometry.g)?.derived().v_s_star;
    Ok(rig)
}

/// The two motors' thrust factors, `(weaker, stronger)`, when the weaker is short of the
/// stronger by `mismatch` (a fraction): they average 1, so the rig's `K_f` is what the lab
/// identifies on it (from the hover voltage, the two motors together), the mismatch split
/// around it.
fn motor_pair(mismatch: f64) -> (f64, f64) {
    let stronger = 2.0 / (2.0 - mismatch);
    (stronger * (1.0 - mismatch), stronger)
}

/// A figure of a rig's flight. For every figure larger is worse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Figure {
    /// The slowest pitch step's 10-90 % rise, s.
    PitchRise,
    /// The largest pitch overshoot, fraction of the step.
    PitchOvershoot,
    /// The largest pitch final error, rad.
    PitchFinalError,
    /// The slowest elevation-rate step's rise, s.
    ElevationRateRise,
    /// The largest elevation-rate overshoot, fraction of the step.
    ElevationRateOvershoot,
    /// The largest elevation-rate final error, rad/s.
    ElevationRateFinalError,
    /// Fraction of ticks with a motor in saturation.
    SaturatedFraction,
    /// Largest |pitch|, rad.
    MaxAbsPitch,
}

impl Figure {
    /// Every figure, in the order summaries list them.
    pub const ALL: [Figure; 8] = [
        Figure::PitchRise,
        Figure::PitchOvershoot,
        Figure::PitchFinalError,
        Figure::ElevationRateRise,
        Figure::ElevationRateOvershoot,
        Figure::ElevationRateFinalError,
        Figure::SaturatedFraction,
        Figure::MaxAbsPitch,
    ];

    /// Its key in `--json`.
    pub fn key(self) -> &'static str {
        match self {
            Figure::PitchRise => "pitch_rise_s",
            Figure::PitchOvershoot => "pitch_overshoot",
            Figure::PitchFinalError => "pitch_final_error_rad",
            Figure::ElevationRateRise => "elevation_rate_rise_s",
            Figure::ElevationRateOvershoot => "elevation_rate_overshoot",
            Figure::ElevationRateFinalError => "elevation_rate_final_error_rad_per_s",
            Figure::SaturatedFraction => "saturated_fraction",
            Figure::MaxAbsPitch => "max_abs_pitch_rad",
        }
    }

    /// Its name in text.
    fn label(self) -> &'static str {
        match self {
            Figure::PitchRise => "pitch rise (slowest step)",
            Figure::PitchOvershoot => "pitch overshoot",
            Figure::PitchFinalError => "pitch final error",
            Figure::ElevationRateRise => "elevation-rate rise (slowest step)",
            Figure::ElevationRateOvershoot => "elevation-rate overshoot",
            Figure::ElevationRateFinalError => "elevation-rate final error",
            Figure::SaturatedFraction => "saturated ticks",
            Figure::MaxAbsPitch => "max |pitch|",
        }
    }

    /// A value in text, with its unit.
    fn format(self, value: Option<f64>) -> String {
        let Some(v) = value else {
            return "n/a".to_owned();
        };
        match self {
            Figure::PitchRise | Figure::ElevationRateRise => format!("{v:.3} s"),
            Figure::PitchOvershoot | Figure::ElevationRateOvershoot => {
                format!("{:.1} %", 100.0 * v)
            }
            Figure::PitchFinalError | Figure::MaxAbsPitch => format!("{v:.4} rad"),
            Figure::ElevationRateFinalError => format!("{v:.4} rad/s"),
            Figure::SaturatedFraction => format!("{:.2} %", 100.0 * v),
        }
    }
}

/// A rig's figures, by [`Figure::ALL`]; `None`: not measured (no step, a step that never
/// reached 90 %, a non-finite value), which counts as the worst.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures(pub [Option<f64>; 8]);

impl Figures {
    /// The figures of a flight's metrics: per signal the worst of its steps.
    pub fn of(metrics: &FlightMetrics) -> Self {
        fn worst(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
            let mut any = false;
            let mut most = f64::NEG_INFINITY;
            for v in values {
                any = true;
                match v {
                    Some(v) if v.is_finite() => most = most.max(v),
                    _ => return None,
                }
            }
            any.then_some(most)
        }
        let steps = |t: &Tracking| {
            [
                worst(t.steps.iter().map(|s| s.rise_s)),
                worst(t.steps.iter().map(|s| Some(s.overshoot))),
                worst(t.steps.iter().map(|s| Some(s.final_error))),
            ]
        };
        let [pr, po, pf] = steps(&metrics.tracking.pitch);
        let [er, eo, ef] = steps(&metrics.tracking.elevation_rate);
        let finite = |v: f64| v.is_finite().then_some(v);
        Self([
            pr,
            po,
            pf,
            er,
            eo,
            ef,
            finite(metrics.saturated_fraction),
            finite(metrics.max_abs_pitch),
        ])
    }

    /// One figure.
    pub fn get(&self, figure: Figure) -> Option<f64> {
        self.0[Figure::ALL.iter().position(|&f| f == figure).unwrap_or(0)]
    }

    /// For ordering: the value, or infinity when not measured.
    fn badness(&self, figure: Figure) -> f64 {
        self.get(figure).unwrap_or(f64::INFINITY)
    }
}

impl Serialize for Figures {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(Figure::ALL.len()))?;
        for (f, v) in Figure::ALL.iter().zip(&self.0) {
            map.serialize_entry(f.key(), v)?;
        }
        map.end()
    }
}

/// A rig's flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigRun {
    /// The rig.
    #[serde(flatten)]
    pub rig: DrawnRig,
    /// Its figures.
    pub figures: Figures,
    /// Whether its state became non-finite or left the mechanical range.
    pub diverged: bool,
    /// Why it left the envelope (empty: it did not).
    pub envelope: Vec<String>,
    /// Why the flight ended.
    pub exit_reason: &'static str,
    /// The supervisor's final state.
    pub supervisor_state: &'static str,
    /// Simulated time, s.
    pub duration_s: f64,
    /// [`DrawnRig::hold_v`] at the scenario's largest pitch reference, V.
    pub hold_v: f64,
    /// `hold_v` above the motors' bound (`[control] motor_max_v`): the rig cannot hold the
    /// scenario's pitch at level elevation.
    pub beyond_motors: bool,
}

impl RigRun {
    /// Whether it diverged or left the envelope.
    pub fn failed(&self) -> bool {
        self.diverged || !self.envelope.is_empty()
    }
}

/// Flies `preflight`'s flight (its controller and estimator, designed from the nominal plant)
/// against the simulated rig `rig`: the configuration's `[sim]` with the rig's plant, thrust
/// factors, lag, noise and seed.
///
/// # Errors
/// Exit 2 when the rig's parameters make no physical sense.
pub fn fly(preflight: &Preflight, rig: &DrawnRig) -> Result<RigRun, Failure> {
    let sim_rig = simulated(preflight, rig)?;
    let hold_v = rig.hold_v(largest_pitch_rad(preflight));
    let flight = preflight.flight(None, starts_in_flight(&sim_rig));
    let summary = heli_sim::run(
        flight,
        sim_rig,
        heli_sim::RunOptions::<std::io::Sink> {
            duration_s: preflight.scenario.duration_s,
            log: None,
            progress: None,
        },
    )
    .map_err(|e| Failure::internal(format!("rig {}: {e}", rig.index)))?;
    let ending = Ending::of(&summary.outcome, false, "duration reached");
    let m = &summary.metrics;
    let mut envelope = Vec::new();
    for t in &ending.transitions {
        envelope.push(format!(
            "{:.3} s: {} -> {} ({})",
            t.time_s, t.from, t.to, t.trigger
        ));
    }
    if ending.supervisor_state != "flying" {
        envelope.push(format!("ended {}", ending.supervisor_state));
    }
    if ending.exit_code != 0 {
        envelope.push(format!(
            "exit {} ({})",
            ending.exit_code, ending.exit_reason
        ));
    }
    let limits = &preflight.supervisor;
    if m.max_abs_pitch.is_nan() || m.max_abs_pitch > limits.envelope_pitch_rad {
        envelope.push(format!(
            "max |pitch| {:.3} rad beyond the envelope's {} rad",
            m.max_abs_pitch, limits.envelope_pitch_rad
        ));
    }
    if m.max_abs_elevation.is_nan() || m.max_abs_elevation > limits.envelope_elevation_max_rad {
        envelope.push(format!(
            "max |elevation| {:.3} rad beyond the envelope's {} rad",
            m.max_abs_elevation, limits.envelope_elevation_max_rad
        ));
    }
    Ok(RigRun {
        rig: *rig,
        figures: Figures::of(m),
        diverged: m.diverged,
        envelope,
        exit_reason: ending.exit_reason,
        supervisor_state: ending.supervisor_state,
        duration_s: summary.duration_s,
        hold_v,
        beyond_motors: hold_v > preflight.config.file.control.motor_max_v,
    })
}

/// The largest pitch reference of the preflight's scenario, rad.
fn largest_pitch_rad(preflight: &Preflight) -> f64 {
    preflight
        .scenario
        .segments
        .iter()
        .filter_map(|s| s.pitch_rad)
        .fold(0.0, |m: f64, p| m.max(p.abs()))
}

/// Rig `index` of the family `heli sim --family` flies with `preflight` (the stated
/// tolerances, `[sim] seed` as the family's seed): drawn as the whole family draws it.
///
/// # Errors
/// Exit 2 when the tolerances cannot draw around the nominal plant.
pub fn draw_one(preflight: &Preflight, index: usize) -> Result<DrawnRig, Failure> {
    draw(
        preflight.gains.plant.params(),
        &Tolerances::STATED,
        preflight.config.file.sim.seed,
        index,
    )
}

/// The simulated rig of `rig`: the configuration's `[sim]` with the rig's plant, thrust
/// factors, lag, noise and seed.
///
/// # Errors
/// Exit 2 when the rig's parameters make no physical sense.
pub fn simulated(preflight: &Preflight, rig: &DrawnRig) -> Result<SimRig, Failure> {
    let plant = rig.plant(preflight.gains.plant.params().g)?;
    let mut sim = settings::sim_settings(&preflight.config, preflight.scenario.start);
    sim.thrust_front = rig.thrust_front;
    sim.thrust_back = rig.thrust_back;
    sim.motor_time_constant_s = rig.motor_time_constant_s;
    sim.encoder_noise_counts = rig.encoder_noise_counts;
    sim.seed = rig.seed;
    Ok(sim_rig_of(preflight, Purpose::Flight, plant, sim))
}

/// The workers to use when none are asked for: the machine's parallelism.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// Flies every rig of `rigs` on `jobs` workers (each takes the next rig not yet flown); the
/// runs come back in the order of `rigs`, the same whatever `jobs` is.
///
/// # Errors
/// The first rig (in order) that could not be flown.
pub fn fly_all(
    preflight: &Preflight,
    rigs: &[DrawnRig],
    jobs: usize,
) -> Result<Vec<RigRun>, Failure> {
    let next = AtomicUsize::new(0);
    let mut runs: Vec<Option<Result<RigRun, Failure>>> = vec![None; rigs.len()];
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs.clamp(1, rigs.len().max(1)))
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(rig) = rigs.get(i) else {
                            return mine;
                        };
                        mine.push((i, fly(preflight, rig)));
                    }
                })
            })
            .collect();
        for worker in workers {
            match worker.join() {
                Ok(mine) => {
                    for (i, run) in mine {
                        runs[i] = Some(run);
                    }
                }
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
    runs.into_iter()
        .enumerate()
        .map(|(i, run)| {
            run.unwrap_or_else(|| Err(Failure::internal(format!("rig {i} was not flown"))))
        })
        .collect()
}

/// A figure's worst value over the family, and which rig has it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Worst {
    /// The value (`null`: not measured on that rig).
    pub value: Option<f64>,
    /// The rig's index.
    pub rig: usize,
}

/// Per figure, in [`Figure::ALL`] order.
#[derive(Debug, Clone, PartialEq)]
pub struct PerFigure<T>(pub Vec<T>);

impl<T: Serialize> Serialize for PerFigure<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for (f, v) in Figure::ALL.iter().zip(&self.0) {
            map.serialize_entry(f.key(), v)?;
        }
        map.end()
    }
}

/// The rigs: how many, and each.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rigs {
    /// How many rigs flew.
    pub count: usize,
    /// Each rig's parameters, figures and ending, by index.
    pub each: Vec<RigRun>,
}

/// How fast the family flew.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Speed {
    /// Simulated seconds (all rigs) per wall second.
    pub simulated_s_per_wall_s: f64,
    /// Rigs per wall second.
    pub rigs_per_s: f64,
}

/// `heli sim --family N --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FamilySummary {
    /// The scenario every rig flies.
    pub scenario: String,
    /// The family's seed.
    pub seed: u64,
    /// The tolerances the rigs were drawn within.
    pub tolerances: Tolerances,
    /// The nominal rig (the design's plant and the configuration's `[sim]`).
    pub nominal: DrawnRig,
    /// The rigs.
    pub rigs: Rigs,
    /// The indices of the rigs that diverged.
    pub diverged: Vec<usize>,
    /// The indices of the rigs that left the envelope.
    pub left_envelope: Vec<usize>,
    /// Each figure's median over the rigs (`null`: not measured on half of them or more).
    pub median: PerFigure<Option<f64>>,
    /// Each figure's worst value and rig.
    pub worst: PerFigure<Worst>,
    /// The rigs whose weaker motor cannot hold the scenario's largest pitch at level
    /// elevation within the motors' bound ([`RigRun::beyond_motors`]).
    pub beyond_motors: Vec<usize>,
    /// Each figure's worst value and rig over the other rigs (`null` values when there are
    /// none).
    pub worst_within_motors: PerFigure<Worst>,
    /// The workers.
    pub jobs: usize,
    /// Simulated time over all rigs, s.
    pub simulated_s: f64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// How fast.
    pub speed: Speed,
    /// 0, or 3 when a rig diverged or left the envelope.
    pub exit_code: u8,
}

/// What a family is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FamilyOptions {
    /// How many rigs.
    pub rigs: usize,
    /// The family's seed.
    pub seed: u64,
    /// Workers.
    pub jobs: usize,
    /// The tolerances.
    pub tolerances: Tolerances,
}

/// The nominal rig of `preflight`: the design's plant and `[sim]`'s realism.
pub fn nominal(preflight: &Preflight) -> DrawnRig {
    let p = preflight.gains.plant.params();
    let s = &preflight.config.file.sim;
    DrawnRig {
        index: 0,
        m_c: p.m_c,
        m_p: p.m_p,
        l_c: p.l_c,
        l_h: p.l_h,
        l_p: p.l_p,
        k_f: p.k_f,
        v_s_star: preflight.gains.plant.derived().v_s_star,
        thrust_front: s.thrust_front,
        thrust_back: s.thrust_back,
        motor_time_constant_s: s.motor_time_constant_s,
        encoder_noise_counts: s.encoder_noise_counts,
        seed: s.seed,
    }
}

/// Draws and flies the family of `preflight` (which must fly the `steps` scenario).
///
/// # Errors
/// Exit 2 for no rigs, another scenario than `steps`, an ideal simulated rig (`[sim] ideal`
/// turns the drawn realism off), or a nominal plant the tolerances cannot draw around.
pub fn fly_family(
    preflight: &Preflight,
    options: &FamilyOptions,
) -> Result<FamilySummary, Failure> {
    if options.rigs == 0 {
        return Err(Failure::usage("--family must be at least 1 rig, got 0"));
    }
    if options.jobs == 0 {
        return Err(Failure::usage("--jobs must be at least 1, got 0"));
    }
    if preflight.scenario != Scenario::steps() {
        return Err(Failure::usage(format!(
            "--family flies the steps scenario, got scenario {}",
            preflight.scenario.name
        )));
    }
    if preflight.config.file.sim.ideal {
        return Err(Failure::usage(format!(
            "{}: key `sim.ideal`: --family draws the motors, lag and noise of real rigs, which an ideal simulated rig turns off (set it to false)",
            preflight.config.source
        )));
    }
    let nominal_params = preflight.gains.plant.params();
    let rigs = (0..options.rigs)
        .map(|i| draw(nominal_params, &options.tolerances, options.seed, i))
        .collect::<Result<Vec<_>, _>>()?;
    let started = Instant::now();
    let runs = fly_all(preflight, &rigs, options.jobs)?;
    let wall_s = started.elapsed().as_secs_f64();
    Ok(summarise(preflight, options, runs, wall_s))
}

/// The summary of a family's runs.
pub fn summarise(
    preflight: &Preflight,
    options: &FamilyOptions,
    runs: Vec<RigRun>,
    wall_s: f64,
) -> FamilySummary {
    let median = Figure::ALL
        .iter()
        .map(|&f| {
            let mut v: Vec<f64> = runs.iter().map(|r| r.figures.badness(f)).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            let m = if n == 0 {
                f64::NAN
            } else if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            };
            m.is_finite().then_some(m)
        })
        .collect();
    let worst = worst_of(runs.iter());
    let worst_within_motors = worst_of(runs.iter().filter(|r| !r.beyond_motors));
    let beyond_motors: Vec<usize> = runs
        .iter()
        .filter(|r| r.beyond_motors)
        .map(|r| r.rig.index)
        .collect();
    let diverged: Vec<usize> = runs
        .iter()
        .filter(|r| r.diverged)
        .map(|r| r.rig.index)
        .collect();
    let left_envelope: Vec<usize> = runs
        .iter()
        .filter(|r| !r.envelope.is_empty())
        .map(|r| r.rig.index)
        .collect();
    let simulated_s = runs.iter().map(|r| r.duration_s).sum();
    let failed = runs.iter().any(RigRun::failed);
    FamilySummary {
        scenario: preflight.scenario.name.clone(),
        seed: options.seed,
        tolerances: options.tolerances,
        nominal: nominal(preflight),
        rigs: Rigs {
            count: runs.len(),
            each: runs,
        },
        diverged,
        left_envelope,
        median: PerFigure(median),
        worst,
        beyond_motors,
        worst_within_motors,
        jobs: options.jobs,
        simulated_s,
        wall_s,
        speed: Speed {
            simulated_s_per_wall_s: heli_sim::speed(simulated_s, wall_s),
            rigs_per_s: heli_sim::speed(options.rigs as f64, wall_s),
        },
        exit_code: if failed { crate::EXIT_RIG_FAULT } else { 0 },
    }
}

/// Each figure's worst value over `runs`, and the rig: the first with the largest value
/// (ties: the lowest index).
fn worst_of<'a>(runs: impl Iterator<Item = &'a RigRun> + Clone) -> PerFigure<Worst> {
    PerFigure(
        Figure::ALL
            .iter()
            .map(|&f| {
                let mut worst = Worst {
                    value: None,
                    rig: 0,
                };
                let mut most = f64::NEG_INFINITY;
                for r in runs.clone() {
                    let b = r.figures.badness(f);
                    if b > most {
                        most = b;
                        worst = Worst {
                            value: r.figures.get(f),
                            rig: r.rig.index,
                        };
                    }
                }
                worst
            })
            .collect(),
    )
}

impl FamilySummary {
    /// The summary as text.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        let n = self.rigs.count;
        let _ = writeln!(
            out,
            "heli sim --family {n}: scenario {} on {n} rigs drawn around the nominal (seed {}), the controller and estimator designed from the nominal",
            self.scenario, self.seed
        );
        let _ = writeln!(out, "nominal: {}", self.nominal.to_text());
        let _ = writeln!(out, "tolerances: {}", self.tolerances.to_text());
        let (lo, hi) = self
            .rigs
            .each
            .iter()
            .map(|r| r.rig.v_s_star)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        let _ = writeln!(
            out,
            "drawn hover voltages V_s_star {lo:.2}..{hi:.2} V (nominal {:.2} V)",
            self.nominal.v_s_star
        );
        let _ = writeln!(
            out,
            "{:<36} {:>16} {:>16}  worst rig {:>16}  rig",
            "figure", "median", "worst", "within motors"
        );
        for (i, f) in Figure::ALL.iter().enumerate() {
            let (w, m) = (self.worst.0[i], self.worst_within_motors.0[i]);
            let _ = writeln!(
                out,
                "{:<36} {:>16} {:>16}  rig {:<5} {:>16}  rig {}",
                f.label(),
                f.format(self.median.0[i]),
                f.format(w.value),
                w.rig,
                f.format(m.value),
                m.rig
            );
        }
        if self.beyond_motors.is_empty() {
            let _ = writeln!(
                out,
                "within motors: every rig's weaker motor holds the scenario's largest pitch at level elevation"
            );
        } else {
            let most = self
                .rigs
                .each
                .iter()
                .map(|r| r.hold_v)
                .fold(f64::NEG_INFINITY, f64::max);
            let _ = writeln!(
                out,
                "beyond the motors: {} of {n} rigs need more than the motors' bound on the weaker motor to hold the scenario's largest pitch at level elevation (up to {most:.2} V), so they sink when they hold it: rigs {:?}",
                self.beyond_motors.len(),
                self.beyond_motors
            );
        }
        let failed: Vec<&RigRun> = self.rigs.each.iter().filter(|r| r.failed()).collect();
        if failed.is_empty() {
            let _ = writeln!(out, "diverged or left the envelope: none of {n}");
        } else {
            let _ = writeln!(
                out,
                "diverged or left the envelope: {} of {n} ({} diverged, {} left the envelope)",
                failed.len(),
                self.diverged.len(),
                self.left_envelope.len()
            );
            for r in failed {
                let mut why = r.envelope.clone();
                if r.diverged {
                    why.insert(0, "diverged".to_owned());
                }
                let _ = writeln!(
                    out,
                    "  rig {}: {}\n    {}",
                    r.rig.index,
                    why.join("; "),
                    r.rig.to_text()
                );
            }
        }
        let _ = writeln!(
            out,
            "{:.0} s simulated in {:.2} s wall on {} workers: {:.0}x real time, {:.2} rigs/s",
            self.simulated_s,
            self.wall_s,
            self.jobs,
            self.speed.simulated_s_per_wall_s,
            self.speed.rigs_per_s
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steps_preflight() -> Preflight {
        let config = crate::load_config(None).expect("the default config loads");
        crate::preflight(&config, Some("steps")).expect("the default config flies")
    }

    #[test]
    fn rigs_are_drawn_within_the_tolerances_the_same_whatever_the_family() {
        let preflight = steps_preflight();
        let p = preflight.gains.plant.params();
        let t = Tolerances::STATED;
        let balance = p.geometry().hover_torque_nm();
        let mut front_weaker = 0;
        for i in 0..500 {
            let r = draw(p, &t, 7, i).unwrap();
            assert_eq!(r, draw(p, &t, 7, i).unwrap(), "rig {i} drawn twice differs");
            for (drawn, nominal) in [
                (r.m_c, p.m_c),
                (r.m_p, p.m_p),
                (r.l_c, p.l_c),
                (r.l_h, p.l_h),
                (r.l_p, p.l_p),
            ] {
                assert!((drawn / nominal - 1.0).abs() <= 0.05, "rig {i}: {r:?}");
            }
            let plant = r.plant(p.g).unwrap();
            let b = plant.params().geometry().hover_torque_nm();
            assert!((b / balance - 1.0).abs() <= 0.05, "rig {i}: balance {b}");
            assert!((r.k_f / p.k_f - 1.0).abs() <= 0.15, "rig {i}: {r:?}");
            // The pair averages 1 (K_f is the pair's), the weaker 0-15 % short of the other.
            let (weaker, stronger) = (
                r.thrust_front.min(r.thrust_back),
                r.thrust_front.max(r.thrust_back),
            );
            assert!(
                ((weaker + stronger) / 2.0 - 1.0).abs() < 1e-12,
                "rig {i}: {r:?}"
            );
            assert!(weaker / stronger >= 0.85 - 1e-12, "rig {i}: {r:?}");
            front_weaker += usize::from(r.thrust_front < 1.0);
            assert!((0.02..=0.05).contains(&r.motor_time_constant_s));
            assert!((0.1..=0.5).contains(&r.encoder_noise_counts));
        }
        // Either motor, evenly: 250 +- 5 sigma (11).
        assert!((195..=305).contains(&front_weaker), "{front_weaker} of 500");
        assert_ne!(draw(p, &t, 7, 0).unwrap(), draw(p, &t, 8, 0).unwrap());
        assert_ne!(draw(p, &t, 7, 0).unwrap(), draw(p, &t, 7, 1).unwrap());
    }

    #[test]
    fn the_nominal_rig_flies_as_heli_sim_does() {
        let preflight = steps_preflight();
        let run = fly(&preflight, &nominal(&preflight)).unwrap();
        let sim = crate::sim::simulate(
            &preflight,
            crate::sim::SimOptions::<std::io::Sink>::for_duration(preflight.scenario.duration_s),
        )
        .unwrap();
        assert_eq!(run.figures, Figures::of(&sim.metrics));
        assert_eq!(run.duration_s, sim.duration_s);
        assert!(!run.failed(), "{run:?}");
        assert!(run.figures.0.iter().all(Option::is_some), "{run:?}");
        // The figures: the worst step's, a step that never rose (or none) is the worst.
        let mut m = sim.metrics;
        let pitch = &m.tracking.pitch.steps;
        assert!(pitch.len() >= 2, "{pitch:?}");
        let most = pitch.iter().map(|s| s.final_error).fold(0.0, f64::max);
        assert_eq!(run.figures.get(Figure::PitchFinalError), Some(most));
        m.tracking.pitch.steps[1].rise_s = None;
        assert_eq!(Figures::of(&m).get(Figure::PitchRise), None);
        assert_eq!(Figures::of(&m).badness(Figure::PitchRise), f64::INFINITY);
        m.tracking.pitch.steps.clear();
        assert_eq!(Figures::of(&m).get(Figure::PitchOvershoot), None);
    }

    #[test]
    fn a_rig_that_cannot_fly_the_steps_is_reported() {
        let preflight = steps_preflight();
        let mut weak = nominal(&preflight);
        weak.index = 1;
        weak.thrust_back = 0.3;
        let good = nominal(&preflight);
        let runs = fly_all(&preflight, &[good, weak], 2).unwrap();
        assert!(!runs[0].failed(), "{:?}", runs[0]);
        assert!(runs[1].failed(), "{:?}", runs[1]);
        let options = FamilyOptions {
            rigs: 2,
            seed: 1,
            jobs: 2,
            tolerances: Tolerances::STATED,
        };
        let summary = summarise(&preflight, &options, runs, 1.0);
        assert_eq!(summary.exit_code, crate::EXIT_RIG_FAULT);
        assert!(
            summary.diverged == [1] || summary.left_envelope == [1],
            "{summary:?}"
        );
        assert!(summary.worst.0.iter().any(|w| w.rig == 1), "{summary:?}");
        assert!(
            summary.to_text().contains("rig 1: "),
            "{}",
            summary.to_text()
        );
    }
}
