//! `heli bringup hover`'s identification, in lockstep on the nonlinear simulated rig: it finds
//! the rig's hover voltage, and so its motor constant, from a config that guesses them wrong.

use heli_config::Config;
use heli_control::{HoverId, HoverIdError, HoverPhase};
use heli_engine::EncoderConversion;
use heli_hal::{MotorCommand, Rig};
use heli_hal_sim::SimRig;
use heli_scenario::Scenario;

/// The rig: `k_f = 0.15` N/V, equal motors; the config flown believes `v_s_star = 7.3`.
fn rig_and_config() -> (SimRig, Config, f64) {
    let truth = Config::parse(
        "[plant]\nk_f = 0.15\n[sim]\nthrust_back = 1.0\n",
        "truth.toml",
    )
    .unwrap();
    let plant = truth.plant().unwrap();
    let rig = SimRig::new(plant, heli_sim::sim_settings(&truth, &Scenario::hover()));
    let config = Config::parse("[plant]\nv_s_star = 7.3\n", "guess.toml").unwrap();
    (rig, config, 0.15)
}

fn identify(rig: &mut SimRig, config: &Config, abort_at_s: Option<f64>) -> HoverId {
    let gains = heli_gains::design(config).unwrap();
    let settings = heli_engine::bringup::hover_id_settings(config, &gains);
    let conversion = EncoderConversion::from_config(config);
    let mut id = HoverId::new(settings).unwrap();
    let dt = settings.dt_s;
    let mut t = 0.0;
    while id.phase() != HoverPhase::Done {
        let counts = rig.read().unwrap().counts;
        let v = id.step(&conversion.measure(counts));
        rig.write_motors(MotorCommand::new(v.front, v.back))
            .unwrap();
        rig.advance(dt);
        t += dt;
        if abort_at_s.is_some_and(|a| t >= a) {
            id.abort();
        }
        assert!(t < 200.0, "never finished: {:?}", id.phase());
        let x = rig.state();
        assert!(x[0].abs() < 0.3, "pitch {} at {t} s", x[0]);
    }
    // Landed: on the table, motors off.
    assert!(rig.is_resting_on_table());
    let v = rig.commanded_motor_volts();
    assert_eq!((v.front, v.back), (0.0, 0.0));
    id
}

#[test]
fn hover_identification_recovers_k_f_within_2_percent() {
    let (mut rig, config, k_f_true) = rig_and_config();
    let id = identify(&mut rig, &config, None);
    let r = id.result().unwrap().unwrap();
    let plant = config.plant().unwrap();
    let torque = plant.params().geometry().hover_torque_nm();
    let l_h = plant.params().l_h;
    let k_f = torque / (l_h * r.v_s_star);
    let v_true = torque / (l_h * k_f_true);
    assert!(
        (k_f - k_f_true).abs() / k_f_true < 0.02,
        "K_f {k_f} vs {k_f_true} (V_s_star {} vs {v_true}, sd {})",
        r.v_s_star,
        r.v_s_sd
    );
    assert!(r.mean_elevation_rad.abs() < 0.01, "{r:?}");
    eprintln!(
        "V_s_star {:.4} V (true {v_true:.4}), K_f {k_f:.5} N/V (true {k_f_true}), {:.1} s",
        r.v_s_star,
        id.time_s()
    );
}

#[test]
fn an_aborted_identification_lands_and_reports_no_result() {
    let (mut rig, config, _) = rig_and_config();
    let id = identify(&mut rig, &config, Some(12.0));
    assert_eq!(id.result(), Some(Err(HoverIdError::Aborted)));
}

#[test]
fn dead_motors_give_never_level_not_a_hang() {
    let truth = Config::parse("[plant]\nk_f = 0.02\n", "weak.toml").unwrap();
    let mut rig = SimRig::new(
        truth.plant().unwrap(),
        heli_sim::sim_settings(&truth, &Scenario::hover()),
    );
    let config = Config::parse("", "guess.toml").unwrap();
    let id = identify(&mut rig, &config, None);
    assert_eq!(id.result(), Some(Err(HoverIdError::NeverLevel)));
}
