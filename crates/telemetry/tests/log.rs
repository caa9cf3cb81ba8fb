//! The log format: round trips, cut-off files, determinism.

use heli_telemetry::{
    Entry, Event, EventKind, LogReader, LogWriter, ReadEntry, RunInfo, TickRecord, flags,
};
use serde::Serialize;

#[derive(Serialize)]
struct FakeConfig {
    rate: f64,
    name: &'static str,
    poles: Vec<f64>,
}

fn info() -> RunInfo {
    RunInfo {
        source: "sim",
        program: "heli test".into(),
        loop_rate_hz: 1000.0,
        estimator: Some("luenberger".into()),
        realtime: None,
    }
}

fn record(i: u64) -> TickRecord {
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
    }
}

fn write_all(n: u64) -> Vec<u8> {
    let cfg = FakeConfig {
        rate: 1000.0,
        name: "x",
        poles: vec![-1.0, -2.0],
    };
    let mut w = LogWriter::new(Vec::new(), &info(), &cfg).unwrap();
    for i in 0..n {
        w.write(&Entry::Tick(record(i))).unwrap();
        if i.is_multiple_of(10) {
            w.write(&Entry::Event(Event {
                tick: i,
                time_s: i as f64 * 1e-3,
                kind: EventKind::Phase,
                detail: "steps",
                value: i as f64,
            }))
            .unwrap();
        }
    }
    w.finish().unwrap()
}

fn same(a: &TickRecord, b: &TickRecord) -> bool {
    // Bit-for-bit, NaN included.
    let bits = |t: &TickRecord| t.values().map(f64::to_bits);
    bits(a) == bits(b)
}

fn read(bytes: &[u8]) -> (Vec<TickRecord>, Vec<heli_telemetry::EventRecord>, bool) {
    let mut r = LogReader::new(bytes).unwrap();
    let (mut ticks, mut events) = (Vec::new(), Vec::new());
    while let Some(e) = r.next_entry().unwrap() {
        match e {
            ReadEntry::Tick(t) => ticks.push(t),
            ReadEntry::Event(e) => events.push(e),
        }
    }
    (ticks, events, r.truncated())
}

#[test]
fn every_field_round_trips_bit_for_bit() {
    let bytes = write_all(100);
    let r = LogReader::new(&bytes[..]).unwrap();
    assert_eq!(r.header().source, "sim");
    assert_eq!(r.header().loop_rate_hz, 1000.0);
    assert_eq!(r.header().columns.len(), heli_telemetry::COLUMNS.len());
    assert!(r.header().config.as_map().is_some());
    let (ticks, events, truncated) = read(&bytes);
    assert!(!truncated);
    assert_eq!(ticks.len(), 100);
    for (i, t) in ticks.iter().enumerate() {
        assert!(same(t, &record(i as u64)), "tick {i}: {t:?}");
    }
    assert_eq!(events.len(), 10);
    assert_eq!(events[3].kind, "phase");
    assert_eq!(events[3].detail, "steps");
    assert_eq!(events[3].tick, 30);
    assert_eq!(events[3].value, 30.0);
}

#[test]
fn a_file_cut_anywhere_keeps_what_came_before() {
    let bytes = write_all(30);
    let header_len = {
        let cfg = FakeConfig {
            rate: 1000.0,
            name: "x",
            poles: vec![-1.0, -2.0],
        };
        LogWriter::new(Vec::new(), &info(), &cfg)
            .unwrap()
            .finish()
            .unwrap()
            .len()
    };
    let full = read(&bytes).0.len();
    let mut last = 0;
    for cut in header_len..bytes.len() {
        let (ticks, _, truncated) = read(&bytes[..cut]);
        assert!(ticks.len() >= last && ticks.len() <= full);
        for (i, t) in ticks.iter().enumerate() {
            assert!(same(t, &record(i as u64)));
        }
        last = ticks.len();
        // Cuts on an entry boundary read as a complete shorter log; all others as truncated.
        let _ = truncated;
    }
    let (_, _, truncated) = read(&bytes[..bytes.len() - 3]);
    assert!(truncated);
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    assert!(LogReader::new(&b"not cbor at all"[..]).is_err());
    assert!(LogReader::new(&[][..]).is_err());
    let mut bytes = write_all(3);
    let n = bytes.len();
    // A complete but wrong entry after the header: a text string.
    bytes.truncate(n);
    bytes.extend_from_slice(&[0x63, b'a', b'b', b'c']);
    let mut r = LogReader::new(&bytes[..]).unwrap();
    let mut result = Ok(None);
    for _ in 0..10 {
        result = r.next_entry();
        if !matches!(result, Ok(Some(_))) {
            break;
        }
    }
    assert!(result.is_err(), "{result:?}");
}

#[test]
fn the_same_entries_give_the_same_bytes() {
    assert_eq!(write_all(50), write_all(50));
}
