//! Simulated helicopter rig: the nonlinear plant behind the HAL trait.
//!
//! [`SimRig`] is a [`heli_hal::Rig`] backend like any other: the engine reads encoder counts and
//! writes motor volts. Behind it sits the nonlinear plant of `heli-model`, integrated with RK4,
//! plus what the real rig adds: first-order motor lag, unequal motors, encoder quantisation and
//! noise, the table, the mechanical stops, and injectable faults.
//!
//! The simulator is pure and deterministic: no clocks, threads or I/O. The caller advances
//! simulated time with [`SimRig::advance`]; the same settings (and seed) give the same run.
//! Noise comes from an in-crate PRNG (SplitMix64-seeded xoshiro256**), not from `rand`.
//!
//! # Mechanical limits (off when [`SimSettings::ideal`])
//! Applied after every RK4 sub-step, all inelastic (the velocity into the stop is zeroed):
//! - pitch stops at `+-pitch_limit_rad`, the upper elevation stop at `elevation_max_rad`;
//! - the table at `rest_elevation_rad`: elevation cannot go below it. The arm *rests* on the
//!   table when it is at the table and the net elevation acceleration (gravity plus lift) is
//!   not upward. While resting, contact friction holds pitch and travel: `e_dot`, `p_dot` and
//!   `lambda_dot` are 0, pitch and travel do not move, except that pitch settles to
//!   `rest_pitch_rad` with time constant [`TABLE_SETTLE_TIME_S`] (the head lies flat on its
//!   skids). Lift-off happens as soon as the lift overcomes gravity (about
//!   `V_s = V_s_star cos(rest_elevation)` at equal thrust).
//!
//! # IMU (optional)
//! By default the rig reports no IMU (`RigSample::imu` is `None`). [`SimRig::with_imu`] adds the
//! lab's MPU-9250 on the head, read from the true state by [`imu_from_state`] (gravity and body
//! rates, with noise from its own seeded generator, so the encoder noise stream is the same
//! with or without it): a fresh reading at [`SimImuSettings::rate_hz`] of simulated time, the
//! last one with `fresh = false` on the reads in between.
//!
//! Neither [`Rig::read`], [`Rig::write_motors`] nor [`SimRig::advance`] allocates; the fault
//! list is allocated once with the settings and only iterated.

#![deny(unsafe_code)]

use core::f64::consts::TAU;

use heli_hal::{EncoderCounts, ErrorKind, HalError, MotorVolts, Rig, RigSample};
use heli_model::{Plant, State, idx};

mod imu;
mod rng;

pub use heli_protocol::imu::{imu_reading, imu_sample};
pub use imu::{
    IMU_GRAVITY_M_PER_S2, SIM_MAG_UT, SIM_TEMPERATURE_C, SimImuSettings, imu_from_state,
};
pub use rng::Rng;

/// How a run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Start {
    /// Resting on the table at `rest_elevation_rad`, `rest_pitch_rad`, travel 0, all rates 0,
    /// motors off (commanded and applied 0 V).
    #[default]
    Rest,
    /// At the model's equilibrium (`p = e = lambda = 0`, rates 0) with the equilibrium command
    /// (`V_f = V_b = V_s_star / 2`) already written and the motors already spun up (applied
    /// volts equal the command), as if it had been hovering. With the realistic unequal motors
    /// this is not an exact equilibrium: the controller must take over.
    Hover,
}

/// A motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Motor {
    /// Front motor (positive pitch is front up).
    Front,
    /// Back motor.
    Back,
}

/// An encoder axis. The discriminant order is the order of [`SimSettings::counts_per_rev`]
/// and [`SimSettings::count_sign`]: travel, pitch, elevation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Travel (index 0).
    Travel,
    /// Pitch (index 1).
    Pitch,
    /// Elevation (index 2).
    Elevation,
}

