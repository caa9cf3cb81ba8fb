//! Any byte stream: the decoder never panics, and every message it yields re-encodes to a
//! frame that decodes to the same message.
#![no_main]

use heli_protocol::{DefaultFrameDecoder, FrameDecoder, MAX_FRAME_LEN, decode_frame, encode};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut dec = DefaultFrameDecoder::new();
    let mut big = FrameDecoder::<256>::new();
    let mut small_msgs = 0usize;
    let mut big_msgs = 0usize;
    dec.feed(data, |r| {
        if let Ok(msg) = r {
            small_msgs += 1;
            let mut out = [0u8; MAX_FRAME_LEN];
            let n = encode(&msg, &mut out).expect("MAX_FRAME_LEN suffices");
            assert_eq!(decode_frame(&out[..n]), Ok(msg));
        }
    });
    big.feed(data, |r| big_msgs += usize::from(r.is_ok()));
    // A larger buffer only changes which oversize frames are reported as Overflow.
    assert_eq!(small_msgs, big_msgs);
    let _ = decode_frame(data);
    for chunk in data.split(|&b| b == 0) {
        let _ = decode_frame(chunk);
    }
});
