//! Format version 2: one damaged byte costs at most the block it is in, and is reported; a
//! damaged header is an error that says so; cut-off files, adjacent damage, blocks the writer
//! could not write; the version-1 fixture; the header flushed at creation; determinism.

mod common;

use std::cell::RefCell;
use std::io::{self, Write};
use std::rc::Rc;

use common::{V1_FIXTURE_TICKS, config, info, phase_event, record, same, v1_fixture_events};
use heli_telemetry::{
    BLOCK_ENTRIES, Entry, Event, EventKind, FRAME_LEN, Log, LogReader, LogWriter, ReadEntry, SYNC,
    read_log_from,
};

const TICKS: u64 = 5000;

/// The entries of the 5000-tick log, in order: a transition first, a phase event after
/// every 10th tick, the end after the last.
fn entries() -> Vec<Entry> {
    let mut v = vec![Entry::Event(Event {
        tick: 0,
        time_s: 0.0,
        kind: EventKind::Transition,
        detail: "flying",
        value: 2.0,
    })];
    for i in 0..TICKS {
        v.push(Entry::Tick(record(i)));
        if let Some(e) = phase_event(i) {
            v.push(Entry::Event(e));
        }
    }
    v.push(Entry::Event(Event {
        tick: TICKS - 1,
        time_s: (TICKS - 1) as f64 * 1e-3,
        kind: EventKind::End,
        detail: "duration reached",
        value: 0.0,
    }));
    v
}

fn write(entries: &[Entry]) -> Vec<u8> {
    let mut w = LogWriter::new(Vec::new(), &info(), &config()).unwrap();
    for e in entries {
        w.write(e).unwrap();
    }
    w.finish().unwrap()
}

/// A frame as the test finds it by walking the file: offset, whole length (frame header and
/// payload), and the entries it holds (indexes into `entries()`).
#[derive(Debug, Clone)]
struct FrameAt {
    offset: usize,
    len: usize,
    entries: std::ops::Range<usize>,
}

/// Walks the frames of an undamaged file; the first is the header.
fn walk_frames(bytes: &[u8]) -> Vec<FrameAt> {
    let mut v = Vec::new();
    let mut at = 0;
    let mut entry = 0;
    while at < bytes.len() {
        assert_eq!(bytes[at..at + 8], SYNC, "a frame at {at}");
        let len = u32::from_le_bytes(bytes[at + 12..at + 16].try_into().unwrap()) as usize;
        let n = usize::from(bytes[at + 9]) + usize::from(bytes[at + 10]);
        v.push(FrameAt {
            offset: at,
            len: FRAME_LEN + len,
            entries: entry..entry + n,
        });
        entry += n;
        at += FRAME_LEN + len;
    }
    assert_eq!(at, bytes.len());
    v
}

/// SplitMix64: a seeded, dependency-free generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The ticks and events of `entries` as the reader returns them.
fn split(entries: &[Entry]) -> (Vec<heli_telemetry::TickRecord>, Vec<Event>) {
    let mut ticks = Vec::new();
    let mut events = Vec::new();
    for e in entries {
        match e {
            Entry::Tick(t) => ticks.push(*t),
            Entry::Event(ev) => events.push(*ev),
        }
    }
    (ticks, events)
}

fn same_event(a: &heli_telemetry::EventRecord, b: &Event) -> bool {
    a.tick == b.tick
        && a.time_s.to_bits() == b.time_s.to_bits()
        && a.kind == b.kind.name()
        && a.detail == b.detail
        && a.value.to_bits() == b.value.to_bits()
}

/// Checks a damaged copy's log against the original entries: every record read is the
/// original's bit for bit and in order, and those missing are exactly the entries `lost`
/// (a range of entry indexes); returns the missing ticks' numbers.
fn check_against(log: &Log, all: &[Entry], lost: std::ops::Range<usize>) -> Vec<u64> {
    let kept: Vec<Entry> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| !lost.contains(i))
        .map(|(_, e)| *e)
        .collect();
    let (ticks, events) = split(&kept);
    assert_eq!(log.ticks.len(), ticks.len(), "ticks read");
    for (a, b) in log.ticks.iter().zip(&ticks) {
        assert!(same(a, b), "tick {} differs", b.tick);
    }
    assert_eq!(log.events.len(), events.len(), "events read");
    for (a, b) in log.events.iter().zip(&events) {
        assert!(same_event(a, b), "{a:?} != {b:?}");
    }
    let (lost_ticks, _) = split(&all[lost]);
    lost_ticks.iter().map(|t| t.tick).collect()
}

