//! The channels a flight log is published on, defined once: topic, JSON Schema and message
//! JSON of each, as pure functions of a tick record or an event (no I/O, no clock), so that
//! the MCAP export (`heli log mcap`) and a live view (a Foxglove WebSocket server)
//! publish exactly the same topics, schemas and messages.
//!
//! Every channel has message encoding [`MESSAGE_ENCODING`] (`json`) and schema encoding
//! [`SCHEMA_ENCODING`] (`jsonschema`); its schema ([`Channel::schema`]) is an object whose
//! properties each have one `type` and a `description` with the unit. Every message
//! ([`Channel::message`]) begins with the same three fields:
//! - `timestamp`: `{"sec": .., "nsec": ..}`, Foxglove's time, the tick's loop time
//!   ([`log_time_ns`], the MCAP log and publish time);
//! - `tick`: the tick number, as in the CSV export;
//! - `time_s`: the loop time, s, exactly as logged.
//!
//! Then the channel's [`Field`]s, named as in the MATLAB export where it has the signal
//! (`p`, `p_ref`, `e_dot`, `e_dot_ref`, `lambda`, `V_f`, `V_b`, ...): the topic says whether
//! `p` is measured, estimated or true.
//!
//! Rules:
//! - A float that is not finite (NaN, infinite) is written as `null`: JSON has no such
//!   number. The schema still says `"type": "number"` (Foxglove reads one type per field, not
//!   `["number", "null"]`); the descriptions say where a null is expected (`e_ref` without
//!   the angle loop).
//! - A finite float is written in serde_json's shortest form that parses back to the same
//!   `f64` (`0.1`, `-0.0`, `1e-7`): an exact reader (JavaScript's `JSON.parse`, serde_json
//!   with `float_roundtrip`, Python's `json`) gets the logged value bit for bit.
//! - `/heli/truth` has a message only at ticks where some true state is known (the
//!   simulated rig); a real rig's ticks, whose truth is all NaN, have none, so its file
//!   holds the channel and its schema with no messages rather than columns of nulls. Every
//!   other tick channel has one message per tick; `/heli/events` one per event.

use std::fmt::Write as _;

use crate::{EventRecord, TickRecord, flags};

/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// The schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// A record that is published: it has a tick number and a loop time.
pub trait Stamped {
    /// The tick number.
    fn tick(&self) -> u64;
    /// The loop time, s.
    fn time_s(&self) -> f64;
}

impl Stamped for TickRecord {
    fn tick(&self) -> u64 {
        self.tick
    }
    fn time_s(&self) -> f64 {
        self.time_s
    }
}

impl Stamped for EventRecord {
    fn tick(&self) -> u64 {
        self.tick
    }
    fn time_s(&self) -> f64 {
        self.time_s
    }
}

/// How a field's value is taken from a record; the variant is its JSON type.
#[derive(Debug, Clone, Copy)]
pub enum Getter<T: 'static> {
    /// `"number"`; `null` when not finite.
    Number(fn(&T) -> f64),
    /// `"integer"`, never negative.
    Unsigned(fn(&T) -> u64),
    /// `"integer"`.
    Signed(fn(&T) -> i64),
    /// `"boolean"`.
    Boolean(fn(&T) -> bool),
    /// `"string"`.
    Text(fn(&T) -> &str),
}

impl<T> Getter<T> {
    /// The JSON Schema type.
    pub fn json_type(&self) -> &'static str {
        match self {
            Getter::Number(_) => "number",
            Getter::Unsigned(_) | Getter::Signed(_) => "integer",
            Getter::Boolean(_) => "boolean",
            Getter::Text(_) => "string",
        }
    }
}

/// One field of a channel's messages.
#[derive(Debug, Clone, Copy)]
pub struct Field<T: 'static> {
    /// The JSON key.
    pub name: &'static str,
    /// What it is, with its unit.
    pub description: &'static str,
    /// Its value.
    pub get: Getter<T>,
}

/// A channel: its topic, its schema's name and text, and its messages.
#[derive(Debug, Clone, Copy)]
pub struct Channel<T: 'static> {
    /// The topic, e.g. `/heli/measured`.
    pub topic: &'static str,
    /// The schema's name (and the JSON Schema's `title`), e.g. `heli.Measured`.
    pub schema_name: &'static str,
    /// What the channel carries.
    pub description: &'static str,
    /// The fields after `timestamp`, `tick` and `time_s`, in order.
    pub fields: &'static [Field<T>],
    /// Whether a record has a message on this channel (`/heli/truth`: only where the truth
    /// is known).
    pub publishes: fn(&T) -> bool,
}