impl Axis {
    /// All axes, in settings order.
    pub const ALL: [Axis; 3] = [Axis::Travel, Axis::Pitch, Axis::Elevation];

    /// Index into the `[travel, pitch, elevation]` arrays of [`SimSettings`].
    pub const fn index(self) -> usize {
        match self {
            Axis::Travel => 0,
            Axis::Pitch => 1,
            Axis::Elevation => 2,
        }
    }

    /// Index of this axis's angle in the plant [`State`].
    pub const fn state_index(self) -> usize {
        match self {
            Axis::Travel => idx::LAMBDA,
            Axis::Pitch => idx::P,
            Axis::Elevation => idx::E,
        }
    }
}

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The motor's thrust is multiplied by `factor` (nominally in 0..1) from the fault time on.
    /// Several losses on one motor multiply. Applies in ideal mode too.
    ThrustLoss {
        /// Which motor.
        motor: Motor,
        /// Thrust multiplier, dimensionless.
        factor: f64,
    },
    /// The axis's counts stop changing from the fault time on: they hold the noise-free count
    /// of the state at the first sub-step boundary (or read) at or after the fault time.
    EncoderFreeze {
        /// Which encoder.
        axis: Axis,
    },
    /// The axis's counts are offset by `counts` from the fault time on (a missed index or a
    /// glitch on the quadrature lines). Several jumps on one axis add.
    EncoderJump {
        /// Which encoder.
        axis: Axis,
        /// Offset, counts.
        counts: i32,
    },
}

/// A fault and when it begins.
///
/// A fault is active from the first sub-step that starts at or after `at_s` (with a 1 ns
/// tolerance for accumulated rounding in simulated time), so its onset is resolved to one
/// sub-step (`dt / substeps`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// Onset, simulated seconds since the start of the run.
    pub at_s: f64,
    /// What happens.
    pub kind: FaultKind,
}

/// Simulator settings. `Default` is the realistic rig; see [`SimSettings::idealized`].
///
/// Nothing here is validated (the config crate validates); [`SimRig::new`] only clamps
/// `substeps` to at least 1.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// `true` turns off, exactly: encoder noise, motor lag (applied volts equal the command at
    /// once), the thrust factors (both motors use factor 1.0), travel damping, and every
    /// mechanical limit (the table with its contact friction, the upper elevation stop, the
    /// pitch stops). What remains is the pure model of `heli-model` behind quantised encoders
    /// (counts are still rounded, scaled, signed and zeroed at the rest pose), RK4 at
    /// `substeps`, and the faults (an explicitly injected fault still applies).
    pub ideal: bool,
    /// Initial condition.
    pub start: Start,
    /// Seed of the encoder-noise generator.
    pub seed: u64,
    /// RK4 sub-steps per [`SimRig::advance`] call (per control period). Default 1 (docs/model.md
    /// has the accuracy table that decides it).
    pub substeps: u32,
    /// Encoder counts per revolution `[travel, pitch, elevation]`, quadrature x4.
    /// Default `[8192, 4096, 4096]`.
    pub counts_per_rev: [u32; 3],
    /// Count direction `[travel, pitch, elevation]`, +1 or -1. Default `[+1, +1, -1]`:
    /// elevation counts go negative as the arm rises (the lab template's `-2 pi / 4096`).
    pub count_sign: [i8; 3],
    /// Elevation of the arm resting on the table, rad. Default -0.5. Encoders are zeroed here.
    pub rest_elevation_rad: f64,
    /// Pitch while resting on the table, rad. Default 0. Encoders are zeroed here.
    pub rest_pitch_rad: f64,
    /// Upper elevation stop, rad. Default +0.576 (about +33 deg).
    pub elevation_max_rad: f64,
    /// Symmetric pitch stops at `+-pitch_limit_rad`, rad. Default 0.56 (about 32 deg).
    pub pitch_limit_rad: f64,
    /// Front motor thrust factor, dimensionless. Default 1.0.
    pub thrust_front: f64,
    /// Back motor thrust factor, dimensionless. Default 0.97 (unequal motors: with equal
    /// commands the rig pitches front up, the constant pitch the report saw).
    pub thrust_back: f64,
    /// First-order motor lag time constant, s. Default 0.03. `<= 0` (or NaN) means no lag.
    pub motor_time_constant_s: f64,
    /// Standard deviation of Gaussian noise added to each encoder before rounding, counts.
    /// Default 0.3 (about 9 % of reads are off by one count).
    pub encoder_noise_counts: f64,
    /// Viscous friction on the travel rate, 1/s: `lambda_ddot -= c * lambda_dot`. Default 0.0
    /// (the model has none and the slip-ring bearing is light); set it to study drift.
    pub travel_damping_per_s: f64,
    /// Faults to inject, in any order.
    pub faults: Vec<Fault>,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            ideal: false,
            start: Start::Rest,
            seed: 0,
            substeps: 1,
            counts_per_rev: [8192, 4096, 4096],
            count_sign: [1, 1, -1],
            rest_elevation_rad: -0.5,
            rest_pitch_rad: 0.0,
            elevation_max_rad: 0.576,
            pitch_limit_rad: 0.56,
            thrust_front: 1.0,
            thrust_back: 0.97,
            motor_time_constant_s: 0.03,
            encoder_noise_counts: 0.3,
            travel_damping_per_s: 0.0,
            faults: Vec::new(),
        }
    }
}

