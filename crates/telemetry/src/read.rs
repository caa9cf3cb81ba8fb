//! Reading logs back: version 2 block by block, each verified, damage skipped and reported;
//! version 1 as it always was (a file cut off mid-record is tolerated).

use std::collections::VecDeque;
use std::fmt;
use std::io::{self, BufRead, Read};
use std::path::Path;

use ciborium::Value;

use crate::block::{BLOCK_ENTRIES, FRAME_LEN, Frame, FrameFault, KIND_BLOCK, KIND_HEADER, SYNC};
use crate::{COLUMNS, FORMAT, FieldValue, FlightInfo, TickRecord, VERSION};

/// Why a log could not be read.
#[derive(Debug)]
pub enum LogError {
    /// The file could not be opened or read.
    Io(io::Error),
    /// The file is not a heli log, its header is damaged (the message says "the header is
    /// damaged"), or a version-1 entry is malformed (with where).
    Format(String),
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogError::Io(e) => write!(f, "cannot read the log: {e}"),
            LogError::Format(m) => write!(f, "not a valid heli log: {m}"),
        }
    }
}

impl std::error::Error for LogError {}

impl From<io::Error> for LogError {
    fn from(e: io::Error) -> Self {
        LogError::Io(e)
    }
}

/// The header of a log as read.
#[derive(Debug, Clone, PartialEq)]
pub struct LogHeader {
    /// Format version.
    pub version: u32,
    /// Program and version that wrote it.
    pub program: String,
    /// `"sim"` or `"run"`.
    pub source: String,
    /// Control loop rate, Hz.
    pub loop_rate_hz: f64,
    /// The daemon's real-time setup, if the writer was the daemon.
    pub realtime: Option<String>,
    /// The estimator that flew (`derivative`, `luenberger`, `kalman`, `kalman-imu`), if the
    /// writer said.
    pub estimator: Option<String>,
    /// Tick record field names.
    pub columns: Vec<String>,
    /// The configuration used, as written.
    pub config: Value,
    /// What the run was asked besides the configuration (version 3; `None` before).
    pub flight: Option<FlightInfo>,
}

impl LogHeader {
    /// How many columns of a tick record carry data in this log's version.
    pub fn data_columns(&self) -> usize {
        if self.version >= 3 {
            crate::DATA_COLUMNS
        } else {
            crate::fields::DATA_COLUMNS_V2
        }
    }
}

/// An event as read.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRecord {
    /// Tick number.
    pub tick: u64,
    /// Loop time, s.
    pub time_s: f64,
    /// `transition`, `fault`, `dropout`, `phase`, `end`, or a kind from a newer writer.
    pub kind: String,
    /// Description.
    pub detail: String,
    /// Number that goes with it.
    pub value: f64,
}

/// A tick that was read, by its record number and time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickMark {
    /// The record's tick number.
    pub tick: u64,
    /// Its loop time, s.
    pub time_s: f64,
}

/// A region of a version-2 log that was skipped: a block that failed its check, or bytes
/// where the framing was lost, up to the next block that checks out (or the end of the file).
/// Also a jump in the blocks' entry counts with no damaged bytes (`bytes` 0): blocks the
/// writer could not write.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte offset in the file of the first byte skipped.
    pub offset: u64,
    /// Bytes skipped.
    pub bytes: u64,
    /// The last tick read before the region (`None`: none was).
    pub last_tick_before: Option<TickMark>,
    /// The first tick read after it (`None`: none was, the damage runs to the end or only
    /// events follow).
    pub first_tick_after: Option<TickMark>,
    /// Tick records lost in it, from the counts of the next good block (`None` when no good
    /// block follows to tell).
    pub ticks_missing: Option<u64>,
    /// Events lost in it, likewise.
    pub events_missing: Option<u64>,
}

/// A whole log in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// The header.
    pub header: LogHeader,
    /// Every tick record, in order.
    pub ticks: Vec<TickRecord>,
    /// Every event, in order.
    pub events: Vec<EventRecord>,
    /// The file ended inside an entry (version 1) or a block (version 2): the writer was cut
    /// off; everything before is kept.
    pub truncated: bool,
    /// Regions skipped because they failed their checks (version 2; empty for version 1,
    /// which has none), in file order.
    pub damage: Vec<Damage>,
}

