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
    /// `[loop]`: the control loop's rate.
    #[serde(rename = "loop")]
    pub control_loop: LoopSection,
    /// `[control]`: which controller flies, and the motor limits.
    pub control: ControlSection,
    /// `[estimator]`: where the velocities come from.
    pub estimator: EstimatorSection,
    /// `[kalman]`: noise covariances of the Kalman filter.
    pub kalman: KalmanSection,
    /// `[shaping]`: the LQR modes' reference shaping.
    pub shaping: ShapingSection,
    /// `[elevation_hold]`: the elevation-angle loop the rate controllers use to lift off and land.
    pub elevation_hold: ElevationHoldSection,
    /// `[joystick]`: shaping of the two axes.
    pub joystick: JoystickSection,
    /// `[feedforward]`: the report's Part 1, joystick straight to the motors.
    pub feedforward: FeedforwardSection,
    /// `[encoders]`: counts to radians.
    pub encoders: EncodersSection,
    /// `[sim]`: the simulated rig's realism and faults.
    pub sim: SimSection,
    /// `[scenario]`: the references when no joystick flies.
    pub scenario: ScenarioSection,
    /// `[supervisor]`: arming, failsafes, landing.
    pub supervisor: SupervisorSection,
    /// `[realtime]`: the daemon's thread setup, telemetry and logs.
    pub realtime: RealtimeSection,
    /// `[rig]`: which rig the daemon flies (the simulated one, or the serial I/O board).
    pub rig: RigSection,
    /// `[imu]`: the lab's Arduino IMU on its own serial port.
    pub imu: ImuSection,
    /// `[emulator]`: what `heli emulate-rig` plays (line faults, IMU noise).
    pub emulator: EmulatorSection,
    /// `[quanser]`: the Q8-USB card and Quanser's HIL library (`[rig] backend = "quanser"`).
    pub quanser: QuanserSection,
    /// `[live]`: the daemon's live view (Foxglove WebSocket).
    pub live: LiveSection,
}

/// `[live]`: the flight served live over the Foxglove WebSocket protocol while `heli run`
/// flies (`heli run --live [ADDR]` turns it on too).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSection {
    /// Serve the live view (default false).
    pub enabled: bool,
    /// Address and port to listen on (default `"127.0.0.1:8765"`, this machine only; the
    /// view has no authentication).
    pub address: String,
    /// Ticks published per second on each channel, Hz (default 100; at most the loop rate:
    /// the log keeps every tick).
    pub rate_hz: f64,
}

impl Default for LiveSection {
    fn default() -> Self {
        Self {
            enabled: false,
            address: "127.0.0.1:8765".to_owned(),
            rate_hz: 100.0,
        }
    }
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
    /// Six poles, rad/s, and one more per entry of `disturbances`: numbers or `[re, im]`
    /// pairs (default the report's eq. 52: `[-150, -155, -130, -135, -140, -145]`).
    pub poles: Vec<PoleSpec>,
    /// Constant biases the observer (or the Kalman filter) estimates as extra states:
    /// `"v_s"` (on the sum voltage: a lift error, K_f off) and `"v_d"` (on the difference:
    /// unequal motors), which the LQR modes cancel, and `"travel"` (on the travel
    /// acceleration: a cable's or the bearing's torque) (default none, the report's).
    pub disturbances: Vec<Disturbance>,
    /// The model the estimate is predicted with: `"linear"` (the linearisation at hover, the
    /// report's; default) or `"nonlinear"` (the linear prediction plus the nonlinear model's
    /// difference in the elevation and travel accelerations: no bias from `cos e`, `cos p`,
    /// `sin p` away from hover).
    pub prediction: Prediction,
    /// The motors' first-order lag the estimators predict with, s (default: none, the
    /// report's: thrust follows the voltage at once).
    pub motor_lag_s: Option<f64>,
}

/// An input bias an estimator can estimate (`[observer] disturbances`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Disturbance {
    /// On `V_s` (sum).
    VS,
    /// On `V_d` (difference).
    VD,
    /// On the travel acceleration.
    Travel,
}

impl Disturbance {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            Disturbance::VS => "v_s",
            Disturbance::VD => "v_d",
            Disturbance::Travel => "travel",
        }
    }

    /// Index among the estimators' biases `[d_s, d_d, d_lambda]`.
    pub fn index(self) -> usize {
        match self {
            Disturbance::VS => 0,
            Disturbance::VD => 1,
            Disturbance::Travel => 2,
        }
    }
}

