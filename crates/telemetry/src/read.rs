//! Reading logs back, tolerating a file cut off mid-record.

use std::fmt;
use std::io::{self, BufRead};
use std::path::Path;

use ciborium::Value;

use crate::{COLUMNS, FORMAT, FieldValue, TickRecord, VERSION};

/// Why a log could not be read.
#[derive(Debug)]
pub enum LogError {
    /// The file could not be opened or read.
    Io(io::Error),
    /// The file is not a heli log, or an entry is malformed (with where).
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

/// A whole log in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// The header.
    pub header: LogHeader,
    /// Every tick record, in order.
    pub ticks: Vec<TickRecord>,
    /// Every event, in order.
    pub events: Vec<EventRecord>,
    /// The file ended inside an entry (the writer was cut off); everything before is kept.
    pub truncated: bool,
}

/// An entry as read.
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
    input: R,
    header: LogHeader,
    index: u64,
    truncated: bool,
}

/// Reads a whole log file.
///
/// # Errors
/// The file cannot be read, has no valid header, or has a malformed entry (a cut-off last
/// entry is not an error: see [`Log::truncated`]).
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
    })
}

/// Whether an item ended early: the input ran out inside it.
fn is_cut_off<E: fmt::Debug>(e: &ciborium::de::Error<E>) -> bool {
    matches!(e, ciborium::de::Error::Io(_))
}

impl<R: BufRead> LogReader<R> {
    /// Reads and checks the header.
    ///
    /// # Errors
    /// No header, the wrong format name, or a newer version.
    pub fn new(mut input: R) -> Result<Self, LogError> {
        let value: Value = ciborium::from_reader(&mut input)
            .map_err(|e| LogError::Format(format!("header: {e}")))?;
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
        if columns.len() != COLUMNS.len() || columns.iter().zip(COLUMNS).any(|(a, b)| a != b) {
            return Err(LogError::Format(
                "the header's columns are not this version's".into(),
            ));
        }
        let header = LogHeader {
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
        };
        Ok(Self {
            input,
            header,
            index: 0,
            truncated: false,
        })
    }

    /// The header.
    pub fn header(&self) -> &LogHeader {
        &self.header
    }

    /// Whether the last read found the file cut off.
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    /// The next entry, `None` at the end (or at a cut-off).
    ///
    /// # Errors
    /// A complete entry that is malformed.
    pub fn next_entry(&mut self) -> Result<Option<ReadEntry>, LogError> {
        if self.truncated || self.input.fill_buf()?.is_empty() {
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
        let entry = match value {
            Value::Array(items) => ReadEntry::Tick(
                tick_from(&items)
                    .map_err(|m| LogError::Format(format!("entry {}: {m}", self.index)))?,
            ),
            Value::Map(pairs) => ReadEntry::Event(
                event_from(&pairs)
                    .map_err(|m| LogError::Format(format!("entry {}: {m}", self.index)))?,
            ),
            _ => {
                return Err(LogError::Format(format!(
                    "entry {} is neither a tick nor an event",
                    self.index
                )));
            }
        };
        self.index += 1;
        Ok(Some(entry))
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

fn tick_from(items: &[Value]) -> Result<TickRecord, String> {
    if items.len() < crate::DATA_COLUMNS {
        return Err(format!(
            "a tick record has {} fields, expected {}",
            items.len(),
            COLUMNS.len()
        ));
    }
    TickRecord::from_fields(|i| {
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