/// The tick before and after the entries `lost`, by tick number.
fn ticks_around(all: &[Entry], lost: &std::ops::Range<usize>) -> (Option<u64>, Option<u64>) {
    let tick = |e: &Entry| match e {
        Entry::Tick(t) => Some(t.tick),
        Entry::Event(_) => None,
    };
    let before = all[..lost.start].iter().rev().find_map(tick);
    let after = all[lost.end..].iter().find_map(tick);
    (before, after)
}

#[test]
fn the_log_is_in_blocks_of_at_most_64_entries_and_reads_back_bit_for_bit() {
    let all = entries();
    let bytes = write(&all);
    let frames = walk_frames(&bytes);
    assert_eq!(bytes[8], b'H', "the header frame comes first");
    let blocks = &frames[1..];
    assert!(blocks.iter().all(|b| b.entries.len() <= BLOCK_ENTRIES));
    assert_eq!(blocks.len(), all.len().div_ceil(BLOCK_ENTRIES));
    let log = read_log_from(&bytes[..]).unwrap();
    assert_eq!(log.header.version, heli_telemetry::VERSION);
    assert_eq!(log.header.source, "sim");
    assert!(!log.truncated);
    assert!(log.damage.is_empty());
    assert!(check_against(&log, &all, 0..0).is_empty());
}

/// Ten copies, one byte flipped in each: two in the header (its frame and its map), three
/// in a block's framing (the sync marker, the length, the frame CRC), one in the last
/// block's payload, four in payloads spread over the file. Positions and values seeded.
#[test]
fn one_flipped_byte_costs_at_most_its_block_and_is_reported() {
    let all = entries();
    let bytes = write(&all);
    let frames = walk_frames(&bytes);
    let header = frames[0].clone();
    let blocks = &frames[1..];
    let mut rng = Rng(0x5eed_f1e5_5eed);
    let payload_of =
        |rng: &mut Rng, b: &FrameAt| b.offset + FRAME_LEN + rng.below(b.len - FRAME_LEN);
    let mut positions = vec![
        header.offset + rng.below(FRAME_LEN),
        header.offset + FRAME_LEN + rng.below(header.len - FRAME_LEN),
    ];
    let b = &blocks[rng.below(blocks.len())];
    positions.push(b.offset + rng.below(8));
    let b = &blocks[rng.below(blocks.len())];
    positions.push(b.offset + 12 + rng.below(4));
    let b = &blocks[rng.below(blocks.len())];
    positions.push(b.offset + 36 + rng.below(4));
    positions.push(payload_of(&mut rng, blocks.last().unwrap()));
    for quarter in 0..4 {
        let span = blocks.len() / 4;
        let b = &blocks[quarter * span + rng.below(span)];
        positions.push(payload_of(&mut rng, b));
    }
    assert_eq!(positions.len(), 10);

    for &pos in &positions {
        let mut copy = bytes.clone();
        copy[pos] ^= 1 + rng.below(255) as u8;
        let frame = frames
            .iter()
            .position(|f| (f.offset..f.offset + f.len).contains(&pos))
            .unwrap();
        let result = read_log_from(&copy[..]);
        if frame == 0 {
            let e = result
                .expect_err("a damaged header is an error")
                .to_string();
            assert!(e.contains("header is damaged"), "byte {pos}: {e}");
            continue;
        }
        let log = result.unwrap_or_else(|e| panic!("byte {pos}: {e}"));
        let hit = &frames[frame];
        assert!(!log.truncated, "byte {pos}");
        assert_eq!(log.damage.len(), 1, "byte {pos}: {:?}", log.damage);
        let d = &log.damage[0];
        // The region is the damaged block, no more.
        assert_eq!(
            (d.offset, d.bytes),
            (hit.offset as u64, hit.len as u64),
            "byte {pos}"
        );
        let missing = check_against(&log, &all, hit.entries.clone());
        assert!(hit.entries.len() <= BLOCK_ENTRIES);
        let (before, after) = ticks_around(&all, &hit.entries);
        assert_eq!(d.last_tick_before.map(|t| t.tick), before, "byte {pos}");
        assert_eq!(d.first_tick_after.map(|t| t.tick), after, "byte {pos}");
        if let (Some(b), Some(a)) = (before, after) {
            assert_eq!(missing, (b + 1..a).collect::<Vec<_>>());
        }
        let is_last = frame == frames.len() - 1;
        if is_last {
            // Nothing after it to count by.
            assert_eq!(d.ticks_missing, None);
        } else {
            assert_eq!(d.ticks_missing, Some(missing.len() as u64), "byte {pos}");
            let events = hit.entries.len() - missing.len();
            assert_eq!(d.events_missing, Some(events as u64), "byte {pos}");
        }
        for t in [d.last_tick_before, d.first_tick_after]
            .into_iter()
            .flatten()
        {
            assert_eq!(t.time_s.to_bits(), record(t.tick).time_s.to_bits());
        }
    }
}