/// The estimators' prediction model (`[observer] prediction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prediction {
    /// The linearisation at hover.
    #[default]
    Linear,
    /// The linearisation plus the nonlinear model's difference.
    Nonlinear,
}

impl Default for ObserverSection {
    fn default() -> Self {
        Self {
            measured: vec![Angle::P, Angle::E, Angle::Lambda],
            poles: [-150.0, -155.0, -130.0, -135.0, -140.0, -145.0]
                .into_iter()
                .map(PoleSpec::Real)
                .collect(),
            disturbances: Vec::new(),
            prediction: Prediction::Linear,
            motor_lag_s: None,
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
    /// Elevation PID proportional gain on `e_c - e`, V/rad (default 15, the lab's).
    pub k_ep: Option<f64>,
    /// Elevation PID integral gain, V/(rad s) (default 5).
    pub k_ei: Option<f64>,
    /// Elevation PID derivative gain on `-e_dot`, V s/rad (default 12).
    pub k_ed: Option<f64>,
    /// Bound on the elevation integral term, V (default 3).
    pub integral_limit_v: Option<f64>,
}

/// `[travel]`: `p_c = k_rp (lambda_dot_c - lambda_dot)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TravelSection {
    /// Travel-rate gain, rad per rad/s; must be negative (default -1.6, the report's choice).
    pub k_rp: f64,
    /// Bound on the pitch reference the travel loop asks for, rad (default 0.5).
    pub max_pitch_ref_rad: f64,
}

impl Default for TravelSection {
    fn default() -> Self {
        Self {
            k_rp: -1.6,
            max_pitch_ref_rad: 0.5,
        }
    }
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopSection {
    /// Control loop rate, Hz (default 1000). The observer is discretised at this period.
    pub rate_hz: f64,
}

impl Default for LoopSection {
    fn default() -> Self {
        Self { rate_hz: 1000.0 }
    }
}

/// A controller the loop can fly with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlMode {
    /// Joystick straight to `V_s`, `V_d` (the report's Part 1). Open loop.
    Feedforward,
    /// Elevation PID and PD pitch (Part 2.1).
    Pd,
    /// Travel-rate P cascaded on the PD pitch (Part 2.2).
    PdTravel,
    /// 3-state LQR with feed-forward (Part 3.2).
    Lqr,
    /// 5-state LQR with integral action (Part 3.3).
    LqrI,
}

impl ControlMode {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            ControlMode::Feedforward => "feedforward",
            ControlMode::Pd => "pd",
            ControlMode::PdTravel => "pd-travel",
            ControlMode::Lqr => "lqr",
            ControlMode::LqrI => "lqr-i",
        }
    }
}

/// Which feed-forward the LQR with integral action uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LqrIFeedforward {
    /// `P = inv(C inv(B K_x - A) B)` from its own state gain: references are met before the
    /// integrators act.
    Own,
    /// The 3-state LQR's `P`, as the report did.
    Lqr,
}

/// `[control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    /// `"feedforward"`, `"pd"`, `"pd-travel"`, `"lqr"` or `"lqr-i"` (default `"lqr-i"`).
    pub mode: ControlMode,
    /// Feed-forward of `lqr-i`: `"own"` (default) or `"lqr"` (the report's reuse).
    pub lqr_i_feedforward: LqrIFeedforward,
    /// Lowest command per motor, V (default -5: the DAC's saturation blocks).
    pub motor_min_v: f64,
    /// Highest command per motor, V (default 5).
    pub motor_max_v: f64,
    /// `"clamp"` (default): integrate always, bound each integrator's share of the outputs;
    /// `"conditional"`: also skip increments that push a clipped motor further; `"off"`.
    pub anti_windup: AntiWindupMode,
    /// Bound on each LQR-I integrator's share of `V_s` and `V_d`, V (default 2).
    pub integrator_limit_v: f64,
    /// LQR-I pauses the pitch integrator while the pitch is farther than this from its
    /// reference and moving toward it (a step's transient), rad (default: never pause).
    pub pitch_integral_band_rad: Option<f64>,
    /// The LQR modes hover at `V_s_star cos e / cos p`, the nonlinear model's equilibrium at
    /// the estimated attitude, instead of `V_s_star` (default false, the report's).
    pub attitude_trim: bool,
    /// What gives way when a command does not fit the motors: `"per-motor"` (default, the
    /// lab's saturation blocks: each motor clamped) or `"pitch"` (`V_d` kept, `V_s` moved to
    /// fit: a rig short of lift sinks level instead of losing its pitch).
    pub saturation_priority: SaturationPriorityMode,
}

