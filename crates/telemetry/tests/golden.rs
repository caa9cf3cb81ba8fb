//! The bytes of a version-3 log do not change: fixed entries (the fixtures' 300 ticks and
//! events, then records full of awkward floats and integers at their edges, flushes between)
//! are written and compared byte for byte with `fixtures/v3-golden.cbor`, written by the
//! writer at commit 506ada2 (before the encoder was rewritten for speed). Then the log is read
//! back and every field is compared bit for bit.
//!
//! `HELI_WRITE_GOLDEN=1 cargo test -p heli-telemetry --test golden` writes the fixture anew:
//! only for a deliberate change of the format (and a new version).

mod common;

use common::{V1_FIXTURE_TICKS, config, info, record, same, v1_fixture_events};
use heli_telemetry::{
    Entry, Event, EventKind, LogWriter, MAX_PAYLOAD, TickInputs, TickRecord, read_log_from,
};

/// A fixed xorshift, so the entries are the same on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// Floats that take every path of the shortest-width choice: the special values, the edges
/// of the half's and the single's normal and subnormal ranges, NaNs with payloads, and bit
/// patterns with random exponents and random runs of trailing zero mantissa bits (uniform
/// random bits are almost never a single or a half).
fn awkward_floats() -> Vec<f64> {
    let mut v = vec![
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.1,
        -1.5,
        65504.0,
        65505.0,
        65520.0,
        -65504.0,
        f64::from(f32::MAX),
        f64::from(f32::MIN),
        f64::MAX,
        f64::MIN,
        f64::MIN_POSITIVE,
        f64::EPSILON,
        5e-324,
        -5e-324,
        f64::from_bits(0x000f_ffff_ffff_ffff),
        f64::from_bits(0x0000_0000_2000_0000),
        6.103_515_625e-5,         // 2^-14
        6.097_555_160_522_461e-5, // the largest subnormal half
        5.960_464_477_539_063e-8, // 2^-24
        2.980_232_238_769_531_5e-8,
        8.940_696_716_308_594e-8,
        f64::from(f32::MIN_POSITIVE),
        f64::from(f32::from_bits(1)),
        f64::from(f32::from_bits(0x007f_ffff)),
        f64::from(-f32::from_bits(3)),
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        -f64::NAN,
        f64::from_bits(0x7ff8_0000_0000_0001),
        f64::from_bits(0x7ff0_0000_0000_0001),
        f64::from_bits(0x7ff4_0000_0000_0000),
        f64::from_bits(0x7ffc_0000_0000_0000),
        f64::from_bits(0x7ff8_0400_0000_0000),
        f64::from_bits(0x7ff8_0200_0000_0000),
        f64::from_bits(0x7ff8_0000_2000_0000),
        f64::from_bits(0xfff8_0000_1000_0000),
        f64::from_bits(0x7fff_ffff_e000_0000),
        f64::from_bits(0x7ff7_ffff_e000_0000),
        f64::from(1.0f32 + f32::EPSILON),
        1.000_976_562_5,
        1.000_488_281_25,
        2048.0,
        2049.0,
        4097.0,
        16_777_216.0,
        16_777_217.0,
        1e300,
        -1e-300,
    ];
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    for _ in 0..4000 {
        let r = rng.next();
        let sign = r & (1 << 63);
        // Exponents around every edge that matters, and anywhere.
        let exp = match r % 8 {
            0 => 1023 - 14 + (r >> 8) % 30,  // the half's normal range
            1 => 1023 - 25 + (r >> 8) % 12,  // the half's subnormals
            2 => 1023 - 150 + (r >> 8) % 26, // the single's subnormals
            3 => 1023 + 120 + (r >> 8) % 16, // the single's overflow
            4 => [0, 0x7ff][((r >> 8) & 1) as usize],
            _ => (r >> 8) % 0x800,
        };
        // A random mantissa with 0..=52 trailing zero bits.
        let zeros = rng.next() % 53;
        let man = (rng.next() & ((1 << 52) - 1)) >> zeros << zeros;
        v.push(f64::from_bits(sign | exp << 52 | man));
    }
    v
}