impl SimSettings {
    /// The defaults with `ideal = true`.
    pub fn idealized() -> Self {
        Self {
            ideal: true,
            ..Self::default()
        }
    }
}

/// Time constant with which pitch settles back to `rest_pitch_rad` while the arm rests on the
/// table (the head lies flat on its skids), s.
pub const TABLE_SETTLE_TIME_S: f64 = 0.05;

/// Tolerance on fault onset times for accumulated rounding in simulated time, s.
const FAULT_TIME_TOLERANCE_S: f64 = 1e-9;

/// The simulated rig. See the crate docs.
#[derive(Debug, Clone)]
pub struct SimRig {
    plant: Plant,
    settings: SimSettings,
    x: State,
    t: f64,
    cmd: MotorVolts,
    applied: MotorVolts,
    rng: Rng,
    /// Latched raw counts (before jump offsets) of frozen encoders, `[travel, pitch, elevation]`.
    frozen: [Option<i64>; 3],
    /// Resting on the table at the end of the last sub-step (contact friction holds).
    on_table: bool,
    /// The optional IMU ([`SimRig::with_imu`]).
    imu: Option<imu::SimImu>,
    /// The sub-step's constants, for the sub-step length they were computed for.
    step: StepConstants,
    /// What the settings imply, computed once (the settings do not change).
    fixed: Fixed,
}

/// What the per-tick code needs from the settings, computed once in [`SimRig::new`]: the same
/// values the settings give on every call, so the same numbers bit for bit.
#[derive(Debug, Clone, Copy)]
struct Fixed {
    /// Per axis `[travel, pitch, elevation]`: `f64::from(count_sign)`.
    sign: [f64; 3],
    /// Per axis: `f64::from(counts_per_rev)`.
    cpr: [f64; 3],
    /// Per axis: the angle of count 0 (0, `rest_pitch_rad`, `rest_elevation_rad`).
    zero: [f64; 3],
    /// The encoder noise's standard deviation, counts (0 when ideal).
    sigma: f64,
    /// Whether the motors lag (not ideal, and a positive time constant).
    lag: bool,
    /// The thrust factors (front, back): 1 when ideal.
    thrust: (f64, f64),
    /// The travel damping, 1/s (0 when ideal).
    damping: f64,
    /// `cos e` at the table, `sin_cos(rest_elevation_rad).1`.
    table_cos_e: f64,
}

