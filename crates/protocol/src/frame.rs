//! Frame encoding and the streaming decoder.

use crate::cobs;
use crate::message::{MAX_PAYLOAD_LEN, Message};

/// The framing/protocol version carried in byte 0 of every frame.
pub const PROTOCOL_VERSION: u8 = 1;

/// The CRC: CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740: poly 0x1021, init 0xFFFF, no
/// reflection, xorout 0). Check value (CRC of ASCII `123456789`): `0x29B1`.
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// Header bytes before the payload (version, type).
pub const HEADER_LEN: usize = 2;
/// CRC bytes after the payload.
pub const CRC_LEN: usize = 2;
/// Smallest raw (un-stuffed) frame: header and CRC, empty payload.
pub const MIN_RAW_LEN: usize = HEADER_LEN + CRC_LEN;
/// Largest raw (un-stuffed) frame: version, type, payload, CRC.
pub const MAX_RAW_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// Largest COBS-encoded frame, without the delimiter.
pub const MAX_ENCODED_LEN: usize = cobs::max_encoded_len(MAX_RAW_LEN);
/// Largest complete frame on the wire, including the trailing `0x00` delimiter.
pub const MAX_FRAME_LEN: usize = MAX_ENCODED_LEN + 1;

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EncodeError {
    /// The output buffer is shorter than the frame (`needed` bytes; [`MAX_FRAME_LEN`] always
    /// suffices).
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
    },
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BufferTooSmall { needed } => {
                write!(f, "output buffer too small: need {needed} bytes")
            }
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why a received frame was rejected. `Copy`, so callers can keep per-variant counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecodeError {
    /// The CRC does not match (corruption on the line).
    Crc,
    /// The COBS stuffing is malformed.
    Cobs,
    /// The frame is intact but its message type is unknown.
    UnknownType(u8),
    /// The frame is shorter than a header and CRC, or the payload length does not match the type.
    BadLength,
    /// The frame is intact but carries another protocol version.
    Version(u8),
    /// More bytes than the decoder buffer holds arrived without a delimiter; they are discarded
    /// up to the next `0x00`.
    Overflow,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Crc => f.write_str("CRC mismatch"),
            Self::Cobs => f.write_str("malformed COBS stuffing"),
            Self::UnknownType(t) => write!(f, "unknown message type 0x{t:02x}"),
            Self::BadLength => f.write_str("bad frame length"),
            Self::Version(v) => write!(f, "unsupported protocol version {v}"),
            Self::Overflow => f.write_str("frame longer than the decoder buffer"),
        }
    }
}

impl core::error::Error for DecodeError {}

/// Writes the raw (un-stuffed) frame: version, type, payload, CRC (LE). Returns its length.
pub fn encode_raw(msg: &Message, out: &mut [u8; MAX_RAW_LEN]) -> usize {
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let plen = msg.write_payload(&mut payload);
    out[0] = PROTOCOL_VERSION;
    out[1] = msg.type_byte();
    out[HEADER_LEN..HEADER_LEN + plen].copy_from_slice(&payload[..plen]);
    let body = HEADER_LEN + plen;
    let crc = CRC16.checksum(&out[..body]);
    out[body..body + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    body + CRC_LEN
}

/// Encodes `msg` as a complete wire frame (COBS-stuffed, `0x00` delimiter last) into `out`,
/// returning the number of bytes written. `out` of [`MAX_FRAME_LEN`] bytes always suffices.
pub fn encode(msg: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_RAW_LEN];
    let n = encode_raw(msg, &mut raw);
    let needed = cobs::max_encoded_len(n) + 1;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall { needed });
    }
    let len = cobs::encode(&raw[..n], out).ok_or(EncodeError::BufferTooSmall { needed })?;
    // The encoded length of a frame is always exactly max_encoded_len: frames are < 254 bytes.
    *out.get_mut(len)
        .ok_or(EncodeError::BufferTooSmall { needed })? = 0;
    Ok(len + 1)
}

