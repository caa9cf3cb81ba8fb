//! Range checks that one key or section can tell, collected rather than stopping at the first.

use crate::{ConfigFile, PoleSpec, plant_of};

type Problems = Vec<(String, String)>;

pub(crate) fn check(file: &ConfigFile) -> Problems {
    let mut problems = Problems::new();
    if let Err(problem) = plant_of(&file.plant) {
        problems.push(problem);
    }
    weights(&mut problems, "lqr.q", &file.lqr.q, false);
    weights(&mut problems, "lqr.r", &file.lqr.r, true);
    weights(&mut problems, "lqr_i.q", &file.lqr_i.q, false);
    weights(&mut problems, "lqr_i.r", &file.lqr_i.r, true);
    observer(&mut problems, file);
    for (key, value) in [("pd.k_pp", file.pd.k_pp), ("pd.k_pd", file.pd.k_pd)] {
        if let Some(v) = value
            && !(v.is_finite() && v > 0.0)
        {
            problems.push((key.to_owned(), format!("must be a positive gain, got {v}")));
        }
    }
    if !(file.travel.k_rp.is_finite() && file.travel.k_rp < 0.0) {
        problems.push((
            "travel.k_rp".to_owned(),
            format!(
                "must be negative (K3 < 0: positive pitch drives travel negative), got {}",
                file.travel.k_rp
            ),
        ));
    }
    for (key, value) in [
        ("pd.k_ep", file.pd.k_ep),
        ("pd.k_ei", file.pd.k_ei),
        ("pd.k_ed", file.pd.k_ed),
        ("pd.integral_limit_v", file.pd.integral_limit_v),
    ] {
        if let Some(v) = value {
            non_negative(&mut problems, key, v);
        }
    }
    positive(
        &mut problems,
        "travel.max_pitch_ref_rad",
        file.travel.max_pitch_ref_rad,
    );
    sections(&mut problems, file);
    supervisor(&mut problems, file);
    problems
}

fn positive(problems: &mut Problems, key: &str, v: f64) {
    if !(v.is_finite() && v > 0.0) {
        problems.push((
            key.to_owned(),
            format!("must be a positive number, got {v}"),
        ));
    }
}

fn non_negative(problems: &mut Problems, key: &str, v: f64) {
    if !(v.is_finite() && v >= 0.0) {
        problems.push((
            key.to_owned(),
            format!("must be a non-negative number, got {v}"),
        ));
    }
}

fn within(problems: &mut Problems, key: &str, v: f64, lo: f64, hi: f64, unit: &str) {
    if !(v.is_finite() && v >= lo && v <= hi) {
        problems.push((
            key.to_owned(),
            format!("must be within [{lo}, {hi}] {unit}, got {v}"),
        ));
    }
}

fn sign(problems: &mut Problems, key: &str, v: f64) {
    if v != 1.0 && v != -1.0 {
        problems.push((key.to_owned(), format!("must be 1 or -1, got {v}")));
    }
}

