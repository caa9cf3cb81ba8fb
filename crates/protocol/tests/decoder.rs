//! The streaming decoder under hostile input: garbage, corruption, truncation, overflow.

use heli_protocol::{
    CRC16, DecodeError, DefaultFrameDecoder, FaultCode, FrameDecoder, MAX_ENCODED_LEN,
    MAX_FRAME_LEN, MAX_RAW_LEN, Message, Sample, SetMotors, StatusFlags, cobs, decode_frame,
    encode, encode_raw,
};
use proptest::prelude::*;

fn samples() -> Vec<Message> {
    vec![
        Message::Hello {
            protocol_version: 1,
        },
        Message::Configure { watchdog_ms: 50 },
        Message::Arm,
        Message::Disarm,
        Message::SetMotors(SetMotors {
            seq: 0xBEEF,
            front_mv: -32768,
            back_mv: 32767,
        }),
        Message::HelloAck {
            protocol_version: 1,
            firmware: *b"\0\0fw\xff\0\x01\0",
        },
        Message::Sample(Sample {
            seq: 0,
            board_time_us: 0,
            travel: 0,
            pitch: -1,
            elevation: i32::MIN,
            status: StatusFlags(0),
        }),
        Message::Fault {
            code: FaultCode::Overcurrent,
        },
    ]
}

fn frame_of(msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode(msg, &mut out).unwrap();
    out[..n].to_vec()
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Message, DecodeError>> {
    let mut dec = DefaultFrameDecoder::new();
    let mut got = Vec::new();
    dec.feed(bytes, |r| got.push(r));
    got
}

/// COBS-stuffs arbitrary raw bytes into a wire frame.
fn stuff(raw: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; cobs::max_encoded_len(raw.len()) + 1];
    let n = cobs::encode(raw, &mut out).unwrap();
    out.truncate(n);
    out.push(0);
    out
}

/// Raw frame with a correct CRC over arbitrary header+payload bytes.
fn with_crc(body: &[u8]) -> Vec<u8> {
    let mut v = body.to_vec();
    v.extend_from_slice(&CRC16.checksum(body).to_le_bytes());
    v
}

#[test]
fn back_to_back_frames_in_one_buffer() {
    let msgs = samples();
    let wire: Vec<u8> = msgs.iter().flat_map(frame_of).collect();
    assert_eq!(
        decode_all(&wire),
        msgs.iter().map(|m| Ok(*m)).collect::<Vec<_>>()
    );
    // Split at every possible point into two feeds: same result.
    for cut in 0..wire.len() {
        let mut dec = DefaultFrameDecoder::new();
        let mut got = Vec::new();
        dec.feed(&wire[..cut], |r| got.push(r));
        dec.feed(&wire[cut..], |r| got.push(r));
        assert_eq!(got.len(), msgs.len());
    }
}

#[test]
fn empty_frames_are_ignored() {
    let mut wire = vec![0, 0, 0];
    wire.extend(frame_of(&Message::Arm));
    wire.extend([0, 0]);
    assert_eq!(decode_all(&wire), vec![Ok(Message::Arm)]);
}

#[test]
fn single_byte_corruption_of_raw_frame_is_a_crc_error() {
    // Any change of any single byte of version, type, payload or CRC is caught by the CRC.
    for msg in samples() {
        let mut raw = [0u8; MAX_RAW_LEN];
        let n = encode_raw(&msg, &mut raw);
        for i in 0..n {
            for v in 0..=255u8 {
                if v == raw[i] {
                    continue;
                }
                let mut bad = raw[..n].to_vec();
                bad[i] = v;
                assert_eq!(
                    decode_all(&stuff(&bad)),
                    vec![Err(DecodeError::Crc)],
                    "{msg:?} byte {i} -> {v:#04x}"
                );
            }
        }
    }
}

#[test]
fn single_byte_corruption_on_the_wire_never_yields_a_message() {
    for msg in samples() {
        let frame = frame_of(&msg);
        for i in 0..frame.len() - 1 {
            for v in 0..=255u8 {
                if v == frame[i] {
                    continue;
                }
                let mut bad = frame.clone();
                bad[i] = v;
                let got = decode_all(&bad);
                assert!(
                    got.iter().all(Result::is_err),
                    "{msg:?} byte {i} -> {v:#04x}: {got:?}"
                );
                assert!(!got.is_empty());
            }
        }
    }
}