/// Records whose float fields walk `floats` and whose integer fields sit at their edges.
fn awkward_records(first_tick: u64, floats: &[f64]) -> Vec<TickRecord> {
    let u32s = [
        0,
        1,
        23,
        24,
        255,
        256,
        65_535,
        65_536,
        u32::MAX - 1,
        u32::MAX,
    ];
    let i32s = [
        0,
        1,
        -1,
        23,
        -24,
        24,
        -25,
        255,
        -256,
        -257,
        65_536,
        -65_537,
        i32::MAX,
        i32::MIN,
    ];
    let ticks = [
        u64::MAX,
        u64::from(u32::MAX) + 1,
        u64::from(u32::MAX),
        65_536,
    ];
    let mut records = Vec::new();
    for (k, f) in floats.chunks(42).enumerate() {
        let f = |i: usize| f[i % f.len()];
        let u = |i: usize| u32s[(k + i) % u32s.len()];
        let n = |i: usize| i32s[(k + i) % i32s.len()];
        records.push(TickRecord {
            tick: if k < ticks.len() {
                ticks[k]
            } else {
                first_tick + k as u64
            },
            time_s: f(0),
            counts: [n(0), n(1), n(2)],
            measured: [f(1), f(2), f(3)],
            estimate: [f(4), f(5), f(6), f(7), f(8), f(9)],
            truth: [f(10), f(11), f(12), f(13), f(14), f(15)],
            reference: [f(16), f(17), f(18), f(19)],
            integrators: [f(20), f(21)],
            v_s: f(22),
            v_d: f(23),
            v_f: f(24),
            v_b: f(25),
            flags: u(3),
            state: u(4) as u8,
            timing_ns: [u(5), u(6), u(7), u(8), u(9)],
            inputs: TickInputs {
                periods: u(10),
                overrun_streak: u(11),
                stop_requests: u(12),
                flags: u(13),
                joystick_xy: [f(26), f(27)],
                joystick_buttons: u(14),
                joystick_silence_s: f(28),
                board_elapsed_us: u(15),
                // The IMU's are singles: narrowed (NaN payloads and all).
                imu_accel_m_per_s2: [f(29) as f32, f(30) as f32, f(31) as f32],
                imu_gyro_rad_per_s: [f(32) as f32, f(33) as f32, f(34) as f32],
                read_error: u(16) as u8,
                write_error: u(17) as u8,
                link_error_rate: f(35),
            },
        });
    }
    // And the default record (NaN truth, a NaN reference), and one with every flag.
    records.push(TickRecord::default());
    records.push(TickRecord {
        flags: u32::MAX,
        state: u8::MAX,
        ..record(1)
    });
    records
}

/// Every entry of the golden log, and after which entries the writer is flushed.
fn entries() -> (Vec<Entry>, Vec<usize>) {
    let mut v = Vec::new();
    for i in 0..V1_FIXTURE_TICKS {
        v.push(Entry::Tick(record(i)));
        v.extend(v1_fixture_events(i).into_iter().map(Entry::Event));
    }
    let floats = awkward_floats();
    for (k, t) in awkward_records(V1_FIXTURE_TICKS, &floats)
        .into_iter()
        .enumerate()
    {
        v.push(Entry::Tick(t));
        if k % 17 == 0 {
            v.push(Entry::Event(Event {
                tick: t.tick,
                time_s: floats[k],
                kind: EventKind::Fault,
                detail: "pitch encoder frozen, 3 ticks",
                value: floats[k + 1],
            }));
        }
    }
    let flushes = vec![5, 64, 65, 200, 401, v.len() - 3];
    (v, flushes)
}