fn sections(problems: &mut Problems, file: &ConfigFile) {
    let rate = file.control_loop.rate_hz;
    within(problems, "loop.rate_hz", rate, 50.0, 20_000.0, "Hz");

    let c = &file.control;
    within(
        problems,
        "control.motor_min_v",
        c.motor_min_v,
        -24.0,
        24.0,
        "V",
    );
    within(
        problems,
        "control.motor_max_v",
        c.motor_max_v,
        -24.0,
        24.0,
        "V",
    );
    if c.motor_max_v.is_finite() && c.motor_max_v <= 0.0 {
        problems.push((
            "control.motor_max_v".to_owned(),
            format!(
                "must be positive: a motor that cannot be driven forward cannot lift, got {} V",
                c.motor_max_v
            ),
        ));
    } else if c.motor_max_v <= c.motor_min_v {
        problems.push((
            "control.motor_max_v".to_owned(),
            format!(
                "must be above control.motor_min_v ({} V), got {} V",
                c.motor_min_v, c.motor_max_v
            ),
        ));
    }

    positive(problems, "control.integrator_limit_v", c.integrator_limit_v);
    if let Some(band) = c.pitch_integral_band_rad {
        positive(problems, "control.pitch_integral_band_rad", band);
    }

    let cutoff = file.estimator.derivative_cutoff_rad_per_s;
    positive(problems, "estimator.derivative_cutoff_rad_per_s", cutoff);
    if rate.is_finite() && cutoff.is_finite() && cutoff >= std::f64::consts::PI * rate {
        problems.push((
            "estimator.derivative_cutoff_rad_per_s".to_owned(),
            format!("{cutoff} rad/s is above the Nyquist frequency of the {rate} Hz loop"),
        ));
    }

    for (i, &q) in file.kalman.q.iter().enumerate() {
        if !(q.is_finite() && q >= 0.0) {
            problems.push((
                "kalman.q".to_owned(),
                format!("entry {i} must be a non-negative variance, got {q}"),
            ));
        }
    }
    for (i, &r) in file.kalman.r.iter().enumerate() {
        if !(r.is_finite() && r > 0.0) {
            problems.push((
                "kalman.r".to_owned(),
                format!("entry {i} must be a positive variance, got {r}"),
            ));
        }
    }

    let h = &file.elevation_hold;
    positive(problems, "elevation_hold.gain_per_s", h.gain_per_s);
    positive(
        problems,
        "elevation_hold.max_rate_rad_per_s",
        h.max_rate_rad_per_s,
    );
    if h.max_accel_rad_per_s2.is_nan() || h.max_accel_rad_per_s2 <= 0.0 {
        problems.push((
            "elevation_hold.max_accel_rad_per_s2".to_owned(),
            format!(
                "must be positive (inf disables the slew limit), got {}",
                h.max_accel_rad_per_s2
            ),
        ));
    }

    let j = &file.joystick;
    within(problems, "joystick.dead_zone", j.dead_zone, 0.0, 0.9, "");
    positive(problems, "joystick.x_scale", j.x_scale);
    positive(problems, "joystick.y_scale", j.y_scale);
    sign(problems, "joystick.x_sign", j.x_sign);
    sign(problems, "joystick.y_sign", j.y_sign);

    within(
        problems,
        "feedforward.gain_s_v",
        file.feedforward.gain_s_v,
        -24.0,
        24.0,
        "V",
    );
    within(
        problems,
        "feedforward.gain_d_v",
        file.feedforward.gain_d_v,
        -24.0,
        24.0,
        "V",
    );

    let e = &file.encoders;
    for (key, cpr) in [
        ("encoders.travel_counts_per_rev", e.travel_counts_per_rev),
        ("encoders.pitch_counts_per_rev", e.pitch_counts_per_rev),
        (
            "encoders.elevation_counts_per_rev",
            e.elevation_counts_per_rev,
        ),
    ] {
        if cpr == 0 {
            problems.push((
                key.to_owned(),
                "must be a positive number of counts".to_owned(),
            ));
        }
    }
    for (key, s) in [
        ("encoders.travel_sign", e.travel_sign),
        ("encoders.pitch_sign", e.pitch_sign),
        ("encoders.elevation_sign", e.elevation_sign),
    ] {
        sign(problems, key, f64::from(s));
    }
    within(
        problems,
        "encoders.pitch_offset_rad",
        e.pitch_offset_rad,
        -3.2,
        3.2,
        "rad",
    );
    within(
        problems,
        "encoders.elevation_offset_rad",
        e.elevation_offset_rad,
        -3.2,
        3.2,
        "rad",
    );

    let sim = &file.sim;
    if !(1..=1000).contains(&sim.substeps) {
        problems.push((
            "sim.substeps".to_owned(),
            format!("must be within [1, 1000], got {}", sim.substeps),
        ));
    }
    within(
        problems,
        "sim.rest_elevation_rad",
        sim.rest_elevation_rad,
        -1.5,
        0.0,
        "rad",
    );
    within(
        problems,
        "sim.elevation_max_rad",
        sim.elevation_max_rad,
        0.0,
        1.5,
        "rad",
    );
    within(
        problems,
        "sim.pitch_limit_rad",
        sim.pitch_limit_rad,
        0.05,
        1.5,
        "rad",
    );
    within(problems, "sim.thrust_front", sim.thrust_front, 0.0, 2.0, "");
    within(problems, "sim.thrust_back", sim.thrust_back, 0.0, 2.0, "");
    within(
        problems,
        "sim.motor_time_constant_s",
        sim.motor_time_constant_s,
        0.0,
        1.0,
        "s",
    );
    within(
        problems,
        "sim.encoder_noise_counts",
        sim.encoder_noise_counts,
        0.0,
        100.0,
        "counts",
    );
    within(
        problems,
        "sim.travel_damping_per_s",
        sim.travel_damping_per_s,
        0.0,
        100.0,
        "1/s",
    );
    for fault in &sim.faults {
        let at_s = match fault {
            crate::SimFault::ThrustLoss { at_s, factor, .. } => {
                within(problems, "sim.faults.factor", *factor, 0.0, 1.0, "");
                *at_s
            }
            crate::SimFault::EncoderFreeze { at_s, .. }
            | crate::SimFault::EncoderJump { at_s, .. } => *at_s,
        };
        non_negative(problems, "sim.faults.at_s", at_s);
    }
}