/// Parses a raw (un-stuffed) frame: checks length, CRC, version, type and payload length.
pub fn decode_raw(raw: &[u8]) -> Result<Message, DecodeError> {
    if raw.len() < MIN_RAW_LEN || raw.len() > MAX_RAW_LEN {
        return Err(DecodeError::BadLength);
    }
    let (body, crc) = raw.split_at(raw.len() - CRC_LEN);
    let crc = u16::from_le_bytes([crc[0], crc[1]]);
    if CRC16.checksum(body) != crc {
        return Err(DecodeError::Crc);
    }
    let (version, type_byte) = (body[0], body[1]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version(version));
    }
    let payload = &body[HEADER_LEN..];
    match Message::payload_len_of(type_byte) {
        None => Err(DecodeError::UnknownType(type_byte)),
        Some(len) if len != payload.len() => Err(DecodeError::BadLength),
        Some(_) => Message::read_payload(type_byte, payload).ok_or(DecodeError::BadLength),
    }
}

/// Decodes one frame given as its COBS-stuffed bytes, with or without the trailing `0x00`.
///
/// The bytes are copied into a [`MAX_ENCODED_LEN`] stack buffer; longer input is `BadLength`.
pub fn decode_frame(frame: &[u8]) -> Result<Message, DecodeError> {
    let frame = frame.strip_suffix(&[0]).unwrap_or(frame);
    if frame.len() > MAX_ENCODED_LEN {
        return Err(DecodeError::BadLength);
    }
    let mut buf = [0u8; MAX_ENCODED_LEN];
    let buf = &mut buf[..frame.len()];
    buf.copy_from_slice(frame);
    let n = cobs::decode_in_place(buf).ok_or(DecodeError::Cobs)?;
    decode_raw(&buf[..n])
}

/// Streaming frame decoder with a fixed `N`-byte buffer (no allocation).
///
/// Push received bytes one by one; each `0x00` ends a frame and yields its result. Empty frames
/// (repeated `0x00`) are ignored, so a sender may prefix frames with `0x00` to force resync.
/// More than `N` bytes without a delimiter yield one [`DecodeError::Overflow`] and the rest up
/// to the next `0x00` is discarded. No byte sequence makes it panic.
///
/// `N` must be at least [`MAX_ENCODED_LEN`] (checked at compile time);
/// [`DefaultFrameDecoder`] uses exactly that.
#[derive(Debug, Clone)]
pub struct FrameDecoder<const N: usize> {
    buf: [u8; N],
    len: usize,
    discarding: bool,
}

/// A [`FrameDecoder`] sized for the largest frame of this protocol.
pub type DefaultFrameDecoder = FrameDecoder<MAX_ENCODED_LEN>;

impl<const N: usize> Default for FrameDecoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameDecoder<N> {
    /// An empty decoder.
    #[must_use]
    pub const fn new() -> Self {
        const {
            assert!(
                N >= MAX_ENCODED_LEN,
                "FrameDecoder buffer smaller than MAX_ENCODED_LEN"
            )
        };
        Self {
            buf: [0; N],
            len: 0,
            discarding: false,
        }
    }

    /// Forgets any partial frame (e.g. after a line break or port reopen).
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
    }

    /// Bytes of the current partial frame held in the buffer.
    #[must_use]
    pub const fn pending(&self) -> usize {
        self.len
    }

    /// Feeds one byte. Returns `Some` when the byte completes a frame (a message or an error).
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, DecodeError>> {
        if byte == 0 {
            let len = core::mem::take(&mut self.len);
            if core::mem::take(&mut self.discarding) || len == 0 {
                return None;
            }
            let block = self.buf.get_mut(..len)?;
            return Some(match cobs::decode_in_place(block) {
                None => Err(DecodeError::Cobs),
                Some(n) => block.get(..n).map_or(Err(DecodeError::Cobs), decode_raw),
            });
        }
        if self.discarding {
            return None;
        }
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = byte;
                self.len += 1;
                None
            }
            None => {
                self.len = 0;
                self.discarding = true;
                Some(Err(DecodeError::Overflow))
            }
        }
    }

    /// Feeds a chunk of bytes, calling `on_frame` for every completed frame, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<Message, DecodeError>)) {
        for &b in bytes {
            if let Some(r) = self.push(b) {
                on_frame(r);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn frame_sizes() {
        assert_eq!(MAX_RAW_LEN, 24);
        assert_eq!(MAX_ENCODED_LEN, 25);
        assert_eq!(MAX_FRAME_LEN, 26);
    }

    #[test]
    fn encode_reports_small_buffer() {
        let mut out = [0u8; 4];
        assert_eq!(
            encode(&Message::Arm, &mut out),
            Err(EncodeError::BufferTooSmall { needed: 6 })
        );
        let mut out = [0u8; 6];
        assert_eq!(encode(&Message::Arm, &mut out), Ok(6));
    }
}
