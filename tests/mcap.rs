//! `heli log mcap`: the file Foxglove Studio and PlotJuggler open, read back by the `mcap`
//! crate's reader: every channel with its JSON Schema, a message per tick on every tick
//! channel, every value equal to the CSV export's bit for bit, every event the log's.

mod common;

use std::collections::HashMap;

use common::{heli, scratch, stderr, write_config};
use serde_json::Value;

/// The tick channels and, per field, the CSV column that holds the same value.
const TICK_CHANNELS: [(&str, &[(&str, &str)]); 8] = [
    (
        "/heli/measured",
        &[
            ("p", "p"),
            ("e", "e"),
            ("lambda", "lambda"),
            ("counts_travel", "counts_travel"),
            ("counts_pitch", "counts_pitch"),
            ("counts_elevation", "counts_elevation"),
        ],
    ),
    (
        "/heli/estimate",
        &[
            ("p", "est_p"),
            ("p_dot", "est_p_dot"),
            ("e", "est_e"),
            ("e_dot", "est_e_dot"),
            ("lambda", "est_lambda"),
            ("lambda_dot", "est_lambda_dot"),
        ],
    ),
    (
        "/heli/truth",
        &[
            ("p", "true_p"),
            ("p_dot", "true_p_dot"),
            ("e", "true_e"),
            ("e_dot", "true_e_dot"),
            ("lambda", "true_lambda"),
            ("lambda_dot", "true_lambda_dot"),
        ],
    ),
    (
        "/heli/reference",
        &[
            ("p_ref", "ref_p"),
            ("e_dot_ref", "ref_e_dot"),
            ("e_ref", "ref_e"),
            ("lambda_dot_ref", "ref_lambda_dot"),
        ],
    ),
    ("/heli/integrators", &[("gamma", "gamma"), ("zeta", "zeta")]),
    (
        "/heli/motors",
        &[
            ("V_s", "v_s"),
            ("V_d", "v_d"),
            ("V_f", "v_f"),
            ("V_b", "v_b"),
        ],
    ),
    (
        "/heli/supervisor",
        &[("state", "state"), ("flags", "flags")],
    ),
    (
        "/heli/timing",
        &[
            ("wake_latency_ns", "wake_latency_ns"),
            ("read_ns", "read_ns"),
            ("estimate_ns", "estimate_ns"),
            ("control_ns", "control_ns"),
            ("write_ns", "write_ns"),
        ],
    ),
];

/// `got` (a JSON number or null) is the CSV's `want` (Rust's `{:?}` of an f64 or an
/// integer), bit for bit; null stands for a value that is not finite.
fn same(got: &Value, want: &str) -> bool {
    let want: f64 = want.parse().expect("a CSV number");
    match got {
        Value::Null => !want.is_finite(),
        Value::Number(n) => n.as_f64().is_some_and(|g| g.to_bits() == want.to_bits()),
        _ => false,
    }
}