/// What gives way when a command does not fit the motors' bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SaturationPriorityMode {
    /// Each motor clamped on its own.
    #[default]
    PerMotor,
    /// `V_d` kept, `V_s` moved into the range where both motors fit.
    Pitch,
}

/// Anti-windup of the integrators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AntiWindupMode {
    /// Bound each integrator's share of the outputs.
    Clamp,
    /// Bound, and skip increments that push a clipped motor further into saturation.
    Conditional,
    /// Plain integrators.
    Off,
}

impl Default for ControlSection {
    fn default() -> Self {
        Self {
            mode: ControlMode::LqrI,
            lqr_i_feedforward: LqrIFeedforward::Own,
            motor_min_v: -5.0,
            motor_max_v: 5.0,
            anti_windup: AntiWindupMode::Clamp,
            integrator_limit_v: 2.0,
            pitch_integral_band_rad: None,
            attitude_trim: false,
            saturation_priority: SaturationPriorityMode::PerMotor,
        }
    }
}

/// A source of the state estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// Measured angles, rates from the filtered derivative `w s / (s + w)`.
    Derivative,
    /// The Luenberger observer of `[observer]`, discretised at the loop period.
    Luenberger,
    /// A steady-state discrete Kalman filter with `[kalman]`'s covariances.
    Kalman,
    /// The extended Kalman filter on the nonlinear model, with each motor's thrust factor as
    /// a state: `[kalman]`'s covariances and its `q_thrust`, `thrust_variance_initial`.
    Ekf,
}

impl EstimatorKind {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Derivative => "derivative",
            EstimatorKind::Luenberger => "luenberger",
            EstimatorKind::Kalman => "kalman",
            EstimatorKind::Ekf => "ekf",
        }
    }
}

/// `[estimator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorSection {
    /// `"derivative"`, `"luenberger"`, `"kalman"` or `"ekf"` (default `"luenberger"`).
    pub kind: EstimatorKind,
    /// Corner of the filtered derivative, rad/s (default 50, the lab template's).
    pub derivative_cutoff_rad_per_s: f64,
}

impl Default for EstimatorSection {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Luenberger,
            derivative_cutoff_rad_per_s: 50.0,
        }
    }
}

/// `[kalman]`: `x[k+1] = Ad x + Bd u + w`, `y = C x + v`, measured angles of `[observer]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KalmanSection {
    /// Diagonal of the process noise covariance per tick, state units squared
    /// (default `[1e-8, 1e-4, 1e-8, 1e-5, 1e-8, 1e-5]`).
    pub q: [f64; 6],
    /// Measurement noise variance per measured angle `[p, e, lambda]`, rad^2 (default
    /// `[2e-6, 2e-6, 5e-7]`: about one encoder count).
    pub r: [f64; 3],
    /// Process noise per tick of the bias states of `[observer] disturbances`, on
    /// `[v_s, v_d, travel]`: V^2, V^2, (rad/s^2)^2 (default `[1e-8, 1e-8, 1e-8]`).
    pub q_disturbance: [f64; 3],
    /// `estimator.kind = "ekf"`: process noise per tick of the thrust factors' deviations
    /// `[front, back]` (default `[1e-10, 1e-10]`).
    pub q_thrust: [f64; 2],
    /// `estimator.kind = "ekf"`: variance of each thrust factor's deviation at the start
    /// (default 0.01: 10 % standard deviation).
    pub thrust_variance_initial: f64,
}

impl Default for KalmanSection {
    fn default() -> Self {
        Self {
            q: [1e-8, 1e-4, 1e-8, 1e-5, 1e-8, 1e-5],
            r: [2e-6, 2e-6, 5e-7],
            q_disturbance: [1e-8, 1e-8, 1e-8],
            q_thrust: [1e-10, 1e-10],
            thrust_variance_initial: 0.01,
        }
    }
}

/// `[shaping]`: steps of the references turned into the fastest trajectories the model
/// allows with these voltages, with the matching feed-forward (LQR modes only). A key left
/// out leaves that axis unshaped (the report's).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShapingSection {
    /// Pitch: the largest `V_d` the trajectory's acceleration may ask for, V (default: none,
    /// unshaped).
    pub pitch_v_d_max_v: Option<f64>,
    /// Elevation rate: the largest `V_s - V_s_star` the trajectory's acceleration may ask
    /// for, V (default: none, unshaped).
    pub elevation_v_s_max_v: Option<f64>,
    /// How far the feed-forward leads the trajectory the feedback follows, s: the motors'
    /// lag (default 0).
    pub feedforward_lead_s: f64,
}