impl Fixed {
    fn new(s: &SimSettings) -> Self {
        let tau = s.motor_time_constant_s;
        Self {
            sign: s.count_sign.map(f64::from),
            cpr: s.counts_per_rev.map(f64::from),
            zero: [0.0, s.rest_pitch_rad, s.rest_elevation_rad],
            sigma: if s.ideal { 0.0 } else { s.encoder_noise_counts },
            lag: !(s.ideal || tau.is_nan() || tau <= 0.0),
            thrust: if s.ideal {
                (1.0, 1.0)
            } else {
                (s.thrust_front, s.thrust_back)
            },
            damping: if s.ideal { 0.0 } else { s.travel_damping_per_s },
            table_cos_e: heli_model::sin_cos(s.rest_elevation_rad).1,
        }
    }

    /// The count of the axis of index `i` at `angle` with `noise_counts` added, before
    /// rounding: scaled, signed and zeroed at the rest pose.
    #[inline(always)]
    fn exact_count(&self, i: usize, angle: f64, noise_counts: f64) -> f64 {
        self.sign[i] * (angle - self.zero[i]) * self.cpr[i] / TAU + noise_counts
    }

    /// [`Fixed::raw_count`] saturated to `i32` (the same number), by the cheaper rounding of
    /// the read without faults.
    #[inline(always)]
    fn count(&self, i: usize, angle: f64, noise_counts: f64) -> i32 {
        round_count(self.exact_count(i, angle, noise_counts))
    }

    /// The count of `axis` at the state `x` with `noise_counts` added, rounded (halves away
    /// from zero) to `i64`: `as` saturates and maps NaN to 0; read() refuses non-finite states
    /// before this.
    fn raw_count(&self, axis: Axis, x: &State, noise_counts: f64) -> i64 {
        let i = axis.index();
        round_to_i64(self.exact_count(i, x[axis.state_index()], noise_counts))
    }
}

/// What a sub-step of length `h` needs that depends only on `h` and the settings: computed
/// once for a sub-step length, not on every sub-step.
#[derive(Debug, Clone, Copy)]
struct StepConstants {
    /// The sub-step length these are for, s (NaN: none yet).
    h: f64,
    /// The motor lag over a sub-step, `exp(-h / tau)`.
    decay: f64,
    /// The mean of the lag's response over a sub-step, `(1 - exp(-h / tau)) / (h / tau)`.
    mean_gain: f64,
    /// The pitch's settling on the table over a sub-step, `1 - exp(-h / TABLE_SETTLE_TIME_S)`.
    settle: f64,
}

impl StepConstants {
    const NONE: Self = Self {
        h: f64::NAN,
        decay: 0.0,
        mean_gain: 0.0,
        settle: 0.0,
    };

    // Out of line and cold: inlined, the compiler computed the `exp`s on every sub-step
    // before testing whether they were needed (they are pure), which undid the caching.
    #[cold]
    #[inline(never)]
    fn new(h: f64, tau: f64) -> Self {
        let r = h / tau;
        Self {
            h,
            decay: (-r).exp(),
            // (1 - exp(-r)) / r, with its limit 1 for r -> 0 (an infinite time constant).
            mean_gain: if r > 0.0 { -(-r).exp_m1() / r } else { 1.0 },
            settle: -(-h / TABLE_SETTLE_TIME_S).exp_m1(),
        }
    }
}

impl SimRig {
    /// A rig at time 0 in the settings' start pose. Validates nothing; clamps `substeps >= 1`.
    pub fn new(plant: Plant, mut settings: SimSettings) -> Self {
        settings.substeps = settings.substeps.max(1);
        let (x, volts) = match settings.start {
            Start::Rest => {
                let mut x = State::zeros();
                x[idx::P] = settings.rest_pitch_rad;
                x[idx::E] = settings.rest_elevation_rad;
                (x, MotorVolts::default())
            }
            Start::Hover => plant.equilibrium(),
        };
        let fixed = Fixed::new(&settings);
        Self {
            rng: Rng::new(settings.seed),
            plant,
            settings,
            x,
            t: 0.0,
            cmd: volts,
            applied: volts,
            frozen: [None; 3],
            on_table: false,
            imu: None,
            step: StepConstants::NONE,
            fixed,
        }
    }