/// An entry as read.
// Ticks are nearly every entry: boxing them would allocate once per tick read.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum ReadEntry {
    /// A tick record.
    Tick(TickRecord),
    /// An event.
    Event(EventRecord),
}

/// Reads a log entry by entry.
#[derive(Debug)]
pub struct LogReader<R: BufRead> {
    input: Input<R>,
    header: LogHeader,
    /// Entries read (version 1's error messages name them).
    index: u64,
    truncated: bool,
    damage: Vec<Damage>,
    /// Version 2's block state; `None` for version 1.
    blocks: Option<Blocks>,
}

/// Where a version-2 reader is.
#[derive(Debug, Default)]
struct Blocks {
    /// The entries of the last good block, not yet returned.
    queue: VecDeque<ReadEntry>,
    /// No more blocks: the end, or the file was cut off.
    done: bool,
    /// Ticks and events the next block should say came before it.
    ticks_expected: u64,
    events_expected: u64,
    /// The last tick of a good block.
    last_tick: Option<TickMark>,
    /// Where skipped bytes began, while skipping.
    skipping_from: Option<u64>,
    /// Regions from this index on still wait for their first tick after.
    awaiting_tick: usize,
}

/// Reads a whole log file.
///
/// # Errors
/// The file cannot be read, has no valid header (or a damaged one), or is a version-1 log
/// with a malformed entry. Damaged blocks of a version-2 log are not errors (see
/// [`Log::damage`]), nor is a cut-off last entry or block (see [`Log::truncated`]).
pub fn read_log(path: &Path) -> Result<Log, LogError> {
    let file = std::fs::File::open(path)?;
    read_log_from(io::BufReader::with_capacity(1 << 16, file))
}

/// Reads a whole log from any buffered input (a file, bytes in memory), as [`read_log`].
///
/// # Errors
/// As [`read_log`].
pub fn read_log_from<R: BufRead>(input: R) -> Result<Log, LogError> {
    let mut reader = LogReader::new(input)?;
    let mut ticks = Vec::new();
    let mut events = Vec::new();
    while let Some(entry) = reader.next_entry()? {
        match entry {
            ReadEntry::Tick(t) => ticks.push(t),
            ReadEntry::Event(e) => events.push(e),
        }
    }
    Ok(Log {
        header: reader.header,
        ticks,
        events,
        truncated: reader.truncated,
        damage: reader.damage,
    })
}

/// Whether an item ended early: the input ran out inside it.
fn is_cut_off<E: fmt::Debug>(e: &ciborium::de::Error<E>) -> bool {
    matches!(e, ciborium::de::Error::Io(_))
}

/// How many of the first 8 bytes agree with [`SYNC`].
fn sync_likeness(head: &[u8]) -> usize {
    head.iter().zip(SYNC).filter(|(a, b)| **a == *b).count()
}

fn damaged(what: &str) -> LogError {
    LogError::Format(format!("the header is damaged: {what}"))
}

impl<R: BufRead> LogReader<R> {
    /// Reads and checks the header: a version-2 header frame (its CRCs checked) or a
    /// version-1 header map.
    ///
    /// # Errors
    /// No header, a damaged header, the wrong format name, or a newer version.
    pub fn new(input: R) -> Result<Self, LogError> {
        let mut input = Input::new(input);
        let have = input.ensure(FRAME_LEN)?;
        let head = input.peek();
        if have == 0 {
            return Err(LogError::Format("the file is empty".into()));
        }
        let framed = if have >= SYNC.len() {
            // A version-2 start with a few bytes damaged is still a version-2 start.
            sync_likeness(head) >= 4
        } else {
            SYNC.starts_with(head)
        };
        let (header, blocks) = if framed {
            (read_framed_header(&mut input)?, Some(Blocks::default()))
        } else if head[0] >> 5 == 5 {
            // A CBOR map: a version-1 header.
            let value: Value = ciborium::from_reader(&mut input)
                .map_err(|e| LogError::Format(format!("header: {e}")))?;
            let header = header_from(&value)?;
            if header.version > 1 {
                return Err(LogError::Format(format!(
                    "the header says format version {} but is not framed as version 2 and \
                     later headers are",
                    header.version
                )));
            }
            (header, None)
        } else {
            return Err(LogError::Format(
                "it starts with neither a header frame nor a header map".into(),
            ));
        };
        Ok(Self {
            input,
            header,
            index: 0,
            truncated: false,
            damage: Vec::new(),
            blocks,
        })
    }

