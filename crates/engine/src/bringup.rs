//! The bring-up procedures' settings from a config: what `heli bringup hover` flies with.

use heli_config::Config;
use heli_control::HoverIdSettings;
use heli_gains::Gains;

/// The hover identification's settings: the pitch PD and elevation PID of `[pd]` (the lab's
/// gains), the motor limits of `[control]`, the table and landing of `[encoders]` and
/// `[supervisor]`. The ramp starts at 60 % of the config's `V_s_star` (below lift-off for any
/// plausible rig) and may go up to both motors' limit.
pub fn hover_id_settings(config: &Config, gains: &Gains) -> HoverIdSettings {
    let c = &config.file.control;
    let pd = &config.file.pd;
    let v_s_star = gains.plant.derived().v_s_star;
    HoverIdSettings {
        dt_s: heli_gains::loop_period_s(config),
        k_pp: gains.pd.k_pp,
        k_pd: gains.pd.k_pd,
        k_ep: pd.k_ep.unwrap_or(15.0),
        k_ei: pd.k_ei.unwrap_or(5.0),
        k_ed: pd.k_ed.unwrap_or(12.0),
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
