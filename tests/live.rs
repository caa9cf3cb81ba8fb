//! `heli run --live`: a Foxglove WebSocket client subscribes to every channel and receives
//! the flight as the log has it; a client that never reads costs the loop nothing.

mod common;

use std::collections::HashMap;
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

use common::{finish_run, scratch, spawn_run};
use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// One real-time flight at a time: two cores.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A port nothing listens on now.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

/// Connects as the Foxglove app does (subprotocol `foxglove.sdk.v1`), retrying while the
/// daemon starts; returns the socket and the advertised channels (topic -> id).
fn connect(port: u16) -> (Socket, HashMap<String, u64>) {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut socket = loop {
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        request
            .headers_mut()
            .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
        match tungstenite::connect(request) {
            Ok((socket, response)) => {
                assert_eq!(
                    response.headers()["sec-websocket-protocol"],
                    "foxglove.sdk.v1"
                );
                break socket;
            }
            Err(e) => {
                assert!(Instant::now() < deadline, "cannot connect: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    };
    let mut channels = HashMap::new();
    while channels.len() < 9 {
        match socket.read().expect("the server's greeting") {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        assert_eq!(c["encoding"], "json", "{c}");
                        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
                        let schema: Value =
                            serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
                        assert_eq!(schema["type"], "object", "{c}");
                        channels.insert(
                            c["topic"].as_str().unwrap().to_owned(),
                            c["id"].as_u64().unwrap(),
                        );
                    }
                }
            }
            other => panic!("before the advertisement: {other:?}"),
        }
    }
    (socket, channels)
}

/// Subscribes to every channel; subscription `k` is the `k`-th topic of `topics`.
fn subscribe_all(socket: &mut Socket, channels: &HashMap<String, u64>, topics: &[String]) {
    let subscriptions: Vec<Value> = topics
        .iter()
        .enumerate()
        .map(|(k, t)| serde_json::json!({"id": k, "channelId": channels[t]}))
        .collect();
    socket
        .send(Message::text(
            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string(),
        ))
        .unwrap();
}

fn run_with_live(dir: &Path, name: &str, port: Option<u16>, duration: &str) -> std::process::Child {
    run_config(dir, name, port, duration, "configs/sim.toml")
}

fn run_config(
    dir: &Path,
    name: &str,
    port: Option<u16>,
    duration: &str,
    config: &str,
) -> std::process::Child {
    let log = dir.join(format!("{name}.cbor"));
    let live = port.map(|p| format!("127.0.0.1:{p}"));
    let mut extra: Vec<&std::ffi::OsStr> = vec!["--duration".as_ref(), duration.as_ref()];
    if let Some(live) = &live {
        extra.push("--live".as_ref());
        extra.push(live.as_ref());
    }
    spawn_run(config, &log, &extra)
}

#[test]
fn a_client_receives_every_channel_with_the_logs_values() {
    let _rt = exclusive();
    let dir = scratch("live-read");
    let port = free_port();
    let run = run_with_live(&dir, "read", Some(port), "8");
    let (mut socket, channels) = connect(port);
    let mut topics: Vec<String> = channels.keys().cloned().collect();
    topics.sort();
    subscribe_all(&mut socket, &channels, &topics);
    // Everything until the daemon ends and the server closes the connection.
    let mut received: Vec<(String, u64, Value)> = Vec::new();
    loop {
        match socket.read() {
            Ok(Message::Binary(b)) => {
                assert_eq!(b[0], 1, "message data");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as usize;
                let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let v: Value = serde_json::from_slice(&b[13..]).unwrap();
                received.push((topics[sub].clone(), log_time, v));
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let (code, s, stderr) = finish_run(run);
    assert_eq!(code, Some(0), "{stderr}\n{s}");
    assert_eq!(s["live"], format!("ws://127.0.0.1:{port}"), "{s}");
    assert_eq!(s["dropped_records"], 0, "{s}");
    let log = heli_telemetry::read_log(&dir.join("read.cbor")).unwrap();
    let by_tick: HashMap<u64, &heli_telemetry::TickRecord> =
        log.ticks.iter().map(|t| (t.tick, t)).collect();
    let mut per_topic: HashMap<&str, usize> = HashMap::new();
    for (topic, log_time, m) in &received {
        *per_topic.entry(topic.as_str()).or_default() += 1;
        let time_s = m["time_s"].as_f64().unwrap();
        assert_eq!(*log_time, heli_telemetry::channels::log_time_ns(time_s));
        if topic == "/heli/events" {
            let e = log
                .events
                .iter()
                .find(|e| e.tick == m["tick"].as_u64().unwrap() && e.detail == m["detail"])
                .unwrap_or_else(|| panic!("an event the log does not have: {m}"));
            assert_eq!(e.time_s, time_s);
            continue;
        }
        let t = by_tick[&m["tick"].as_u64().unwrap()];
        assert_eq!(t.time_s, time_s, "{topic} {m}");
        let num = |k: &str| m[k].as_f64().unwrap_or(f64::NAN);
        // The values are the log's, bit for bit (NaN as null).
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        let expect: Vec<(&str, f64)> = match topic.as_str() {
            "/heli/measured" => vec![
                ("p", t.measured[0]),
                ("e", t.measured[1]),
                ("lambda", t.measured[2]),
            ],
            "/heli/estimate" => vec![
                ("p", t.estimate[0]),
                ("e_dot", t.estimate[3]),
                ("lambda_dot", t.estimate[5]),
            ],
            "/heli/truth" => vec![("p", t.truth[0]), ("e_dot", t.truth[3])],
            "/heli/reference" => vec![
                ("p_ref", t.reference[0]),
                ("e_dot_ref", t.reference[1]),
                ("e_ref", t.reference[2]),
            ],
            "/heli/motors" => vec![
                ("V_f", t.v_f),
                ("V_b", t.v_b),
                ("V_s", t.v_s),
                ("V_d", t.v_d),
            ],
            "/heli/integrators" => vec![("gamma", t.integrators[0]), ("zeta", t.integrators[1])],
            "/heli/supervisor" => {
                vec![("state", f64::from(t.state)), ("flags", f64::from(t.flags))]
            }
            "/heli/timing" => vec![
                ("read_ns", f64::from(t.timing_ns[1])),
                ("write_ns", f64::from(t.timing_ns[4])),
            ],
            other => panic!("an unknown topic {other}"),
        };
        for (k, v) in expect {
            assert!(
                same(num(k), v),
                "{topic} {k}: live {} log {v} ({m})",
                num(k)
            );
        }
    }
    // Every channel, at about the configured 100 Hz (the client joined during the start).
    for topic in &topics {
        let n = per_topic.get(topic.as_str()).copied().unwrap_or(0);
        if topic == "/heli/events" {
            assert!(n >= 2, "{topic}: {n} (the landing at least)");
        } else {
            assert!((400..=820).contains(&n), "{topic}: {n} messages in 8 s");
        }
    }
    eprintln!("received {} messages: {per_topic:?}", received.len());
}

#[test]
fn a_client_that_never_reads_costs_the_loop_nothing() {
    let _rt = exclusive();
    let dir = scratch("live-stuck");
    // Every tick on every channel (about 2.4 MB/s): a client that does not read has filled
    // its socket's buffers within a few seconds, and the server's queue for it overflows.
    let config = dir.join("every-tick.toml");
    std::fs::write(
        &config,
        common::edited("sim.toml", &[("live", "rate_hz", Some("1000.0"))]),
    )
    .unwrap();
    let config = config.to_str().unwrap().to_owned();
    let flight = |port: Option<u16>| {
        let name = if port.is_some() { "stuck" } else { "alone" };
        let run = run_config(&dir, name, port, "10", &config);
        // The client subscribes to everything and then never reads another byte.
        let stuck = port.map(|p| {
            let (mut socket, channels) = connect(p);
            let topics: Vec<String> = channels.keys().cloned().collect();
            subscribe_all(&mut socket, &channels, &topics);
            socket
        });
        let started = Instant::now();
        // A daemon held at its exit by the client (the server waiting for it) is killed
        // after 40 s, and the assertions below say so.
        let pid = nix::unistd::Pid::from_raw(run.id() as i32);
        let ended = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let watchdog = {
            let ended = std::sync::Arc::clone(&ended);
            std::thread::spawn(move || {
                for _ in 0..400 {
                    if ended.load(std::sync::atomic::Ordering::Relaxed) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL);
            })
        };
        let (code, s, stderr) = finish_run(run);
        ended.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = watchdog.join();
        drop(stuck);
        assert_eq!(code, Some(0), "{stderr}\n{s}");
        (s, started.elapsed())
    };
    let (alone, _) = flight(None);
    let (stuck, waited) = flight(Some(free_port()));
    let figures = |s: &Value| {
        (
            s["dropped_records"].as_u64().unwrap(),
            s["missed_periods"].as_u64().unwrap(),
            s["latency_us"]["p99"].as_f64().unwrap_or(f64::NAN),
        )
    };
    let (a_dropped, a_missed, a_p99) = figures(&alone);
    let (s_dropped, s_missed, s_p99) = figures(&stuck);
    eprintln!(
        "without a client: {a_dropped} dropped, {a_missed} missed, p99 {a_p99} us; \
         with a stuck one: {s_dropped} dropped, {s_missed} missed, p99 {s_p99} us"
    );
    assert_eq!(a_dropped, 0, "{alone}");
    assert_eq!(
        s_dropped, 0,
        "the logger never waited on the client: {stuck}"
    );
    // A loop the client could hold would be held for good once the client's buffers were
    // full, a few seconds in: thousands of missed periods, or a daemon that never ends (the
    // watchdog above). The machine's noise is far below that but not small: on these shared
    // VMs a 10 s flight has missed from 0 to a few dozen periods (late wake-ups the scheduler
    // caused, each measured), and 301 in one flight with other work on both cores (the
    // alone flight just before it: 5). So the bound is a tenth of the flight's periods.
    assert!(
        s_missed <= a_missed * 3 + 1000,
        "with a stuck client {s_missed} missed periods, without {a_missed}"
    );
    // And the daemon ended on time, not held by the client at shutdown.
    assert!(waited < Duration::from_secs(16), "{waited:?}");
}

#[test]
fn the_shipped_foxglove_layout_plots_fields_the_channels_have() {
    let text = std::fs::read_to_string(common::root().join("docs/foxglove-layout.json")).unwrap();
    let layout: Value = serde_json::from_str(&text).unwrap();
    let fields = |topic: &str| -> Vec<String> {
        let channel = heli_telemetry::channels::TICK_CHANNELS
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        let schema: Value = serde_json::from_str(&channel.schema()).unwrap();
        schema["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect()
    };
    let mut plotted = 0;
    for (id, panel) in layout["configById"].as_object().unwrap() {
        for path in panel["paths"].as_array().into_iter().flatten() {
            let value = path["value"].as_str().unwrap();
            let (topic, field) = value.rsplit_once('.').unwrap();
            assert!(fields(topic).contains(&field.to_owned()), "{id}: {value}");
            plotted += 1;
        }
    }
    // The report's figures: pitch and its reference, the elevation rate and its reference,
    // travel, the two voltages.
    for needed in [
        "/heli/reference.p_ref",
        "/heli/estimate.p",
        "/heli/reference.e_dot_ref",
        "/heli/estimate.e_dot",
        "/heli/measured.lambda",
        "/heli/motors.V_f",
        "/heli/motors.V_b",
    ] {
        assert!(text.contains(&format!("\"{needed}\"")), "{needed}");
    }
    assert!(plotted >= 10);
}
