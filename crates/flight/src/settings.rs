//! Every conversion from a [`Config`] to the settings of a domain crate, each default in one
//! place: the engine's conversion, estimator and controller, the supervisor, the simulated
//! rig and its IMU, the serial board and the lab's IMU, the joystick, the emulated rig,
//! bring-up, the daemon's real-time setup.

use std::time::Duration;

use heli_bringup::HoverIdSettings;
use heli_config::{
    AntiWindupMode, AxisName, Config, ConfigError, ControlMode, EstimatorKind, LqrIFeedforward,
    MotorName, Prediction, SaturationPriorityMode, SimFault, SimStart,
};
use heli_control::{
    AntiWindup, Controller, ControllerConfig, DerivativeFilter, EkfModel, EkfNoise,
    ElevationHoldConfig, Estimator, ExtendedKalman, ImuKalman, JoystickShaping, LinearObserver,
    Mixer, Mode, NonlinearPrediction, PdGains, SaturationPriority, SettingsError, ShapingConfig,
};
use heli_emulators::{BoardFaults, CardFaults, CardSettings, CardWiring, EmulatedRigSettings};
use heli_engine::supervisor::SupervisorSettings;
use heli_engine::{ControlLoop, EncoderConversion, ReferenceSource};
use heli_gains::Gains;
use heli_hal_evdev::{EvdevMapping, MappingField};
use heli_hal_imu::ImuSettings;
use heli_hal_quanser::{CardClock, QuanserSettings};
use heli_hal_serial::SerialSettings;
use heli_hal_sim::{Axis, Fault, FaultKind, Motor, SimImuSettings, SimSettings, Start};
use heli_runtime::realtime::RealtimeSettings;
use heli_scenario::{Scenario, StartPose};

/// The loop period, s.
pub fn loop_period_s(config: &Config) -> f64 {
    heli_gains::loop_period_s(config)
}

/// Counts to radians from `[encoders]`.
pub fn encoder_conversion(config: &Config) -> EncoderConversion {
    let e = &config.file.encoders;
    EncoderConversion::new(
        [
            e.travel_counts_per_rev,
            e.pitch_counts_per_rev,
            e.elevation_counts_per_rev,
        ],
        [e.travel_sign, e.pitch_sign, e.elevation_sign],
        [0.0, e.pitch_offset_rad, e.elevation_offset_rad],
    )
}

fn refused(config: &Config, key: &str, e: &SettingsError) -> ConfigError {
    config.error(key, e.to_string())
}