#[test]
fn every_byte_of_the_header_is_checked() {
    // All 256 values... of every byte would be slow; every byte, one flip each.
    let bytes = write(&entries()[..10]);
    let header_len = walk_frames(&bytes)[0].len;
    for pos in 0..header_len {
        let mut copy = bytes.clone();
        copy[pos] ^= 0x10;
        let e = read_log_from(&copy[..]).expect_err("damaged").to_string();
        assert!(e.contains("header is damaged"), "byte {pos}: {e}");
    }
}

#[test]
fn two_adjacent_damaged_blocks_are_one_region_and_the_rest_reads() {
    let all = entries();
    let bytes = write(&all);
    let frames = walk_frames(&bytes);
    let (a, b) = (&frames[11], &frames[12]);
    let mut copy = bytes.clone();
    copy[a.offset + FRAME_LEN + 100] ^= 0xff;
    copy[b.offset + 3] ^= 0x01;
    let log = read_log_from(&copy[..]).unwrap();
    assert_eq!(log.damage.len(), 1, "{:?}", log.damage);
    let d = &log.damage[0];
    assert_eq!(d.offset, a.offset as u64);
    assert_eq!(d.bytes, (a.len + b.len) as u64);
    let lost = a.entries.start..b.entries.end;
    let missing = check_against(&log, &all, lost.clone());
    assert_eq!(d.ticks_missing, Some(missing.len() as u64));
    assert_eq!(d.events_missing, Some((lost.len() - missing.len()) as u64));
    let (before, after) = ticks_around(&all, &lost);
    assert_eq!(d.last_tick_before.map(|t| t.tick), before);
    assert_eq!(d.first_tick_after.map(|t| t.tick), after);

    // Two blocks apart: two regions, each with its own ticks.
    let c = &frames[40];
    let mut copy = bytes.clone();
    copy[a.offset + FRAME_LEN + 7] ^= 0x40;
    copy[c.offset + 20] ^= 0x40;
    let log = read_log_from(&copy[..]).unwrap();
    assert_eq!(log.damage.len(), 2, "{:?}", log.damage);
    assert_eq!(log.damage[0].offset, a.offset as u64);
    assert_eq!(log.damage[1].offset, c.offset as u64);
    assert_eq!(
        log.ticks.len() as u64,
        TICKS
            - log
                .damage
                .iter()
                .map(|d| d.ticks_missing.unwrap())
                .sum::<u64>()
    );
}