fn supervisor(problems: &mut Problems, file: &ConfigFile) {
    let s = &file.supervisor;
    // Arming waits this long for the encoders to be still: longer than a minute never arms
    // a rig anyone is waiting for.
    within(
        problems,
        "supervisor.arm_window_s",
        s.arm_window_s,
        0.0,
        60.0,
        "s",
    );
    positive(
        problems,
        "supervisor.at_rest_motion_rad",
        s.at_rest_motion_rad,
    );
    non_negative(problems, "supervisor.arm_delay_s", s.arm_delay_s);
    for (i, &r) in s.max_rate_rad_per_s.iter().enumerate() {
        if !(r.is_finite() && r > 0.0) {
            problems.push((
                "supervisor.max_rate_rad_per_s".to_owned(),
                format!("entry {i} must be a positive rate, got {r}"),
            ));
        }
    }
    within(
        problems,
        "supervisor.envelope_pitch_rad",
        s.envelope_pitch_rad,
        0.05,
        1.5,
        "rad",
    );
    within(
        problems,
        "supervisor.envelope_elevation_max_rad",
        s.envelope_elevation_max_rad,
        0.0,
        1.5,
        "rad",
    );
    positive(
        problems,
        "supervisor.consistency_window_s",
        s.consistency_window_s,
    );
    positive(
        problems,
        "supervisor.consistency_threshold_rad_per_s",
        s.consistency_threshold_rad_per_s,
    );
    positive(
        problems,
        "supervisor.joystick_hold_after_s",
        s.joystick_hold_after_s,
    );
    if !(s.joystick_land_after_s.is_finite() && s.joystick_land_after_s >= s.joystick_hold_after_s)
    {
        problems.push((
            "supervisor.joystick_land_after_s".to_owned(),
            format!(
                "must be at least joystick_hold_after_s ({} s), got {}",
                s.joystick_hold_after_s, s.joystick_land_after_s
            ),
        ));
    }
    if s.overrun_streak_limit == 0 {
        problems.push((
            "supervisor.overrun_streak_limit".to_owned(),
            "must be at least 1".to_owned(),
        ));
    }
    // A stall is at least two loop periods long (one late period is an overrun), at most a
    // second: a loop that did not run for longer has long lost the rig.
    let period_s = 1.0 / file.control_loop.rate_hz;
    within(
        problems,
        "supervisor.stall_land_s",
        s.stall_land_s,
        2.0 * period_s,
        1.0,
        "s",
    );
    within(
        problems,
        "supervisor.stall_cut_s",
        s.stall_cut_s,
        s.stall_land_s.max(2.0 * period_s),
        1.0,
        "s (and at least stall_land_s)",
    );
    positive(
        problems,
        "supervisor.landing_rate_rad_per_s",
        s.landing_rate_rad_per_s,
    );
    positive(
        problems,
        "supervisor.touchdown_margin_rad",
        s.touchdown_margin_rad,
    );
    positive(
        problems,
        "supervisor.touchdown_rate_rad_per_s",
        s.touchdown_rate_rad_per_s,
    );
    positive(
        problems,
        "supervisor.lift_lost_after_s",
        s.lift_lost_after_s,
    );
    positive(problems, "supervisor.motor_ramp_s", s.motor_ramp_s);
    positive(problems, "supervisor.blind_ramp_s", s.blind_ramp_s);

    let r = &file.realtime;
    if r.priority > 99 {
        problems.push((
            "realtime.priority".to_owned(),
            format!("must be 0 (normal scheduling) or 1..99, got {}", r.priority),
        ));
    }
    if !(16..=1 << 24).contains(&r.ring_capacity) {
        problems.push((
            "realtime.ring_capacity".to_owned(),
            format!(
                "must be within [16, 16777216] records, got {}",
                r.ring_capacity
            ),
        ));
    }
    if r.prefault_stack_bytes > 64 << 20 {
        problems.push((
            "realtime.prefault_stack_bytes".to_owned(),
            format!("must be at most 64 MiB, got {}", r.prefault_stack_bytes),
        ));
    }
    within(problems, "realtime.status_hz", r.status_hz, 0.1, 50.0, "Hz");
    let live = &file.live;
    if live.address.parse::<std::net::SocketAddr>().is_err() {
        problems.push((
            "live.address".to_owned(),
            format!(
                "must be an address and port like \"127.0.0.1:8765\", got {:?}",
                live.address
            ),
        ));
    }
    within(problems, "live.rate_hz", live.rate_hz, 1.0, 1000.0, "Hz");
    devices(problems, file);
}

