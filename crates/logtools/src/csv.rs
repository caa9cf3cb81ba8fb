//! CSV export of the tick records and events, and import of the ticks back.
//!
//! The tick CSV has a header row of [`COLUMNS`] and one row per tick with every field.
//! Integers (tick, counts, flags, state, timings, the reserved columns) are written as
//! integers; floats in Rust's shortest representation that parses back to the same `f64`
//! (`{:?}`: `0.1`, `-0.0`, `1e-7`, `NaN`, `inf`), so [`read_csv`] gets every field back bit
//! for bit (every NaN reads back as the one quiet NaN the writers produce).

use std::fmt;
use std::io::{self, BufRead, Write};

use heli_telemetry::{COLUMNS, EventRecord, FieldValue, Log, TickRecord};

/// The header of the events CSV.
pub const EVENT_COLUMNS: [&str; 5] = ["tick", "time_s", "event", "detail", "value"];

/// Why a CSV could not be read.
#[derive(Debug)]
pub enum CsvError {
    /// Reading failed.
    Io(io::Error),
    /// The text is not a tick CSV: `line` (from 1) and what is wrong.
    Format {
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl fmt::Display for CsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CsvError::Io(e) => write!(f, "cannot read the CSV: {e}"),
            CsvError::Format { line, message } => write!(f, "line {line}: {message}"),
        }
    }
}

impl std::error::Error for CsvError {}

impl From<io::Error> for CsvError {
    fn from(e: io::Error) -> Self {
        CsvError::Io(e)
    }
}

/// Writes every tick of `log` as CSV (header row, then one row per tick).
///
/// # Errors
/// Writing fails.
pub fn write_csv(log: &Log, out: impl Write) -> io::Result<()> {
    let mut out = io::BufWriter::with_capacity(1 << 16, out);
    writeln!(out, "{}", COLUMNS.join(","))?;
    let mut row = String::with_capacity(1024);
    for t in &log.ticks {
        row.clear();
        tick_row(&mut row, t);
        out.write_all(row.as_bytes())?;
    }
    out.flush()
}

fn tick_row(row: &mut String, t: &TickRecord) {
    use std::fmt::Write as _;
    for (i, field) in t.fields().into_iter().enumerate() {
        if i > 0 {
            row.push(',');
        }
        // `{:?}` of an f64 is the shortest text that parses back to it, with an exponent for
        // very small or large values (`{}` would spell 1e-300 out in full).
        let _ = match field {
            FieldValue::Int(v) => write!(row, "{v}"),
            FieldValue::Float(v) => write!(row, "{v:?}"),
        };
    }
    row.push('\n');
}

/// Reads a tick CSV written by [`write_csv`] back into records.
///
/// # Errors
/// Reading fails, the header is not [`COLUMNS`], or a row has the wrong number of fields or
/// a field that is not a number of its column's type.
pub fn read_csv(input: impl BufRead) -> Result<Vec<TickRecord>, CsvError> {
    let mut lines = input.lines();
    let header = lines.next().transpose()?.unwrap_or_default();
    let names: Vec<&str> = header.trim_end_matches('\r').split(',').collect();
    if names != COLUMNS {
        return Err(CsvError::Format {
            line: 1,
            message: "the header row is not the tick record's columns".into(),
        });
    }
    let mut ticks = Vec::new();
    for (i, line) in lines.enumerate() {
        let line = line?;
        let line = line.trim_end_matches('\r');
        if line.is_empty() {
            continue;
        }
        ticks.push(parse_row(line).map_err(|message| CsvError::Format {
            line: i + 2,
            message,
        })?);
    }
    Ok(ticks)
}

fn parse_row(line: &str) -> Result<TickRecord, String> {
    let fields: Vec<&str> = line.split(',').collect();
    if fields.len() != COLUMNS.len() {
        return Err(format!(
            "{} fields, expected {}",
            fields.len(),
            COLUMNS.len()
        ));
    }
    // Integer columns read as integers; every other column as a float (`NaN`, `inf` too).
    let mut bad = None;
    let record = TickRecord::from_fields(heli_telemetry::DATA_COLUMNS, |i| {
        let text = fields[i].trim();
        let value = text
            .parse::<i128>()
            .map(FieldValue::Int)
            .or_else(|_| text.parse::<f64>().map(FieldValue::Float));
        match value {
            Ok(v) => Some(v),
            Err(_) => {
                bad.get_or_insert_with(|| {
                    format!("{} = {:?} is not a number", COLUMNS[i], fields[i])
                });
                None
            }
        }
    });
    match bad {
        Some(message) => Err(message),
        None => record,
    }
}

/// A CSV field, quoted (RFC 4180) if it holds a comma, a quote or a line break.
fn quoted(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

/// Writes the events of `log` as CSV: a header row of [`EVENT_COLUMNS`], one row per event.
///
/// # Errors
/// Writing fails.
pub fn write_events_csv(log: &Log, out: impl Write) -> io::Result<()> {
    let mut out = io::BufWriter::new(out);
    writeln!(out, "{}", EVENT_COLUMNS.join(","))?;
    for EventRecord {
        tick,
        time_s,
        kind,
        detail,
        value,
    } in &log.events
    {
        writeln!(
            out,
            "{tick},{time_s:?},{},{},{value:?}",
            quoted(kind),
            quoted(detail)
        )?;
    }
    out.flush()
}