/// `[elevation_hold]`: `e_dot_c = clamp(gain (e_target - e), +-max_rate)`, slew-limited.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ElevationHoldSection {
    /// 1/s (default 1.0).
    pub gain_per_s: f64,
    /// rad/s (default 0.3).
    pub max_rate_rad_per_s: f64,
    /// rad/s^2 (default 1.0).
    pub max_accel_rad_per_s2: f64,
}

impl Default for ElevationHoldSection {
    fn default() -> Self {
        Self {
            gain_per_s: 1.0,
            max_rate_rad_per_s: 0.3,
            max_accel_rad_per_s2: 1.0,
        }
    }
}

/// `[joystick]`: dead zone, then the gain that maps the rest back onto [-1, 1], then per axis
/// a scale into reference units and a sign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JoystickSection {
    /// Linux evdev device of the joystick, e.g. `"/dev/input/by-id/usb-...-event-joystick"`
    /// (default: none, the scenario gives the references).
    pub device: Option<String>,
    /// evdev code of the x axis (default `"ABS_X"`).
    pub x_axis: String,
    /// evdev code of the y axis (default `"ABS_Y"`).
    pub y_axis: String,
    /// Button that arms the rig when `supervisor.auto_arm` is false (default `"BTN_TRIGGER"`).
    pub arm_button: String,
    /// Button that lands (default `"BTN_THUMB"`).
    pub land_button: String,
    /// Emergency button: motors cut at once (default `"BTN_THUMB2"`).
    pub cut_button: String,
    /// How often the reader thread polls the device, Hz (default 100, the lab's rate).
    pub poll_hz: f64,
    /// Dead zone on each raw axis (default 0.1).
    pub dead_zone: f64,
    /// x axis full scale: pitch reference rad, or travel rate rad/s in `pd-travel`
    /// (default 0.5).
    pub x_scale: f64,
    /// y axis full scale: elevation rate reference, rad/s (default 0.3).
    pub y_scale: f64,
    /// Sign of the x axis (default 1).
    pub x_sign: f64,
    /// Sign of the y axis (default -1, the init file's: stick forward is down).
    pub y_sign: f64,
}

impl Default for JoystickSection {
    fn default() -> Self {
        Self {
            device: None,
            x_axis: "ABS_X".to_owned(),
            y_axis: "ABS_Y".to_owned(),
            arm_button: "BTN_TRIGGER".to_owned(),
            land_button: "BTN_THUMB".to_owned(),
            cut_button: "BTN_THUMB2".to_owned(),
            poll_hz: 100.0,
            dead_zone: 0.1,
            x_scale: 0.5,
            y_scale: 0.3,
            x_sign: 1.0,
            y_sign: -1.0,
        }
    }
}

/// `[feedforward]`: `V_s = V_s_star + gain_s_v y`, `V_d = gain_d_v x` (shaped joystick axes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedforwardSection {
    /// V per unit y (default 7, the report's K).
    pub gain_s_v: f64,
    /// V per unit x (default 7).
    pub gain_d_v: f64,
}

impl Default for FeedforwardSection {
    fn default() -> Self {
        Self {
            gain_s_v: 7.0,
            gain_d_v: 7.0,
        }
    }
}

/// `[encoders]`: `angle = sign * counts * 2 pi / counts_per_rev + offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncodersSection {
    /// Travel counts per revolution (default 8192, quadrature x4).
    pub travel_counts_per_rev: u32,
    /// Pitch counts per revolution (default 4096).
    pub pitch_counts_per_rev: u32,
    /// Elevation counts per revolution (default 4096).
    pub elevation_counts_per_rev: u32,
    /// Travel count direction, 1 or -1 (default 1).
    pub travel_sign: i8,
    /// Pitch count direction (default 1).
    pub pitch_sign: i8,
    /// Elevation count direction (default -1, the lab template's).
    pub elevation_sign: i8,
    /// Added to the pitch angle, rad (default 0).
    pub pitch_offset_rad: f64,
    /// Added to the elevation angle, rad: the elevation the encoder's zero stands for. The
    /// encoders are zeroed with the helicopter resting on the table, about 0.5 rad below
    /// level (default -0.5; the report's offset was -30 deg).
    pub elevation_offset_rad: f64,
}