fn devices(problems: &mut Problems, file: &ConfigFile) {
    let rig = &file.rig;
    if rig.device.trim().is_empty() {
        problems.push(("rig.device".to_owned(), "must not be empty".to_owned()));
    }
    for (key, baud) in [("rig.baud", rig.baud), ("imu.baud", file.imu.baud)] {
        if !(300..=12_000_000).contains(&baud) {
            problems.push((
                key.to_owned(),
                format!("must be within [300, 12000000] baud, got {baud}"),
            ));
        }
    }
    within(
        problems,
        "rig.connect_timeout_s",
        rig.connect_timeout_s,
        0.0,
        3600.0,
        "s",
    );
    if !(10..=10_000).contains(&rig.handshake_timeout_ms) {
        problems.push((
            "rig.handshake_timeout_ms".to_owned(),
            format!(
                "must be within [10, 10000] ms, got {}",
                rig.handshake_timeout_ms
            ),
        ));
    }
    if !(5..=1000).contains(&rig.watchdog_ms) {
        problems.push((
            "rig.watchdog_ms".to_owned(),
            format!("must be within [5, 1000] ms, got {}", rig.watchdog_ms),
        ));
    }
    // A stale line must be noticed within a second at any loop rate.
    let max_stale = (file.control_loop.rate_hz.max(1.0) as u32).max(1);
    if !(1..=max_stale).contains(&rig.stale_after_ticks) {
        problems.push((
            "rig.stale_after_ticks".to_owned(),
            format!(
                "must be within [1, {max_stale}] reads (a second at the loop rate), got {}",
                rig.stale_after_ticks
            ),
        ));
    }
    if !(100..=100_000).contains(&rig.sample_period_us) {
        problems.push((
            "rig.sample_period_us".to_owned(),
            format!(
                "must be within [100, 100000] us, got {}",
                rig.sample_period_us
            ),
        ));
    }
    within(
        problems,
        "rig.max_error_rate",
        rig.max_error_rate,
        0.0,
        1.0,
        "",
    );
    if rig.error_window_frames < 10 {
        problems.push((
            "rig.error_window_frames".to_owned(),
            format!("must be at least 10, got {}", rig.error_window_frames),
        ));
    }
    let imu = &file.imu;
    if imu.device.as_deref().is_some_and(|d| d.trim().is_empty()) {
        problems.push((
            "imu.device".to_owned(),
            "must not be empty (leave the key out for no IMU)".to_owned(),
        ));
    }
    within(
        problems,
        "imu.request_hz",
        imu.request_hz,
        1.0,
        1000.0,
        "Hz",
    );
    positive(
        problems,
        "imu.accel_angle_variance_rad2",
        imu.accel_angle_variance_rad2,
    );
    positive(problems, "imu.gyro_rate_variance", imu.gyro_rate_variance);
    if imu.use_in_estimator && imu.device.is_none() && file.rig.backend != crate::RigBackend::Sim {
        problems.push((
            "imu.use_in_estimator".to_owned(),
            "needs an IMU: set imu.device".to_owned(),
        ));
    }
    if imu.use_in_estimator && file.estimator.kind != crate::EstimatorKind::Kalman {
        problems.push((
            "imu.use_in_estimator".to_owned(),
            "needs estimator.kind = \"kalman\"".to_owned(),
        ));
    }
    let j = &file.joystick;
    if j.device.as_deref().is_some_and(|d| d.trim().is_empty()) {
        problems.push((
            "joystick.device".to_owned(),
            "must not be empty (leave the key out for no joystick)".to_owned(),
        ));
    }
    within(problems, "joystick.poll_hz", j.poll_hz, 1.0, 1000.0, "Hz");
    let em = &file.emulator;
    if !(100..=100_000).contains(&em.sample_period_us) {
        problems.push((
            "emulator.sample_period_us".to_owned(),
            format!(
                "must be within [100, 100000] us, got {}",
                em.sample_period_us
            ),
        ));
    }
    non_negative(problems, "emulator.faults_after_s", em.faults_after_s);
    for (key, v) in [
        ("emulator.stall_after_s", em.stall_after_s),
        ("emulator.hangup_after_s", em.hangup_after_s),
    ] {
        if let Some(v) = v {
            non_negative(problems, key, v);
        }
    }
    within(
        problems,
        "emulator.imu_rate_hz",
        em.imu_rate_hz,
        1.0,
        1000.0,
        "Hz",
    );
    non_negative(
        problems,
        "emulator.imu_accel_noise_m_per_s2",
        em.imu_accel_noise_m_per_s2,
    );
    non_negative(
        problems,
        "emulator.imu_gyro_noise_rad_per_s",
        em.imu_gyro_noise_rad_per_s,
    );
    for (key, v) in [
        (
            "emulator.card_reads_fail_after_s",
            em.card_reads_fail_after_s,
        ),
        (
            "emulator.card_watchdog_expires_after_s",
            em.card_watchdog_expires_after_s,
        ),
    ] {
        if let Some(v) = v {
            non_negative(problems, key, v);
        }
    }
    quanser(problems, file);
}