    /// The header.
    pub fn header(&self) -> &LogHeader {
        &self.header
    }

    /// Whether the file was found cut off (inside an entry or a block).
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    /// The regions skipped so far (version 2), in file order. A region's first tick after
    /// and its counts of missing records are filled in once the reader has got past it.
    pub fn damage(&self) -> &[Damage] {
        &self.damage
    }

    /// The next entry, `None` at the end (or at a cut-off).
    ///
    /// # Errors
    /// Reading the input fails, or (version 1) a complete entry is malformed. In version 2
    /// a block that fails its checks is skipped and reported in [`LogReader::damage`].
    pub fn next_entry(&mut self) -> Result<Option<ReadEntry>, LogError> {
        if self.blocks.is_some() {
            return self.next_framed();
        }
        if self.truncated || self.input.ensure(1)? == 0 {
            return Ok(None);
        }
        let value: Value = match ciborium::from_reader(&mut self.input) {
            Ok(v) => v,
            Err(e) if is_cut_off(&e) => {
                self.truncated = true;
                return Ok(None);
            }
            Err(e) => return Err(LogError::Format(format!("entry {}: {e}", self.index))),
        };
        let entry = entry_from(value, self.header.data_columns())
            .map_err(|m| LogError::Format(format!("entry {}: {m}", self.index)))?;
        self.index += 1;
        Ok(Some(entry))
    }

    fn next_framed(&mut self) -> Result<Option<ReadEntry>, LogError> {
        loop {
            let Some(b) = self.blocks.as_mut() else {
                return Ok(None);
            };
            if let Some(entry) = b.queue.pop_front() {
                self.index += 1;
                return Ok(Some(entry));
            }
            if b.done {
                return Ok(None);
            }
            self.next_block()?;
        }
    }

    /// Reads on to the next block that checks out and queues its entries, skipping (and
    /// recording) whatever does not; or finds the end or a cut-off.
    fn next_block(&mut self) -> Result<(), LogError> {
        loop {
            let at = self.input.offset();
            let have = self.input.ensure(FRAME_LEN)?;
            if have == 0 {
                self.end_skipping(at);
                self.finish_blocks(false);
                return Ok(());
            }
            let head = self.input.peek();
            let n = have.min(SYNC.len());
            if head[..n] != SYNC[..n] {
                self.skip(at)?;
                continue;
            }
            if have < FRAME_LEN {
                // The file ends inside a frame header: cut off.
                self.end_skipping(at);
                self.finish_blocks(true);
                return Ok(());
            }
            let mut bytes = [0u8; FRAME_LEN];
            bytes.copy_from_slice(&head[..FRAME_LEN]);
            let frame = match Frame::decode(&bytes) {
                Ok(f) if f.kind == KIND_BLOCK => f,
                _ => {
                    self.skip(at)?;
                    continue;
                }
            };
            let total = FRAME_LEN + frame.len as usize;
            if self.input.ensure(total)? < total {
                // A block whose frame header checks out but whose payload the file does not
                // hold: cut off inside it.
                self.end_skipping(at);
                self.finish_blocks(true);
                return Ok(());
            }
            let payload = &self.input.peek()[FRAME_LEN..total];
            // A frame header that checks out is taken at its word for its length: a damaged
            // payload is skipped whole, and no byte is checked as a payload twice (scanning
            // inside it would cost a payload's CRC per sync marker a crafted file holds).
            if crate::block::CRC32.checksum(payload) != frame.payload_crc {
                self.skip_frame(at, total);
                continue;
            }
            let Some(entries) = entries_of(payload, &frame, self.header.data_columns()) else {
                // It checks out but does not hold what it says: not written by a writer of
                // this format; skipped as damage.
                self.skip_frame(at, total);
                continue;
            };
            self.input.advance(total);
            self.accept(at, &frame, entries);
            return Ok(());
        }
    }