/// The estimator `[estimator]` names, discretised at the loop period, and its fastest pole as
/// a continuous rate, rad/s (for the check against the loop rate).
///
/// # Errors
/// An estimator that cannot be designed at the loop rate, naming the key.
pub fn estimator(config: &Config, gains: &Gains) -> Result<(Estimator, f64), ConfigError> {
    let f = &config.file;
    let dt_s = loop_period_s(config);
    // A discrete filter's error poles as continuous rates: |ln z| / T.
    let rate =
        |z: &nalgebra::Complex<f64>| nalgebra::Complex::new(z.norm().ln(), z.arg()).norm() / dt_s;
    let fastest =
        |poles: &[nalgebra::Complex<f64>], from: f64| poles.iter().map(rate).fold(from, f64::max);
    Ok(match f.estimator.kind {
        EstimatorKind::Derivative => {
            let cutoff = f.estimator.derivative_cutoff_rad_per_s;
            let filter = DerivativeFilter::new(cutoff, dt_s)
                .map_err(|e| refused(config, "estimator.derivative_cutoff_rad_per_s", &e))?;
            (Estimator::FilteredDerivative(filter), cutoff)
        }
        EstimatorKind::Luenberger => {
            let g = heli_gains::luenberger_discrete(config, gains)?;
            let observer = LinearObserver::new(g.ad, g.bd, g.l, g.measured)
                .map_err(|e| refused(config, "observer.poles", &e))?;
            let observer = model_based(config, gains, observer, &g)?;
            // Placed in continuous time: the poles asked for.
            let fastest = gains
                .observer
                .poles
                .iter()
                .map(|p| p.norm())
                .fold(0.0, f64::max);
            (Estimator::Luenberger(observer), fastest)
        }
        EstimatorKind::Kalman if f.imu.use_in_estimator => {
            let g = heli_gains::kalman_imu_discrete(config, gains)?;
            let e = &g.encoders;
            let filter = ImuKalman::new(e.ad, e.bd, e.l, g.l_imu, e.measured)
                .map_err(|e| refused(config, "imu.use_in_estimator", &e))?;
            let fastest = fastest(&g.poles_z_imu, fastest(&e.poles_z, 0.0));
            (Estimator::KalmanImu(filter), fastest)
        }
        EstimatorKind::Kalman => {
            let g = heli_gains::kalman_discrete(config, gains)?;
            let filter = LinearObserver::new(g.ad, g.bd, g.l, g.measured)
                .map_err(|e| refused(config, "kalman.q", &e))?;
            let filter = model_based(config, gains, filter, &g)?;
            (Estimator::Kalman(filter), fastest(&g.poles_z, 0.0))
        }
        EstimatorKind::Ekf => {
            let k = &f.kalman;
            let model = EkfModel::of(&gains.plant, dt_s);
            let noise = EkfNoise {
                q: k.q,
                q_thrust: k.q_thrust,
                r: k.r,
                thrust_variance_initial: k.thrust_variance_initial,
            };
            let measured = heli_gains::measured_mask(config);
            let mut filter = ExtendedKalman::new(model, noise, measured)
                .map_err(|e| refused(config, "kalman.q", &e))?;
            if let Some(lag) = f.observer.motor_lag_s {
                filter = filter
                    .with_input_lag(lag)
                    .map_err(|e| refused(config, "observer.motor_lag_s", &e))?;
            }
            // Time-varying: no fixed poles. Its fastest is that of the steady-state filter of
            // the hover linearisation with the same `q` and `r` (what its gain settles near
            // at hover once the thrust factors are learnt).
            let hover = heli_gains::kalman_discrete(config, gains)?;
            (Estimator::Extended(filter), fastest(&hover.poles_z, 0.0))
        }
    })
}

/// A linear observer with the bias states and the prediction model of `[observer]`.
fn model_based(
    config: &Config,
    gains: &Gains,
    observer: LinearObserver,
    g: &heli_gains::DiscreteEstimatorGains,
) -> Result<LinearObserver, ConfigError> {
    let dt_s = loop_period_s(config);
    let mut observer = observer;
    if g.disturbed.iter().any(|&d| d) {
        observer = observer
            .with_disturbances(g.disturbed, g.gd, g.ld)
            .map_err(|e| refused(config, "observer.disturbances", &e))?;
    }
    if let Some(lag) = config.file.observer.motor_lag_s {
        observer = observer
            .with_input_lag(lag, dt_s)
            .map_err(|e| refused(config, "observer.motor_lag_s", &e))?;
    }
    if config.file.observer.prediction == Prediction::Nonlinear {
        observer = observer
            .with_nonlinear_prediction(NonlinearPrediction::of(&gains.plant, dt_s))
            .map_err(|e| refused(config, "observer.prediction", &e))?;
    }
    Ok(observer)
}

/// The PD pitch and elevation PID gains: the designed pitch PD (`[pd] k_pp`, `k_pd`, or the
/// report's `4/K1`, `2/K1`) and `[pd]`'s elevation PID, unset keys the lab's
/// ([`PdGains::lab`]).
pub fn pd_gains(config: &Config, gains: &Gains) -> PdGains {
    let pd = &config.file.pd;
    let lab = PdGains::lab(gains.plant.derived().k1);
    PdGains {
        k_ep: pd.k_ep.unwrap_or(lab.k_ep),
        k_ei: pd.k_ei.unwrap_or(lab.k_ei),
        k_ed: pd.k_ed.unwrap_or(lab.k_ed),
        k_pp: gains.pd.k_pp,
        k_pd: gains.pd.k_pd,
        integral_limit_v: pd.integral_limit_v.unwrap_or(lab.integral_limit_v),
    }
}