fn write(entries: &[Entry], flushes: &[usize]) -> Vec<u8> {
    let mut w = LogWriter::new(Vec::new(), &info(), &config()).unwrap();
    for (i, e) in entries.iter().enumerate() {
        w.write(e).unwrap();
        if flushes.contains(&i) {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap()
}

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/v3-golden.cbor");

#[test]
fn the_writer_writes_the_golden_bytes() {
    let (entries, flushes) = entries();
    let bytes = write(&entries, &flushes);
    if std::env::var_os("HELI_WRITE_GOLDEN").is_some() {
        std::fs::write(GOLDEN, &bytes).unwrap();
    }
    let golden = std::fs::read(GOLDEN).unwrap();
    assert_eq!(bytes.len(), golden.len(), "the lengths differ");
    if let Some(at) = bytes.iter().zip(&golden).position(|(a, b)| a != b) {
        panic!(
            "byte {at} differs: {:02x?} written, {:02x?} golden",
            &bytes[at..(at + 16).min(bytes.len())],
            &golden[at..(at + 16).min(golden.len())]
        );
    }
}

#[test]
fn the_golden_log_reads_back_bit_for_bit() {
    let (entries, _) = entries();
    let log = read_log_from(&std::fs::read(GOLDEN).unwrap()[..]).unwrap();
    assert!(!log.truncated && log.damage.is_empty());
    let ticks: Vec<&TickRecord> = entries
        .iter()
        .filter_map(|e| match e {
            Entry::Tick(t) => Some(t),
            Entry::Event(_) => None,
        })
        .collect();
    assert_eq!(log.ticks.len(), ticks.len());
    for (i, (a, b)) in log.ticks.iter().zip(ticks).enumerate() {
        assert!(same(a, b), "tick {i}: {a:?} != {b:?}");
        assert_eq!(
            a.inputs.imu_accel_m_per_s2.map(f32::to_bits),
            b.inputs.imu_accel_m_per_s2.map(f32::to_bits)
        );
        assert_eq!(
            a.inputs.imu_gyro_rad_per_s.map(f32::to_bits),
            b.inputs.imu_gyro_rad_per_s.map(f32::to_bits)
        );
    }
    let events = entries
        .iter()
        .filter(|e| matches!(e, Entry::Event(_)))
        .count();
    assert_eq!(log.events.len(), events);
}

/// Length and CRC-32 of the log of [`big_entries`] as the writer at commit 506ada2 wrote it
/// (a megabyte: kept as its checksum, not as a file).
const BIG_LOG: (usize, u32) = (2_991_091, 0xbc5c_c103);

/// Events so large that a block closes before one rather than grow past [`MAX_PAYLOAD`],
/// between ticks.
fn big_entries() -> Vec<Entry> {
    let detail: &'static str = "x".repeat(MAX_PAYLOAD * 2 / 5).leak();
    let big = |i: u64| {
        Entry::Event(Event {
            tick: i,
            time_s: i as f64 * 1e-3,
            kind: EventKind::Phase,
            detail,
            value: -0.0,
        })
    };
    let mut v = Vec::new();
    for i in 0..200 {
        v.push(Entry::Tick(record(i)));
        if [3, 10, 11, 12, 70, 71, 199].contains(&i) {
            v.push(big(i));
        }
    }
    v
}

#[test]
fn blocks_close_before_an_entry_that_would_overflow_them_as_before() {
    let bytes = write(&big_entries(), &[]);
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes);
    assert_eq!((bytes.len(), crc), BIG_LOG, "{:#010x}", crc);
    let log = read_log_from(&bytes[..]).unwrap();
    assert!(!log.truncated && log.damage.is_empty());
    assert_eq!((log.ticks.len(), log.events.len()), (200, 7));
}

/// Length and CRC-32 of the log of [`edge_log`] as the writer at commit 506ada2 wrote it.
const EDGE_LOG: (usize, u32) = (3_147_550, 0x6c08_9607);

/// Events sized so that the block's payload is a tick short of [`MAX_PAYLOAD`]: a tick that
/// fits exactly stays in the block, one byte more closes it first.
fn edge_log() -> Vec<u8> {
    // The bytes of an entry: what a block of it alone adds to a log.
    let size = |e: &Entry| {
        let log = |entries: &[Entry]| write(entries, &[]).len();
        log(std::slice::from_ref(e)) - log(&[]) - heli_telemetry::FRAME_LEN
    };
    let event = |len: usize| {
        Entry::Event(Event {
            tick: 1,
            time_s: 1e-3,
            kind: EventKind::Fault,
            detail: "y".repeat(len).leak(),
            value: 0.5,
        })
    };
    // Past 65535 bytes of text an event grows by one byte per byte of detail.
    let fixed = size(&event(100_000)) - 100_000;
    let tick = Entry::Tick(record(9));
    let tick_len = size(&tick);
    let mut w = LogWriter::new(Vec::new(), &info(), &config()).unwrap();
    for slack in [1, 2, 3] {
        // This event and the tick: MAX_PAYLOAD + slack - 1 bytes (the first time, exactly a block).
        w.write(&event(MAX_PAYLOAD - tick_len - fixed + slack - 1))
            .unwrap();
        w.write(&tick).unwrap();
        w.write(&tick).unwrap();
        w.flush().unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn a_tick_closes_a_block_it_would_overflow_as_before() {
    let bytes = edge_log();
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes);
    assert_eq!((bytes.len(), crc), EDGE_LOG, "{:#010x}", crc);
    let log = read_log_from(&bytes[..]).unwrap();
    assert!(!log.truncated && log.damage.is_empty());
    assert_eq!((log.ticks.len(), log.events.len()), (6, 3));
    // The payloads: the first block full to the byte, then event and tick apart.
    let mut payloads = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let len = u32::from_le_bytes(bytes[at + 12..at + 16].try_into().unwrap()) as usize;
        payloads.push(len);
        at += heli_telemetry::FRAME_LEN + len;
    }
    assert_eq!(payloads[1], MAX_PAYLOAD, "{payloads:?}");
    assert_eq!(payloads.len(), 1 + 2 * 3, "{payloads:?}");
}
