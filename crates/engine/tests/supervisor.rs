//! The supervisor's state machine and failsafes, tick by tick.

use heli_control::{ElevationRef, Measurement};
use heli_engine::Drive;
use heli_engine::supervisor::{
    Supervisor, SupervisorInputs, SupervisorSettings, SupervisorState, Trigger,
};
use heli_hal::ErrorKind;
use heli_model::State;

const DT: f64 = 0.001;

fn settings() -> SupervisorSettings {
    SupervisorSettings {
        dt_s: DT,
        auto_arm: true,
        arm_window_s: 0.1,
        at_rest_motion_rad: 0.02,
        arm_delay_s: 0.05,
        max_rate_rad_per_s: [10.0, 30.0, 10.0],
        count_rad: [
            std::f64::consts::TAU / 8192.0,
            std::f64::consts::TAU / 4096.0,
            std::f64::consts::TAU / 4096.0,
        ],
        envelope_pitch_rad: 0.5,
        envelope_elevation_max_rad: 0.5,
        consistency_window_s: 1.0,
        consistency_threshold_rad_per_s: 0.15,
        travel_accel_per_v: -0.0838,
        joystick_hold_after_s: 0.5,
        joystick_land_after_s: 3.0,
        overrun_streak_limit: 50,
        stall_land_s: 0.02,
        stall_cut_s: 0.25,
        land_on_log_failure: true,
        table_elevation_rad: -0.5,
        landing_rate_rad_per_s: 0.15,
        touchdown_margin_rad: 0.04,
        touchdown_rate_rad_per_s: 0.05,
        lift_lost_after_s: 2.0,
        motor_ramp_s: 1.0,
        blind_ramp_s: 3.0,
        v_s_star_v: 7.3,
        max_link_error_rate: 0.05,
        rig_wait_s: 2.0,
    }
}

/// A hovering helicopter at elevation `e`, at rest.
fn still(t: f64, e: f64) -> SupervisorInputs {
    let mut x = State::zeros();
    x[2] = e;
    SupervisorInputs {
        time_s: t,
        elapsed_s: DT,
        measured: Measurement {
            p_rad: 0.0,
            e_rad: e,
            lambda_rad: 0.0,
        },
        estimate: x,
        hal_error: None,
        non_finite: false,
        applied_v_s: 7.3,
        motor_at_max: false,
        overrun_streak: 0,
        log_failed: false,
        stop_requests: 0,
        joystick_silence_s: None,
        buttons: 0,
        link_error_rate: 0.0,
        remaining_s: None,
    }
}

/// Ticks until flying, holding level (a hover start); returns the supervisor and the time.
fn flying() -> (Supervisor, f64) {
    let mut s = Supervisor::new(settings());
    let mut t = 0.0;
    let mut states = Vec::new();
    while s.state() != SupervisorState::Flying {
        let d = s.step(&still(t, 0.0));
        if let Some(tr) = d.transition {
            states.push(tr.to);
        }
        t += DT;
        assert!(t < 1.0, "never took off: {states:?}");
    }
    assert_eq!(states, [SupervisorState::Armed, SupervisorState::Flying]);
    // Arming waited out the still window, flying the arming delay.
    assert!(t >= 0.15 - 1e-9, "{t}");
    (s, t)
}

#[test]
fn arms_when_still_then_takes_off_after_the_delay_with_motors_at_zero_until_then() {
    let mut s = Supervisor::new(settings());
    for k in 0..100 {
        let d = s.step(&still(k as f64 * DT, -0.5));
        assert_eq!(d.drive, Drive::Idle, "motors stay at 0 V before flying");
    }
    let (_, _) = flying();
}

#[test]
fn a_moving_arm_does_not_arm() {
    let mut s = Supervisor::new(settings());
    for k in 0..1000 {
        let t = k as f64 * DT;
        let mut i = still(t, -0.5 + 0.3 * (10.0 * t).sin());
        i.measured.e_rad = i.estimate[2];
        s.step(&i);
        assert_eq!(
            s.state(),
            SupervisorState::Disarmed,
            "armed while moving at {t}"
        );
    }
}