/// The loop time `time_s` in whole nanoseconds, rounded: the MCAP log and publish time of
/// the record's messages and their `timestamp`. A negative or NaN time is 0; one beyond
/// `u64::MAX` ns (585 years) is `u64::MAX`.
pub fn log_time_ns(time_s: f64) -> u64 {
    let ns = (time_s * 1e9).round();
    // `as` saturates, and takes NaN to 0.
    if ns > 0.0 { ns as u64 } else { 0 }
}

/// The supervisor state's name for its code (the names `heli-engine`'s `SupervisorState`
/// logs), `"unknown"` for a code no writer uses.
pub fn state_name(code: u8) -> &'static str {
    match code {
        0 => "disarmed",
        1 => "armed",
        2 => "flying",
        3 => "landing",
        4 => "fault",
        _ => "unknown",
    }
}

/// Appends `s` as a JSON string: as it is where nothing needs escaping (the channels' own
/// names), else escaped by serde_json.
fn push_string(out: &mut String, s: &str) {
    if s.chars().any(|c| c == '"' || c == '\\' || c.is_control()) {
        out.push_str(&serde_json::Value::from(s).to_string());
    } else {
        out.push('"');
        out.push_str(s);
        out.push('"');
    }
}

/// JSON text of one object, keys in the order written.
struct Object {
    text: String,
    empty: bool,
}

impl Object {
    fn new() -> Self {
        Object {
            text: String::from("{"),
            empty: true,
        }
    }
    fn key(&mut self, key: &str) -> &mut String {
        if !self.empty {
            self.text.push(',');
        }
        self.empty = false;
        push_string(&mut self.text, key);
        self.text.push(':');
        &mut self.text
    }
    fn raw(&mut self, key: &str, json: &str) {
        self.key(key).push_str(json);
    }
    fn string(&mut self, key: &str, s: &str) {
        push_string(self.key(key), s);
    }
    fn number(&mut self, key: &str, x: f64) {
        let out = self.key(key);
        match serde_json::Number::from_f64(x) {
            // Writing into a String cannot fail.
            Some(n) => {
                let _ = write!(out, "{n}");
            }
            None => out.push_str("null"),
        }
    }
    fn integer(&mut self, key: &str, n: impl std::fmt::Display) {
        let _ = write!(self.key(key), "{n}");
    }
    fn finish(mut self) -> String {
        self.text.push('}');
        self.text
    }
}

/// `{"type": TYPE, "description": DESCRIPTION}`.
fn property(json_type: &str, description: &str) -> String {
    let mut p = Object::new();
    p.string("type", json_type);
    p.string("description", description);
    p.finish()
}

impl<T: Stamped> Channel<T> {
    /// The JSON Schema of the messages (`"type": "object"`, every property with a `type`
    /// and a `description` with its unit), as text.
    pub fn schema(&self) -> String {
        let mut props = Object::new();
        let mut stamp = Object::new();
        stamp.raw(
            "sec",
            &property("integer", "whole seconds of the loop time, s"),
        );
        stamp.raw(
            "nsec",
            &property("integer", "nanoseconds of the loop time past sec, ns"),
        );
        let mut timestamp = Object::new();
        timestamp.string("type", "object");
        timestamp.string(
            "description",
            "loop time of the tick (Foxglove time), rounded to the ns",
        );
        timestamp.raw("properties", &stamp.finish());
        props.raw("timestamp", &timestamp.finish());
        props.raw("tick", &property("integer", "tick number from 0"));
        props.raw(
            "time_s",
            &property("number", "loop time at the tick's deadline, s"),
        );
        for f in self.fields {
            props.raw(f.name, &property(f.get.json_type(), f.description));
        }
        let mut schema = Object::new();
        schema.string("title", self.schema_name);
        schema.string("description", self.description);
        schema.string("type", "object");
        schema.raw("properties", &props.finish());
        schema.finish()
    }

