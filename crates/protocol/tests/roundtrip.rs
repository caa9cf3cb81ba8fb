//! Property tests: every message survives encode -> decode with arbitrary field values.

use heli_protocol::{
    DefaultFrameDecoder, FaultCode, MAX_FRAME_LEN, Message, PROTOCOL_VERSION, Sample, SetMotors,
    StatusFlags, decode_frame, encode,
};
use proptest::prelude::*;

fn any_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        any::<u8>().prop_map(|protocol_version| Message::Hello { protocol_version }),
        any::<u16>().prop_map(|watchdog_ms| Message::Configure { watchdog_ms }),
        Just(Message::Arm),
        Just(Message::Disarm),
        (any::<u16>(), any::<i16>(), any::<i16>()).prop_map(|(seq, front_mv, back_mv)| {
            Message::SetMotors(SetMotors {
                seq,
                front_mv,
                back_mv,
            })
        }),
        (any::<u8>(), any::<[u8; 8]>()).prop_map(|(protocol_version, firmware)| {
            Message::HelloAck {
                protocol_version,
                firmware,
            }
        }),
        (
            any::<u16>(),
            any::<u32>(),
            any::<i32>(),
            any::<i32>(),
            any::<i32>(),
            any::<u16>()
        )
            .prop_map(|(seq, board_time_us, travel, pitch, elevation, status)| {
                Message::Sample(Sample {
                    seq,
                    board_time_us,
                    travel,
                    pitch,
                    elevation,
                    status: StatusFlags(status),
                })
            }),
        any::<u8>().prop_map(|c| Message::Fault {
            code: FaultCode::from_u8(c)
        }),
    ]
}

fn frame_of(msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode(msg, &mut out).expect("MAX_FRAME_LEN suffices");
    out[..n].to_vec()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn roundtrip_every_message(msg in any_message()) {
        let frame = frame_of(&msg);
        prop_assert!(frame.len() <= MAX_FRAME_LEN);
        prop_assert_eq!(frame.last(), Some(&0));
        prop_assert!(!frame[..frame.len() - 1].contains(&0), "COBS body has no zero");
        prop_assert_eq!(decode_frame(&frame), Ok(msg));
        let mut dec = DefaultFrameDecoder::new();
        let mut got = Vec::new();
        dec.feed(&frame, |r| got.push(r));
        prop_assert_eq!(got, vec![Ok(msg)]);
        prop_assert_eq!(dec.pending(), 0);
    }

    #[test]
    fn roundtrip_streams_of_messages(msgs in proptest::collection::vec(any_message(), 0..20)) {
        let wire: Vec<u8> = msgs.iter().flat_map(frame_of).collect();
        let mut dec = DefaultFrameDecoder::new();
        let mut got = Vec::new();
        dec.feed(&wire, |r| got.push(r.unwrap()));
        prop_assert_eq!(got, msgs);
    }

    #[test]
    fn encode_fails_cleanly_on_short_buffers(msg in any_message(), len in 0usize..MAX_FRAME_LEN) {
        let needed = frame_of(&msg).len();
        let mut out = vec![0u8; len];
        let r = encode(&msg, &mut out);
        if len < needed {
            prop_assert!(r.is_err());
        } else {
            prop_assert_eq!(r, Ok(needed));
        }
    }

    #[test]
    fn from_volts_saturates_and_rounds(seq in any::<u16>(), f in -100.0f64..100.0, b in proptest::num::f64::ANY) {
        let m = SetMotors::from_volts(seq, f, b);
        prop_assert_eq!(m.seq, seq);
        let expect = (f * 1000.0).round().clamp(-32768.0, 32767.0);
        prop_assert_eq!(f64::from(m.front_mv), expect);
        prop_assert!((m.front_volts() - f).abs() <= 0.0005 + 1e-12 || f.abs() > 32.767);
        if b.is_nan() {
            prop_assert_eq!(m.back_mv, 0);
        }
    }
}

#[test]
fn header_carries_protocol_version() {
    // Wire frame: [cobs code, version, type, ...]; all our headers are non-zero.
    let frame = frame_of(&Message::Arm);
    assert_eq!(frame[1], PROTOCOL_VERSION);
}