#[test]
fn the_mcap_file_has_every_channel_and_the_csv_values_bit_for_bit() {
    let dir = scratch("mcap");
    let log = dir.join("f.cbor");
    let mcap_path = dir.join("f.mcap");
    let csv = dir.join("f.csv");
    // Pitch steps both ways within the 2 s, so that the references move.
    let scenario = write_config(
        &dir,
        "steps.toml",
        "name = \"short steps\"\nduration_s = 2\nstart = \"hover\"\nelevation = \"rate\"\n\
         [[segment]]\nfrom_s = 0.5\nto_s = 1.2\npitch_rad = 0.2\n\
         [[segment]]\nfrom_s = 1.2\nto_s = 1.8\npitch_rad = -0.2\n",
    );
    let out = heli(&[
        "sim",
        "--scenario",
        scenario.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for args in [
        [
            "log",
            "mcap",
            log.to_str().unwrap(),
            "--out",
            mcap_path.to_str().unwrap(),
        ],
        [
            "log",
            "csv",
            log.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
        ],
    ] {
        let out = heli(&args);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    assert_eq!(rows.len(), 2000, "2 s at 1 kHz");
    let bytes = std::fs::read(&mcap_path).unwrap();

    // The channels, each with its JSON Schema, from the summary section.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().expect("statistics");
    let mut topics: Vec<&str> = TICK_CHANNELS.iter().map(|(t, _)| *t).collect();
    topics.push("/heli/events");
    assert_eq!(summary.channels.len(), topics.len());
    for topic in &topics {
        let channel = summary
            .channels
            .values()
            .find(|c| c.topic == *topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(channel.message_encoding, "json", "{topic}");
        let schema = channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "jsonschema", "{topic}");
        let schema: Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(schema["type"], "object", "{topic}");
        let props = schema["properties"].as_object().unwrap();
        for key in ["timestamp", "tick", "time_s"] {
            assert!(props.contains_key(key), "{topic} {key}");
        }
        if let Some((_, fields)) = TICK_CHANNELS.iter().find(|(t, _)| t == topic) {
            for (field, _) in *fields {
                let p = &props[*field];
                assert!(p["type"].is_string(), "{topic} {field}");
                assert!(p["description"].is_string(), "{topic} {field}");
            }
            // Every tick has a message on every tick channel (a simulated rig's truth is known).
            assert_eq!(
                stats.channel_message_counts.get(&channel.id).copied(),
                Some(rows.len() as u64),
                "{topic}"
            );
        }
    }

    // Every message, in file order.
    let mut by_topic: HashMap<String, Vec<(u64, Value)>> = HashMap::new();
    let mut last_time = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.log_time, m.publish_time);
        assert!(m.log_time >= last_time, "messages in time order");
        last_time = m.log_time;
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, v));
    }
    let (tick, time_s) = (column("tick"), column("time_s"));
    for (topic, fields) in TICK_CHANNELS {
        let messages = &by_topic[topic];
        assert_eq!(messages.len(), rows.len(), "{topic}");
        for ((log_time, m), row) in messages.iter().zip(&rows) {
            assert!(same(&m["tick"], row[tick]), "{topic} tick {}", row[tick]);
            assert!(same(&m["time_s"], row[time_s]), "{topic} {}", row[tick]);
            let t: f64 = row[time_s].parse().unwrap();
            assert_eq!(*log_time, (t * 1e9).round() as u64, "{topic}");
            assert_eq!(
                m["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                    + m["timestamp"]["nsec"].as_u64().unwrap(),
                *log_time,
                "{topic}"
            );
            for (field, csv_column) in fields {
                let want = row[column(csv_column)];
                assert!(
                    same(&m[*field], want),
                    "{topic} {field} at tick {}: {} in the MCAP, {want} in the CSV",
                    row[tick],
                    m[*field]
                );
            }
        }
    }
    // Not every value is the same: the test would pass on a column of zeros otherwise.
    let motors = &by_topic["/heli/motors"];
    assert!(motors.iter().any(|(_, m)| m["V_f"] != motors[0].1["V_f"]));
    let refs = &by_topic["/heli/reference"];
    assert!(refs.iter().any(|(_, m)| m["p_ref"] != refs[0].1["p_ref"]));

    // The events are the log's.
    let logged = heli_telemetry::read_log(&log).unwrap();
    assert!(!logged.events.is_empty(), "the run's end is an event");
    let events = &by_topic["/heli/events"];
    assert_eq!(events.len(), logged.events.len());
    for ((_, m), e) in events.iter().zip(&logged.events) {
        assert_eq!(m["event"], e.kind.as_str());
        assert_eq!(m["detail"], e.detail.as_str());
        assert_eq!(m["tick"].as_u64(), Some(e.tick));
        assert_eq!(
            m["time_s"].as_f64().map(f64::to_bits),
            Some(e.time_s.to_bits())
        );
        assert_eq!(
            m["value"].as_f64().map(f64::to_bits),
            Some(e.value.to_bits())
        );
    }

    // A damaged log exports what could be read, and the metadata says it was damaged.
    let mut cbor = std::fs::read(&log).unwrap();
    let middle = cbor.len() / 2;
    cbor[middle] ^= 0xff;
    let damaged = dir.join("damaged.cbor");
    std::fs::write(&damaged, &cbor).unwrap();
    let damaged_mcap = dir.join("damaged.mcap");
    let out = heli(&[
        "log",
        "mcap",
        damaged.to_str().unwrap(),
        "--out",
        damaged_mcap.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let read_back = heli_telemetry::read_log(&damaged).unwrap();
    assert!(read_back.ticks.len() < rows.len() && !read_back.damage.is_empty());
    let bytes = std::fs::read(&damaged_mcap).unwrap();
    let messages = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/heli/estimate")
        .count();
    assert_eq!(messages, read_back.ticks.len());
    let metadata = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .find_map(|r| match r.unwrap() {
            mcap::records::Record::Metadata(m) => Some(m),
            _ => None,
        })
        .expect("the header's metadata record");
    assert_eq!(metadata.metadata["damaged_regions"], "1");
    assert_eq!(metadata.metadata["source"], "sim");
    assert!(metadata.metadata["program"].starts_with("heli "));
}

#[test]
fn a_file_that_is_not_a_log_is_refused_and_nothing_is_written() {
    let dir = scratch("mcap-refused");
    let bad = dir.join("bad.cbor");
    std::fs::write(&bad, b"not a heli log at all").unwrap();
    let out_path = dir.join("bad.mcap");
    let out = heli(&[
        "log",
        "mcap",
        bad.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
    ]);
    let mat = heli(&[
        "log",
        "mat",
        bad.to_str().unwrap(),
        "--out",
        dir.join("bad.mat").to_str().unwrap(),
    ]);
    // The same refusal as the other exports'.
    assert_ne!(out.status.code(), Some(0));
    assert_eq!(out.status.code(), mat.status.code(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("not a heli flight log"),
        "{}",
        stderr(&out)
    );
    assert!(!out_path.exists());
}

/// Messages per topic of an MCAP file.
fn counts(path: &std::path::Path) -> HashMap<String, usize> {
    let bytes = std::fs::read(path).unwrap();
    let mut n = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *n.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    n
}

#[test]
fn run_and_sim_take_an_mcap_log_and_keep_the_cbor_beside_it() {
    let dir = scratch("mcap-log");
    let sim = dir.join("sim.mcap");
    let out = heli(&["sim", "--duration", "2", "--log", sim.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let run = dir.join("run.mcap");
    let out = heli(&[
        "run",
        "--duration",
        "2",
        "--json",
        "--log",
        run.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for mcap in [&sim, &run] {
        let cbor = mcap.with_extension("cbor");
        let log = heli_telemetry::read_log(&cbor).unwrap();
        let n = counts(mcap);
        for topic in [
            "/heli/measured",
            "/heli/estimate",
            "/heli/motors",
            "/heli/timing",
        ] {
            assert_eq!(n[topic], log.ticks.len(), "{}: {topic}", mcap.display());
        }
        assert!(n["/heli/events"] >= 1, "{n:?}");
        // The CBOR log stays the replay format.
        common::assert_replays(&cbor);
    }
    // A file that is not an MCAP file is not replaced.
    let precious = dir.join("notes.mcap");
    std::fs::write(&precious, "my notes").unwrap();
    let out = heli(&[
        "sim",
        "--duration",
        "1",
        "--log",
        precious.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "my notes");
}
