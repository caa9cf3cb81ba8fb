use super::*;
use proptest::prelude::*;

fn ch(c: &[u32]) -> Channels {
    Channels::new(c).unwrap()
}

/// One of every request, with full and empty lists.
fn samples() -> Vec<Request> {
    let three = ch(&[0, 1, 2]);
    let sixteen = ch(&[7; MAX_CHANNELS]);
    let f = |c: &Channels, v: f64| per_channel(c, &vec![v; c.len()]).unwrap();
    let i = |c: &Channels, v: i32| per_channel(c, &vec![v; c.len()]).unwrap();
    vec![
        Request::Open {
            card_type: Text::new("q8_usb").unwrap(),
        },
        Request::Open {
            card_type: Text::new(&"x".repeat(MAX_TEXT)).unwrap(),
        },
        Request::SetCardSpecificOptions {
            options: Text::new("update_rate=normal").unwrap(),
        },
        Request::SetAnalogOutputRanges {
            channels: sixteen,
            min_v: f(&sixteen, -10.0),
            max_v: f(&sixteen, 10.0),
        },
        Request::SetEncoderQuadratureMode {
            channels: three,
            modes: i(&three, 4),
        },
        Request::SetEncoderCounts {
            channels: three,
            counts: i(&three, -123_456),
        },
        Request::ReadEncoder { channels: three },
        Request::ReadEncoder {
            channels: Channels::default(),
        },
        Request::WriteAnalog {
            channels: ch(&[0, 1]),
            volts: f(&ch(&[0, 1]), 2.5),
        },
        Request::ReadWrite {
            encoders: three,
            analog: ch(&[0, 1]),
            volts: f(&ch(&[0, 1]), -1.25),
        },
        Request::WatchdogSetAnalogExpirationState {
            channels: ch(&[0, 1]),
            volts: f(&ch(&[0, 1]), 0.0),
        },
        Request::WatchdogStart { timeout_s: 0.1 },
        Request::WatchdogReload,
        Request::WatchdogIsExpired,
        Request::WatchdogClear,
        Request::WatchdogStop,
        Request::TaskCreateEncoderReader {
            samples_in_buffer: 1000,
            channels: three,
        },
        Request::TaskStart {
            clock: -1,
            frequency_hz: 500.0,
            num_samples: u32::MAX,
        },
        Request::TaskReadEncoder { num_samples: 1 },
        Request::TaskStop,
        Request::TaskDelete,
        Request::Close,
    ]
}

fn encoded() -> Vec<Vec<u8>> {
    samples()
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let mut buf = [0u8; MAX_FRAME];
            let n = encode_request(k as u16, r, &mut buf).unwrap();
            buf[..n].to_vec()
        })
        .collect()
}

#[test]
fn every_request_round_trips_with_its_sequence_number() {
    let reqs = samples();
    let ops: std::collections::HashSet<Op> = reqs.iter().map(Request::op).collect();
    assert_eq!(ops.len(), Op::ALL.len(), "a sample of every operation");
    for (k, (req, frame)) in reqs.iter().zip(encoded()).enumerate() {
        assert_eq!(decode_request(&frame), Ok((k as u16, *req)));
        assert!(frame.len() <= MAX_FRAME);
    }
}

#[test]
fn replies_round_trip_up_to_the_bound() {
    let mut buf = [0u8; MAX_FRAME];
    for n in [0usize, 1, 3, MAX_REPLY_COUNTS] {
        let mut r = Reply::new(if n == 0 { codes::WATCHDOG_EXPIRED } else { 1 });
        let v: Vec<i32> = (0..n as i32).map(|x| x * -7919).collect();
        r.set_counts(&v).unwrap();
        let len = encode_reply(Op::TaskReadEncoder, 42, &r, &mut buf).unwrap();
        let mut back = Reply::default();
        assert_eq!(
            decode_reply(&buf[..len], &mut back),
            Ok((Op::TaskReadEncoder, 42))
        );
        assert_eq!(back, r);
    }
    let mut r = Reply::default();
    assert_eq!(
        r.set_counts(&[0; MAX_REPLY_COUNTS + 1]),
        Err(WireError::TooLong)
    );
    assert_eq!(MAX_FRAME, HEADER_LEN + 6 + 4 * MAX_REPLY_COUNTS);
}