    /// Adds an IMU (see the crate docs): from now on every [`Rig::read`] reports
    /// `RigSample::imu`, a fresh reading when one is due (the first read, then every
    /// `1 / rate_hz` s of simulated time), else the last one with `fresh = false`.
    #[must_use]
    pub fn with_imu(mut self, settings: SimImuSettings) -> Self {
        self.imu = Some(imu::SimImu::new(settings, self.t));
        self
    }

    /// The IMU's settings, if the rig has one.
    pub fn imu_settings(&self) -> Option<&SimImuSettings> {
        self.imu.as_ref().map(|i| &i.settings)
    }

    /// Integrates the plant over `dt_s` seconds with the last written command held: RK4 at
    /// `substeps` equal sub-steps, with the motor lag, thrust factors, the faults active at
    /// each sub-step's start, and the mechanical limits applied after each sub-step.
    ///
    /// A non-finite or non-positive `dt_s` does nothing.
    pub fn advance(&mut self, dt_s: f64) {
        // Finite and positive (NaN fails both).
        if !(dt_s > 0.0 && dt_s < f64::INFINITY) {
            return;
        }
        let n = self.settings.substeps.max(1);
        let t0 = self.t;
        if n == 1 {
            // The loop below with one sub-step, written out (dt_s / 1 is dt_s, t0 + 0 h is
            // t0, t0 + 1 h is t0 + dt_s): the same numbers, without the loop's set-up.
            self.substep(t0, dt_s);
            self.latch_freezes(t0 + dt_s);
            self.t = t0 + dt_s;
            return;
        }
        let h = dt_s / f64::from(n);
        for i in 0..n {
            self.substep(t0 + f64::from(i) * h, h);
            self.latch_freezes(t0 + f64::from(i + 1) * h);
        }
        self.t = t0 + dt_s;
    }

    /// Simulated time since construction, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// The true (physical) state `[p, p_dot, e, e_dot, lambda, lambda_dot]`.
    pub fn state(&self) -> State {
        self.x
    }

    /// Overwrites the physical state (time, motors, fault latches and noise are kept). Limits
    /// are not applied until the next sub-step.
    pub fn set_state(&mut self, x: State) {
        self.x = x;
        self.on_table = false;
    }

    /// Motor volts after the lag (what produces thrust, before thrust factors and faults).
    pub fn applied_motor_volts(&self) -> MotorVolts {
        self.applied
    }

    /// The last accepted command (0 V after a refused one).
    pub fn commanded_motor_volts(&self) -> MotorVolts {
        self.cmd
    }

    /// Whether the arm rested on the table at the end of the last sub-step.
    pub fn is_resting_on_table(&self) -> bool {
        self.on_table
    }

    /// The plant behind the rig.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The settings (with `substeps` clamped).
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// The counts a perfect encoder would read at `x`: scaled, signed, zeroed at the rest pose
    /// and rounded, without noise or faults.
    pub fn ideal_counts(&self, x: &State) -> EncoderCounts {
        let c = Axis::ALL.map(|a| saturate(self.fixed.raw_count(a, x, 0.0)));
        EncoderCounts {
            travel: c[0],
            pitch: c[1],
            elevation: c[2],
        }
    }

    /// The constants of a sub-step of `h` seconds (computed when `h` changes).
    fn step_constants(&mut self, h: f64) -> StepConstants {
        if self.step.h.to_bits() != h.to_bits() {
            self.step = StepConstants::new(h, self.settings.motor_time_constant_s);
        }
        self.step
    }