#[test]
fn a_file_cut_inside_its_last_block_is_truncated_with_every_complete_block_kept() {
    let all = entries();
    let bytes = write(&all);
    let frames = walk_frames(&bytes);
    let last = frames.last().unwrap();
    // Cuts in the sync marker, the frame header and the payload of the last block.
    for cut in [
        1,
        7,
        8,
        20,
        FRAME_LEN - 1,
        FRAME_LEN,
        FRAME_LEN + 1,
        last.len - 1,
    ] {
        let log = read_log_from(&bytes[..last.offset + cut]).unwrap();
        assert!(log.truncated, "cut {cut}");
        assert!(log.damage.is_empty(), "cut {cut}: {:?}", log.damage);
        check_against(&log, &all, last.entries.clone());
    }
    // A cut after a damaged block: the damage and the cut-off are both reported.
    let mut copy = bytes[..last.offset + 30].to_vec();
    let prev = &frames[frames.len() - 2];
    copy[prev.offset + FRAME_LEN + 5] ^= 0x08;
    let log = read_log_from(&copy[..]).unwrap();
    assert!(log.truncated);
    assert_eq!(log.damage.len(), 1);
    assert_eq!(log.damage[0].offset, prev.offset as u64);
    assert_eq!(log.damage[0].bytes, prev.len as u64);
    // Anywhere (every 97th byte of a shorter log, block boundaries too): the blocks before
    // the cut, and no damage.
    let short = &all[..300];
    let bytes = write(short);
    let short_frames = walk_frames(&bytes);
    let cuts = (short_frames[0].len + 1..bytes.len()).step_by(97);
    for cut in cuts.chain(short_frames[1..].iter().map(|f| f.offset)) {
        let log = read_log_from(&bytes[..cut]).unwrap();
        let inside = short_frames
            .iter()
            .find(|f| (f.offset..f.offset + f.len).contains(&cut))
            .unwrap();
        let on_boundary = inside.offset == cut;
        assert_eq!(log.truncated, !on_boundary, "cut {cut}");
        assert!(log.damage.is_empty(), "cut {cut}");
        check_against(&log, &short[..inside.entries.start], 0..0);
    }
}

#[test]
fn the_reader_reports_damage_as_it_goes() {
    let all = entries();
    let bytes = write(&all);
    let frames = walk_frames(&bytes);
    let hit = &frames[30];
    let mut copy = bytes.clone();
    copy[hit.offset + FRAME_LEN + 1] ^= 0x02;
    let mut r = LogReader::new(&copy[..]).unwrap();
    let mut ticks = 0;
    while let Some(e) = r.next_entry().unwrap() {
        if let ReadEntry::Tick(t) = e {
            ticks += 1;
            if !r.damage().is_empty() {
                // The first tick after the region is the one just returned.
                assert_eq!(r.damage()[0].first_tick_after.map(|m| m.tick), Some(t.tick));
                break;
            }
        }
    }
    assert!(ticks > 0);
    assert_eq!(r.damage().len(), 1);
    assert_eq!(r.damage()[0].offset, hit.offset as u64);
}

/// A writer that takes bytes, shared so the test can look while the log writer holds it,
/// and fails its `fail_at`-th write.
#[derive(Clone, Default)]
struct Shared {
    bytes: Rc<RefCell<Vec<u8>>>,
    writes: Rc<RefCell<usize>>,
    fail_at: Option<usize>,
    fail_flush: bool,
}

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        let n = {
            let mut w = self.writes.borrow_mut();
            *w += 1;
            *w
        };
        if Some(n) == self.fail_at {
            return Err(io::Error::new(io::ErrorKind::StorageFull, "no space left"));
        }
        self.bytes.borrow_mut().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        if self.fail_flush {
            Err(io::Error::other("flush refused"))
        } else {
            Ok(())
        }
    }
}

#[test]
fn the_header_is_written_and_flushed_at_creation() {
    // A writer that fails at its first write: the log cannot be created.
    let full = Shared {
        fail_at: Some(1),
        ..Shared::default()
    };
    assert!(LogWriter::new(full, &info(), &config()).is_err());
    let no_flush = Shared {
        fail_flush: true,
        ..Shared::default()
    };
    assert!(LogWriter::new(no_flush, &info(), &config()).is_err());
    // A full disk.
    if let Ok(dev_full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let e = LogWriter::new(dev_full, &info(), &config()).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::StorageFull, "{e}");
    }

    // Before any entry, the underlying writer holds the whole header.
    let sink = Shared::default();
    let mut w = LogWriter::new(sink.clone(), &info(), &config()).unwrap();
    let header = sink.bytes.borrow().clone();
    let r = LogReader::new(&header[..]).unwrap();
    assert_eq!(r.header().program, "heli test");
    // A block reaches the writer when it has 64 entries, or on flush.
    for i in 0..BLOCK_ENTRIES as u64 - 1 {
        w.write_tick(&record(i)).unwrap();
    }
    assert_eq!(
        sink.bytes.borrow().len(),
        header.len(),
        "the block is still open"
    );
    w.write_tick(&record(63)).unwrap();
    assert!(
        sink.bytes.borrow().len() > header.len(),
        "64 entries close it"
    );
    let after_one = sink.bytes.borrow().len();
    w.write_tick(&record(64)).unwrap();
    w.flush().unwrap();
    assert!(sink.bytes.borrow().len() > after_one, "flush closes it");
    let bytes = sink.bytes.borrow().clone();
    assert_eq!(walk_frames(&bytes).len(), 3);
    // Dropped without finish: the open block is written best-effort.
    w.write_tick(&record(65)).unwrap();
    drop(w);
    let log = read_log_from(&sink.bytes.borrow()[..]).unwrap();
    assert_eq!(log.ticks.len(), 66);
    assert!(!log.truncated && log.damage.is_empty());
}

