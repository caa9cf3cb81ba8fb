//! The Kalman filter with IMU measurements (`[imu] use_in_estimator = true`): its design,
//! correction only on fresh samples, bit-identical behaviour without them, and the estimate
//! errors on the nonlinear simulated plant with and without the IMU.
//!
//! `cargo test -p heli-engine --test imu_estimator -- --nocapture` prints the measured errors.

use heli_config::Config;
use heli_control::{ElevationRef, References};
use heli_engine::{ControlLoop, Drive, NoClock};
use heli_hal::{EncoderCounts, HalError, ImuSample, MotorVolts, Rig, RigSample};
use heli_hal_sim::{SimImuSettings, SimRig, SimSettings, Start, imu_from_state, imu_sample};
use heli_model::{State, idx};

#[global_allocator]
static GLOBAL: heli_alloc_counter::CountingAllocator = heli_alloc_counter::CountingAllocator;

fn config(use_imu: bool, extra: &str) -> Config {
    let text =
        format!("[estimator]\nkind = \"kalman\"\n[imu]\nuse_in_estimator = {use_imu}\n{extra}");
    Config::parse(&text, "test.toml").expect("valid")
}

#[test]
fn the_imu_design_keeps_the_encoder_gain_and_is_stable() {
    for measured in ["[\"p\", \"e\", \"lambda\"]", "[\"e\", \"lambda\"]"] {
        let c = Config::parse(
            &format!(
                "[estimator]\nkind = \"kalman\"\n[observer]\nmeasured = {measured}\npoles = [-8, -9, -10, -11, -30, -35]\n[imu]\nuse_in_estimator = true\n"
            ),
            "t.toml",
        )
        .unwrap();
        let gains = heli_gains::design(&c).unwrap();
        let plain = heli_gains::kalman_discrete(&c, &gains).unwrap();
        let g = heli_gains::kalman_imu_discrete(&c, &gains).unwrap();
        assert_eq!(g.encoders, plain);
        assert_eq!(g.poles_z_imu.len(), 6);
        assert!(g.poles_z_imu.iter().all(|z| z.norm() < 1.0), "{measured}");
        // Unmeasured encoder columns are zero; the IMU columns are not.
        for (j, &m) in plain.measured.iter().enumerate() {
            assert_eq!(g.l_imu.column(j).amax() > 0.0, m, "{measured} column {j}");
        }
        for j in 3..7 {
            assert!(g.l_imu.column(j).amax() > 0.0, "{measured} column {j}");
        }
        // With the IMU the filter leans less on the encoders' pitch differences for p_dot.
        assert!(g.l_imu[(idx::P_DOT, 5)] > 0.0 && g.l_imu[(idx::E_DOT, 6)] > 0.0);
    }
}

/// A rig that reads fixed counts and a given IMU sample.
struct Fixed {
    counts: EncoderCounts,
    imu: Option<ImuSample>,
}

impl Rig for Fixed {
    fn read(&mut self) -> Result<RigSample, HalError> {
        Ok(RigSample {
            counts: self.counts,
            imu: self.imu,
            board_elapsed_us: None,
        })
    }
    fn write_motors(&mut self, _cmd: MotorVolts) -> Result<(), HalError> {
        Ok(())
    }
}

/// An IMU sample that says the head is pitched 0.3 rad and turning, whatever the encoders say.
fn lying_imu(fresh: bool) -> ImuSample {
    let x = State::new(0.3, 0.5, 0.1, 0.2, 0.0, 0.0);
    imu_sample(
        &imu_from_state(&x, 0.0, 0.0, &mut heli_hal_sim::Rng::new(0)),
        fresh,
    )
}

fn fly_fixed(
    control: &mut ControlLoop,
    rig: &mut Fixed,
    ticks: u32,
    fresh_every: u32,
) -> Vec<State> {
    let refs = References::default();
    (0..ticks)
        .map(|k| {
            if let Some(s) = rig.imu.as_mut() {
                s.fresh = fresh_every > 0 && k % fresh_every == 0;
            }
            let out = control.tick(rig, &refs, f64::from(k) * 1e-3, Drive::Fly, &mut NoClock);
            State::from_column_slice(&out.record.estimate)
        })
        .collect()
}