    /// The candidate at `at` failed: skipping starts there (if it had not already), and the
    /// input moves to the next place [`SYNC`] starts.
    fn skip(&mut self, at: u64) -> io::Result<()> {
        if let Some(b) = self.blocks.as_mut() {
            b.skipping_from.get_or_insert(at);
        }
        self.input.advance(1);
        self.input.seek_sync()
    }

    /// The frame at `at`, `total` bytes long with its payload, checked out but its payload
    /// did not: skipping starts there (if it had not already) and goes on after it.
    fn skip_frame(&mut self, at: u64, total: usize) {
        if let Some(b) = self.blocks.as_mut() {
            b.skipping_from.get_or_insert(at);
        }
        self.input.advance(total);
    }

    /// The skipped bytes end at `at` (a good block, the end, or a cut-off): records them.
    fn end_skipping(&mut self, at: u64) {
        let Some(b) = self.blocks.as_mut() else {
            return;
        };
        if let Some(from) = b.skipping_from.take() {
            self.damage.push(Damage {
                offset: from,
                bytes: at - from,
                last_tick_before: b.last_tick,
                first_tick_after: None,
                ticks_missing: None,
                events_missing: None,
            });
        }
    }

    fn finish_blocks(&mut self, truncated: bool) {
        self.truncated = truncated;
        if let Some(b) = self.blocks.as_mut() {
            b.done = true;
        }
    }

    /// A good block at `at`: closes any skipped region before it (with the records missing
    /// by the block's counts) and queues its entries.
    fn accept(&mut self, at: u64, frame: &Frame, entries: VecDeque<ReadEntry>) {
        let skipped = self
            .blocks
            .as_ref()
            .is_some_and(|b| b.skipping_from.is_some());
        self.end_skipping(at);
        let Some(b) = self.blocks.as_mut() else {
            return;
        };
        let ticks_missing = frame.ticks_before.saturating_sub(b.ticks_expected);
        let events_missing = frame.events_before.saturating_sub(b.events_expected);
        if !skipped && (ticks_missing > 0 || events_missing > 0) {
            // Blocks missing with no damaged bytes in their place.
            self.damage.push(Damage {
                offset: at,
                bytes: 0,
                last_tick_before: b.last_tick,
                first_tick_after: None,
                ticks_missing: None,
                events_missing: None,
            });
        }
        if (skipped || ticks_missing > 0 || events_missing > 0)
            && let Some(d) = self.damage.last_mut()
        {
            d.ticks_missing = Some(ticks_missing);
            d.events_missing = Some(events_missing);
        }
        // Saturating: the counts of a crafted file may be anything.
        b.ticks_expected = frame.ticks_before.saturating_add(u64::from(frame.ticks));
        b.events_expected = frame.events_before.saturating_add(u64::from(frame.events));
        let mark = |e: &ReadEntry| match e {
            ReadEntry::Tick(t) => Some(TickMark {
                tick: t.tick,
                time_s: t.time_s,
            }),
            ReadEntry::Event(_) => None,
        };
        if let Some(first) = entries.iter().find_map(mark) {
            for d in &mut self.damage[b.awaiting_tick..] {
                d.first_tick_after = Some(first);
            }
            b.awaiting_tick = self.damage.len();
            b.last_tick = entries.iter().rev().find_map(mark);
        }
        b.queue = entries;
    }
}