/// The Q8-USB has 8 encoder inputs and 8 analog outputs, channels 0 to 7.
const Q8_CHANNELS: u32 = 8;

fn quanser(problems: &mut Problems, file: &ConfigFile) {
    let q = &file.quanser;
    for (key, text, may_be_empty) in [
        (
            "quanser.library",
            q.library.as_deref().unwrap_or("-"),
            false,
        ),
        ("quanser.card_type", q.card_type.as_str(), false),
        ("quanser.card_identifier", q.card_identifier.as_str(), false),
        ("quanser.card_options", q.card_options.as_str(), true),
    ] {
        if text.contains('\0') {
            problems.push((key.to_owned(), "must not contain a NUL byte".to_owned()));
        } else if !may_be_empty && text.trim().is_empty() {
            problems.push((key.to_owned(), "must not be empty".to_owned()));
        }
    }
    // The watchdog must outlast a period with room for a late one, and still cut a lost
    // daemon's motors in well under a second.
    let period_s = 1.0 / file.control_loop.rate_hz.max(1.0);
    within(
        problems,
        "quanser.watchdog_s",
        q.watchdog_s,
        (5.0 * period_s).max(0.005),
        1.0,
        "s",
    );
    channels(problems, "quanser.encoder_channels", &q.encoder_channels);
    channels(problems, "quanser.analog_channels", &q.analog_channels);
    let [lo, hi] = q.analog_range_v;
    if !(lo.is_finite() && hi.is_finite() && -10.0 <= lo && lo < hi && hi <= 10.0) {
        problems.push((
            "quanser.analog_range_v".to_owned(),
            format!("must be [min, max] with -10 <= min < max <= 10 V, got [{lo}, {hi}]"),
        ));
    } else if file.rig.backend == crate::RigBackend::Quanser
        && (file.control.motor_max_v > hi || file.control.motor_min_v < lo)
    {
        problems.push((
            "quanser.analog_range_v".to_owned(),
            format!(
                "[{lo}, {hi}] V does not hold control.motor_min_v..motor_max_v ({} to {} V)",
                file.control.motor_min_v, file.control.motor_max_v
            ),
        ));
    }
    if !(2..=100_000).contains(&q.task_buffer_samples) {
        problems.push((
            "quanser.task_buffer_samples".to_owned(),
            format!("must be within [2, 100000], got {}", q.task_buffer_samples),
        ));
    }
}