    /// Motor lifts (N) held over one sub-step starting at `t_s`, advancing the motor lag.
    fn lifts_and_lag(&mut self, t_s: f64, c: &StepConstants) -> (f64, f64) {
        let s = &self.settings;
        let (v_front, v_back) = if !self.fixed.lag {
            self.applied = self.cmd;
            (self.cmd.front, self.cmd.back)
        } else {
            // v(t) = cmd + (v0 - cmd) exp(-t / tau), exact for a held command. The lift over
            // the sub-step uses the mean of v(t), so the thrust impulse per sub-step is exact.
            let (decay, mean_gain) = (c.decay, c.mean_gain);
            let step = |v0: f64, cmd: f64| (cmd + (v0 - cmd) * decay, cmd + (v0 - cmd) * mean_gain);
            let (front, mean_front) = step(self.applied.front, self.cmd.front);
            let (back, mean_back) = step(self.applied.back, self.cmd.back);
            self.applied = MotorVolts { front, back };
            (mean_front, mean_back)
        };
        let (mut f_front, mut f_back) = self.fixed.thrust;
        for fault in &s.faults {
            if let FaultKind::ThrustLoss { motor, factor } = fault.kind
                && active(fault.at_s, t_s)
            {
                match motor {
                    Motor::Front => f_front *= factor,
                    Motor::Back => f_back *= factor,
                }
            }
        }
        let k_f = self.plant.params().k_f;
        (k_f * v_front * f_front, k_f * v_back * f_back)
    }

    #[inline(always)]
    fn substep(&mut self, t_s: f64, h: f64) {
        let constants = self.step_constants(h);
        let (lift_front, lift_back) = self.lifts_and_lag(t_s, &constants);
        let damping = self.fixed.damping;
        // Borrowed, not copied. The lift is held over the sub-step: its terms are computed
        // once, not on every RK4 stage.
        let plant = &self.plant;
        let held = plant.held_lift(lift_front, lift_back);
        let mut x = plant.rk4_step_held(&self.x, h, &held, damping);
        let mut on_table = false;
        if !self.settings.ideal {
            let s = &self.settings;
            // Pitch stops, inelastic.
            if x[idx::P] > s.pitch_limit_rad {
                x[idx::P] = s.pitch_limit_rad;
                x[idx::P_DOT] = x[idx::P_DOT].min(0.0);
            } else if x[idx::P] < -s.pitch_limit_rad {
                x[idx::P] = -s.pitch_limit_rad;
                x[idx::P_DOT] = x[idx::P_DOT].max(0.0);
            }
            // Upper elevation stop, inelastic.
            if x[idx::E] > s.elevation_max_rad {
                x[idx::E] = s.elevation_max_rad;
                x[idx::E_DOT] = x[idx::E_DOT].min(0.0);
            }
            // The table: inelastic floor; while resting (net elevation acceleration not
            // upward) contact friction holds travel and pitch, and the head settles flat.
            if x[idx::E] <= s.rest_elevation_rad {
                x[idx::E] = s.rest_elevation_rad;
                x[idx::E_DOT] = x[idx::E_DOT].max(0.0);
                // The net elevation acceleration there, `derivative_held`'s (whose `cos e` is
                // the table's: `e` is at it).
                if x[idx::E_DOT] <= 0.0
                    && plant.elevation_accel_held(x[idx::P], self.fixed.table_cos_e, &held) <= 0.0
                {
                    if self.on_table {
                        // Already resting through the whole sub-step: friction held the
                        // positions (the landing sub-step keeps its integrated motion).
                        x[idx::P] = self.x[idx::P];
                        x[idx::LAMBDA] = self.x[idx::LAMBDA];
                    }
                    on_table = true;
                    x[idx::E_DOT] = 0.0;
                    x[idx::P_DOT] = 0.0;
                    x[idx::LAMBDA_DOT] = 0.0;
                    x[idx::P] += (s.rest_pitch_rad - x[idx::P]) * constants.settle;
                }
            }
        }
        self.x = x;
        self.on_table = on_table;
    }