/// The version-2 header frame at the start of the input, verified.
fn read_framed_header<R: BufRead>(input: &mut Input<R>) -> Result<LogHeader, LogError> {
    let head = input.peek();
    if head.len() < FRAME_LEN {
        return Err(damaged("the file ends inside it (the file is cut off)"));
    }
    let mut bytes = [0u8; FRAME_LEN];
    bytes.copy_from_slice(&head[..FRAME_LEN]);
    let frame = match Frame::decode(&bytes) {
        Ok(f) if f.kind == KIND_HEADER => f,
        Ok(_) => return Err(damaged("the file starts with a block, not a header frame")),
        Err(FrameFault::Sync) => return Err(damaged("its sync marker is wrong")),
        Err(FrameFault::Crc) => return Err(damaged("its frame fails its CRC")),
        Err(FrameFault::Invalid) => return Err(damaged("its frame holds impossible values")),
    };
    let total = FRAME_LEN + frame.len as usize;
    if input.ensure(total)? < total {
        return Err(damaged("the file ends inside it (the file is cut off)"));
    }
    let payload = &input.peek()[FRAME_LEN..total];
    if crate::block::CRC32.checksum(payload) != frame.payload_crc {
        return Err(damaged("its bytes fail their CRC"));
    }
    let mut rest = payload;
    let value: Value = ciborium::from_reader(&mut rest)
        .map_err(|e| damaged(&format!("it checks out but is not CBOR ({e})")))?;
    if !rest.is_empty() {
        return Err(damaged("its frame holds more than the header map"));
    }
    input.advance(total);
    let header = header_from(&value)?;
    if header.version < 2 {
        return Err(LogError::Format(format!(
            "a header frame that says format version {}",
            header.version
        )));
    }
    Ok(header)
}

/// The header's fields from its map, checked.
fn header_from(value: &Value) -> Result<LogHeader, LogError> {
    let map = value
        .as_map()
        .ok_or_else(|| LogError::Format("the header is not a map".into()))?;
    let get = |k: &str| {
        map.iter()
            .find(|(key, _)| key.as_text() == Some(k))
            .map(|(_, v)| v)
    };
    let text = |k: &str| get(k).and_then(Value::as_text).map(str::to_owned);
    if text("format").as_deref() != Some(FORMAT) {
        return Err(LogError::Format(format!(
            "the header does not say format = \"{FORMAT}\""
        )));
    }
    let version = get("version")
        .and_then(Value::as_integer)
        .and_then(|i| u32::try_from(i).ok())
        .ok_or_else(|| LogError::Format("the header has no version".into()))?;
    if version > VERSION {
        return Err(LogError::Format(format!(
            "format version {version} is newer than this program reads ({VERSION})"
        )));
    }
    let columns: Vec<String> = get("columns")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(Value::as_text)
                .map(str::to_owned)
                .collect()
        })
        .unwrap_or_default();
    let expected: &[&str] = if version >= 3 {
        &COLUMNS
    } else {
        &crate::COLUMNS_V2
    };
    if columns.len() != expected.len() || columns.iter().zip(expected).any(|(a, b)| a != b) {
        return Err(LogError::Format(format!(
            "the header's columns are not version {version}'s"
        )));
    }
    let flight = match get("flight") {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            v.deserialized::<FlightInfo>()
                .map_err(|e| LogError::Format(format!("the header's `flight`: {e}")))?,
        ),
    };
    Ok(LogHeader {
        version,
        program: text("program").unwrap_or_default(),
        source: text("source").unwrap_or_default(),
        loop_rate_hz: get("loop_rate_hz")
            .and_then(Value::as_float)
            .unwrap_or(f64::NAN),
        realtime: text("realtime"),
        estimator: text("estimator"),
        columns,
        config: get("config").cloned().unwrap_or(Value::Null),
        flight,
    })
}

/// A block's entries, if its payload holds exactly as many ticks and events as its frame
/// says, each well formed.
fn entries_of(payload: &[u8], frame: &Frame, data_columns: usize) -> Option<VecDeque<ReadEntry>> {
    let n = usize::from(frame.ticks) + usize::from(frame.events);
    let mut entries = VecDeque::with_capacity(n.min(BLOCK_ENTRIES));
    let mut rest = payload;
    let (mut ticks, mut events) = (0u8, 0u8);
    while !rest.is_empty() {
        if entries.len() == n {
            return None;
        }
        let entry = match fast_tick(rest, data_columns) {
            Some((tick, used)) => {
                rest = &rest[used..];
                ReadEntry::Tick(tick.ok()?)
            }
            None => {
                let value: Value = ciborium::from_reader(&mut rest).ok()?;
                entry_from(value, data_columns).ok()?
            }
        };
        match entry {
            ReadEntry::Tick(_) => ticks = ticks.checked_add(1)?,
            ReadEntry::Event(_) => events = events.checked_add(1)?,
        }
        entries.push_back(entry);
    }
    (ticks == frame.ticks && events == frame.events).then_some(entries)
}

