//! The framing of a version-2 log: every frame (the header's and each block of entries) is
//! a fixed 40-byte frame header, then its payload. See the crate docs for the layout.

/// The 8 bytes every frame starts with, found by scanning after damage. `HLOG` and four
/// bytes that cannot occur inside CBOR text (0xb1 after an ASCII byte is not UTF-8), so no
/// event detail or config string can hold it.
pub const SYNC: [u8; 8] = [0x48, 0x4c, 0x4f, 0x47, 0xb1, 0x0c, 0xe5, 0x9a];
/// Bytes of a frame header, before its payload.
pub const FRAME_LEN: usize = 40;
/// Entries (ticks and events) in a block at most; a block also closes on `flush`/`finish`.
pub const BLOCK_ENTRIES: usize = 64;
/// The largest payload a frame may have (a block of 64 ticks is about 26 KiB; the header
/// holds the config). The reader refuses longer lengths before reading them.
pub const MAX_PAYLOAD: usize = 1 << 20;
/// Frame kind of the header, `H`.
pub const KIND_HEADER: u8 = b'H';
/// Frame kind of a block of entries, `B`.
pub const KIND_BLOCK: u8 = b'B';

/// CRC-32 (ISO-HDLC: the zlib/PNG/Ethernet CRC, reflected polynomial 0xedb88320).
pub(crate) struct Crc32;

/// The log's CRC-32.
pub(crate) const CRC32: Crc32 = Crc32;

impl Crc32 {
    /// The CRC-32 of `bytes`: `crc32fast` (carry-less multiplication where the CPU has it,
    /// slice-by-16 tables else), the same checksum as the bytewise definition (the tests
    /// check it against `crc`'s).
    pub fn checksum(&self, bytes: &[u8]) -> u32 {
        crc32fast::hash(bytes)
    }
}

/// A frame header's fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Frame {
    pub kind: u8,
    pub ticks: u8,
    pub events: u8,
    pub len: u32,
    pub ticks_before: u64,
    pub events_before: u64,
    pub payload_crc: u32,
}

/// Why a frame header was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FrameFault {
    /// The bytes do not start with [`SYNC`].
    Sync,
    /// The frame header's own CRC does not match.
    Crc,
    /// It checks out but says something no writer writes (unknown kind, too many entries,
    /// too long a payload, a reserved byte set).
    Invalid,
}

impl Frame {
    /// The 40 bytes of this frame header, its CRC computed.
    pub fn encode(&self) -> [u8; FRAME_LEN] {
        let mut b = [0u8; FRAME_LEN];
        b[..8].copy_from_slice(&SYNC);
        b[8] = self.kind;
        b[9] = self.ticks;
        b[10] = self.events;
        b[11] = 0;
        b[12..16].copy_from_slice(&self.len.to_le_bytes());
        b[16..24].copy_from_slice(&self.ticks_before.to_le_bytes());
        b[24..32].copy_from_slice(&self.events_before.to_le_bytes());
        b[32..36].copy_from_slice(&self.payload_crc.to_le_bytes());
        let crc = CRC32.checksum(&b[..36]);
        b[36..40].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Checks and reads a frame header.
    pub fn decode(b: &[u8; FRAME_LEN]) -> Result<Frame, FrameFault> {
        if b[..8] != SYNC {
            return Err(FrameFault::Sync);
        }
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let u64_at = |i: usize| {
            let mut x = [0u8; 8];
            x.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(x)
        };
        if CRC32.checksum(&b[..36]) != u32_at(36) {
            return Err(FrameFault::Crc);
        }
        let f = Frame {
            kind: b[8],
            ticks: b[9],
            events: b[10],
            len: u32_at(12),
            ticks_before: u64_at(16),
            events_before: u64_at(24),
            payload_crc: u32_at(32),
        };
        let entries = usize::from(f.ticks) + usize::from(f.events);
        let valid = b[11] == 0
            && f.len as usize <= MAX_PAYLOAD
            && match f.kind {
                KIND_HEADER => entries == 0 && f.ticks_before == 0 && f.events_before == 0,
                KIND_BLOCK => (1..=BLOCK_ENTRIES).contains(&entries),
                _ => false,
            };
        if valid {
            Ok(f)
        } else {
            Err(FrameFault::Invalid)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_iso_hdlc() {
        let reference = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
        // The catalogue's check value, then lengths around every SIMD and table stride.
        assert_eq!(CRC32.checksum(b"123456789"), 0xcbf4_3926);
        let bytes: Vec<u8> = (0..5000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for len in (0..300).chain([511, 512, 513, 1023, 4096, 5000]) {
            for start in [0, 1, 7] {
                let b = &bytes[start..start + len.min(bytes.len() - start)];
                assert_eq!(CRC32.checksum(b), reference.checksum(b), "{start}+{len}");
            }
        }
    }
}
