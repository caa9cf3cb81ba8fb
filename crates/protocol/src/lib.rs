//! The serial protocol between the host and the helicopter's I/O board, `no_std` and
//! allocation-free so the board firmware uses the very same code.
//!
//! A frame on the wire is `COBS(version, type, payload…, crc16_le) 0x00`:
//! - `version` is [`PROTOCOL_VERSION`], `type` one of [`msg_type`], the payload is the
//!   message's fields, little-endian, in declaration order;
//! - the CRC is CRC-16/CCITT-FALSE ([`CRC16`], check value `0x29B1`) over version, type and
//!   payload, sent little-endian;
//! - COBS stuffing removes every `0x00`, so `0x00` only ever ends a frame and a receiver
//!   resynchronises at the next one.
//!
//! [`encode`] writes one frame; [`FrameDecoder`] decodes a byte stream and never panics. The
//! arming/watchdog rules live in [`BoardWatchdog`], and the IMU side channel in [`imu`].
//! `docs/protocol.md` has the byte layouts and the test vectors (checked by `tests/vectors.rs`).

#![no_std]

pub mod cobs;
mod frame;
pub mod imu;
mod message;
mod watchdog;

pub use frame::{
    CRC_LEN, CRC16, DecodeError, DefaultFrameDecoder, EncodeError, FrameDecoder, HEADER_LEN,
    MAX_ENCODED_LEN, MAX_FRAME_LEN, MAX_RAW_LEN, MIN_RAW_LEN, PROTOCOL_VERSION, decode_frame,
    decode_raw, encode, encode_raw,
};
pub use message::{
    FIRMWARE_ID_LEN, FaultCode, MAX_PAYLOAD_LEN, Message, Sample, SetMotors, StatusFlags, msg_type,
    volts_to_mv,
};
pub use watchdog::{BoardWatchdog, DEFAULT_WATCHDOG_MS, WatchdogState};