/// The most items a tick record is read with by [`fast_tick`] (a writer writes
/// [`COLUMNS`]`.len()`).
const FAST_ITEMS: usize = 64;

/// A tick record decoded straight from its bytes, without building a CBOR value tree: a
/// definite-length array of integers and floats, as the writer writes it. `None` when the
/// item is anything else (an event, or a form this fast path does not take: the general
/// decoder then reads it); else the record (or why its fields are wrong) and the bytes used.
fn fast_tick(bytes: &[u8], data_columns: usize) -> Option<(Result<TickRecord, String>, usize)> {
    /// A head's major type and argument, and its length.
    fn head(b: &[u8]) -> Option<(u8, u64, usize)> {
        let first = *b.first()?;
        let (major, info) = (first >> 5, first & 0x1f);
        let (arg, len) = match info {
            0..=23 => (u64::from(info), 1),
            24 => (u64::from(*b.get(1)?), 2),
            25 => (
                u64::from(u16::from_be_bytes(b.get(1..3)?.try_into().ok()?)),
                3,
            ),
            26 => (
                u64::from(u32::from_be_bytes(b.get(1..5)?.try_into().ok()?)),
                5,
            ),
            27 => (u64::from_be_bytes(b.get(1..9)?.try_into().ok()?), 9),
            _ => return None,
        };
        Some((major, arg, len))
    }
    let (major, n, mut at) = head(bytes)?;
    let n = usize::try_from(n).ok()?;
    if major != 4 || n > FAST_ITEMS {
        return None;
    }
    let mut items = [FieldValue::Int(0); FAST_ITEMS];
    for item in items.iter_mut().take(n) {
        let b = bytes.get(at..)?;
        let (major, arg, len) = head(b)?;
        *item = match (major, len) {
            (0, _) => FieldValue::Int(i128::from(arg)),
            (1, _) => FieldValue::Int(-1 - i128::from(arg)),
            // Floats: the argument is the value's bits in its width.
            (7, 3) => FieldValue::Float(f64::from(half::f16::from_bits(arg as u16))),
            (7, 5) => FieldValue::Float(f64::from(f32::from_bits(arg as u32))),
            (7, 9) => FieldValue::Float(f64::from_bits(arg)),
            _ => return None,
        };
        at += len;
    }
    let record = if n < data_columns {
        Err(format!(
            "a tick record has {n} fields, expected at least {data_columns}"
        ))
    } else {
        TickRecord::from_fields(data_columns, |i| items[..n].get(i).copied())
    };
    Some((record, at))
}

/// An entry from its CBOR item: an array is a tick, a map an event.
fn entry_from(value: Value, data_columns: usize) -> Result<ReadEntry, String> {
    match value {
        Value::Array(items) => tick_from(&items, data_columns).map(ReadEntry::Tick),
        Value::Map(pairs) => event_from(&pairs).map(ReadEntry::Event),
        _ => Err("it is neither a tick nor an event".into()),
    }
}

fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(i128::from(*i) as f64),
        _ => None,
    }
}

fn integer(v: &Value) -> Option<i128> {
    v.as_integer().map(i128::from)
}

fn tick_from(items: &[Value], data_columns: usize) -> Result<TickRecord, String> {
    if items.len() < data_columns {
        return Err(format!(
            "a tick record has {} fields, expected at least {data_columns}",
            items.len(),
        ));
    }
    TickRecord::from_fields(data_columns, |i| {
        let v = items.get(i)?;
        match v {
            Value::Integer(n) => Some(FieldValue::Int(i128::from(*n))),
            Value::Float(f) => Some(FieldValue::Float(*f)),
            _ => None,
        }
    })
}