impl Default for EncodersSection {
    fn default() -> Self {
        Self {
            travel_counts_per_rev: 8192,
            pitch_counts_per_rev: 4096,
            elevation_counts_per_rev: 4096,
            travel_sign: 1,
            pitch_sign: 1,
            elevation_sign: -1,
            pitch_offset_rad: 0.0,
            elevation_offset_rad: -0.5,
        }
    }
}

/// Where the simulated rig starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimStart {
    /// Resting on the table, motors off.
    Rest,
    /// At the equilibrium.
    Hover,
}

/// A motor of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotorName {
    /// Front motor.
    Front,
    /// Back motor.
    Back,
}

/// An encoder axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AxisName {
    /// Travel.
    Travel,
    /// Pitch.
    Pitch,
    /// Elevation.
    Elevation,
}

/// A fault the simulated rig injects, from `at_s` on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum SimFault {
    /// A motor's thrust is multiplied by `factor` (the report saw sudden thrust loss).
    ThrustLoss {
        /// s.
        at_s: f64,
        /// `"front"` or `"back"`.
        motor: MotorName,
        /// 0..1.
        factor: f64,
    },
    /// An encoder stops counting.
    EncoderFreeze {
        /// s.
        at_s: f64,
        /// `"travel"`, `"pitch"` or `"elevation"`.
        axis: AxisName,
    },
    /// An encoder jumps by `counts`.
    EncoderJump {
        /// s.
        at_s: f64,
        /// Axis.
        axis: AxisName,
        /// Counts added.
        counts: i32,
    },
}

/// `[sim]`: realism on by default; `ideal = true` turns off noise, motor lag, unequal thrust,
/// travel damping and the mechanical limits (counts stay whole numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    /// Default false.
    pub ideal: bool,
    /// `"rest"` (default) or `"hover"`.
    pub start: SimStart,
    /// Seed of the noise (default 1).
    pub seed: u64,
    /// RK4 sub-steps per control period (default 1: docs/model.md has the accuracy table).
    pub substeps: u32,
    /// Elevation of the table, rad (default -0.5).
    pub rest_elevation_rad: f64,
    /// Pitch of the head resting on the table, rad (default 0).
    pub rest_pitch_rad: f64,
    /// Upper elevation stop, rad (default 0.576, about 33 deg).
    pub elevation_max_rad: f64,
    /// Pitch stops at +-this, rad (default 0.56, about 32 deg).
    pub pitch_limit_rad: f64,
    /// Front motor thrust factor (default 1.0).
    pub thrust_front: f64,
    /// Back motor thrust factor (default 0.97: the motors differ).
    pub thrust_back: f64,
    /// First-order motor lag, s (default 0.03).
    pub motor_time_constant_s: f64,
    /// Encoder noise, counts rms (default 0.3).
    pub encoder_noise_counts: f64,
    /// Viscous friction on travel, 1/s (default 0).
    pub travel_damping_per_s: f64,
    /// Injected faults, `[[sim.faults]]` tables with `kind`, `at_s` and the kind's keys.
    pub faults: Vec<SimFault>,
}