/// Tilts the pitch at 5 rad/s (physically possible) until the supervisor acts; returns the
/// decision and the time.
fn tilt_until_act(
    s: &mut Supervisor,
    mut t: f64,
    nan_estimate: bool,
) -> (heli_engine::supervisor::Decision, f64, f64) {
    let mut p = 0.0;
    loop {
        t += DT;
        p += 5.0 * DT;
        let mut i = still(t, 0.0);
        i.measured.p_rad = p;
        i.estimate[0] = p;
        if nan_estimate {
            i.estimate[2] = f64::NAN;
        }
        let d = s.step(&i);
        if d.transition.is_some() {
            return (d, t, p);
        }
        assert!(p < 1.0, "never acted");
    }
}

#[test]
fn leaving_the_envelope_lands_and_the_landing_ends_disarmed() {
    let (mut s, t) = flying();
    let (d, mut t, p) = tilt_until_act(&mut s, t, false);
    assert_eq!(d.state, SupervisorState::Landing);
    assert_eq!(d.transition.unwrap().trigger, Trigger::Envelope);
    // Descending: the elevation target moves down at the landing rate.
    let mut e = 0.0;
    let mut targets = Vec::new();
    let mut ramp = Vec::new();
    // Travel accelerates as the tilted pitch makes it (the pitch-travel check runs while
    // the landing descends).
    let mut travel_rate = 0.0;
    loop {
        t += DT;
        e = (e - 0.15 * DT).max(-0.5);
        let mut i = still(t, e);
        i.measured.p_rad = p;
        travel_rate += -0.0838 * i.applied_v_s * e.cos() * p.sin() * DT;
        i.estimate[5] = travel_rate;
        let d = s.step(&i);
        match (d.drive, d.references.map(|r| r.elevation)) {
            (Drive::Fly, Some(ElevationRef::Angle(target))) => targets.push(target),
            (Drive::Scaled(f), _) => ramp.push(f),
            (Drive::Idle, _) => break,
            other => panic!("unexpected {other:?}"),
        }
        assert!(t < 20.0, "landing never ended");
    }
    assert_eq!(s.state(), SupervisorState::Disarmed);
    assert!(
        targets
            .windows(2)
            .all(|w| w[1] <= w[0] && w[0] - w[1] <= 0.15 * DT + 1e-12),
        "controlled descent"
    );
    // Touchdown within the margin of the table (the arm follows the target here).
    assert!(
        (targets.last().unwrap() + 0.5).abs() <= 0.04 + 2.0 * 0.15 * DT,
        "down to the table: {}",
        targets.last().unwrap()
    );
    assert!(
        ramp.windows(2).all(|w| w[1] <= w[0]) && ramp[0] > 0.99 && *ramp.last().unwrap() < 0.01,
        "motors ramp down"
    );
    assert!(
        (ramp.len() as f64 * DT - 1.0).abs() < 0.01,
        "over the configured ramp time"
    );
    assert!(s.finished());
    assert_eq!(s.cause(), Some(Trigger::Envelope));
}

#[test]
fn a_lost_link_cuts_at_once_and_the_fault_latches() {
    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.hal_error = Some(ErrorKind::LinkLost);
    let d = s.step(&i);
    assert_eq!(d.state, SupervisorState::Fault);
    assert_eq!(d.drive, Drive::Idle);
    assert_eq!(d.transition.unwrap().trigger, Trigger::LinkLost);
    for k in 1..100 {
        let d = s.step(&still(t + k as f64 * DT, 0.0));
        assert_eq!(
            (d.state, d.drive),
            (SupervisorState::Fault, Drive::Idle),
            "latched"
        );
    }
    assert!(s.finished());
}

#[test]
fn the_rigs_own_faults_cut_each_with_its_own_cause() {
    for (kind, trigger) in [
        (ErrorKind::WatchdogTripped, Trigger::WatchdogTripped),
        (ErrorKind::DeviceFault, Trigger::DeviceFault),
        (ErrorKind::EncoderFault, Trigger::EncoderFault),
        (ErrorKind::Stale, Trigger::StaleSample),
        (ErrorKind::Io, Trigger::HalError),
    ] {
        let (mut s, t) = flying();
        let mut i = still(t, 0.0);
        i.hal_error = Some(kind);
        let d = s.step(&i);
        assert_eq!(d.state, SupervisorState::Fault, "{kind}");
        assert_eq!(d.transition.unwrap().trigger, trigger, "{kind}");
        assert_eq!(s.cause(), Some(trigger));
        assert!(trigger.is_fault() && trigger.is_rig_error(), "{kind}");
    }
    let names: std::collections::HashSet<&str> = [
        Trigger::WatchdogTripped,
        Trigger::DeviceFault,
        Trigger::EncoderFault,
        Trigger::HalError,
    ]
    .into_iter()
    .map(Trigger::name)
    .collect();
    assert_eq!(names.len(), 4, "the log tells them apart");
}

