//! The test vectors of `docs/protocol.md`, read from the document itself so the two can never
//! drift apart: every row of the "Test vectors" table must be listed here (by its exact label),
//! encode to exactly the documented bytes and decode back to the message.

use heli_protocol::{
    DefaultFrameDecoder, FaultCode, MAX_FRAME_LEN, MAX_RAW_LEN, Message, Sample, SetMotors,
    StatusFlags, decode_frame, decode_raw, encode, encode_raw,
};

const DOC: &str = include_str!("../../../docs/protocol.md");

/// The messages behind the document's labels (first column of the table).
const VECTORS: &[(&str, Message)] = &[
    (
        "Hello(protocol_version=1)",
        Message::Hello {
            protocol_version: 1,
        },
    ),
    (
        "Configure(watchdog_ms=50)",
        Message::Configure { watchdog_ms: 50 },
    ),
    ("Arm", Message::Arm),
    ("Disarm", Message::Disarm),
    (
        "SetMotors(seq=1, front=2500 mV, back=-100 mV)",
        Message::SetMotors(SetMotors {
            seq: 1,
            front_mv: 2500,
            back_mv: -100,
        }),
    ),
    (
        "HelloAck(protocol_version=1, firmware=\"heli-fw1\")",
        Message::HelloAck {
            protocol_version: 1,
            firmware: *b"heli-fw1",
        },
    ),
    (
        "Sample(seq=1, board_time_us=1000000, travel=-1234, pitch=56, elevation=-789, status=0x0015)",
        Message::Sample(Sample {
            seq: 1,
            board_time_us: 1_000_000,
            travel: -1234,
            pitch: 56,
            elevation: -789,
            status: StatusFlags(0x0015),
        }),
    ),
    (
        "Fault(code=Watchdog)",
        Message::Fault {
            code: FaultCode::Watchdog,
        },
    ),
    (
        "Fault(code=Other(0x42))",
        Message::Fault {
            code: FaultCode::Other(0x42),
        },
    ),
];

struct Row {
    label: String,
    raw: Vec<u8>,
    frame: Vec<u8>,
}

fn parse_hex(cell: &str) -> Vec<u8> {
    let cell = cell.trim().trim_matches('`');
    cell.split_whitespace()
        .map(|h| {
            u8::from_str_radix(h, 16)
                .unwrap_or_else(|e| panic!("bad hex byte {h:?} in {cell:?}: {e}"))
        })
        .collect()
}

/// Rows `| label | `raw hex` | `frame hex` |` of the table under `## Test vectors`.
fn doc_rows() -> Vec<Row> {
    let section = DOC
        .split("\n## Test vectors")
        .nth(1)
        .expect("docs/protocol.md has a '## Test vectors' section");
    let section = section.split("\n## ").next().unwrap_or(section);
    section
        .lines()
        .filter(|l| l.trim_start().starts_with('|') && l.contains('`'))
        .map(|l| {
            let cells: Vec<&str> = l
                .trim()
                .trim_matches('|')
                .split('|')
                .map(str::trim)
                .collect();
            assert_eq!(cells.len(), 3, "test-vector row needs 3 cells: {l}");
            Row {
                label: cells[0].to_string(),
                raw: parse_hex(cells[1]),
                frame: parse_hex(cells[2]),
            }
        })
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn actual(msg: &Message) -> (Vec<u8>, Vec<u8>) {
    let mut raw = [0u8; MAX_RAW_LEN];
    let n = encode_raw(msg, &mut raw);
    let mut frame = [0u8; MAX_FRAME_LEN];
    let m = encode(msg, &mut frame).unwrap();
    (raw[..n].to_vec(), frame[..m].to_vec())
}

#[test]
fn doc_lists_exactly_the_known_vectors() {
    let rows = doc_rows();
    let doc_labels: Vec<&str> = rows.iter().map(|r| r.label.as_str()).collect();
    let ours: Vec<&str> = VECTORS.iter().map(|(l, _)| *l).collect();
    if doc_labels != ours {
        let mut table = String::new();
        for (label, msg) in VECTORS {
            let (raw, frame) = actual(msg);
            table += &format!("| {label} | `{}` | `{}` |\n", hex(&raw), hex(&frame));
        }
        panic!("doc labels {doc_labels:?} != test labels {ours:?}; expected table rows:\n{table}");
    }
}

#[test]
fn doc_vectors_encode_exactly() {
    for row in doc_rows() {
        let (_, msg) = VECTORS
            .iter()
            .find(|(l, _)| *l == row.label)
            .expect("label known");
        let (raw, frame) = actual(msg);
        assert_eq!(hex(&raw), hex(&row.raw), "raw bytes of {}", row.label);
        assert_eq!(hex(&frame), hex(&row.frame), "wire frame of {}", row.label);
    }
}

#[test]
fn doc_vectors_decode_back() {
    let mut dec = DefaultFrameDecoder::new();
    for row in doc_rows() {
        let (_, msg) = VECTORS
            .iter()
            .find(|(l, _)| *l == row.label)
            .expect("label known");
        assert_eq!(decode_raw(&row.raw), Ok(*msg), "{}", row.label);
        assert_eq!(decode_frame(&row.frame), Ok(*msg), "{}", row.label);
        let mut got = Vec::new();
        dec.feed(&row.frame, |r| got.push(r));
        assert_eq!(got, vec![Ok(*msg)], "{}", row.label);
    }
}

#[test]
fn doc_states_crc_check_value() {
    assert!(DOC.contains("CRC-16/CCITT-FALSE"));
    assert!(DOC.contains("0x29B1"));
    assert_eq!(heli_protocol::CRC16.checksum(b"123456789"), 0x29B1);
}