#[test]
fn bounds_are_enforced_when_building() {
    assert_eq!(
        Channels::new(&[0; MAX_CHANNELS + 1]).map(|_| ()),
        Err(WireError::TooLong)
    );
    assert_eq!(
        Text::new(&"y".repeat(MAX_TEXT + 1)).map(|_| ()),
        Err(WireError::TooLong)
    );
    assert_eq!(
        Text::from_bytes(&[0xff]).map(|_| ()),
        Err(WireError::BadText)
    );
    assert_eq!(per_channel(&ch(&[0, 1]), &[1.0]), Err(WireError::TooLong));
    let mut small = [0u8; 10];
    assert_eq!(
        encode_request(0, &samples()[0], &mut small),
        Err(WireError::BufferTooSmall)
    );
}

#[test]
fn a_garbage_peer_is_rejected_by_the_header() {
    assert_eq!(decode_header(b"GET / HT"), Err(WireError::BadMagic));
    assert_eq!(
        decode_header(&[b'Q', b'W', 9, 1, 0, 0, 0, 0]),
        Err(WireError::BadVersion(9))
    );
    assert_eq!(
        decode_header(&[b'Q', b'W', VERSION, 0, 0, 0, 0, 0]),
        Err(WireError::BadOp(0))
    );
    assert_eq!(
        decode_header(&[b'Q', b'W', VERSION, 1, 0, 0, 0xff, 0xff]),
        Err(WireError::BadLength)
    );
    assert_eq!(decode_header(b"QW"), Err(WireError::Truncated));
    // A channel count over the bound inside a well-formed header.
    let mut f = vec![b'Q', b'W', VERSION, Op::ReadEncoder as u8, 0, 0, 1, 0, 17];
    f[6] = 1;
    f.truncate(9);
    assert_eq!(decode_request(&f), Err(WireError::TooLong));
}

#[test]
fn truncations_extensions_and_every_single_byte_change_decode_without_panicking() {
    let mut reply = Reply::default();
    for frame in encoded() {
        for cut in 0..frame.len() {
            assert!(decode_request(&frame[..cut]).is_err(), "truncated at {cut}");
            let _ = decode_reply(&frame[..cut], &mut reply);
        }
        let mut longer = frame.clone();
        longer.push(0);
        assert!(decode_request(&longer).is_err());
        for pos in 0..frame.len() {
            for b in 0..=255u8 {
                let mut m = frame.clone();
                m[pos] = b;
                let _ = decode_request(&m);
                let _ = decode_reply(&m, &mut reply);
            }
        }
    }
}

#[test]
fn every_payload_of_up_to_two_bytes_after_a_valid_header_is_handled() {
    let mut reply = Reply::default();
    for op in Op::ALL {
        for n in 0..=2usize {
            let total = 1usize << (8 * n);
            for v in 0..total {
                let mut f = vec![b'Q', b'W', VERSION, op as u8, 0, 0, n as u8, 0];
                f.extend_from_slice(&(v as u32).to_le_bytes()[..n]);
                let _ = decode_request(&f);
                let _ = decode_reply(&f, &mut reply);
            }
        }
    }
}

#[test]
fn read_frame_reads_exactly_one_frame_and_rejects_garbage_after_the_header() {
    let frames = encoded();
    let mut stream: Vec<u8> = frames.concat();
    stream.extend_from_slice(b"garbage!more");
    let mut r = &stream[..];
    let mut buf = [0u8; MAX_FRAME];
    for f in &frames {
        let n = read_frame(&mut r, &mut buf).unwrap().unwrap();
        assert_eq!(&buf[..n], &f[..]);
    }
    assert_eq!(
        read_frame(&mut r, &mut buf).unwrap(),
        Err(WireError::BadMagic)
    );
    assert_eq!(r, b"more", "only the header of the garbage was consumed");
}

#[test]
fn every_code_has_its_own_text() {
    let texts: std::collections::HashSet<&str> =
        codes::ALL.iter().map(|&c| codes::message(c)).collect();
    assert_eq!(texts.len(), codes::ALL.len());
    assert!(codes::ALL.iter().all(|&c| c < 0));
    assert_eq!(codes::message(-1), "unknown error code");
    assert_eq!(codes::message(0), "success");
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut reply = Reply::default();
        let _ = decode_request(&bytes);
        let _ = decode_reply(&bytes, &mut reply);
        let _ = decode_header(&bytes);
    }

    #[test]
    fn random_payloads_behind_valid_headers_never_panic(
        op in 1u8..=20,
        payload in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let mut f = vec![b'Q', b'W', VERSION, op, 1, 2];
        f.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        f.extend_from_slice(&payload);
        let mut reply = Reply::default();
        if let Ok((seq, req)) = decode_request(&f) {
            // What decodes re-encodes to the same bytes.
            let mut buf = [0u8; MAX_FRAME];
            let n = encode_request(seq, &req, &mut buf).unwrap();
            prop_assert_eq!(&buf[..n], &f[..]);
        }
        let _ = decode_reply(&f, &mut reply);
    }
}