    /// The encoder noise of one axis, counts (drawn on every read for every axis).
    #[inline(always)]
    fn noise(&mut self) -> f64 {
        let sigma = self.fixed.sigma;
        if sigma > 0.0 {
            sigma * self.rng.gaussian()
        } else {
            0.0
        }
    }

    /// The counts `[travel, pitch, elevation]` of a read without faults: the state's and the
    /// noise's.
    #[inline(always)]
    fn clean_counts(&mut self) -> [i32; 3] {
        let travel = self.noise();
        let travel = self.fixed.count(0, self.x[idx::LAMBDA], travel);
        let pitch = self.noise();
        let pitch = self.fixed.count(1, self.x[idx::P], pitch);
        let elevation = self.noise();
        let elevation = self.fixed.count(2, self.x[idx::E], elevation);
        [travel, pitch, elevation]
    }

    /// The counts of a read with faults: frozen encoders hold, jumps add.
    #[inline(never)]
    fn faulty_counts(&mut self) -> [i32; 3] {
        self.latch_freezes(self.t);
        let mut c = [0i32; 3];
        for axis in Axis::ALL {
            let i = axis.index();
            // Noise is drawn for every axis on every read, frozen or not, so that faults do not
            // shift the noise stream of the other axes.
            let noise = self.noise();
            let mut raw =
                self.frozen[i].unwrap_or_else(|| self.fixed.raw_count(axis, &self.x, noise));
            for fault in &self.settings.faults {
                if let FaultKind::EncoderJump { axis: a, counts } = fault.kind
                    && a == axis
                    && active(fault.at_s, self.t)
                {
                    raw = raw.saturating_add(i64::from(counts));
                }
            }
            c[i] = saturate(raw);
        }
        c
    }

    /// Latches the count of every encoder whose freeze fault is active at `t_s`.
    fn latch_freezes(&mut self, t_s: f64) {
        for fault in &self.settings.faults {
            if let FaultKind::EncoderFreeze { axis } = fault.kind
                && active(fault.at_s, t_s)
                && self.frozen[axis.index()].is_none()
            {
                self.frozen[axis.index()] = Some(self.fixed.raw_count(axis, &self.x, 0.0));
            }
        }
    }
}

/// Whether a fault with onset `at_s` is active at `t_s`.
fn active(at_s: f64, t_s: f64) -> bool {
    t_s >= at_s - FAULT_TIME_TOLERANCE_S
}

/// `x.round() as i64` (halves away from zero, saturating, NaN to 0) without the library
/// call `round` is on x86-64 without SSE4.1: below 2^52 the truncation and the exact
/// fraction it leaves decide.
fn round_to_i64(x: f64) -> i64 {
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = x as i64;
        // Exact: x and its truncation share their exponent's grid.
        let f = x - t as f64;
        t + i64::from(f >= 0.5) - i64::from(f <= -0.5)
    } else {
        x.round() as i64
    }
}

/// `saturate(round_to_i64(x))`, the count of `x`, with fewer instructions: below 2^30 in
/// magnitude, `|x| + 1.5 * 2^52` rounds `|x|` to an integer (to even on a tie) in the
/// mantissa's low bits, the exact remainder says whether a tie went down (then it goes up:
/// halves away from zero), and the sign is put back; beyond, the library's way.
#[inline(always)]
fn round_count(x: f64) -> i32 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let a = x.abs();
    if a < 1_073_741_824.0 {
        let r = a + MAGIC;
        // r is in [2^52, 2^53), where the spacing is 1: its bits count the integers.
        let k = (r.to_bits() - MAGIC.to_bits()) as i32;
        // Both exact: r - MAGIC is the integer k, a - k the rounding's remainder.
        let k = k + i32::from(a - (r - MAGIC) == 0.5);
        if x.is_sign_negative() { -k } else { k }
    } else {
        saturate(round_to_i64(x))
    }
}