/// The controller `[control] mode` names, with the designed gains and `[control]`'s mixer,
/// anti-windup and limits.
///
/// # Errors
/// Settings the controller refuses, naming the key.
pub fn controller(config: &Config, gains: &Gains) -> Result<Controller, ConfigError> {
    let f = &config.file;
    let pd = pd_gains(config, gains);
    let mode = match f.control.mode {
        ControlMode::Feedforward => Mode::Feedforward {
            gain_s_v: f.feedforward.gain_s_v,
            gain_d_v: f.feedforward.gain_d_v,
        },
        ControlMode::Pd => Mode::Pd(pd),
        ControlMode::PdTravel => Mode::PdTravel {
            pd,
            k_rp: gains.travel.k_rp,
            max_pitch_ref_rad: f.travel.max_pitch_ref_rad,
        },
        ControlMode::Lqr => Mode::Lqr {
            k: gains.lqr.k,
            p: gains.lqr.p,
        },
        ControlMode::LqrI => Mode::LqrI {
            k: gains.lqr_i.k,
            p: match f.control.lqr_i_feedforward {
                LqrIFeedforward::Own => gains.lqr_i.p,
                LqrIFeedforward::Lqr => gains.lqr.p,
            },
        },
    };
    let mut settings = ControllerConfig::new(loop_period_s(config), gains.plant.derived().v_s_star);
    settings.mixer = Mixer::new(f.control.motor_min_v, f.control.motor_max_v)
        .map_err(|e| refused(config, "control.motor_max_v", &e))?
        .with_priority(match f.control.saturation_priority {
            SaturationPriorityMode::PerMotor => SaturationPriority::PerMotor,
            SaturationPriorityMode::Pitch => SaturationPriority::Pitch,
        });
    settings.elevation_hold = ElevationHoldConfig {
        gain_per_s: f.elevation_hold.gain_per_s,
        max_rate_rad_per_s: f.elevation_hold.max_rate_rad_per_s,
        max_accel_rad_per_s2: f.elevation_hold.max_accel_rad_per_s2,
    };
    settings.anti_windup = match f.control.anti_windup {
        AntiWindupMode::Clamp => AntiWindup::Clamp,
        AntiWindupMode::Conditional => AntiWindup::Conditional,
        AntiWindupMode::Off => AntiWindup::Off,
    };
    settings.integrator_limit_v = f.control.integrator_limit_v;
    settings.pitch_integral_band_rad = f.control.pitch_integral_band_rad.unwrap_or(f64::INFINITY);
    settings.attitude_trim = f.control.attitude_trim;
    let shaping = &f.shaping;
    if shaping.pitch_v_d_max_v.is_some() || shaping.elevation_v_s_max_v.is_some() {
        let d = gains.plant.derived();
        settings.shaping = Some(ShapingConfig {
            pitch_v_d_max_v: shaping.pitch_v_d_max_v,
            elevation_v_s_max_v: shaping.elevation_v_s_max_v,
            k1: d.k1,
            k2: d.k2,
            lead_s: shaping.feedforward_lead_s,
        });
    }
    Controller::new(mode, settings).map_err(|e| {
        // The shaping's own checks name their `[shaping]` key; the rest are the mode's.
        let key = if e.field.starts_with("shaping.") {
            e.field
        } else {
            "control.mode"
        };
        refused(config, key, &e)
    })
}

/// The engine's control loop: conversion, estimator, controller; with the estimator's fastest
/// pole, rad/s.
///
/// # Errors
/// The estimator or the controller cannot be built, naming the key.
pub fn control_loop(config: &Config, gains: &Gains) -> Result<(ControlLoop, f64), ConfigError> {
    let (estimator, fastest) = estimator(config, gains)?;
    let controller = controller(config, gains)?;
    Ok((
        ControlLoop::new(encoder_conversion(config), estimator, controller),
        fastest,
    ))
}