impl Default for SimSection {
    fn default() -> Self {
        Self {
            ideal: false,
            start: SimStart::Rest,
            seed: 1,
            substeps: 1,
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

/// `[scenario]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSection {
    /// A built-in scenario (`"report"`, `"steps"`, `"hover"`) or a scenario file (default
    /// `"report"`); `--scenario` overrides it.
    pub name: String,
}

impl Default for ScenarioSection {
    fn default() -> Self {
        Self {
            name: "report".to_owned(),
        }
    }
}

/// `[supervisor]`: arming, failsafe thresholds and landing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorSection {
    /// Arm by itself once the encoders are still and plausible (default true; a real rig arms
    /// from the joystick's arm button).
    pub auto_arm: bool,
    /// How long the encoders must be still before arming, s (default 0.1).
    pub arm_window_s: f64,
    /// Largest angle change over the arming window that counts as still, rad (default 0.02).
    pub at_rest_motion_rad: f64,
    /// From armed to flying, s (default 0).
    pub arm_delay_s: f64,
    /// Fastest possible rate `[travel, pitch, elevation]`, rad/s: a larger step in one tick
    /// (plus two counts of quantisation) is an encoder jump, and cuts the motors (default
    /// `[10, 30, 10]`: the head snapping against a stop or the table is fast; a glitch of the
    /// quadrature lines is hundreds of counts).
    pub max_rate_rad_per_s: [f64; 3],
    /// Pitch envelope, rad: beyond it the rig lands (default 0.5; the stops are at 0.56).
    pub envelope_pitch_rad: f64,
    /// Highest elevation before landing, rad (default 0.5; the stop is at 0.576).
    pub envelope_elevation_max_rad: f64,
    /// Window of the pitch-travel consistency check, s (default 1).
    pub consistency_window_s: f64,
    /// Travel-rate disagreement with the measured pitch over the window that cuts, rad/s
    /// (default 0.15: a frozen pitch encoder at the stop gives about 0.3).
    pub consistency_threshold_rad_per_s: f64,
    /// Joystick silence before holding, s (default 0.5).
    pub joystick_hold_after_s: f64,
    /// Joystick silence before landing, s (default 3).
    pub joystick_land_after_s: f64,
    /// Missed periods in a row before landing: consecutive late wake-ups, counted in the
    /// periods they skipped (default 50).
    pub overrun_streak_limit: u32,
    /// A wake-up that skipped more than this (the loop did not run: the rig flew on its last
    /// command) lands, s (default 0.02).
    pub stall_land_s: f64,
    /// A wake-up that skipped more than this cuts the motors, s (default 0.25).
    pub stall_cut_s: f64,
    /// What a log that cannot be written does to the flight: `"land"` (default: the flight's
    /// record is the point of a lab run) or `"fly-on"` (the flight goes on unrecorded; the
    /// daemon still exits 4 at the end).
    pub on_log_failure: LogFailurePolicy,
    /// Descent rate while landing, rad/s (default 0.15).
    pub landing_rate_rad_per_s: f64,
    /// Touchdown: this close to the table, rad (default 0.04).
    pub touchdown_margin_rad: f64,
    /// Touchdown: slower than this, rad/s (default 0.05).
    pub touchdown_rate_rad_per_s: f64,
    /// Flying, an arm back on the table (0.01 rad from it) after it flew, with a motor at
    /// `[control] motor_max_v` this long (added up), has lost its lift: it lands as out of the
    /// envelope, s (default 2).
    pub lift_lost_after_s: f64,
    /// Motor ramp to 0 after touchdown, s (default 1).
    pub motor_ramp_s: f64,
    /// Open-loop `V_s` ramp to 0 when the estimates cannot be trusted, s (default 3).
    pub blind_ramp_s: f64,
}

impl Default for SupervisorSection {
    fn default() -> Self {
        Self {
            auto_arm: true,
            arm_window_s: 0.1,
            at_rest_motion_rad: 0.02,
            arm_delay_s: 0.0,
            max_rate_rad_per_s: [10.0, 30.0, 10.0],
            envelope_pitch_rad: 0.5,
            envelope_elevation_max_rad: 0.5,
            consistency_window_s: 1.0,
            consistency_threshold_rad_per_s: 0.15,
            joystick_hold_after_s: 0.5,
            joystick_land_after_s: 3.0,
            overrun_streak_limit: 50,
            stall_land_s: 0.02,
            stall_cut_s: 0.25,
            on_log_failure: LogFailurePolicy::Land,
            landing_rate_rad_per_s: 0.15,
            touchdown_margin_rad: 0.04,
            touchdown_rate_rad_per_s: 0.05,
            lift_lost_after_s: 2.0,
            motor_ramp_s: 1.0,
            blind_ramp_s: 3.0,
        }
    }
}

/// What a log that cannot be written does to the flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LogFailurePolicy {
    /// Land at once.
    Land,
    /// Fly on without the log.
    FlyOn,
}

/// `[realtime]`: how the daemon sets up its control thread, and where telemetry goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    /// `SCHED_FIFO` priority of the control thread, 1..99; 0 keeps normal scheduling
    /// (default 80).
    pub priority: u8,
    /// CPU to pin the control thread to (default: not pinned).
    pub cpu: Option<usize>,
    /// Lock all memory (`mlockall`) and pre-fault the stack (default true).
    pub lock_memory: bool,
    /// Stack the control thread pre-faults, bytes (default 262144).
    pub prefault_stack_bytes: usize,
    /// Wake-up latency to ask the kernel's power management for while running, us (default
    /// 0: no deep idle states, as cyclictest does). A large value (e.g. 100000) asks for
    /// nothing the idle states do not already give, which leaves power management as it is.
    pub cpu_dma_latency_us: Option<u32>,
    /// Telemetry ring capacity, records (default 8192: 8 s at 1 kHz).
    pub ring_capacity: usize,
    /// Directory for logs with timestamped names when `--log` is not given (default: none, no
    /// log).
    pub log_dir: Option<String>,
    /// Live status line rate when stderr is a terminal, Hz (default 5).
    pub status_hz: f64,
}