fn saturate(c: i64) -> i32 {
    c.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

impl Rig for SimRig {
    /// Encoder counts of the current state, and the IMU's sample if the rig has one
    /// ([`SimRig::with_imu`]; else `imu` is `None`).
    ///
    /// # Errors
    /// [`ErrorKind::OutOfRange`] if the simulated state is not finite.
    fn read(&mut self) -> Result<RigSample, HalError> {
        if !self.x.iter().all(|v| v.is_finite()) {
            return Err(HalError::new(
                ErrorKind::OutOfRange,
                "simulated state is not finite",
            ));
        }
        // Without faults nothing freezes or jumps: the counts of the state and the noise alone.
        let c = if self.settings.faults.is_empty() {
            self.clean_counts()
        } else {
            self.faulty_counts()
        };
        // The fields borrowed apart: no copy of the state for a rig without an IMU.
        let imu = match self.imu.as_mut() {
            Some(imu) => Some(imu.read(self.t, &self.x)),
            None => None,
        };
        Ok(RigSample {
            counts: EncoderCounts {
                travel: c[0],
                pitch: c[1],
                elevation: c[2],
            },
            imu,
            board_elapsed_us: None,
        })
    }

    /// Stores the command; it is held over the following [`SimRig::advance`] calls. No DAC
    /// saturation is modelled (the engine saturates).
    ///
    /// # Errors
    /// [`ErrorKind::OutOfRange`] for a non-finite command; the motors are then commanded to 0 V.
    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        if !cmd.is_finite() {
            self.cmd = MotorVolts::default();
            return Err(HalError::new(
                ErrorKind::OutOfRange,
                "motor command is not finite; motors set to 0 V",
            ));
        }
        self.cmd = MotorVolts {
            front: cmd.front,
            back: cmd.back,
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{round_count, round_to_i64, saturate};

    /// A small deterministic generator for the tests (SplitMix64).
    fn bits(state: &mut u64) -> u64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn count_rounding_is_the_saturated_librarys() {
        let check = |x: f64| {
            assert_eq!(
                round_count(x),
                saturate(x.round() as i64),
                "{x:e} ({:#x})",
                x.to_bits()
            );
        };
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            1_073_741_823.5,
            -1_073_741_823.5,
            1_073_741_824.0,
            -1_073_741_824.0,
            2_147_483_647.5,
            -2_147_483_648.5,
            1e300,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            check(x);
            check(x.next_up());
            check(x.next_down());
        }
        // Every quarter (halves and their neighbours) over the counts an encoder reaches and
        // around 2^30.
        for k in -400_000i64..400_000 {
            for base in [
                0.0,
                1_073_741_824.0 - 200_000.0,
                -1_073_741_824.0 + 200_000.0,
            ] {
                let x = base + k as f64 * 0.25;
                check(x);
                check(x.next_up());
                check(x.next_down());
            }
        }
        // Random magnitudes below 2^33 (every exponent, random mantissas) and random bits.
        let mut state = 1;
        for _ in 0..3_000_000 {
            let b = bits(&mut state);
            let mantissa = b & ((1 << 52) - 1);
            let exponent = 1023 - 60 + (b >> 52) % 94;
            let x = f64::from_bits((b & (1 << 63)) | exponent << 52 | mantissa);
            check(x);
            check(f64::from_bits(bits(&mut state)));
        }
    }

    #[test]
    fn rounding_is_the_librarys() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            9.3e18,
            -9.3e18,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for k in -20_000..20_000 {
            let x = f64::from(k) * 0.25;
            values.extend([
                x,
                f64::from_bits(x.to_bits() + 1),
                x.next_down(),
                x.next_up(),
            ]);
        }
        for x in values {
            assert_eq!(round_to_i64(x), x.round() as i64, "{x:e}");
        }
    }
}