    /// The message of `record` on this channel as JSON text, or `None` where the channel has
    /// none for it ([`Channel::publishes`]).
    pub fn message(&self, record: &T) -> Option<String> {
        if !(self.publishes)(record) {
            return None;
        }
        let ns = log_time_ns(record.time_s());
        let mut stamp = Object::new();
        stamp.integer("sec", ns / 1_000_000_000);
        stamp.integer("nsec", ns % 1_000_000_000);
        let mut m = Object::new();
        m.raw("timestamp", &stamp.finish());
        m.integer("tick", record.tick());
        m.number("time_s", record.time_s());
        for f in self.fields {
            match f.get {
                Getter::Number(get) => m.number(f.name, get(record)),
                Getter::Unsigned(get) => m.integer(f.name, get(record)),
                Getter::Signed(get) => m.integer(f.name, get(record)),
                Getter::Boolean(get) => m.raw(f.name, if get(record) { "true" } else { "false" }),
                Getter::Text(get) => m.string(f.name, get(record)),
            }
        }
        Some(m.finish())
    }
}

const fn number(
    name: &'static str,
    description: &'static str,
    get: fn(&TickRecord) -> f64,
) -> Field<TickRecord> {
    Field {
        name,
        description,
        get: Getter::Number(get),
    }
}

const fn unsigned(
    name: &'static str,
    description: &'static str,
    get: fn(&TickRecord) -> u64,
) -> Field<TickRecord> {
    Field {
        name,
        description,
        get: Getter::Unsigned(get),
    }
}

const fn boolean(
    name: &'static str,
    description: &'static str,
    get: fn(&TickRecord) -> bool,
) -> Field<TickRecord> {
    Field {
        name,
        description,
        get: Getter::Boolean(get),
    }
}

fn always<T>(_: &T) -> bool {
    true
}

fn truth_known(t: &TickRecord) -> bool {
    t.truth.iter().any(|x| !x.is_nan())
}

/// `/heli/measured`: the angles as measured, and the raw encoder counts.
pub const MEASURED: Channel<TickRecord> = Channel {
    topic: "/heli/measured",
    schema_name: "heli.Measured",
    description: "angles measured by the encoders, after conversion and offsets",
    fields: &[
        number("p", "pitch, measured, rad", |t| t.measured[0]),
        number("e", "elevation, measured, rad", |t| t.measured[1]),
        number("lambda", "travel, measured, rad", |t| t.measured[2]),
        Field {
            name: "counts_travel",
            description: "travel encoder, counts",
            get: Getter::Signed(|t| i64::from(t.counts[0])),
        },
        Field {
            name: "counts_pitch",
            description: "pitch encoder, counts",
            get: Getter::Signed(|t| i64::from(t.counts[1])),
        },
        Field {
            name: "counts_elevation",
            description: "elevation encoder, counts",
            get: Getter::Signed(|t| i64::from(t.counts[2])),
        },
    ],
    publishes: always,
};

/// `/heli/estimate`: the estimator's state.
pub const ESTIMATE: Channel<TickRecord> = Channel {
    topic: "/heli/estimate",
    schema_name: "heli.Estimate",
    description: "the estimated state the controller flies on",
    fields: &[
        number("p", "pitch, estimated, rad", |t| t.estimate[0]),
        number("p_dot", "pitch rate, estimated, rad/s", |t| t.estimate[1]),
        number("e", "elevation, estimated, rad", |t| t.estimate[2]),
        number("e_dot", "elevation rate, estimated, rad/s", |t| {
            t.estimate[3]
        }),
        number("lambda", "travel, estimated, rad", |t| t.estimate[4]),
        number("lambda_dot", "travel rate, estimated, rad/s", |t| {
            t.estimate[5]
        }),
    ],
    publishes: always,
};

/// `/heli/truth`: the simulated rig's true state; no message where it is unknown.
pub const TRUTH: Channel<TickRecord> = Channel {
    topic: "/heli/truth",
    schema_name: "heli.Truth",
    description: "true state of the simulated rig (no messages from a real rig)",
    fields: &[
        number("p", "pitch, true, rad", |t| t.truth[0]),
        number("p_dot", "pitch rate, true, rad/s", |t| t.truth[1]),
        number("e", "elevation, true, rad", |t| t.truth[2]),
        number("e_dot", "elevation rate, true, rad/s", |t| t.truth[3]),
        number("lambda", "travel, true, rad", |t| t.truth[4]),
        number("lambda_dot", "travel rate, true, rad/s", |t| t.truth[5]),
    ],
    publishes: truth_known,
};

