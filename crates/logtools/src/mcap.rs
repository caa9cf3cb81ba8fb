//! MCAP export, the container Foxglove Studio and PlotJuggler open: one channel per group of
//! signals and one for the events, as [`crate::channels`] defines them (JSON messages, JSON
//! Schemas), and a metadata record `heli` with the log's header.
//!
//! Every tick has a message on every tick channel (but `/heli/truth` only where the truth is
//! known: none from a real rig), every event one on `/heli/events`, each with the tick's loop
//! time as its log and publish time ([`crate::channels::log_time_ns`]). Messages are written
//! in time order: each tick's, then the events up to the next tick. The chunks are not
//! compressed (both of the format's compressions, zstd and lz4, would build C libraries) and
//! are indexed, with a summary section, so that a viewer seeks without reading the whole file.

use std::collections::BTreeMap;
use std::io::{self, Seek, Write};

use ::mcap::records::{MessageHeader, Metadata};
use ::mcap::{McapError, WriteOptions, Writer};
use heli_telemetry::Log;

use crate::channels::{self, Channel, EVENTS, MESSAGE_ENCODING, SCHEMA_ENCODING, TICK_CHANNELS};

/// The name of the metadata record that holds the log's header.
pub const MCAP_METADATA_NAME: &str = "heli";

fn io_error(e: McapError) -> io::Error {
    match e {
        McapError::Io(e) => e,
        e => io::Error::other(e),
    }
}

/// The channel's schema and channel records; its channel id.
fn add<T: channels::Stamped, W: Write + Seek>(
    writer: &mut Writer<W>,
    channel: &Channel<T>,
) -> Result<u16, McapError> {
    let schema = writer.add_schema(
        channel.schema_name,
        SCHEMA_ENCODING,
        channel.schema().as_bytes(),
    )?;
    writer.add_channel(schema, channel.topic, MESSAGE_ENCODING, &BTreeMap::new())
}

/// The metadata record: the log's header and what was read.
fn metadata(log: &Log) -> Metadata {
    let h = &log.header;
    let mut m = BTreeMap::new();
    m.insert("program".to_owned(), h.program.clone());
    m.insert("source".to_owned(), h.source.clone());
    m.insert("log_version".to_owned(), h.version.to_string());
    m.insert("loop_rate_hz".to_owned(), h.loop_rate_hz.to_string());
    if let Some(e) = &h.estimator {
        m.insert("estimator".to_owned(), e.clone());
    }
    if let Some(r) = &h.realtime {
        m.insert("realtime".to_owned(), r.clone());
    }
    m.insert("ticks".to_owned(), log.ticks.len().to_string());
    m.insert("events".to_owned(), log.events.len().to_string());
    m.insert("truncated".to_owned(), log.truncated.to_string());
    m.insert("damaged_regions".to_owned(), log.damage.len().to_string());
    // The configuration as JSON, where it has a JSON form (it has, as `heli` writes it).
    if let Ok(config) = serde_json::to_string(&h.config) {
        m.insert("config".to_owned(), config);
    }
    Metadata {
        name: MCAP_METADATA_NAME.to_owned(),
        metadata: m,
    }
}

fn write_all<W: Write + Seek>(log: &Log, writer: &mut Writer<W>) -> Result<(), McapError> {
    writer.write_metadata(&metadata(log))?;
    let mut tick_ids = [0u16; TICK_CHANNELS.len()];
    for (id, channel) in tick_ids.iter_mut().zip(&TICK_CHANNELS) {
        *id = add(writer, channel)?;
    }
    let event_id = add(writer, &EVENTS)?;
    // Message sequence numbers: per channel, from 0 (wrapping at 2^32).
    let mut sequence = [0u32; TICK_CHANNELS.len()];
    let mut event_sequence = 0u32;
    let mut events = log.events.iter().peekable();
    let mut write_event = |writer: &mut Writer<W>, e| -> Result<(), McapError> {
        if let Some(text) = EVENTS.message(e) {
            let time = channels::log_time_ns(e.time_s);
            let header = MessageHeader {
                channel_id: event_id,
                sequence: event_sequence,
                log_time: time,
                publish_time: time,
            };
            writer.write_to_known_channel(&header, text.as_bytes())?;
            event_sequence = event_sequence.wrapping_add(1);
        }
        Ok(())
    };
    for t in &log.ticks {
        let time = channels::log_time_ns(t.time_s);
        // The events before this tick (an event at a tick's time follows that tick's
        // messages: it happened in that period).
        while let Some(e) = events.next_if(|e| channels::log_time_ns(e.time_s) < time) {
            write_event(writer, e)?;
        }
        for (k, channel) in TICK_CHANNELS.iter().enumerate() {
            if let Some(text) = channel.message(t) {
                let header = MessageHeader {
                    channel_id: tick_ids[k],
                    sequence: sequence[k],
                    log_time: time,
                    publish_time: time,
                };
                writer.write_to_known_channel(&header, text.as_bytes())?;
                sequence[k] = sequence[k].wrapping_add(1);
            }
        }
    }
    for e in events {
        write_event(writer, e)?;
    }
    Ok(())
}

