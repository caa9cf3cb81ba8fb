//! `heli bringup hover`'s identification through the bring-up driver on a manual clock,
//! against the nonlinear simulated rig: it finds the rig's hover voltage, and so its motor
//! constant, from a config that guesses them wrong; a stop request lands it; dead motors end
//! it instead of hanging. No waiting: the ticker's clock moves by hand.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use heli_bringup::{BringupError, Ended, HoverId, HoverIdError, HoverPhase, Limits};
use heli_config::Config;
use heli_flight::settings;
use heli_hal::Rig;
use heli_hal_sim::SimRig;
use heli_runtime::clock::ManualClock;
use heli_runtime::ticker::Ticker;

/// The rig: `k_f = 0.15` N/V, equal motors; the config flown believes `v_s_star = 7.3`.
fn rig_and_config() -> (SimRig, Config, f64) {
    let truth = Config::parse(
        "[plant]\nk_f = 0.15\n[sim]\nthrust_back = 1.0\n",
        "truth.toml",
    )
    .unwrap();
    let rig = SimRig::new(truth.plant().unwrap(), settings::sim_settings(&truth, None));
    let config = Config::parse("[plant]\nv_s_star = 7.3\n", "guess.toml").unwrap();
    (rig, config, 0.15)
}

/// Flies the identification through [`heli_bringup::run`]; a stop request comes at
/// `stop_at_s`.
fn identify(
    rig: &mut SimRig,
    config: &Config,
    stop_at_s: Option<f64>,
) -> (HoverId, Result<Ended, BringupError>) {
    let gains = heli_gains::design(config).unwrap();
    let mut id = HoverId::new(settings::hover_id_settings(config, &gains)).unwrap();
    let clock = Arc::new(ManualClock::new(0));
    let mut ticker = Ticker::at_rate_hz(Arc::clone(&clock), config.file.control_loop.rate_hz);
    let limits = Limits {
        conversion: settings::encoder_conversion(config),
        envelope: settings::supervisor_settings(config, &gains).envelope(),
    };
    let stops = AtomicU32::new(0);
    let mut max_pitch = 0.0f64;
    let ended = heli_bringup::run(
        rig,
        &mut |rig: &mut SimRig, dt| {
            rig.advance(dt);
            max_pitch = max_pitch.max(rig.state()[0].abs());
        },
        &mut ticker,
        &limits,
        &stops,
        &mut id,
        &mut |id, t| {
            if stop_at_s.is_some_and(|s| t >= s) {
                stops.store(1, Ordering::Relaxed);
            }
            assert!(t < 200.0, "never finished: {:?}", id.phase());
        },
    );
    assert!(max_pitch < 0.3, "pitch reached {max_pitch}");
    // Landed: on the table, motors off (the driver stops them on every way out).
    assert!(rig.is_resting_on_table());
    let v = rig.commanded_motor_volts();
    assert_eq!((v.front, v.back), (0.0, 0.0));
    (id, ended)
}

#[test]
fn hover_identification_recovers_k_f_within_2_percent() {
    let (mut rig, config, k_f_true) = rig_and_config();
    let (id, ended) = identify(&mut rig, &config, None);
    assert_eq!(ended, Ok(Ended::Finished));
    assert_eq!(id.phase(), HoverPhase::Done);
    let r = id.result().unwrap().unwrap();
    let geometry = config.plant().unwrap().params().geometry();
    let k_f = r.motor_constant_n_per_v(geometry).unwrap();
    assert!(
        (k_f - k_f_true).abs() / k_f_true < 0.02,
        "K_f {k_f} vs {k_f_true} (V_s_star {}, sd {})",
        r.v_s_star,
        r.v_s_sd
    );
    assert!(r.mean_elevation_rad.abs() < 0.01, "{r:?}");
    eprintln!(
        "V_s_star {:.4} V, K_f {k_f:.5} N/V (true {k_f_true}), {:.1} s",
        r.v_s_star,
        id.time_s()
    );
}

#[test]
fn a_stop_request_lands_and_reports_no_result() {
    let (mut rig, config, _) = rig_and_config();
    let (id, ended) = identify(&mut rig, &config, Some(12.0));
    assert_eq!(ended, Ok(Ended::Finished), "landed, not cut");
    assert_eq!(id.result(), Some(Err(HoverIdError::Aborted)));
}

#[test]
fn dead_motors_give_never_level_not_a_hang() {
    // Hovers at about 20 V: a rig (two motors up to 24 V each), but out of reach of the
    // ramp's 2 x motor_max_v = 10 V.
    let truth = Config::parse("[plant]\nk_f = 0.05\n", "weak.toml").unwrap();
    let mut rig = SimRig::new(truth.plant().unwrap(), settings::sim_settings(&truth, None));
    let config = Config::parse("", "guess.toml").unwrap();
    let (id, _) = identify(&mut rig, &config, None);
    assert_eq!(id.result(), Some(Err(HoverIdError::NeverLevel)));
}

#[test]
fn a_second_stop_request_cuts_the_motors() {
    let (mut rig, config, _) = rig_and_config();
    let gains = heli_gains::design(&config).unwrap();
    let mut id = HoverId::new(settings::hover_id_settings(&config, &gains)).unwrap();
    let clock = Arc::new(ManualClock::new(0));
    let mut ticker = Ticker::at_rate_hz(Arc::clone(&clock), 1000.0);
    let limits = Limits {
        conversion: settings::encoder_conversion(&config),
        envelope: settings::supervisor_settings(&config, &gains).envelope(),
    };
    let stops = AtomicU32::new(0);
    let ended = heli_bringup::run(
        &mut rig,
        &mut |rig: &mut SimRig, dt| rig.advance(dt),
        &mut ticker,
        &limits,
        &stops,
        &mut id,
        &mut |_, t| {
            if t >= 5.0 {
                stops.store(2, Ordering::Relaxed);
            }
        },
    );
    assert_eq!(ended, Err(BringupError::SecondStop));
    assert_eq!(rig.commanded_motor_volts(), heli_hal::MotorVolts::ZERO);
    assert!(rig.read().is_ok());
}
