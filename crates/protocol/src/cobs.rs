//! Consistent Overhead Byte Stuffing (COBS), the framing under every protocol frame.
//!
//! The encoded form never contains `0x00`, so a `0x00` on the wire always ends a frame and a
//! receiver that starts listening mid-stream resynchronises at the next one. Both functions are
//! total: they return `None` instead of panicking on short buffers or malformed input.

/// Worst-case encoded length of `n` raw bytes (without the `0x00` delimiter).
#[must_use]
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// COBS-encodes `src` into `dst`, returning the encoded length (no delimiter is written).
///
/// Returns `None` when `dst` is shorter than [`max_encoded_len`]`(src.len())`.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    if dst.len() < max_encoded_len(src.len()) {
        return None;
    }
    let mut code_idx = 0;
    let mut out = 1;
    let mut code: u8 = 1;
    for &b in src {
        if b == 0 {
            *dst.get_mut(code_idx)? = code;
            code_idx = out;
            out += 1;
            code = 1;
        } else {
            *dst.get_mut(out)? = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                *dst.get_mut(code_idx)? = code;
                code_idx = out;
                out += 1;
                code = 1;
            }
        }
    }
    *dst.get_mut(code_idx)? = code;
    Some(out)
}

/// Decodes a COBS block (without its delimiter) in place, returning the decoded length; the
/// decoded bytes are `buf[..len]`.
///
/// Returns `None` if the block contains a `0x00` or a code byte points past its end.
pub fn decode_in_place(buf: &mut [u8]) -> Option<usize> {
    let n = buf.len();
    let mut read = 0;
    let mut write = 0;
    while read < n {
        let code = usize::from(*buf.get(read)?);
        if code == 0 {
            return None;
        }
        read += 1;
        let end = read + code - 1;
        if end > n {
            return None;
        }
        let block = buf.get(read..end)?;
        if block.contains(&0) {
            return None;
        }
        buf.copy_within(read..end, write);
        write += end - read;
        read = end;
        if code != 0xFF && read < n {
            *buf.get_mut(write)? = 0;
            write += 1;
        }
    }
    Some(write)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(raw: &[u8], encoded: &[u8]) {
        let mut buf = [0u8; 600];
        let n = encode(raw, &mut buf).unwrap();
        assert_eq!(&buf[..n], encoded);
        let m = decode_in_place(&mut buf[..n]).unwrap();
        assert_eq!(&buf[..m], raw);
    }

    #[test]
    fn cobs_known_vectors() {
        roundtrip(&[], &[0x01]);
        roundtrip(&[0x00], &[0x01, 0x01]);
        roundtrip(&[0x00, 0x00], &[0x01, 0x01, 0x01]);
        roundtrip(&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        roundtrip(&[0x11, 0x22, 0x33, 0x44], &[0x05, 0x11, 0x22, 0x33, 0x44]);
        roundtrip(&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]);
    }

    #[test]
    fn cobs_long_runs() {
        let mut raw = [0u8; 520];
        for (i, b) in raw.iter_mut().enumerate() {
            *b = (i % 255) as u8 + 1;
        }
        let mut buf = [0u8; 600];
        for len in [253, 254, 255, 508, 509, 520] {
            let n = encode(&raw[..len], &mut buf).unwrap();
            assert!(n <= max_encoded_len(len));
            assert!(!buf[..n].contains(&0));
            let m = decode_in_place(&mut buf[..n]).unwrap();
            assert_eq!(&buf[..m], &raw[..len]);
        }
    }

    #[test]
    fn cobs_rejects_malformed() {
        assert_eq!(decode_in_place(&mut [0x05, 0x11]), None);
        assert_eq!(decode_in_place(&mut [0x02, 0x00]), None);
        assert_eq!(decode_in_place(&mut [0x00]), None);
        assert_eq!(encode(&[1, 2, 3], &mut [0u8; 3]), None);
    }
}