fn channels(problems: &mut Problems, key: &str, list: &[u32]) {
    if let Some(c) = list.iter().find(|&&c| c >= Q8_CHANNELS) {
        problems.push((
            key.to_owned(),
            format!("channel {c} does not exist: a Q8-USB has channels 0 to 7"),
        ));
    }
    for (i, c) in list.iter().enumerate() {
        if list[..i].contains(c) {
            problems.push((key.to_owned(), format!("channel {c} is given twice")));
            break;
        }
    }
}

fn weights(problems: &mut Problems, key: &str, values: &[f64], strictly_positive: bool) {
    for (i, &v) in values.iter().enumerate() {
        let ok = v.is_finite() && if strictly_positive { v > 0.0 } else { v >= 0.0 };
        if !ok {
            let expected = if strictly_positive {
                "positive"
            } else {
                "non-negative"
            };
            problems.push((
                key.to_owned(),
                format!("entry {i} must be a {expected} number (a diagonal weight), got {v}"),
            ));
        }
    }
}

fn observer(problems: &mut Problems, file: &ConfigFile) {
    let section = &file.observer;
    if section.measured.is_empty() {
        problems.push((
            "observer.measured".to_owned(),
            "must name at least one of \"p\", \"e\", \"lambda\"".to_owned(),
        ));
    }
    for (i, a) in section.measured.iter().enumerate() {
        if section.measured[..i].contains(a) {
            problems.push((
                "observer.measured".to_owned(),
                format!("\"{}\" is listed twice", a.name()),
            ));
        }
    }
    for (i, d) in section.disturbances.iter().enumerate() {
        if section.disturbances[..i].contains(d) {
            problems.push((
                "observer.disturbances".to_owned(),
                format!("\"{}\" is listed twice", d.name()),
            ));
        }
    }
    if !section.disturbances.is_empty() {
        if file.estimator.kind == crate::EstimatorKind::Derivative {
            problems.push((
                "observer.disturbances".to_owned(),
                "needs a model-based estimator (estimator.kind = \"luenberger\" or \"kalman\"); the filtered derivative has no bias states".to_owned(),
            ));
        }
        if file.imu.use_in_estimator {
            problems.push((
                "observer.disturbances".to_owned(),
                "the Kalman filter with the IMU (imu.use_in_estimator = true) has no bias states yet; leave one of the two out".to_owned(),
            ));
        }
    }
    poles(
        problems,
        "observer.poles",
        &section.poles,
        6 + section.disturbances.len(),
    );
    for (i, &q) in file.kalman.q_disturbance.iter().enumerate() {
        if !(q.is_finite() && q >= 0.0) {
            problems.push((
                "kalman.q_disturbance".to_owned(),
                format!("entry {i} must be a non-negative variance, got {q}"),
            ));
        }
    }
    for (i, &q) in file.kalman.q_thrust.iter().enumerate() {
        if !(q.is_finite() && q >= 0.0) {
            problems.push((
                "kalman.q_thrust".to_owned(),
                format!("entry {i} must be a non-negative variance, got {q}"),
            ));
        }
    }
    positive(
        problems,
        "kalman.thrust_variance_initial",
        file.kalman.thrust_variance_initial,
    );
    if file.estimator.kind == crate::EstimatorKind::Ekf && !section.disturbances.is_empty() {
        problems.push((
            "observer.disturbances".to_owned(),
            "the extended Kalman filter (estimator.kind = \"ekf\") estimates the motors' thrust factors itself; leave the bias states out".to_owned(),
        ));
    }
    if let Some(lag) = section.motor_lag_s
        && !(lag.is_finite() && lag > 0.0 && lag <= 1.0)
    {
        problems.push((
            "observer.motor_lag_s".to_owned(),
            format!("must be a time constant in (0, 1] s, got {lag}"),
        ));
    }
    shaping(problems, file);
}