/// Writes `log` as an MCAP file: every tick on every tick channel of
/// [`crate::channels::TICK_CHANNELS`] (`/heli/truth` only where the truth is known), every
/// event on `/heli/events`, and a metadata record [`MCAP_METADATA_NAME`] with the header
/// (program, source, loop rate, estimator, counts, the configuration as JSON).
///
/// # Errors
/// Writing or seeking `out` fails. Any log that was read can be written: values that are
/// not finite become JSON nulls.
pub fn write_mcap<W: Write + Seek>(log: &Log, out: W) -> io::Result<()> {
    let options = WriteOptions::new().compression(None);
    let mut writer = Writer::with_options(io::BufWriter::with_capacity(1 << 16, out), options)
        .map_err(io_error)?;
    write_all(log, &mut writer).map_err(io_error)?;
    writer.finish().map_err(io_error)?;
    writer.into_inner().flush()
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;
    use std::io::Cursor;

    use heli_telemetry::{COLUMNS, EventRecord, LogHeader, TickRecord, VERSION};

    use super::*;

    fn log(ticks: usize, truth: bool) -> Log {
        let ticks = (0..ticks)
            .map(|k| {
                let mut t = TickRecord {
                    tick: k as u64,
                    time_s: k as f64 * 1e-3,
                    v_f: 2.0 + k as f64 * 1e-3,
                    v_b: f64::NAN,
                    state: 2,
                    ..TickRecord::default()
                };
                t.measured[0] = 0.1 * k as f64;
                if truth {
                    t.truth = [0.5; 6];
                }
                t
            })
            .collect();
        let event = |tick: u64, kind: &str, detail: &str| EventRecord {
            tick,
            time_s: tick as f64 * 1e-3,
            kind: kind.into(),
            detail: detail.into(),
            value: 0.0,
        };
        Log {
            header: LogHeader {
                version: VERSION,
                program: "heli 0.1.0".into(),
                source: "run".into(),
                loop_rate_hz: 1000.0,
                realtime: None,
                estimator: Some("kalman".into()),
                columns: COLUMNS.iter().map(|c| (*c).to_owned()).collect(),
                config: ciborium::Value::Null,
                flight: None,
            },
            ticks,
            events: vec![
                event(0, "transition", "flying"),
                event(5, "phase", "step"),
                event(1000, "end", "operator stop"),
            ],
            truncated: false,
            damage: Vec::new(),
        }
    }

    fn export(log: &Log) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        write_mcap(log, &mut out).unwrap();
        out.into_inner()
    }

    /// Each topic's messages.
    type ByTopic = HashMap<String, Vec<serde_json::Value>>;

    /// Messages per topic, and the topic and log time of each in file order.
    fn read(bytes: &[u8]) -> (ByTopic, Vec<(String, u64)>) {
        let mut by_topic: HashMap<String, Vec<_>> = HashMap::new();
        let mut order = Vec::new();
        for m in ::mcap::MessageStream::new(bytes).unwrap() {
            let m = m.unwrap();
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            order.push((m.channel.topic.clone(), m.log_time));
            by_topic.entry(m.channel.topic.clone()).or_default().push(v);
        }
        (by_topic, order)
    }

    #[test]
    fn every_tick_and_event_is_a_message_in_time_order() {
        let log = log(20, true);
        let bytes = export(&log);
        let (by_topic, order) = read(&bytes);
        for c in &TICK_CHANNELS {
            assert_eq!(by_topic[c.topic].len(), 20, "{}", c.topic);
        }
        assert_eq!(by_topic[EVENTS.topic].len(), 3);
        assert!(order.windows(2).all(|w| w[0].1 <= w[1].1));
        // The phase at tick 5 follows tick 5's messages, before tick 6's.
        let phase = order.iter().position(|(t, _)| t == EVENTS.topic).unwrap();
        assert_eq!(order[phase].1, 0);
        let step = order
            .iter()
            .enumerate()
            .filter(|(_, (t, _))| t == EVENTS.topic)
            .nth(1)
            .unwrap()
            .0;
        assert_eq!(order[step - 1], ("/heli/timing".to_owned(), 5_000_000));
        assert_eq!(order[step + 1], ("/heli/measured".to_owned(), 6_000_000));
        // The end, after the last tick.
        assert_eq!(
            order.last().unwrap(),
            &(EVENTS.topic.to_owned(), 1_000_000_000)
        );
        let motors = &by_topic["/heli/motors"];
        assert_eq!(motors[7]["V_f"].as_f64(), Some(2.007));
        assert!(motors[7]["V_b"].is_null());
        assert_eq!(by_topic["/heli/measured"][3]["p"].as_f64(), Some(0.1 * 3.0));

        let summary = ::mcap::Summary::read(&bytes).unwrap().unwrap();
        let stats = summary.stats.unwrap();
        assert_eq!(stats.message_count, 20 * 8 + 3);
        assert_eq!(stats.metadata_count, 1);
        assert_eq!(summary.channels.len(), 9);
        for c in summary.channels.values() {
            let schema = c.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(c.message_encoding, "json");
        }
    }

    #[test]
    fn a_real_rigs_truth_channel_is_there_with_no_messages() {
        let log = log(10, false);
        let bytes = export(&log);
        let (by_topic, _) = read(&bytes);
        assert!(!by_topic.contains_key("/heli/truth"));
        assert_eq!(by_topic["/heli/estimate"].len(), 10);
        let summary = ::mcap::Summary::read(&bytes).unwrap().unwrap();
        let truth = summary
            .channels
            .values()
            .find(|c| c.topic == "/heli/truth")
            .unwrap();
        assert_eq!(truth.schema.as_ref().unwrap().name, "heli.Truth");
        let counts = summary.stats.unwrap().channel_message_counts;
        assert_eq!(counts.get(&truth.id).copied().unwrap_or(0), 0);
    }

    #[test]
    fn the_header_is_a_metadata_record() {
        let bytes = export(&log(3, true));
        let mut found = None;
        for r in ::mcap::read::LinearReader::new(&bytes).unwrap() {
            if let ::mcap::records::Record::Metadata(m) = r.unwrap() {
                found = Some(m);
            }
        }
        let m = found.unwrap();
        assert_eq!(m.name, MCAP_METADATA_NAME);
        assert_eq!(m.metadata["program"], "heli 0.1.0");
        assert_eq!(m.metadata["source"], "run");
        assert_eq!(m.metadata["loop_rate_hz"], "1000");
        assert_eq!(m.metadata["estimator"], "kalman");
        assert_eq!(m.metadata["ticks"], "3");
        assert_eq!(m.metadata["config"], "null");
    }

    #[test]
    fn an_empty_log_is_a_valid_file_and_a_failing_writer_an_error() {
        let mut empty = log(0, false);
        empty.events.clear();
        let bytes = export(&empty);
        assert_eq!(::mcap::MessageStream::new(&bytes).unwrap().count(), 0);
        assert_eq!(
            ::mcap::Summary::read(&bytes)
                .unwrap()
                .unwrap()
                .channels
                .len(),
            9
        );

        /// Takes `room` bytes, then fails.
        struct Full {
            at: u64,
            room: u64,
        }
        impl Write for Full {
            fn write(&mut self, b: &[u8]) -> io::Result<usize> {
                if self.at + b.len() as u64 > self.room {
                    return Err(io::Error::new(io::ErrorKind::StorageFull, "full"));
                }
                self.at += b.len() as u64;
                Ok(b.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        impl Seek for Full {
            fn seek(&mut self, to: io::SeekFrom) -> io::Result<u64> {
                self.at = match to {
                    io::SeekFrom::Start(n) => n,
                    io::SeekFrom::Current(d) => self.at.saturating_add_signed(d),
                    io::SeekFrom::End(_) => return Err(io::Error::other("no end")),
                };
                Ok(self.at)
            }
            fn stream_position(&mut self) -> io::Result<u64> {
                Ok(self.at)
            }
        }
        let log = log(2000, true);
        for room in [0, 100, 70_000, 1_000_000] {
            let e = write_mcap(&log, Full { at: 0, room }).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::StorageFull, "{room}: {e}");
        }
    }
}