/// `/heli/reference`: what the controller is asked to track.
pub const REFERENCE: Channel<TickRecord> = Channel {
    topic: "/heli/reference",
    schema_name: "heli.Reference",
    description: "references of the controller",
    fields: &[
        number("p_ref", "pitch reference, rad", |t| t.reference[0]),
        number("e_dot_ref", "elevation-rate reference, rad/s", |t| {
            t.reference[1]
        }),
        number(
            "e_ref",
            "elevation reference of the angle loop, rad (null when the angle loop is off)",
            |t| t.reference[2],
        ),
        number("lambda_dot_ref", "travel-rate reference, rad/s", |t| {
            t.reference[3]
        }),
    ],
    publishes: always,
};

/// `/heli/integrators`: the controller's integrators.
pub const INTEGRATORS: Channel<TickRecord> = Channel {
    topic: "/heli/integrators",
    schema_name: "heli.Integrators",
    description: "integrator states of the controller",
    fields: &[
        number(
            "gamma",
            "integrator of the pitch error (LQR-I), rad s; the elevation PID's integral with PID",
            |t| t.integrators[0],
        ),
        number(
            "zeta",
            "integrator of the elevation-rate error (LQR-I), rad; 0 with PID",
            |t| t.integrators[1],
        ),
    ],
    publishes: always,
};

/// `/heli/motors`: the controller's output and the motor commands.
pub const MOTORS: Channel<TickRecord> = Channel {
    topic: "/heli/motors",
    schema_name: "heli.Motors",
    description: "controller output and motor commands",
    fields: &[
        number(
            "V_s",
            "sum voltage, controller output before saturation, V",
            |t| t.v_s,
        ),
        number(
            "V_d",
            "difference voltage, controller output before saturation, V",
            |t| t.v_d,
        ),
        number(
            "V_f",
            "front motor, as commanded after saturation, V",
            |t| t.v_f,
        ),
        number("V_b", "back motor, as commanded after saturation, V", |t| {
            t.v_b
        }),
        boolean("saturated", "a motor command was clipped this tick", |t| {
            t.flags & flags::SATURATED != 0
        }),
    ],
    publishes: always,
};

/// `/heli/supervisor`: the supervisor's state and the tick's flags.
pub const SUPERVISOR: Channel<TickRecord> = Channel {
    topic: "/heli/supervisor",
    schema_name: "heli.Supervisor",
    description: "supervisor state and the tick's flags",
    fields: &[
        unsigned(
            "state",
            "supervisor state code (0 disarmed, 1 armed, 2 flying, 3 landing, 4 fault)",
            |t| u64::from(t.state),
        ),
        Field {
            name: "state_name",
            description: "supervisor state name",
            get: Getter::Text(|t| state_name(t.state)),
        },
        unsigned(
            "flags",
            "tick flags, bits (docs/protocol.md and heli_telemetry::flags)",
            |t| u64::from(t.flags),
        ),
        boolean("saturated", "a motor command was clipped", |t| {
            t.flags & flags::SATURATED != 0
        }),
        boolean(
            "non_finite",
            "the controller produced a non-finite value; the motors got 0 V",
            |t| t.flags & flags::NON_FINITE != 0,
        ),
        boolean("hal_error", "the rig read or write failed", |t| {
            t.flags & flags::HAL_ERROR != 0
        }),
        boolean(
            "integrators_held",
            "the integrators were held (anti-windup)",
            |t| t.flags & flags::INTEGRATORS_HELD != 0,
        ),
        boolean(
            "elevation_hold",
            "the elevation reference came from the elevation-angle loop",
            |t| t.flags & flags::ELEVATION_HOLD != 0,
        ),
        boolean(
            "deadline_missed",
            "the tick's deadline was missed (real-time runs)",
            |t| t.flags & flags::DEADLINE_MISSED != 0,
        ),
    ],
    publishes: always,
};

/// `/heli/timing`: how long the tick's stages took.
pub const TIMING: Channel<TickRecord> = Channel {
    topic: "/heli/timing",
    schema_name: "heli.Timing",
    description: "the tick's wake-up latency and stage times (all 0 in lockstep simulation)",
    fields: &[
        unsigned(
            "wake_latency_ns",
            "wake-up latency past the deadline, ns",
            |t| u64::from(t.timing_ns[0]),
        ),
        unsigned("read_ns", "reading the rig, ns", |t| {
            u64::from(t.timing_ns[1])
        }),
        unsigned("estimate_ns", "the estimator, ns", |t| {
            u64::from(t.timing_ns[2])
        }),
        unsigned("control_ns", "the controller, ns", |t| {
            u64::from(t.timing_ns[3])
        }),
        unsigned("write_ns", "writing the motor commands, ns", |t| {
            u64::from(t.timing_ns[4])
        }),
    ],
    publishes: always,
};