#[test]
fn starting_in_flight_flies_from_the_first_tick() {
    let mut s = Supervisor::in_flight(settings());
    assert_eq!(s.state(), SupervisorState::Flying);
    let d = s.step(&still(0.0, 0.0));
    assert_eq!(
        (d.state, d.drive, d.transition),
        (SupervisorState::Flying, Drive::Fly, None)
    );
}

#[test]
fn an_encoder_jump_cuts() {
    let (mut s, t) = flying();
    s.step(&still(t, 0.0));
    let mut i = still(t + DT, 0.0);
    i.measured.lambda_rad = 500.0 * std::f64::consts::TAU / 8192.0; // 500 counts in one tick
    assert_eq!(s.step(&i).transition.unwrap().trigger, Trigger::EncoderJump);
    assert_eq!(s.state(), SupervisorState::Fault);
}

#[test]
fn travel_accelerating_without_a_measured_pitch_is_a_frozen_encoder() {
    let (mut s, mut t) = flying();
    // The pitch reads 0, yet travel accelerates as a pitch of 0.5 rad would make it.
    let accel = -0.0838 * 7.3 * 0.5f64.sin();
    let mut rate = 0.0;
    for _ in 0..3000 {
        t += DT;
        rate += accel * DT;
        let mut i = still(t, 0.0);
        i.estimate[5] = rate;
        let d = s.step(&i);
        if d.state == SupervisorState::Fault {
            assert_eq!(d.transition.unwrap().trigger, Trigger::EncoderImplausible);
            return;
        }
    }
    panic!("not detected");
}

#[test]
fn the_pitch_travel_check_rests_while_the_arm_is_on_the_table_and_starts_again_off_it() {
    let (mut s, mut t) = flying();
    // Down to the table (at the encoders' rate limit's half), travel steady.
    let mut e = 0.0;
    let mut move_to = |s: &mut Supervisor, t: &mut f64, target: f64, rate: f64| {
        while (e - target).abs() > 1e-9 {
            e += (target - e).clamp(-0.005, 0.005);
            *t += DT;
            let mut i = still(*t, e);
            i.estimate[5] = rate;
            assert_eq!(s.step(&i).state, SupervisorState::Flying, "at {e} rad");
        }
    };
    move_to(&mut s, &mut t, -0.495, 0.0);
    // Flying, but down on the table (within 0.01 rad of it): the table's friction, not
    // the pitch, decides travel, so travel that disagrees with the pitch is not a fault.
    let accel = -0.0838 * 7.3 * 0.5f64.sin();
    let mut rate = 0.0;
    for _ in 0..3000 {
        t += DT;
        rate += accel * DT;
        let mut i = still(t, -0.495);
        i.estimate[5] = rate;
        let d = s.step(&i);
        assert_eq!(d.state, SupervisorState::Flying, "at {t} s");
    }
    // Off the table the same disagreement is a frozen encoder again, measured from where the
    // travel rate is now (not from what built up on the table).
    move_to(&mut s, &mut t, -0.3, rate);
    let mut cut_after = None;
    for k in 0..3000 {
        t += DT;
        rate += accel * DT;
        let mut i = still(t, -0.3);
        i.estimate[5] = rate;
        let d = s.step(&i);
        if d.state == SupervisorState::Fault {
            assert_eq!(d.transition.unwrap().trigger, Trigger::EncoderImplausible);
            cut_after = Some(k);
            break;
        }
    }
    // The residual grows by |accel| 0.31 rad/s per second: past 0.15 within the first
    // window, not at once.
    let k = cut_after.expect("not detected off the table");
    assert!((400..1100).contains(&k), "{k} ticks");
}