#[test]
fn a_block_the_writer_could_not_write_is_reported_missing() {
    // Writes: 1 the header, 2 the first block, 3 the second (fails), 4 the third...
    let sink = Shared {
        fail_at: Some(3),
        ..Shared::default()
    };
    let mut w = LogWriter::new(sink.clone(), &info(), &config()).unwrap();
    let mut errors = 0;
    for i in 0..4 * BLOCK_ENTRIES as u64 {
        errors += usize::from(w.write_tick(&record(i)).is_err());
    }
    w.finish().unwrap();
    assert_eq!(errors, 1);
    let log = read_log_from(&sink.bytes.borrow()[..]).unwrap();
    assert_eq!(log.ticks.len(), 3 * BLOCK_ENTRIES);
    assert_eq!(log.damage.len(), 1, "{:?}", log.damage);
    let d = &log.damage[0];
    assert_eq!(d.bytes, 0);
    assert_eq!(d.ticks_missing, Some(BLOCK_ENTRIES as u64));
    assert_eq!(d.last_tick_before.map(|t| t.tick), Some(63));
    assert_eq!(d.first_tick_after.map(|t| t.tick), Some(128));
}

/// Tick `i`'s record as a log older than version 3 holds it: without the replay's inputs.
fn without_inputs(i: u64) -> heli_telemetry::TickRecord {
    heli_telemetry::TickRecord {
        inputs: heli_telemetry::TickInputs::default(),
        ..record(i)
    }
}

/// An old fixture's records and events, complete and as written (its ticks without inputs).
fn assert_fixture_entries(log: &Log) {
    assert!(!log.truncated);
    assert!(log.damage.is_empty());
    assert_eq!(log.ticks.len() as u64, V1_FIXTURE_TICKS);
    for (i, t) in log.ticks.iter().enumerate() {
        assert!(same(t, &without_inputs(i as u64)), "tick {i}");
    }
    let events: Vec<Event> = (0..V1_FIXTURE_TICKS).flat_map(v1_fixture_events).collect();
    assert_eq!(log.events.len(), events.len());
    for (a, b) in log.events.iter().zip(&events) {
        assert!(same_event(a, b), "{a:?} != {b:?}");
    }
}

#[test]
fn the_version_2_fixture_reads_as_before_without_inputs() {
    let bytes = include_bytes!("fixtures/v2-300.cbor");
    let log = read_log_from(&bytes[..]).unwrap();
    assert_eq!(log.header.version, 2);
    assert_eq!(log.header.columns.len(), 44);
    assert_eq!(log.header.flight, None);
    assert_eq!(log.header.program, "heli test");
    assert!(log.header.config.as_map().is_some());
    assert_fixture_entries(&log);
    // Version 3 is what is written now, with every input back bit for bit.
    let now = write(&[Entry::Tick(record(7))]);
    let read = read_log_from(&now[..]).unwrap();
    assert_eq!(read.header.version, 3);
    assert!(same(&read.ticks[0], &record(7)));
    assert_eq!(read.ticks[0].inputs, record(7).inputs);
}