/// The supervisor's settings from `[supervisor]`, the loop rate and the plant (the table is
/// where the elevation encoder's zero is, `encoders.elevation_offset_rad`).
pub fn supervisor_settings(config: &Config, gains: &Gains) -> SupervisorSettings {
    let s = &config.file.supervisor;
    let d = gains.plant.derived();
    SupervisorSettings {
        dt_s: loop_period_s(config),
        auto_arm: s.auto_arm,
        arm_window_s: s.arm_window_s,
        at_rest_motion_rad: s.at_rest_motion_rad,
        arm_delay_s: s.arm_delay_s,
        max_rate_rad_per_s: s.max_rate_rad_per_s,
        count_rad: encoder_conversion(config).rad_per_count.map(f64::abs),
        envelope_pitch_rad: s.envelope_pitch_rad,
        envelope_elevation_max_rad: s.envelope_elevation_max_rad,
        consistency_window_s: s.consistency_window_s,
        consistency_threshold_rad_per_s: s.consistency_threshold_rad_per_s,
        travel_accel_per_v: d.l4 / d.j_lambda,
        joystick_hold_after_s: s.joystick_hold_after_s,
        joystick_land_after_s: s.joystick_land_after_s,
        overrun_streak_limit: s.overrun_streak_limit,
        stall_land_s: s.stall_land_s,
        stall_cut_s: s.stall_cut_s,
        land_on_log_failure: s.on_log_failure == heli_config::LogFailurePolicy::Land,
        table_elevation_rad: config.file.encoders.elevation_offset_rad,
        landing_rate_rad_per_s: s.landing_rate_rad_per_s,
        touchdown_margin_rad: s.touchdown_margin_rad,
        touchdown_rate_rad_per_s: s.touchdown_rate_rad_per_s,
        lift_lost_after_s: s.lift_lost_after_s,
        motor_ramp_s: s.motor_ramp_s,
        blind_ramp_s: s.blind_ramp_s,
        v_s_star_v: d.v_s_star,
        max_link_error_rate: config.file.rig.max_error_rate,
        rig_wait_s: config.file.rig.connect_timeout_s,
    }
}

/// Where the references come from: the scenario, and `[joystick]`'s full scales.
pub fn references(config: &Config, scenario: &Scenario) -> ReferenceSource {
    ReferenceSource {
        scenario: scenario.clone(),
        joystick_scale: [config.file.joystick.x_scale, config.file.joystick.y_scale],
    }
}

/// The simulated rig's settings from `[sim]` and `[encoders]` (the simulated encoders are the
/// ones the config says the rig has), starting where `start` says, else where `[sim] start`
/// says.
pub fn sim_settings(config: &Config, start: Option<StartPose>) -> SimSettings {
    let s = &config.file.sim;
    let e = &config.file.encoders;
    let start = match start {
        Some(StartPose::Hover) => Start::Hover,
        Some(StartPose::Rest) => Start::Rest,
        None => match s.start {
            SimStart::Hover => Start::Hover,
            SimStart::Rest => Start::Rest,
        },
    };
    let axis = |a: AxisName| match a {
        AxisName::Travel => Axis::Travel,
        AxisName::Pitch => Axis::Pitch,
        AxisName::Elevation => Axis::Elevation,
    };
    let faults = s
        .faults
        .iter()
        .map(|f| match *f {
            SimFault::ThrustLoss {
                at_s,
                motor,
                factor,
            } => Fault {
                at_s,
                kind: FaultKind::ThrustLoss {
                    motor: match motor {
                        MotorName::Front => Motor::Front,
                        MotorName::Back => Motor::Back,
                    },
                    factor,
                },
            },
            SimFault::EncoderFreeze { at_s, axis: a } => Fault {
                at_s,
                kind: FaultKind::EncoderFreeze { axis: axis(a) },
            },
            SimFault::EncoderJump {
                at_s,
                axis: a,
                counts,
            } => Fault {
                at_s,
                kind: FaultKind::EncoderJump {
                    axis: axis(a),
                    counts,
                },
            },
        })
        .collect();
    SimSettings {
        ideal: s.ideal,
        start,
        seed: s.seed,
        substeps: s.substeps,
        counts_per_rev: [
            e.travel_counts_per_rev,
            e.pitch_counts_per_rev,
            e.elevation_counts_per_rev,
        ],
        count_sign: [e.travel_sign, e.pitch_sign, e.elevation_sign],
        rest_elevation_rad: s.rest_elevation_rad,
        rest_pitch_rad: s.rest_pitch_rad,
        elevation_max_rad: s.elevation_max_rad,
        pitch_limit_rad: s.pitch_limit_rad,
        thrust_front: s.thrust_front,
        thrust_back: s.thrust_back,
        motor_time_constant_s: s.motor_time_constant_s,
        encoder_noise_counts: s.encoder_noise_counts,
        travel_damping_per_s: s.travel_damping_per_s,
        faults,
    }
}