#[test]
fn an_arm_that_flew_and_is_back_on_the_table_at_full_thrust_has_lost_its_lift_and_lands() {
    // Taking off: on the table with a motor at its bound is how a heavy rig lifts off, not a
    // lost lift (it has not flown yet).
    let mut s = Supervisor::new(settings());
    let mut t = 0.0;
    for _ in 0..5000 {
        let mut i = still(t, -0.5);
        i.motor_at_max = s.state() == SupervisorState::Flying;
        let d = s.step(&i);
        assert!(
            d.transition
                .is_none_or(|tr| tr.to != SupervisorState::Landing)
        );
        t += DT;
    }
    assert_eq!(s.state(), SupervisorState::Flying);

    // Down from the air onto the table (at the encoders' rate limit's half).
    let descend = |with_motor_at_max: bool| {
        let (mut s, mut t) = flying();
        let mut e = 0.0;
        while e > -0.5 {
            e = (e - 0.005f64).max(-0.5);
            t += DT;
            let mut i = still(t, e);
            i.motor_at_max = with_motor_at_max;
            assert_eq!(s.step(&i).state, SupervisorState::Flying, "at {e} rad");
        }
        (s, t)
    };
    // A descent the references asked for: the motors are below their bound; it flies on.
    let (mut s, mut t) = descend(false);
    for _ in 0..5000 {
        t += DT;
        assert_eq!(s.step(&still(t, -0.5)).state, SupervisorState::Flying);
    }
    // A lost lift: a motor at its bound on the table, every other tick (the command dithers
    // about it there), adds up to the 2 s of `lift_lost_after_s` in 4 s: it lands, out of the
    // envelope.
    let (mut s, mut t) = descend(false);
    let mut landed_after = None;
    for k in 0..6000 {
        t += DT;
        let mut i = still(t, -0.5);
        i.motor_at_max = k % 2 == 0;
        let d = s.step(&i);
        if let Some(tr) = d.transition {
            assert_eq!(
                (tr.to, tr.trigger),
                (SupervisorState::Landing, Trigger::Envelope)
            );
            landed_after = Some(k);
            break;
        }
    }
    let k = landed_after.expect("a lost lift flew on");
    assert!((3990..=4010).contains(&k), "landed after {k} ticks");
    // A rig hovering low, above the table's contact (0.02 rad up), is flying, not resting.
    let (mut s, mut t) = flying();
    let mut e = 0.0;
    while e > -0.48 {
        e = (e - 0.005f64).max(-0.48);
        t += DT;
        assert_eq!(s.step(&still(t, e)).state, SupervisorState::Flying);
    }
    for _ in 0..5000 {
        t += DT;
        let mut i = still(t, -0.48);
        i.motor_at_max = true;
        assert_eq!(s.step(&i).state, SupervisorState::Flying);
    }
}

#[test]
fn a_stall_that_moves_the_travel_estimate_is_not_a_frozen_encoder_but_a_frozen_pitch_still_is() {
    // Every 70 ticks a tick 9 periods late on which the travel-rate estimate steps by 0.16
    // rad/s and stays (the estimator stepped through periods it did not see), up one time,
    // down the next: the steps alone are not a disagreement of travel and pitch.
    let (mut s, mut t) = flying();
    let mut offset = 0.0;
    for k in 0..3000 {
        let late = k % 70 == 69;
        let dt = if late { 9.0 * DT } else { DT };
        if late {
            offset = if offset == 0.0 { 0.16 } else { 0.0 };
        }
        t += dt;
        let mut i = still(t, 0.0);
        i.elapsed_s = dt;
        i.estimate[5] = offset;
        let d = s.step(&i);
        assert_ne!(
            d.state,
            SupervisorState::Fault,
            "tick {k}: {:?}",
            d.transition
        );
    }
    // A frozen pitch encoder with the same stalls is still caught on the on-time ticks.
    let (mut s, mut t) = flying();
    let accel = -0.0838 * 7.3 * 0.5f64.sin();
    let mut rate = 0.0;
    for k in 0..3000 {
        let late = k % 70 == 69;
        let dt = if late { 9.0 * DT } else { DT };
        t += dt;
        rate += accel * dt;
        let mut i = still(t, 0.0);
        i.elapsed_s = dt;
        i.estimate[5] = rate;
        let d = s.step(&i);
        if d.state == SupervisorState::Fault {
            assert_eq!(d.transition.unwrap().trigger, Trigger::EncoderImplausible);
            return;
        }
    }
    panic!("a frozen pitch with stalls was not detected");
}