fn event_from(pairs: &[(Value, Value)]) -> Result<EventRecord, String> {
    let get = |k: &str| {
        pairs
            .iter()
            .find(|(key, _)| key.as_text() == Some(k))
            .map(|(_, v)| v)
    };
    let text = |k: &str| get(k).and_then(Value::as_text).map(str::to_owned);
    Ok(EventRecord {
        kind: text("event").ok_or("an event without `event`")?,
        tick: get("tick")
            .and_then(integer)
            .and_then(|i| u64::try_from(i).ok())
            .ok_or("an event without `tick`")?,
        time_s: get("time_s")
            .and_then(number)
            .ok_or("an event without `time_s`")?,
        detail: text("detail").unwrap_or_default(),
        value: get("value").and_then(number).unwrap_or(0.0),
    })
}

/// The input with a window of bytes read ahead, so that a candidate block can be checked
/// and, if it fails, scanning go on from the byte after its start. The window holds at most
/// what one check needs ([`FRAME_LEN`] + [`crate::MAX_PAYLOAD`]) plus one read.
#[derive(Debug)]
struct Input<R> {
    inner: R,
    buf: Vec<u8>,
    /// The next unread byte in `buf`.
    pos: usize,
    /// File offset of `buf[0]`.
    base: u64,
    eof: bool,
}

/// Bytes taken from the inner reader at a time (when it offers that many).
const READ_CHUNK: usize = 1 << 16;

impl<R: BufRead> Input<R> {
    fn new(inner: R) -> Self {
        Self {
            inner,
            buf: Vec::new(),
            pos: 0,
            base: 0,
            eof: false,
        }
    }

    /// File offset of the next unread byte.
    fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// The bytes read ahead.
    fn peek(&self) -> &[u8] {
        &self.buf[self.pos..]
    }

    /// Moves past `n` bytes read ahead.
    fn advance(&mut self, n: usize) {
        self.pos = (self.pos + n).min(self.buf.len());
    }

    /// Reads ahead until `n` bytes are there or the input ends; how many are there.
    fn ensure(&mut self, n: usize) -> io::Result<usize> {
        while self.buf.len() - self.pos < n && !self.eof {
            if self.pos > 0 {
                self.buf.drain(..self.pos);
                self.base += self.pos as u64;
                self.pos = 0;
            }
            let chunk = match self.inner.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                self.eof = true;
                break;
            }
            let take = chunk.len().min((n - self.buf.len()).max(READ_CHUNK));
            self.buf.extend_from_slice(&chunk[..take]);
            self.inner.consume(take);
        }
        Ok(self.buf.len() - self.pos)
    }

    /// Moves to the next place where [`SYNC`] starts, or where the rest of the input is the
    /// beginning of it (a cut-off), or to the end.
    fn seek_sync(&mut self) -> io::Result<()> {
        loop {
            let have = self.ensure(SYNC.len())?;
            let w = self.peek();
            if have < SYNC.len() {
                let i = (0..w.len())
                    .find(|&i| SYNC.starts_with(&w[i..]))
                    .unwrap_or(w.len());
                self.advance(i);
                return Ok(());
            }
            let last = w.len() - SYNC.len();
            let mut i = 0;
            while i <= last {
                match w[i..=last].iter().position(|&b| b == SYNC[0]) {
                    Some(k) => {
                        i += k;
                        if w[i..i + SYNC.len()] == SYNC {
                            self.advance(i);
                            return Ok(());
                        }
                        i += 1;
                    }
                    None => break,
                }
            }
            // None here; one could begin in the last 7 bytes.
            self.advance(last + 1);
        }
    }
}

impl<R: BufRead> Read for Input<R> {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        let ahead = self.peek();
        if !ahead.is_empty() {
            let n = ahead.len().min(out.len());
            out[..n].copy_from_slice(&ahead[..n]);
            self.pos += n;
            return Ok(n);
        }
        if self.eof {
            return Ok(0);
        }
        let n = self.inner.read(out)?;
        self.base += (self.pos + n) as u64;
        self.buf.clear();
        self.pos = 0;
        Ok(n)
    }
}