/// The seed of the simulated IMU's noise: its own, derived from `[sim] seed` (so the
/// encoders' noise does not depend on whether there is an IMU).
fn imu_seed(config: &Config) -> u64 {
    config.file.sim.seed.wrapping_add(0x1A2B_3C4D)
}

/// The simulated rig's IMU: a reading every `1 / [imu] request_hz`, the `[emulator]` noise.
pub fn sim_imu_settings(config: &Config) -> SimImuSettings {
    SimImuSettings {
        rate_hz: config.file.imu.request_hz,
        ..imu_emulator_settings(config)
    }
}

/// The emulated Arduino: at most `[emulator] imu_rate_hz` readings a second, its noise.
pub fn imu_emulator_settings(config: &Config) -> SimImuSettings {
    let em = &config.file.emulator;
    SimImuSettings {
        rate_hz: em.imu_rate_hz,
        accel_noise_m_per_s2: em.imu_accel_noise_m_per_s2,
        gyro_noise_rad_per_s: em.imu_gyro_noise_rad_per_s,
        seed: imu_seed(config),
    }
}

/// The emulated rig's faults from `[emulator]`.
pub fn emulated_rig_settings(config: &Config) -> EmulatedRigSettings {
    let em = &config.file.emulator;
    let nonzero = |n: u32| (n > 0).then_some(n);
    EmulatedRigSettings {
        line_faults: BoardFaults {
            drop_every_n: nonzero(em.drop_every_n),
            corrupt_every_n: nonzero(em.corrupt_every_n),
            // Stalls count from the host's first frame: the rig's loop does them.
            stall_after_s: None,
        },
        faults_after_s: em.faults_after_s,
        stall_after_s: em.stall_after_s,
        hangup_after_s: em.hangup_after_s,
    }
}

/// The host side of the serial board's link, from `[rig]`.
pub fn serial_settings(config: &Config) -> SerialSettings {
    let r = &config.file.rig;
    SerialSettings {
        stale_after_ticks: r.stale_after_ticks,
        watchdog_ms: r.watchdog_ms,
        handshake_timeout: Duration::from_millis(u64::from(r.handshake_timeout_ms)),
        sample_period_us: r.sample_period_us,
        error_window_frames: r.error_window_frames,
        ..SerialSettings::default()
    }
}

/// The Q8-USB card and its library, from `[quanser]` (and the loop's rate).
pub fn quanser_settings(config: &Config) -> QuanserSettings {
    let q = &config.file.quanser;
    QuanserSettings {
        library: q.library.as_ref().map(std::path::PathBuf::from),
        card_type: q.card_type.clone(),
        card_identifier: q.card_identifier.clone(),
        card_options: q.card_options.clone(),
        watchdog_s: q.watchdog_s,
        clock: match q.clock {
            heli_config::QuanserClock::Host => CardClock::Host,
            heli_config::QuanserClock::Card => CardClock::Card,
        },
        rate_hz: config.file.control_loop.rate_hz,
        encoder_channels: q.encoder_channels,
        analog_channels: q.analog_channels,
        analog_range_v: q.analog_range_v,
        task_buffer_samples: q.task_buffer_samples,
    }
}

