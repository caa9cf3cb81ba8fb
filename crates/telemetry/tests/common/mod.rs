//! What the log tests write: a run info, a small config, and records whose every field is
//! known from the tick number (awkward values included: NaN, extremes, subnormals).

#![allow(dead_code)]

use heli_telemetry::{Event, EventKind, RunInfo, TickInputs, TickRecord, flags};
use serde::Serialize;

#[derive(Serialize)]
pub struct FakeConfig {
    pub rate: f64,
    pub name: &'static str,
    pub poles: Vec<f64>,
}

pub fn config() -> FakeConfig {
    FakeConfig {
        rate: 1000.0,
        name: "x",
        poles: vec![-1.0, -2.0],
    }
}

pub fn info() -> RunInfo {
    RunInfo {
        source: "sim",
        program: "heli test".into(),
        loop_rate_hz: 1000.0,
        estimator: Some("luenberger".into()),
        realtime: None,
        flight: None,
    }
}

/// Tick `i`'s record: every field a function of `i`.
pub fn record(i: u64) -> TickRecord {
    let x = i as f64;
    TickRecord {
        tick: i,
        time_s: x * 1e-3,
        counts: [i as i32 * 3, -(i as i32), i32::MIN + i as i32],
        measured: [0.1 * x, -0.5 + 1e-3 * x, 1.0 / (x + 1.0)],
        estimate: [x.sin(), x.cos(), 1e-300, -1e300, f64::MIN_POSITIVE, 0.1],
        truth: if i.is_multiple_of(2) {
            [f64::NAN; 6]
        } else {
            [1.5; 6]
        },
        reference: [0.3, -0.1, f64::NAN, 0.0],
        integrators: [1e-7 * x, -2.0],
        v_s: 7.3,
        v_d: -0.25,
        v_f: 3.525,
        v_b: 3.775,
        flags: flags::SATURATED | flags::ELEVATION_HOLD,
        state: 3,
        timing_ns: [1, 2, 3, 4, u32::MAX],
        inputs: TickInputs {
            periods: 1 + (i % 3) as u32,
            overrun_streak: (i % 5) as u32,
            stop_requests: (i / 100) as u32,
            flags: (i % 64) as u32,
            joystick_xy: [0.1 * x.sin(), -1.0],
            joystick_buttons: (i % 8) as u32,
            joystick_silence_s: 1e-3 * x,
            board_elapsed_us: 1000 + (i % 7) as u32,
            imu_accel_m_per_s2: [0.1 * x as f32, -9.81, f32::MIN_POSITIVE],
            imu_gyro_rad_per_s: [(x as f32).sin(), 1e-7, -3.5],
            read_error: (i % 11) as u8,
            write_error: (i % 3) as u8,
            link_error_rate: 1.0 / (x + 3.0),
        },
    }
}

/// The event written after tick `i`, if any: a phase every 10 ticks.
pub fn phase_event(i: u64) -> Option<Event> {
    i.is_multiple_of(10).then_some(Event {
        tick: i,
        time_s: i as f64 * 1e-3,
        kind: EventKind::Phase,
        detail: "steps",
        value: i as f64,
    })
}

/// Bit for bit, NaN included.
pub fn same(a: &TickRecord, b: &TickRecord) -> bool {
    let bits = |t: &TickRecord| t.values().map(f64::to_bits);
    bits(a) == bits(b)
}

/// The version-1 fixture (`fixtures/v1-300.cbor`): 300 ticks of [`record`], after each tick
/// `i` the events of [`v1_fixture_events`]`(i)`, written by the version-1 writer.
pub const V1_FIXTURE_TICKS: u64 = 300;

/// The fixture's events after tick `i`: a transition to flying at 0, a phase every 100 ticks,
/// a fault at 250, the end at 299.
pub fn v1_fixture_events(i: u64) -> Vec<Event> {
    let ev = |kind, detail, value| Event {
        tick: i,
        time_s: i as f64 * 1e-3,
        kind,
        detail,
        value,
    };
    let mut v = Vec::new();
    if i == 0 {
        v.push(ev(EventKind::Transition, "flying", 2.0));
    }
    if i.is_multiple_of(100) {
        v.push(ev(EventKind::Phase, "pitch step", i as f64));
    }
    if i == 250 {
        v.push(ev(EventKind::Fault, "pitch encoder frozen, 3 ticks", 0.0));
    }
    if i == V1_FIXTURE_TICKS - 1 {
        v.push(ev(EventKind::End, "duration reached", 0.0));
    }
    v
}