/// Every channel of a tick record, in the order a tick's messages are written.
pub const TICK_CHANNELS: [Channel<TickRecord>; 8] = [
    MEASURED,
    ESTIMATE,
    TRUTH,
    REFERENCE,
    INTEGRATORS,
    MOTORS,
    SUPERVISOR,
    TIMING,
];

/// `/heli/events`: the log's events, one message each.
pub const EVENTS: Channel<EventRecord> = Channel {
    topic: "/heli/events",
    schema_name: "heli.Event",
    description: "events of the run: state transitions, faults, scenario phases, dropped records, the end",
    fields: &[
        Field {
            name: "event",
            description: "kind: transition, fault, dropout, phase or end",
            get: Getter::Text(|e| e.kind.as_str()),
        },
        Field {
            name: "detail",
            description: "the new state (transition), the fault, the phase, the end's reason",
            get: Getter::Text(|e| e.detail.as_str()),
        },
        Field {
            name: "value",
            description: "state code (transition), records dropped (dropout), longest stall of the loop in s (end), else 0",
            get: Getter::Number(|e| e.value),
        },
    ],
    publishes: always,
};

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn parse(text: &str) -> Value {
        serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
    }

    fn all_schemas() -> Vec<(&'static str, String)> {
        let mut v: Vec<_> = TICK_CHANNELS
            .iter()
            .map(|c| (c.topic, c.schema()))
            .collect();
        v.push((EVENTS.topic, EVENTS.schema()));
        v
    }

    #[test]
    fn a_non_finite_float_is_null_and_a_finite_one_a_number() {
        let mut t = TickRecord {
            tick: 7,
            time_s: 0.007,
            v_f: f64::INFINITY,
            v_b: f64::NEG_INFINITY,
            v_s: -0.0,
            ..TickRecord::default()
        };
        t.reference = [0.25, 0.0, f64::NAN, 0.5];
        t.measured[0] = f64::NAN;
        let reference = parse(&REFERENCE.message(&t).unwrap());
        assert_eq!(reference["e_ref"], Value::Null);
        assert_eq!(reference["p_ref"].as_f64(), Some(0.25));
        assert_eq!(reference["lambda_dot_ref"].as_f64(), Some(0.5));
        let motors = parse(&MOTORS.message(&t).unwrap());
        assert_eq!(motors["V_f"], Value::Null);
        assert_eq!(motors["V_b"], Value::Null);
        let v_s = motors["V_s"].as_f64().unwrap();
        assert_eq!(v_s.to_bits(), (-0.0f64).to_bits());
        assert_eq!(parse(&MEASURED.message(&t).unwrap())["p"], Value::Null);
        // An event's value likewise.
        let e = EventRecord {
            tick: 1,
            time_s: f64::NAN,
            kind: "end".into(),
            detail: "x".into(),
            value: f64::NAN,
        };
        let m = parse(&EVENTS.message(&e).unwrap());
        assert_eq!(m["value"], Value::Null);
        assert_eq!(m["time_s"], Value::Null);
        assert_eq!(m["timestamp"]["sec"], 0);
    }

    #[test]
    fn truth_is_published_only_where_it_is_known() {
        let real = TickRecord::default();
        assert!(real.truth.iter().all(|x| x.is_nan()));
        assert_eq!(TRUTH.message(&real), None);
        let mut partly = real;
        partly.truth[2] = 0.1;
        let m = parse(&TRUTH.message(&partly).unwrap());
        assert_eq!(m["e"].as_f64(), Some(0.1));
        assert_eq!(m["p"], Value::Null);
        for c in TICK_CHANNELS.iter().filter(|c| c.topic != TRUTH.topic) {
            assert!(c.message(&real).is_some(), "{}", c.topic);
        }
    }

    #[test]
    fn floats_read_back_bit_for_bit() {
        // Awkward values and a spread of bit patterns (a fixed LCG), each through a message.
        let mut values = vec![
            0.1,
            -0.0,
            1e-7,
            f64::MIN_POSITIVE,
            f64::MIN_POSITIVE / 3.0,
            f64::from_bits(1),
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            1.0 / 3.0,
            123_456_789.123_456_79,
        ];
        let mut x: u64 = 0x2545_f491_4f6c_dd1d;
        while values.len() < 5000 {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let v = f64::from_bits(x);
            if v.is_finite() {
                values.push(v);
            }
        }
        for v in values {
            let t = TickRecord {
                v_f: v,
                ..TickRecord::default()
            };
            let m = parse(&MOTORS.message(&t).unwrap());
            let back = m["V_f"].as_f64().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v:e}");
        }
    }

    #[test]
    fn every_schema_describes_every_field_of_its_messages() {
        let mut t = TickRecord {
            tick: 12,
            time_s: 1.5,
            truth: [0.0; 6],
            flags: flags::SATURATED | flags::DEADLINE_MISSED,
            state: 2,
            counts: [-3, 4, 5],
            ..TickRecord::default()
        };
        t.timing_ns = [1, 2, 3, 4, 5];
        // Every float finite: nulls are the other test's.
        t.reference[2] = 0.1;
        let e = EventRecord {
            tick: 3,
            time_s: 0.003,
            kind: "fault".into(),
            detail: "a \"quoted\"\nline, \\ and \u{7f} é".into(),
            value: 0.0,
        };
        let mut messages: Vec<String> = TICK_CHANNELS
            .iter()
            .map(|c| c.message(&t).unwrap())
            .collect();
        messages.push(EVENTS.message(&e).unwrap());
        let mut topics = Vec::new();
        for ((topic, schema), message) in all_schemas().into_iter().zip(messages) {
            assert!(!topics.contains(&topic), "{topic} twice");
            topics.push(topic);
            assert!(topic.starts_with("/heli/"));
            let schema = parse(&schema);
            let message = parse(&message);
            assert_eq!(schema["type"], "object", "{topic}");
            let props = schema["properties"].as_object().unwrap();
            let fields = message.as_object().unwrap();
            let mut keys: Vec<_> = fields.keys().collect();
            let mut described: Vec<_> = props.keys().collect();
            keys.sort();
            described.sort();
            assert_eq!(keys, described, "{topic}");
            for (name, p) in props {
                let ty = p["type"].as_str().unwrap();
                assert!(
                    !p["description"].as_str().unwrap().is_empty(),
                    "{topic} {name}"
                );
                let v = &fields[name];
                let fits = match ty {
                    "number" => v.is_number(),
                    "integer" => v.is_i64() || v.is_u64(),
                    "boolean" => v.is_boolean(),
                    "string" => v.is_string(),
                    "object" => v.is_object(),
                    _ => false,
                };
                assert!(fits, "{topic} {name}: {v} is not {ty}");
            }
        }
        let m = parse(&SUPERVISOR.message(&t).unwrap());
        assert_eq!(m["state_name"], "flying");
        assert_eq!(m["saturated"], true);
        assert_eq!(m["deadline_missed"], true);
        assert_eq!(m["hal_error"], false);
        assert_eq!(m["flags"], 33);
        let m = parse(&MEASURED.message(&t).unwrap());
        assert_eq!(m["counts_travel"], -3);
        assert_eq!(m["timestamp"]["sec"], 1);
        assert_eq!(m["timestamp"]["nsec"], 500_000_000);
        assert_eq!(m["tick"], 12);
        let m = parse(&EVENTS.message(&e).unwrap());
        assert_eq!(m["detail"], "a \"quoted\"\nline, \\ and \u{7f} é");
        assert_eq!(m["event"], "fault");
    }

    #[test]
    fn log_times_are_rounded_nanoseconds() {
        assert_eq!(log_time_ns(0.0), 0);
        assert_eq!(log_time_ns(0.001), 1_000_000);
        // 0.001 * 3 is 0.003000000000000000062...: still 3 ms.
        assert_eq!(log_time_ns(3.0 * 0.001), 3_000_000);
        assert_eq!(log_time_ns(12.345_678_9), 12_345_678_900);
        assert_eq!(log_time_ns(-1.0), 0);
        assert_eq!(log_time_ns(f64::NAN), 0);
        assert_eq!(log_time_ns(f64::INFINITY), u64::MAX);
    }
}