impl Default for RealtimeSection {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: None,
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
            cpu_dma_latency_us: Some(0),
            ring_capacity: 8192,
            log_dir: None,
            status_hz: 5.0,
        }
    }
}

/// Which rig the daemon flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RigBackend {
    /// The simulated rig, in real time (no hardware).
    Sim,
    /// The I/O board on a serial port (`heli-protocol` frames), or `heli emulate-rig`.
    Serial,
    /// The lab's Quanser Q8-USB through Quanser's HIL library (`[quanser]`), or the stand-in
    /// library with `heli emulate-rig --quanser-card`.
    Quanser,
}

impl RigBackend {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            RigBackend::Sim => "sim",
            RigBackend::Serial => "serial",
            RigBackend::Quanser => "quanser",
        }
    }
}

/// `[rig]`: the backend, and for `"serial"` the port and the link's limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigSection {
    /// `"sim"` (default) or `"serial"`.
    pub backend: RigBackend,
    /// Serial device of the I/O board (default `"/dev/heli-io"`, the udev rule's name);
    /// `heli run --port PATH` overrides it.
    pub device: String,
    /// Baud rate, 8N1 (default 1000000: a 1 kHz sample stream needs about 260 kbit/s).
    pub baud: u32,
    /// How long to wait at start for the device to appear and answer the handshake, s; the
    /// rig is disarmed meanwhile (default 10).
    pub connect_timeout_s: f64,
    /// How long one handshake waits for the board's `HelloAck`, ms (default 500).
    pub handshake_timeout_ms: u32,
    /// Board watchdog: motors 0 when no motor command came for this long, ms (default 50).
    pub watchdog_ms: u16,
    /// Reads without a new sample before the sample counts as stale (motors cut), ticks
    /// (default 20).
    pub stale_after_ticks: u32,
    /// The board's sample period, us (default 1000); gaps in its clock count as lost samples.
    pub sample_period_us: u32,
    /// Fraction of bad frames (CRC or framing errors, and lost frames: a gap in the board's
    /// clock no bad frame explains counts once) against intact samples over the window above
    /// which the supervisor lands, 0..1 (default 0.05). A board that goes quiet is stale
    /// (`stale_after_ticks`).
    pub max_error_rate: f64,
    /// Frames the error rate is averaged over (default 500: half a second at 1 kHz).
    pub error_window_frames: u32,
}

impl Default for RigSection {
    fn default() -> Self {
        Self {
            backend: RigBackend::Sim,
            device: "/dev/heli-io".to_owned(),
            baud: 1_000_000,
            connect_timeout_s: 10.0,
            handshake_timeout_ms: 500,
            watchdog_ms: 50,
            stale_after_ticks: 20,
            sample_period_us: 1000,
            max_error_rate: 0.05,
            error_window_frames: 500,
        }
    }
}

/// What clocks the control loop on a Quanser card.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QuanserClock {
    /// The daemon's own absolute-deadline clock, with immediate reads and writes (default).
    Host,
    /// The card's hardware clock: an encoder reader task samples at the loop rate and the
    /// control thread wakes on the task read, as the lab's model runs.
    Card,
}

impl QuanserClock {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            QuanserClock::Host => "host",
            QuanserClock::Card => "card",
        }
    }
}

/// `[quanser]`: the lab's Q8-USB card, through Quanser's HIL library.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuanserSection {
    /// The HIL library's path (default: none, search `libhil.so.1` then `libhil.so` on the
    /// loader's path and in `/opt/quanser/lib`).
    pub library: Option<String>,
    /// The card type `hil_open` is given (default `"q8_usb"`).
    pub card_type: String,
    /// Which card of that type (default `"0"`, the first; the stand-in library takes the
    /// emulated card's socket path here).
    pub card_identifier: String,
    /// Card-specific options (default `"update_rate=normal"`, as the lab's model sets).
    pub card_options: String,
    /// The card's watchdog: it sets the motors to 0 V by itself when the daemon has not
    /// reloaded it for this long, s (default 0.1).
    pub watchdog_s: f64,
    /// `"host"` (default) or `"card"`: what clocks the control loop.
    pub clock: QuanserClock,
    /// Encoder channels of travel, pitch and elevation (default `[0, 1, 2]`, the lab's
    /// wiring).
    pub encoder_channels: [u32; 3],
    /// Analog output channels of the front and back motors (default `[0, 1]`).
    pub analog_channels: [u32; 2],
    /// The analog outputs' range, V (default `[-10, 10]`, as the lab's model sets).
    pub analog_range_v: [f64; 2],
    /// Samples the card's encoder task buffers with `clock = "card"` (default 100: 0.1 s at
    /// 1 kHz; a loop that falls further behind is a rig fault).
    pub task_buffer_samples: u32,
}