#[test]
fn travel_that_matches_the_measured_pitch_is_fine() {
    let (mut s, mut t) = flying();
    // A pitch step to 0.3 rad over 0.3 s, then held: travel accelerates accordingly.
    let mut rate = 0.0;
    for k in 0..5000 {
        t += DT;
        let p = (f64::from(k) * DT).min(0.3);
        rate += -0.0838 * 7.3 * p.sin() * DT;
        let mut i = still(t, 0.0);
        i.measured.p_rad = p;
        i.estimate[0] = p;
        i.estimate[5] = rate;
        assert_eq!(s.step(&i).state, SupervisorState::Flying, "at {t}");
    }
}

#[test]
fn a_stop_request_lands_and_a_second_cuts() {
    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.stop_requests = 1;
    assert_eq!(
        s.step(&i).transition.unwrap().trigger,
        Trigger::StopRequested
    );
    assert_eq!(s.state(), SupervisorState::Landing);
    i.stop_requests = 2;
    i.time_s += DT;
    let d = s.step(&i);
    assert_eq!((d.state, d.drive), (SupervisorState::Fault, Drive::Idle));
    assert_eq!(d.transition.unwrap().trigger, Trigger::ForcedStop);
}

#[test]
fn a_quiet_joystick_holds_then_lands() {
    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.joystick_silence_s = Some(1.0);
    let d = s.step(&i);
    assert_eq!(d.state, SupervisorState::Flying);
    let r = d.references.expect("hold overrides the references");
    assert_eq!((r.pitch_rad, r.elevation), (0.0, ElevationRef::Rate(0.0)));
    i.joystick_silence_s = Some(3.5);
    i.time_s += DT;
    assert_eq!(
        s.step(&i).transition.unwrap().trigger,
        Trigger::JoystickLost
    );
    assert_eq!(s.state(), SupervisorState::Landing);
}

#[test]
fn the_most_severe_failsafe_wins() {
    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.joystick_silence_s = Some(1.0); // Hold
    i.measured.p_rad = 0.6; // Land
    i.non_finite = true; // Cut
    let d = s.step(&i);
    assert_eq!(d.state, SupervisorState::Fault);
    assert_eq!(d.transition.unwrap().trigger, Trigger::NonFinite);
}

#[test]
fn an_overrun_streak_lands_and_time_running_out_lands_in_time() {
    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.overrun_streak = 50;
    assert_eq!(
        s.step(&i).transition.unwrap().trigger,
        Trigger::OverrunStreak
    );

    let (mut s, t) = flying();
    let mut i = still(t, 0.0);
    i.remaining_s = Some(s.settings().landing_time_s(0.0) + 0.5);
    assert!(s.step(&i).transition.is_none());
    i.remaining_s = Some(s.settings().landing_time_s(0.0) - 0.001);
    assert_eq!(s.step(&i).transition.unwrap().trigger, Trigger::TimeUp);
    assert!(!Trigger::TimeUp.is_fault() && Trigger::Envelope.is_fault());
}

#[test]
fn untrusted_estimates_land_with_an_open_loop_ramp() {
    let (mut s, t) = flying();
    let (d, t, p) = tilt_until_act(&mut s, t, true);
    assert_eq!(d.state, SupervisorState::Landing);
    let mut last = f64::INFINITY;
    let mut k = 1;
    loop {
        let mut i = still(t + k as f64 * DT, 0.0);
        i.measured.p_rad = p;
        let d = s.step(&i);
        match d.drive {
            Drive::Open { v_s, v_d } => {
                assert!(v_s <= last && v_d == 0.0);
                last = v_s;
            }
            Drive::Idle => break,
            other => panic!("{other:?}"),
        }
        k += 1;
    }
    assert!(
        (k as f64 * DT - 3.0).abs() < 0.01,
        "the blind ramp lasts its configured time: {k}"
    );
    assert!(last < 0.01);
}

#[test]
fn a_noisy_line_lands_and_a_clean_one_flies_on() {
    let (mut s, mut t) = flying();
    for _ in 0..1000 {
        t += DT;
        let mut i = still(t, 0.0);
        i.link_error_rate = 0.049;
        s.step(&i);
    }
    assert_eq!(s.state(), SupervisorState::Flying, "under the limit");
    t += DT;
    let mut i = still(t, 0.0);
    i.link_error_rate = 0.051;
    let d = s.step(&i);
    let tr = d.transition.expect("lands");
    assert_eq!(
        (tr.to, tr.trigger),
        (SupervisorState::Landing, Trigger::LinkErrors)
    );
    assert!(
        Trigger::LinkErrors.is_fault(),
        "a noisy line ends the run as a fault"
    );
}