/// `[shaping]`: positive bounds, each within what the motors have at hover (a pitch and an
/// elevation-rate step at the same moment, from the joystick, may saturate a motor briefly:
/// the controller's anti-windup takes that), and a lead of at most 0.1 s.
fn shaping(problems: &mut Problems, file: &ConfigFile) {
    let s = &file.shaping;
    let lead = s.feedforward_lead_s;
    if !(lead.is_finite() && (0.0..=0.1).contains(&lead)) {
        problems.push((
            "shaping.feedforward_lead_s".to_owned(),
            format!("must be between 0 and 0.1 s (the motors' lag), got {lead}"),
        ));
    }
    let plant = plant_of(&file.plant).ok();
    for (key, value) in [
        ("shaping.pitch_v_d_max_v", s.pitch_v_d_max_v),
        ("shaping.elevation_v_s_max_v", s.elevation_v_s_max_v),
    ] {
        let Some(v) = value else { continue };
        if !(v.is_finite() && v > 0.0) {
            problems.push((
                key.to_owned(),
                format!("must be a positive voltage, got {v}"),
            ));
            continue;
        }
        let Some(plant) = &plant else { continue };
        // Each motor's voltage is (V_s + V_d) / 2 or (V_s - V_d) / 2: at hover a bound may
        // use at most twice the smaller distance from V_s_star / 2 to a motor limit.
        let v_s_star = plant.derived().v_s_star;
        let half = v_s_star / 2.0;
        let headroom = 2.0 * (file.control.motor_max_v - half).min(half - file.control.motor_min_v);
        if v > headroom {
            problems.push((
                key.to_owned(),
                format!(
                    "{v} V is more than the {headroom:.3} V the motors have at hover (motor limits {} .. {} V, V_s_star {v_s_star:.3} V)",
                    file.control.motor_min_v, file.control.motor_max_v
                ),
            ));
        }
    }
}

/// Checks a pole list: finite, in the open left half plane, pairs with `im > 0`, and `n`
/// eigenvalues in all.
pub(crate) fn poles(problems: &mut Problems, key: &str, poles: &[PoleSpec], n: usize) {
    let count: usize = poles.iter().map(PoleSpec::count).sum();
    if count != n {
        problems.push((
            key.to_owned(),
            format!("must give {n} poles (a [re, im] pair counts as two), got {count}"),
        ));
    }
    for (i, pole) in poles.iter().enumerate() {
        let (re, im) = match *pole {
            PoleSpec::Real(re) => (re, 0.0),
            PoleSpec::Pair([re, im]) => (re, im),
        };
        if !(re.is_finite() && im.is_finite()) {
            problems.push((key.to_owned(), format!("entry {i} is not a finite number")));
        } else if re >= 0.0 {
            problems.push((
                key.to_owned(),
                format!("entry {i} has real part {re} rad/s: observer poles must be in the open left half plane"),
            ));
        } else if matches!(pole, PoleSpec::Pair(_)) && im <= 0.0 {
            problems.push((
                key.to_owned(),
                format!("entry {i}: a pair [re, im] stands for re +- j im and needs im > 0, got {im}; write a real pole as a number"),
            ));
        }
    }
}