#[test]
fn the_version_1_fixture_reads_as_before() {
    let bytes = include_bytes!("fixtures/v1-300.cbor");
    let log = read_log_from(&bytes[..]).unwrap();
    assert_eq!(log.header.version, 1);
    assert_eq!(log.header.program, "heli test");
    assert_eq!(log.header.source, "sim");
    assert_eq!(log.header.loop_rate_hz, 1000.0);
    assert_eq!(log.header.estimator.as_deref(), Some("luenberger"));
    assert!(log.header.config.as_map().is_some());
    assert_fixture_entries(&log);
    // Cut off mid-record, as version 1 always was: truncated, the records before kept.
    let cut = read_log_from(&bytes[..bytes.len() / 2]).unwrap();
    assert!(cut.truncated);
    assert!(cut.ticks.len() > 100);
    assert!(
        cut.ticks
            .iter()
            .enumerate()
            .all(|(i, t)| same(t, &without_inputs(i as u64)))
    );
}

#[test]
fn the_same_entries_give_byte_identical_files() {
    let all = entries();
    let write_flushing = || {
        let mut w = LogWriter::new(Vec::new(), &info(), &config()).unwrap();
        for (i, e) in all.iter().enumerate() {
            w.write(e).unwrap();
            if i % 1000 == 999 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap()
    };
    let a = write_flushing();
    assert_eq!(a, write_flushing());
    assert_eq!(write(&all), write(&all));
    assert_ne!(a, write(&all), "flushes close blocks early");
    let log = read_log_from(&a[..]).unwrap();
    assert!(check_against(&log, &all, 0..0).is_empty());
}

#[test]
fn garbage_and_hostile_lengths_are_errors_or_damage_never_panics() {
    let mut rng = Rng(7);
    let good = write(&entries()[..300]);
    for _ in 0..300 {
        let n = rng.below(2000);
        let mut junk: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
        if rng.below(2) == 0 && junk.len() >= 8 {
            junk[..8].copy_from_slice(&SYNC);
        }
        let _ = read_log_from(&junk[..]);
        // The good log with junk spliced in somewhere after its header.
        let mut spliced = good.clone();
        let at = walk_frames(&good)[0].len + rng.below(good.len() - walk_frames(&good)[0].len);
        spliced.splice(at..at, junk.iter().copied());
        let log = read_log_from(&spliced[..]).expect("the header is intact");
        assert!(log.ticks.len() <= 300);
        assert!(log.ticks.iter().all(|t| same(t, &record(t.tick))));
    }
    // A frame header that checks out (its CRC recomputed) but claims a 4 GiB payload: not
    // believed, nothing that size allocated.
    let header_len = walk_frames(&good)[0].len;
    let mut hostile = good.clone();
    let b = header_len;
    hostile[b + 12..b + 16].copy_from_slice(&u32::MAX.to_le_bytes());
    let crc = crc32(&hostile[b..b + 36]);
    hostile[b + 36..b + 40].copy_from_slice(&crc.to_le_bytes());
    let log = read_log_from(&hostile[..]).unwrap();
    assert_eq!(log.damage.len(), 1);
    // A crafted file: 2 MiB of frame headers that check out, each claiming a 1 MiB payload
    // that fails its CRC. Each is skipped by its length, so reading stays linear (checking
    // every one's payload would CRC 50 000 MiB).
    let mut forged = [0u8; FRAME_LEN];
    forged[..8].copy_from_slice(&SYNC);
    forged[8] = b'B';
    forged[9] = 1;
    forged[12..16].copy_from_slice(&(heli_telemetry::MAX_PAYLOAD as u32).to_le_bytes());
    let crc = crc32(&forged[..36]);
    forged[36..40].copy_from_slice(&crc.to_le_bytes());
    let mut crafted = good[..header_len].to_vec();
    while crafted.len() < 2 << 20 {
        crafted.extend_from_slice(&forged);
    }
    let started = std::time::Instant::now();
    let log = read_log_from(&crafted[..]).unwrap();
    assert!(log.ticks.is_empty());
    assert!(started.elapsed() < std::time::Duration::from_secs(20));
    // Blocks that check out with counts no writer writes (u64::MAX ticks before, then 0):
    // read, the jump reported, nothing overflows.
    let one = write(&[Entry::Tick(record(5))]);
    let block = &one[walk_frames(&one)[1].offset..];
    let mut crafted = one.clone();
    for before in [u64::MAX, u64::MAX - 1, 0] {
        let mut b = block.to_vec();
        b[16..24].copy_from_slice(&before.to_le_bytes());
        let crc = crc32(&b[..36]);
        b[36..40].copy_from_slice(&crc.to_le_bytes());
        crafted.extend_from_slice(&b);
    }
    let log = read_log_from(&crafted[..]).unwrap();
    assert_eq!(log.ticks.len(), 4);
    assert_eq!(log.damage.len(), 1, "{:?}", log.damage);
    assert_eq!(log.damage[0].ticks_missing, Some(u64::MAX - 1));
    // A version-1 header map with a text claiming 2^62 bytes: an error.
    let mut v1 = vec![0xa1, 0x66];
    v1.extend_from_slice(b"format");
    v1.extend_from_slice(&[0x7b, 0x40, 0, 0, 0, 0, 0, 0, 0]);
    v1.extend_from_slice(b"heli-log");
    assert!(read_log_from(&v1[..]).is_err());
    // Neither header: an error that says what it starts with.
    let e = read_log_from(&b"\x00\x01\x02\x03\x04\x05\x06\x07\x08"[..]).unwrap_err();
    assert!(e.to_string().contains("neither"), "{e}");
}

/// CRC-32/ISO-HDLC, bit by bit (the test's own, to forge a frame).
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Writes `all` through a writer batched by `batch` bytes: the bytes, and the write calls the
/// entries made before `finish`.
fn write_batched(all: &[Entry], batch: usize) -> (Vec<u8>, usize) {
    let sink = Shared::default();
    let mut w = LogWriter::new(sink.clone(), &info(), &config())
        .unwrap()
        .batched(batch);
    let header_writes = *sink.writes.borrow();
    for e in all {
        w.write(e).unwrap();
    }
    let writes = *sink.writes.borrow() - header_writes;
    w.finish().unwrap();
    let bytes = sink.bytes.borrow().clone();
    (bytes, writes)
}

#[test]
fn a_batched_log_is_the_same_bytes_in_fewer_writes() {
    let all = entries();
    let plain = write(&all);
    let blocks = walk_frames(&plain).len() - 1;
    assert!(blocks > 80, "{blocks}");
    for batch in [1, 4096, 64 << 10, 1 << 20, 64 << 20] {
        let (bytes, writes) = write_batched(&all, batch);
        assert!(bytes == plain, "batch {batch}: other bytes");
        // Every batch is at least `batch` bytes (or one block), written in one call; what
        // is left over is written by `finish`.
        let most = (plain.len() / batch.max(1)).min(blocks);
        assert!(
            writes <= most,
            "batch {batch}: {writes} writes, at most {most}"
        );
    }
    assert_eq!(write_batched(&all, 1 << 20).1, 1);
    assert_eq!(write_batched(&all, 64 << 20).1, 0, "all held until finish");

    // Events nearly a block's payload each: a tick that no longer fits moves into the next
    // block, which opens behind the held one.
    let big: &'static str = Box::leak(
        "x".repeat(heli_telemetry::MAX_PAYLOAD - 3000)
            .into_boxed_str(),
    );
    let mut large = Vec::new();
    for i in 0..300u64 {
        if i % 100 == 5 {
            large.push(Entry::Event(Event {
                tick: i,
                time_s: i as f64 * 1e-3,
                kind: EventKind::Phase,
                detail: big,
                value: 0.0,
            }));
        }
        large.push(Entry::Tick(record(i)));
    }
    let plain = write(&large);
    for batch in [1, 1 << 20, 3 << 20, 64 << 20] {
        assert!(write_batched(&large, batch).0 == plain, "batch {batch}");
    }
    let log = read_log_from(&plain[..]).unwrap();
    assert_eq!(log.ticks.len(), 300);
    assert!(!log.truncated && log.damage.is_empty());

    // Dropped without finish, the held blocks and the open one are written.
    let sink = Shared::default();
    let mut w = LogWriter::new(sink.clone(), &info(), &config())
        .unwrap()
        .batched(64 << 20);
    for i in 0..1000 {
        w.write_tick(&record(i)).unwrap();
    }
    drop(w);
    let log = read_log_from(&sink.bytes.borrow()[..]).unwrap();
    assert_eq!(log.ticks.len(), 1000);
    assert!(!log.truncated && log.damage.is_empty());
}
