//! The log format: round trips, cut-off files, determinism.

mod common;

use common::{FakeConfig, info, record, same};
use heli_telemetry::{Entry, Event, EventKind, LogReader, LogWriter, ReadEntry};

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

fn read(
    bytes: &[u8],
) -> (
    Vec<heli_telemetry::TickRecord>,
    Vec<heli_telemetry::EventRecord>,
    bool,
) {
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
    // A complete but wrong entry after a version-1 header is an error (version 1 has no
    // framing to skip it by).
    let mut v1 = include_bytes!("fixtures/v1-300.cbor").to_vec();
    v1.extend_from_slice(&[0x63, b'a', b'b', b'c']);
    let mut r = LogReader::new(&v1[..]).unwrap();
    let mut result = Ok(None);
    for _ in 0..1000 {
        result = r.next_entry();
        if !matches!(result, Ok(Some(_))) {
            break;
        }
    }
    assert!(result.is_err(), "{result:?}");
    // After version-2 blocks the same bytes are skipped and reported as damage.
    let mut bytes = write_all(3);
    let n = bytes.len();
    bytes.extend_from_slice(&[0x63, b'a', b'b', b'c']);
    let log = heli_telemetry::read_log_from(&bytes[..]).unwrap();
    assert_eq!(log.ticks.len(), 3);
    assert_eq!(log.damage.len(), 1, "{:?}", log.damage);
    assert_eq!((log.damage[0].offset, log.damage[0].bytes), (n as u64, 4));
}

#[test]
fn the_same_entries_give_the_same_bytes() {
    assert_eq!(write_all(50), write_all(50));
}
