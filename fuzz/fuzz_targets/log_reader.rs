//! Any bytes as a flight log: the reader never panics, reads the same whatever the input's
//! buffering, and every damaged region it reports lies inside the input, in order.
#![no_main]

use std::fmt::Debug;
use std::io::BufReader;

use heli_telemetry::{Log, LogError, LogReader, read_log_from};
use libfuzzer_sys::fuzz_target;

/// Equal, or (NaN fields) equal in their Debug text.
fn same<T: PartialEq + Debug>(a: &T, b: &T) -> bool {
    a == b || format!("{a:?}") == format!("{b:?}")
}

fn same_read(a: &Result<Log, LogError>, b: &Result<Log, LogError>) -> bool {
    match (a, b) {
        (Ok(a), Ok(b)) => {
            let bits = |l: &Log| -> Vec<u64> {
                l.ticks.iter().flat_map(|t| t.values().map(f64::to_bits)).collect()
            };
            a.truncated == b.truncated
                && bits(a) == bits(b)
                && same(&a.header, &b.header)
                && same(&a.events, &b.events)
                && same(&a.damage, &b.damage)
        }
        (Err(a), Err(b)) => a.to_string() == b.to_string(),
        _ => false,
    }
}

fuzz_target!(|data: &[u8]| {
    let whole = read_log_from(data);
    if let Ok(log) = &whole {
        let mut end = 0;
        for d in &log.damage {
            assert!(d.offset >= end, "regions in order: {:?}", log.damage);
            end = d.offset + d.bytes;
            assert!(end <= data.len() as u64, "a region past the end: {d:?}");
        }
    }
    // The same bytes through a 7-byte buffer: every read-ahead and scan crosses refills.
    let small = read_log_from(BufReader::with_capacity(7, data));
    assert!(same_read(&whole, &small), "{whole:?}\n!=\n{small:?}");
    // Entry by entry, looking at the damage as it goes.
    if let Ok(mut r) = LogReader::new(data) {
        let mut n = 0usize;
        while let Ok(Some(_)) = r.next_entry() {
            n += 1;
            let _ = r.damage().len();
        }
        if let Ok(log) = &whole {
            assert_eq!(n, log.ticks.len() + log.events.len());
            assert!(same(&r.damage(), &&log.damage[..]));
        }
    }
});