#[test]
fn the_joystick_buttons_arm_land_and_cut() {
    let manual = SupervisorSettings {
        auto_arm: false,
        ..settings()
    };
    // Without the arm button a still rig stays disarmed; with it, it arms.
    let mut s = Supervisor::new(manual);
    let mut t = 0.0;
    for _ in 0..500 {
        s.step(&still(t, -0.5));
        t += DT;
    }
    assert_eq!(s.state(), SupervisorState::Disarmed);
    let mut i = still(t, -0.5);
    i.buttons = heli_hal::buttons::ARM;
    let d = s.step(&i);
    assert_eq!(d.transition.map(|tr| tr.to), Some(SupervisorState::Armed));

    // Land: an operator's decision, not a fault.
    let (mut s, t) = flying();
    let mut i = still(t + DT, 0.0);
    i.buttons = heli_hal::buttons::LAND;
    let tr = s.step(&i).transition.expect("lands");
    assert_eq!(
        (tr.to, tr.trigger),
        (SupervisorState::Landing, Trigger::LandButton)
    );
    assert!(!Trigger::LandButton.is_fault());

    // Cut wins over land, from flying, at once.
    let (mut s, t) = flying();
    let mut i = still(t + DT, 0.0);
    i.buttons = heli_hal::buttons::LAND | heli_hal::buttons::CUT;
    let d = s.step(&i);
    let tr = d.transition.expect("cuts");
    assert_eq!(
        (tr.to, tr.trigger),
        (SupervisorState::Fault, Trigger::CutButton)
    );
    assert_eq!(d.drive, Drive::Idle);
}

#[test]
fn a_rig_error_before_arming_is_waited_out_then_cuts() {
    let manual = SupervisorSettings {
        auto_arm: false,
        ..settings()
    };
    let mut s = Supervisor::new(manual);
    let mut t = 0.0;
    for _ in 0..100 {
        s.step(&still(t, -0.5));
        t += DT;
    }
    // The link goes for 1.5 s (the backend reconnects): disarmed throughout, no fault.
    for _ in 0..1500 {
        let mut i = still(t, -0.5);
        i.hal_error = Some(ErrorKind::LinkLost);
        let d = s.step(&i);
        assert_eq!((d.state, d.drive), (SupervisorState::Disarmed, Drive::Idle));
        t += DT;
    }
    // Back, and still: the arm button arms once the still window has passed again.
    let mut i = still(t, -0.5);
    i.buttons = heli_hal::buttons::ARM;
    assert_eq!(
        s.step(&i).state,
        SupervisorState::Disarmed,
        "not still long enough yet"
    );
    for _ in 0..200 {
        t += DT;
        let mut i = still(t, -0.5);
        i.buttons = heli_hal::buttons::ARM;
        s.step(&i);
    }
    assert!(
        matches!(s.state(), SupervisorState::Armed | SupervisorState::Flying),
        "{:?}",
        s.state()
    );

    // Gone for longer than rig_wait_s (2 s): cut, a fault.
    let mut s = Supervisor::new(manual);
    let mut t = 0.0;
    let mut cut_at = None;
    for _ in 0..3000 {
        let mut i = still(t, -0.5);
        i.hal_error = Some(ErrorKind::LinkLost);
        if let Some(tr) = s.step(&i).transition {
            assert_eq!(
                (tr.to, tr.trigger),
                (SupervisorState::Fault, Trigger::LinkLost)
            );
            cut_at = Some(t);
            break;
        }
        t += DT;
    }
    let cut_at = cut_at.expect("cut");
    assert!((cut_at - 2.0).abs() < 0.01, "{cut_at}");

    // In flight nothing is waited out: the first lost read cuts.
    let (mut s, t) = flying();
    let mut i = still(t + DT, 0.0);
    i.hal_error = Some(ErrorKind::LinkLost);
    assert_eq!(s.step(&i).state, SupervisorState::Fault);
}

#[test]
fn the_log_channels_name_the_supervisors_states() {
    use heli_engine::supervisor::SupervisorState as S;
    for s in [S::Disarmed, S::Armed, S::Flying, S::Landing, S::Fault] {
        assert_eq!(heli_telemetry::channels::state_name(s.code()), s.name());
    }
    assert_eq!(heli_telemetry::channels::state_name(200), "unknown");
}