#[test]
fn a_stale_imu_sample_leaves_the_correction_out() {
    let counts = EncoderCounts {
        travel: 10,
        pitch: 0,
        elevation: -300,
    };
    let plain_cfg = config(false, "");
    let imu_cfg = config(true, "");
    let gains = heli_gains::design(&imu_cfg).unwrap();
    let mut plain = heli_flight::settings::control_loop(&plain_cfg, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let mut with_imu = heli_flight::settings::control_loop(&imu_cfg, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let reference = fly_fixed(&mut plain, &mut Fixed { counts, imu: None }, 500, 0);
    // Stale samples only (the IMU answered once, before the loop, and then never again):
    // bit for bit the encoder-only filter.
    let mut stale = Fixed {
        counts,
        imu: Some(lying_imu(false)),
    };
    let stale_run = fly_fixed(&mut with_imu, &mut stale, 500, 0);
    assert_eq!(stale_run, reference);
    // No IMU at all: the same.
    let mut with_imu = heli_flight::settings::control_loop(&imu_cfg, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let none_run = fly_fixed(&mut with_imu, &mut Fixed { counts, imu: None }, 500, 0);
    assert_eq!(none_run, reference);
    // Fresh every 10th tick: the lying IMU pulls the estimate, and only on those ticks.
    let mut with_imu = heli_flight::settings::control_loop(&imu_cfg, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let mut fresh = Fixed {
        counts,
        imu: Some(lying_imu(true)),
    };
    let fresh_run = fly_fixed(&mut with_imu, &mut fresh, 500, 10);
    assert_ne!(fresh_run, reference);
    let last = fresh_run.last().unwrap();
    assert!(
        last[idx::P] > reference.last().unwrap()[idx::P] + 1e-4,
        "{last}"
    );
    assert!(
        last[idx::P_DOT] > reference.last().unwrap()[idx::P_DOT],
        "{last}"
    );
}

/// Max and RMS of `x_hat - x` over `t >= 2 s` for `[p, p_dot, e, e_dot]`.
#[derive(Debug, Clone, Copy)]
struct Errors {
    max: [f64; 4],
    rms: [f64; 4],
}

const CHECKED: [usize; 4] = [idx::P, idx::P_DOT, idx::E, idx::E_DOT];

/// Pitch steps of +-0.15 rad every 2 s and an elevation-rate sine.
fn exciting_refs(t: f64) -> References {
    References {
        pitch_rad: if (t / 2.0).floor() as i64 % 2 == 0 {
            0.15
        } else {
            -0.15
        },
        elevation: ElevationRef::Rate(0.1 * (1.3 * t).sin()),
        ..References::default()
    }
}

/// Flies the realistic simulated rig (noise, motor lag, unequal motors) from hover for
/// `seconds` under LQR-I on the estimate; the rig has the IMU of `imu` (if any).
fn flight(config: &Config, imu: Option<SimImuSettings>, seconds: f64) -> Errors {
    let gains = heli_gains::design(config).unwrap();
    let mut control = heli_flight::settings::control_loop(config, &gains)
        .map(|(c, _)| c)
        .unwrap();
    let settings = SimSettings {
        start: Start::Hover,
        seed: 5,
        ..SimSettings::default()
    };
    let mut rig = SimRig::new(gains.plant, settings);
    if let Some(imu) = imu {
        rig = rig.with_imu(imu);
    }
    let dt = control.period_s();
    let n = (seconds / dt).round() as u64;
    let (mut max, mut sq, mut count) = ([0.0f64; 4], [0.0f64; 4], 0.0);
    let mut run = |control: &mut ControlLoop, rig: &mut SimRig, k: u64| {
        let t = k as f64 * dt;
        let x = rig.state();
        let out = control.tick(rig, &exciting_refs(t), t, Drive::Fly, &mut NoClock);
        assert!(out.hal_error.is_none());
        if t >= 2.0 {
            for (j, &i) in CHECKED.iter().enumerate() {
                let e = out.record.estimate[i] - x[i];
                max[j] = max[j].max(e.abs());
                sq[j] += e * e;
            }
            count += 1.0;
        }
        rig.advance(dt);
    };
    for k in 0..2000.min(n) {
        run(&mut control, &mut rig, k);
    }
    // The steady-state ticks, IMU corrections included, allocate nothing.
    let ((), allocs) = heli_alloc_counter::allocations_in(|| {
        for k in 2000.min(n)..n {
            run(&mut control, &mut rig, k);
        }
    });
    assert_eq!(allocs, 0);
    Errors {
        max,
        rms: sq.map(|s| (s / count).sqrt()),
    }
}

fn report(name: &str, e: &Errors) {
    println!(
        "{name:<36} max |err| p {:.2e} p_dot {:.2e} e {:.2e} e_dot {:.2e} | rms p {:.2e} p_dot {:.2e} e {:.2e} e_dot {:.2e}",
        e.max[0], e.max[1], e.max[2], e.max[3], e.rms[0], e.rms[1], e.rms[2], e.rms[3]
    );
}

#[test]
fn the_imu_aided_filter_tracks_the_nonlinear_plant() {
    let seconds = 20.0;
    let encoders = flight(&config(false, ""), None, seconds);
    // The simulated IMU at the lab's 100 Hz with the [emulator] defaults' noise.
    let imu = SimImuSettings {
        rate_hz: 100.0,
        accel_noise_m_per_s2: 0.05,
        gyro_noise_rad_per_s: 0.005,
        seed: 9,
    };
    // The filter without IMU on a rig with one: the IMU is ignored, same flight.
    let ignored = flight(&config(false, ""), Some(imu), seconds);
    assert_eq!(ignored.rms, encoders.rms);
    // Default [imu] variances (1e-4 rad^2, 1e-4 (rad/s)^2).
    let with_imu = flight(&config(true, ""), Some(imu), seconds);
    // Variances matched to the simulated sensor: (0.05 / 9.81)^2 and 0.005^2.
    let matched = config(
        true,
        "accel_angle_variance_rad2 = 2.6e-5\ngyro_rate_variance = 2.5e-5\n",
    );
    let with_matched = flight(&matched, Some(imu), seconds);
    report("encoders only", &encoders);
    report("encoders + IMU (default variances)", &with_imu);
    report("encoders + IMU (matched variances)", &with_matched);
    for e in [&encoders, &with_imu, &with_matched] {
        // Bounded: angles within a few encoder counts (1.5 mrad), rates within a few 0.01 rad/s.
        assert!(e.max[0] < 6e-3 && e.max[2] < 6e-3, "{e:?}");
        assert!(e.max[1] < 0.1 && e.max[3] < 0.05, "{e:?}");
    }
    // Elevation and travel encoders only: pitch is seen through travel, unless the IMU sees it.
    let reduced =
        "[observer]\nmeasured = [\"e\", \"lambda\"]\npoles = [-8, -9, -10, -11, -30, -35]\n";
    let reduced_encoders = flight(&config(false, reduced), None, seconds);
    let reduced_imu = flight(&config(true, reduced), Some(imu), seconds);
    report("[e, lambda] encoders only", &reduced_encoders);
    report("[e, lambda] + IMU (default var.)", &reduced_imu);
    assert!(reduced_imu.rms[0] < reduced_encoders.rms[0]);
    assert!(reduced_imu.rms[1] < reduced_encoders.rms[1]);
    for e in [&with_imu, &with_matched] {
        // Comparable to or better than the encoders alone: RMS no more than 10 % worse on any
        // checked state.
        for j in 0..4 {
            assert!(
                e.rms[j] <= 1.1 * encoders.rms[j],
                "state {j}: {:.3e} vs {:.3e}",
                e.rms[j],
                encoders.rms[j]
            );
        }
    }
}