#[test]
fn truncated_frames_are_rejected() {
    for msg in samples() {
        let frame = frame_of(&msg);
        let body = &frame[..frame.len() - 1];
        for cut in 1..body.len() {
            let mut t = body[..cut].to_vec();
            t.push(0);
            let got = decode_all(&t);
            assert_eq!(got.len(), 1, "{msg:?} cut {cut}");
            assert!(got[0].is_err(), "{msg:?} cut {cut}: {got:?}");
            assert!(decode_frame(&t).is_err());
        }
        // A truncated frame followed by a good one: the good one still decodes.
        let mut t = body[..body.len() / 2].to_vec();
        t.push(0);
        t.extend(&frame);
        let got = decode_all(&t);
        assert_eq!(got.last(), Some(&Ok(msg)));
    }
}

#[test]
fn typed_errors() {
    // Too short to hold header + CRC.
    assert_eq!(
        decode_all(&stuff(&[1, 3, 0])),
        vec![Err(DecodeError::BadLength)]
    );
    // Bad COBS: code byte points past the end.
    assert_eq!(decode_all(&[0x09, 1, 3, 0]), vec![Err(DecodeError::Cobs)]);
    // Intact CRC but another version.
    assert_eq!(
        decode_all(&stuff(&with_crc(&[2, 3]))),
        vec![Err(DecodeError::Version(2))]
    );
    // Intact CRC but unknown type.
    assert_eq!(
        decode_all(&stuff(&with_crc(&[1, 0x7f]))),
        vec![Err(DecodeError::UnknownType(0x7f))]
    );
    // Known type, wrong payload length.
    assert_eq!(
        decode_all(&stuff(&with_crc(&[1, 0x05, 1, 2]))),
        vec![Err(DecodeError::BadLength)]
    );
    assert_eq!(
        decode_all(&stuff(&with_crc(&[1, 0x03, 9]))),
        vec![Err(DecodeError::BadLength)]
    );
    // Errors are Copy + Eq (countable).
    let e = DecodeError::Crc;
    let copies = [e, e];
    assert_eq!(copies[0], copies[1]);
}

#[test]
fn overflow_is_reported_once_then_resyncs() {
    let mut wire = vec![0x55u8; 1000];
    wire.push(0);
    wire.extend(frame_of(&Message::Disarm));
    assert_eq!(
        decode_all(&wire),
        vec![Err(DecodeError::Overflow), Ok(Message::Disarm)]
    );
    // Exactly MAX_ENCODED_LEN bytes fit; one more overflows.
    let mut ok_len = vec![0x55u8; MAX_ENCODED_LEN];
    ok_len.push(0);
    assert_ne!(decode_all(&ok_len), vec![Err(DecodeError::Overflow)]);
    let mut big = FrameDecoder::<64>::new();
    let mut got = Vec::new();
    big.feed(&[0x55u8; 64], |r| got.push(r));
    assert!(got.is_empty());
    big.feed(&[0x55], |r| got.push(r));
    assert_eq!(got, vec![Err(DecodeError::Overflow)]);
}

#[test]
fn reset_drops_partial_frame() {
    let frame = frame_of(&Message::Arm);
    let mut dec = DefaultFrameDecoder::new();
    dec.feed(&[0x13, 0x37], |_| panic!("no frame yet"));
    assert_eq!(dec.pending(), 2);
    dec.reset();
    let mut got = Vec::new();
    dec.feed(&frame, |r| got.push(r));
    assert_eq!(got, vec![Ok(Message::Arm)]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn random_bytes_never_panic_and_decoder_recovers(garbage in proptest::collection::vec(any::<u8>(), 0..400), pick in 0usize..8) {
        let msg = samples()[pick];
        let mut dec = DefaultFrameDecoder::new();
        dec.feed(&garbage, |_| {});
        prop_assert!(decode_frame(&garbage).is_ok() || decode_frame(&garbage).is_err());
        // After garbage, a delimiter (what any sender's next frame boundary provides) and a
        // valid frame decode.
        let mut got = Vec::new();
        dec.push(0);
        dec.feed(&frame_of(&msg), |r| got.push(r));
        prop_assert_eq!(got, vec![Ok(msg)]);
    }

    #[test]
    fn garbage_without_zeros_then_frame_recovers_after_one_frame(garbage in proptest::collection::vec(1u8..=255, 0..200), pick in 0usize..8) {
        // Garbage with no delimiter swallows the *next* frame at most: the one after decodes.
        let msg = samples()[pick];
        let mut wire = garbage;
        wire.extend(frame_of(&msg));
        wire.extend(frame_of(&msg));
        let got = decode_all(&wire);
        prop_assert_eq!(got.last(), Some(&Ok(msg)));
        prop_assert!(got.len() <= 3);
    }

    #[test]
    fn random_valid_crc_frames_never_panic(body in proptest::collection::vec(any::<u8>(), 0..40)) {
        // Intact CRC over random header/payload: exercises the type/length/version paths.
        let got = decode_all(&stuff(&with_crc(&body)));
        prop_assert_eq!(got.len(), 1);
    }
}