/// The emulated Q8-USB (`heli emulate-rig --quanser-card`): wired as `[quanser]` says, with
/// the `[emulator]` card faults, stepping at `[emulator] sample_period_us`.
pub fn card_settings(config: &Config) -> CardSettings {
    let (q, em) = (&config.file.quanser, &config.file.emulator);
    CardSettings {
        wiring: CardWiring {
            encoder_channels: q.encoder_channels,
            analog_channels: q.analog_channels,
        },
        faults: CardFaults {
            refuse_open: em.card_refuses_open,
            reads_fail_after_s: em.card_reads_fail_after_s,
            watchdog_expires_after_s: em.card_watchdog_expires_after_s,
        },
        step_period_us: em.sample_period_us,
    }
}

/// The lab's IMU poller, from `[imu]`.
pub fn imu_port_settings(config: &Config) -> ImuSettings {
    ImuSettings {
        request_hz: config.file.imu.request_hz,
        ..ImuSettings::default()
    }
}

/// The button and axis codes `[joystick]` names.
///
/// # Errors
/// An unknown or repeated name, naming its key.
pub fn joystick_mapping(config: &Config) -> Result<EvdevMapping, ConfigError> {
    let j = &config.file.joystick;
    EvdevMapping::from_names(
        &j.x_axis,
        &j.y_axis,
        &j.arm_button,
        &j.land_button,
        &j.cut_button,
    )
    .map_err(|e| {
        let key = match e.field() {
            MappingField::XAxis => "joystick.x_axis",
            MappingField::YAxis => "joystick.y_axis",
            MappingField::ArmButton => "joystick.arm_button",
            MappingField::LandButton => "joystick.land_button",
            MappingField::CutButton => "joystick.cut_button",
        };
        config.error(key, e.to_string())
    })
}

/// The dead zone and sign of each axis `[x, y]`; the scale into reference units is the
/// flight's ([`references`]).
pub fn joystick_shaping(config: &Config) -> [JoystickShaping; 2] {
    let j = &config.file.joystick;
    let axis = |sign: f64| JoystickShaping {
        dead_zone: j.dead_zone,
        gain: 1.0 / (1.0 - j.dead_zone),
        scale: 1.0,
        invert: sign < 0.0,
    };
    [axis(j.x_sign), axis(j.y_sign)]
}

/// The hover identification's settings: the pitch PD and elevation PID of `[pd]` (the lab's
/// gains), the motor limits of `[control]`, the table and landing of `[encoders]` and
/// `[supervisor]`. The ramp starts at 60 % of the config's `V_s_star` (below lift-off for any
/// plausible rig) and may go up to both motors' limit.
pub fn hover_id_settings(config: &Config, gains: &Gains) -> HoverIdSettings {
    let c = &config.file.control;
    let pd = pd_gains(config, gains);
    let v_s_star = gains.plant.derived().v_s_star;
    HoverIdSettings {
        dt_s: loop_period_s(config),
        k_pp: pd.k_pp,
        k_pd: pd.k_pd,
        k_ep: pd.k_ep,
        k_ei: pd.k_ei,
        k_ed: pd.k_ed,
        start_v_s: 0.6 * v_s_star,
        ramp_v_per_s: 0.4,
        max_v_s: 2.0 * c.motor_max_v,
        motor_min_v: c.motor_min_v.max(0.0),
        motor_max_v: c.motor_max_v,
        level_band_rad: 0.02,
        still_band_rad_per_s: 0.03,
        settle_s: 3.0,
        measure_s: 5.0,
        table_elevation_rad: config.file.encoders.elevation_offset_rad,
        descend_rad_per_s: config.file.supervisor.landing_rate_rad_per_s,
        motor_ramp_s: config.file.supervisor.motor_ramp_s,
        timeout_s: 90.0,
    }
}

/// The control thread's real-time setup, from `[realtime]`.
pub fn realtime_settings(config: &Config) -> RealtimeSettings {
    let r = &config.file.realtime;
    RealtimeSettings {
        priority: r.priority,
        cpu: r.cpu,
        lock_memory: r.lock_memory,
        prefault_stack_bytes: r.prefault_stack_bytes,
        cpu_dma_latency_us: r.cpu_dma_latency_us,
    }
}