impl Default for QuanserSection {
    fn default() -> Self {
        Self {
            library: None,
            card_type: "q8_usb".to_owned(),
            card_identifier: "0".to_owned(),
            card_options: "update_rate=normal".to_owned(),
            watchdog_s: 0.1,
            clock: QuanserClock::Host,
            encoder_channels: [0, 1, 2],
            analog_channels: [0, 1],
            analog_range_v: [-10.0, 10.0],
            task_buffer_samples: 100,
        }
    }
}

/// `[imu]`: the Arduino with the MPU-9250 (115200 baud 8N1; `'A'` asks for one reading).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuSection {
    /// Serial device of the IMU (default: none, no IMU).
    pub device: Option<String>,
    /// Baud rate (default 115200, the Arduino sketch's).
    pub baud: u32,
    /// How often a reading is requested, Hz (default 100).
    pub request_hz: f64,
    /// Use the IMU's attitude and rates as measurements in the Kalman filter (default false:
    /// logged only). Needs `estimator.kind = "kalman"`.
    pub use_in_estimator: bool,
    /// Measurement noise of the accelerometer's pitch and elevation, rad^2 (default 1e-4).
    pub accel_angle_variance_rad2: f64,
    /// Measurement noise of the gyro's Euler rates, (rad/s)^2 (default 1e-4).
    pub gyro_rate_variance: f64,
}

impl Default for ImuSection {
    fn default() -> Self {
        Self {
            device: None,
            baud: 115_200,
            request_hz: 100.0,
            use_in_estimator: false,
            accel_angle_variance_rad2: 1e-4,
            gyro_rate_variance: 1e-4,
        }
    }
}

/// `[emulator]`: `heli emulate-rig` plays the I/O board (and the IMU) with the simulated rig of
/// `[plant]` and `[sim]`; these are its line faults and sensor noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorSection {
    /// Sample period of the board, us (default 1000).
    pub sample_period_us: u32,
    /// Every n-th sample frame is lost (default 0: none).
    pub drop_every_n: u32,
    /// Every n-th sample frame has a corrupted byte (default 0: none).
    pub corrupt_every_n: u32,
    /// Dropping and corrupting begin this many seconds after the host's first frame
    /// (default 0: from the start).
    pub faults_after_s: f64,
    /// The board hangs this many seconds after the first byte from the host (default: never).
    pub stall_after_s: Option<f64>,
    /// The board hangs up (closes the line) this many seconds after the first byte from the
    /// host (default: never).
    pub hangup_after_s: Option<f64>,
    /// IMU readings per second the emulated Arduino can give, Hz (default 200).
    pub imu_rate_hz: f64,
    /// Accelerometer noise, m/s^2 rms (default 0.05).
    pub imu_accel_noise_m_per_s2: f64,
    /// Gyro noise, rad/s rms (default 0.005).
    pub imu_gyro_noise_rad_per_s: f64,
    /// The emulated Q8-USB (`--quanser-card`) refuses to open (default false).
    pub card_refuses_open: bool,
    /// The emulated Q8-USB's reads, writes and watchdog reloads fail from this many seconds
    /// after the host opened it, as with an unplugged cable (default: never).
    pub card_reads_fail_after_s: Option<f64>,
    /// The emulated Q8-USB's watchdog expires by itself this many seconds after the host
    /// opened it (default: never).
    pub card_watchdog_expires_after_s: Option<f64>,
}

impl Default for EmulatorSection {
    fn default() -> Self {
        Self {
            sample_period_us: 1000,
            drop_every_n: 0,
            corrupt_every_n: 0,
            faults_after_s: 0.0,
            stall_after_s: None,
            hangup_after_s: None,
            imu_rate_hz: 200.0,
            imu_accel_noise_m_per_s2: 0.05,
            imu_gyro_noise_rad_per_s: 0.005,
            card_refuses_open: false,
            card_reads_fail_after_s: None,
            card_watchdog_expires_after_s: None,
        }
    }
}
