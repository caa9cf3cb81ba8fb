//! The messages and their payload layouts (all multi-byte fields little-endian).

/// Message type bytes. Host -> board types are `0x0_`, board -> host types are `0x8_`.
pub mod msg_type {
    /// [`super::Message::Hello`]
    pub const HELLO: u8 = 0x01;
    /// [`super::Message::Configure`]
    pub const CONFIGURE: u8 = 0x02;
    /// [`super::Message::Arm`]
    pub const ARM: u8 = 0x03;
    /// [`super::Message::Disarm`]
    pub const DISARM: u8 = 0x04;
    /// [`super::Message::SetMotors`]
    pub const SET_MOTORS: u8 = 0x05;
    /// [`super::Message::HelloAck`]
    pub const HELLO_ACK: u8 = 0x81;
    /// [`super::Message::Sample`]
    pub const SAMPLE: u8 = 0x82;
    /// [`super::Message::Fault`]
    pub const FAULT: u8 = 0x83;
}

/// Length of the firmware identification string in [`Message::HelloAck`] (NUL padded ASCII).
pub const FIRMWARE_ID_LEN: usize = 8;

/// Largest payload of any message ([`Sample`]).
pub const MAX_PAYLOAD_LEN: usize = 20;

/// A motor command in millivolts (host -> board).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SetMotors {
    /// Sequence number, echoed in the next [`Sample`] so the host can measure the round trip.
    pub seq: u16,
    /// Front motor voltage in mV.
    pub front_mv: i16,
    /// Back motor voltage in mV.
    pub back_mv: i16,
}

/// Volts to millivolts, rounded to nearest and saturated to the `i16` range; NaN becomes 0.
#[must_use]
pub fn volts_to_mv(v: f64) -> i16 {
    // `as` saturates at the i16 bounds and maps NaN to 0.
    libm::round(v * 1000.0) as i16
}

impl SetMotors {
    /// Builds a command from voltages in volts (rounded to the nearest mV, saturated at
    /// ±32.767 V; NaN becomes 0 V).
    #[must_use]
    pub fn from_volts(seq: u16, front_v: f64, back_v: f64) -> Self {
        Self {
            seq,
            front_mv: volts_to_mv(front_v),
            back_mv: volts_to_mv(back_v),
        }
    }

    /// Front motor voltage in volts.
    #[must_use]
    pub fn front_volts(&self) -> f64 {
        f64::from(self.front_mv) / 1000.0
    }

    /// Back motor voltage in volts.
    #[must_use]
    pub fn back_volts(&self) -> f64 {
        f64::from(self.back_mv) / 1000.0
    }
}

/// Board status bits carried by every [`Sample`]. Unknown bits are preserved, never rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct StatusFlags(pub u16);

impl StatusFlags {
    /// The board is armed (motor commands are applied).
    pub const ARMED: Self = Self(1 << 0);
    /// The watchdog tripped: no `SetMotors` within the timeout; motors forced to 0 until `Arm`.
    pub const WATCHDOG_TRIPPED: Self = Self(1 << 1);
    /// The motor amplifiers are enabled (armed, not tripped, no fault).
    pub const MOTORS_ENABLED: Self = Self(1 << 2);
    /// A fault is latched (see the `Fault` frame that was sent).
    pub const FAULT: Self = Self(1 << 3);
    /// A `Configure` was received since power-up.
    pub const CONFIGURED: Self = Self(1 << 4);
    /// The encoder counters saturated or lost counts.
    pub const ENCODER_ERROR: Self = Self(1 << 5);

    /// No bit set.
    #[must_use]
    pub const fn empty() -> Self {
        Self(0)
    }
    /// The raw bits.
    #[must_use]
    pub const fn bits(self) -> u16 {
        self.0
    }
    /// From raw bits (unknown bits are kept).
    #[must_use]
    pub const fn from_bits(bits: u16) -> Self {
        Self(bits)
    }
    /// True if every bit of `other` is set in `self`.
    #[must_use]
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }
    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }
    /// Clears the bits of `other`.
    pub fn remove(&mut self, other: Self) {
        self.0 &= !other.0;
    }
    /// Sets or clears the bits of `other`.
    pub fn set(&mut self, other: Self, on: bool) {
        if on {
            self.insert(other);
        } else {
            self.remove(other);
        }
    }
    /// True if the board is armed.
    #[must_use]
    pub const fn armed(self) -> bool {
        self.contains(Self::ARMED)
    }
    /// True if the watchdog has tripped.
    #[must_use]
    pub const fn watchdog_tripped(self) -> bool {
        self.contains(Self::WATCHDOG_TRIPPED)
    }
    /// True if the motors are enabled.
    #[must_use]
    pub const fn motors_enabled(self) -> bool {
        self.contains(Self::MOTORS_ENABLED)
    }
    /// True if a fault is latched.
    #[must_use]
    pub const fn fault(self) -> bool {
        self.contains(Self::FAULT)
    }
}

impl core::ops::BitOr for StatusFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        Self(self.0 | rhs.0)
    }
}

impl core::ops::BitOrAssign for StatusFlags {
    fn bitor_assign(&mut self, rhs: Self) {
        self.0 |= rhs.0;
    }
}

impl core::ops::BitAnd for StatusFlags {
    type Output = Self;
    fn bitand(self, rhs: Self) -> Self {
        Self(self.0 & rhs.0)
    }
}

/// Why the board reports a fault. Any byte decodes: unassigned codes become [`FaultCode::Other`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultCode {
    /// `0x01`: no `SetMotors` within the watchdog timeout while armed.
    Watchdog,
    /// `0x02`: motor amplifier over-current.
    Overcurrent,
    /// `0x03`: the board received a frame it could not decode.
    BadFrame,
    /// `0x04`: the host's `Hello` asked for a protocol version the board does not speak.
    VersionMismatch,
    /// Any other code. `Other(1..=4)` encodes as the named code it collides with, so it decodes
    /// back as that named variant; prefer the named variants.
    Other(u8),
}

impl FaultCode {
    /// The wire byte.
    #[must_use]
    pub const fn to_u8(self) -> u8 {
        match self {
            Self::Watchdog => 0x01,
            Self::Overcurrent => 0x02,
            Self::BadFrame => 0x03,
            Self::VersionMismatch => 0x04,
            Self::Other(c) => c,
        }
    }
    /// From the wire byte (total).
    #[must_use]
    pub const fn from_u8(code: u8) -> Self {
        match code {
            0x01 => Self::Watchdog,
            0x02 => Self::Overcurrent,
            0x03 => Self::BadFrame,
            0x04 => Self::VersionMismatch,
            c => Self::Other(c),
        }
    }
}

/// A periodic measurement (board -> host).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sample {
    /// The `seq` of the last `SetMotors` the board applied (0 before the first).
    pub seq: u16,
    /// Board clock in microseconds (wraps after ~71 minutes).
    pub board_time_us: u32,
    /// Travel encoder count.
    pub travel: i32,
    /// Pitch encoder count.
    pub pitch: i32,
    /// Elevation encoder count.
    pub elevation: i32,
    /// Status bits.
    pub status: StatusFlags,
}

/// Every message of the protocol, both directions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    /// Host -> board: opens a session, announcing the protocol version the host speaks.
    Hello {
        /// The host's protocol version ([`crate::PROTOCOL_VERSION`]).
        protocol_version: u8,
    },
    /// Host -> board: sets the watchdog timeout (0 means the default, 50 ms).
    Configure {
        /// Watchdog timeout in milliseconds.
        watchdog_ms: u16,
    },
    /// Host -> board: arm (start applying motor commands; clears a watchdog trip).
    Arm,
    /// Host -> board: disarm (motors to 0).
    Disarm,
    /// Host -> board: motor voltages.
    SetMotors(SetMotors),
    /// Board -> host: answer to `Hello`.
    HelloAck {
        /// The board's protocol version.
        protocol_version: u8,
        /// Firmware identification, ASCII, NUL padded.
        firmware: [u8; FIRMWARE_ID_LEN],
    },
    /// Board -> host: a measurement.
    Sample(Sample),
    /// Board -> host: a fault was latched (sent once per occurrence).
    Fault {
        /// Which fault.
        code: FaultCode,
    },
}

impl Message {
    /// The message type byte.
    #[must_use]
    pub const fn type_byte(&self) -> u8 {
        match self {
            Self::Hello { .. } => msg_type::HELLO,
            Self::Configure { .. } => msg_type::CONFIGURE,
            Self::Arm => msg_type::ARM,
            Self::Disarm => msg_type::DISARM,
            Self::SetMotors(_) => msg_type::SET_MOTORS,
            Self::HelloAck { .. } => msg_type::HELLO_ACK,
            Self::Sample(_) => msg_type::SAMPLE,
            Self::Fault { .. } => msg_type::FAULT,
        }
    }

    /// Payload length of a message type, `None` for an unknown type.
    #[must_use]
    pub const fn payload_len_of(type_byte: u8) -> Option<usize> {
        match type_byte {
            msg_type::HELLO => Some(1),
            msg_type::CONFIGURE => Some(2),
            msg_type::ARM | msg_type::DISARM => Some(0),
            msg_type::SET_MOTORS => Some(6),
            msg_type::HELLO_ACK => Some(1 + FIRMWARE_ID_LEN),
            msg_type::SAMPLE => Some(20),
            msg_type::FAULT => Some(1),
            _ => None,
        }
    }

    /// Writes the payload into `out` (at least [`MAX_PAYLOAD_LEN`] long), returning its length.
    pub(crate) fn write_payload(&self, out: &mut [u8; MAX_PAYLOAD_LEN]) -> usize {
        match *self {
            Self::Hello { protocol_version } => {
                out[0] = protocol_version;
                1
            }
            Self::Configure { watchdog_ms } => {
                out[..2].copy_from_slice(&watchdog_ms.to_le_bytes());
                2
            }
            Self::Arm | Self::Disarm => 0,
            Self::SetMotors(m) => {
                out[..2].copy_from_slice(&m.seq.to_le_bytes());
                out[2..4].copy_from_slice(&m.front_mv.to_le_bytes());
                out[4..6].copy_from_slice(&m.back_mv.to_le_bytes());
                6
            }
            Self::HelloAck {
                protocol_version,
                firmware,
            } => {
                out[0] = protocol_version;
                out[1..1 + FIRMWARE_ID_LEN].copy_from_slice(&firmware);
                1 + FIRMWARE_ID_LEN
            }
            Self::Sample(s) => {
                out[..2].copy_from_slice(&s.seq.to_le_bytes());
                out[2..6].copy_from_slice(&s.board_time_us.to_le_bytes());
                out[6..10].copy_from_slice(&s.travel.to_le_bytes());
                out[10..14].copy_from_slice(&s.pitch.to_le_bytes());
                out[14..18].copy_from_slice(&s.elevation.to_le_bytes());
                out[18..20].copy_from_slice(&s.status.0.to_le_bytes());
                20
            }
            Self::Fault { code } => {
                out[0] = code.to_u8();
                1
            }
        }
    }

    /// Parses a payload of a known type. `None` if the type is unknown or the length is wrong.
    pub(crate) fn read_payload(type_byte: u8, p: &[u8]) -> Option<Self> {
        if Self::payload_len_of(type_byte)? != p.len() {
            return None;
        }
        let u16_at = |i: usize| -> Option<u16> {
            Some(u16::from_le_bytes(p.get(i..i + 2)?.try_into().ok()?))
        };
        let i16_at = |i: usize| -> Option<i16> {
            Some(i16::from_le_bytes(p.get(i..i + 2)?.try_into().ok()?))
        };
        let u32_at = |i: usize| -> Option<u32> {
            Some(u32::from_le_bytes(p.get(i..i + 4)?.try_into().ok()?))
        };
        let i32_at = |i: usize| -> Option<i32> {
            Some(i32::from_le_bytes(p.get(i..i + 4)?.try_into().ok()?))
        };
        Some(match type_byte {
            msg_type::HELLO => Self::Hello {
                protocol_version: *p.first()?,
            },
            msg_type::CONFIGURE => Self::Configure {
                watchdog_ms: u16_at(0)?,
            },
            msg_type::ARM => Self::Arm,
            msg_type::DISARM => Self::Disarm,
            msg_type::SET_MOTORS => Self::SetMotors(SetMotors {
                seq: u16_at(0)?,
                front_mv: i16_at(2)?,
                back_mv: i16_at(4)?,
            }),
            msg_type::HELLO_ACK => Self::HelloAck {
                protocol_version: *p.first()?,
                firmware: p.get(1..1 + FIRMWARE_ID_LEN)?.try_into().ok()?,
            },
            msg_type::SAMPLE => Self::Sample(Sample {
                seq: u16_at(0)?,
                board_time_us: u32_at(2)?,
                travel: i32_at(6)?,
                pitch: i32_at(10)?,
                elevation: i32_at(14)?,
                status: StatusFlags(u16_at(18)?),
            }),
            msg_type::FAULT => Self::Fault {
                code: FaultCode::from_u8(*p.first()?),
            },
            _ => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_volts_rounds_and_saturates() {
        let m = SetMotors::from_volts(7, 2.5, -0.1);
        assert_eq!((m.seq, m.front_mv, m.back_mv), (7, 2500, -100));
        let m = SetMotors::from_volts(0, 1.0e6, -1.0e6);
        assert_eq!((m.front_mv, m.back_mv), (i16::MAX, i16::MIN));
        let m = SetMotors::from_volts(0, f64::NAN, f64::INFINITY);
        assert_eq!((m.front_mv, m.back_mv), (0, i16::MAX));
        let m = SetMotors::from_volts(0, 0.0004, -0.0006);
        assert_eq!((m.front_mv, m.back_mv), (0, -1));
        assert!((SetMotors::from_volts(0, 12.345, 0.0).front_volts() - 12.345).abs() < 1e-12);
    }

    #[test]
    fn status_flags_bits() {
        let mut s = StatusFlags::ARMED | StatusFlags::MOTORS_ENABLED;
        assert!(s.armed() && s.motors_enabled() && !s.fault() && !s.watchdog_tripped());
        s.set(StatusFlags::WATCHDOG_TRIPPED, true);
        s.remove(StatusFlags::MOTORS_ENABLED);
        assert_eq!(s.bits(), 0b0011);
        assert_eq!(StatusFlags::from_bits(0x8000).bits(), 0x8000);
    }

    #[test]
    fn fault_codes_are_total() {
        for b in 0..=255u8 {
            assert_eq!(FaultCode::from_u8(b).to_u8(), b);
        }
        assert_eq!(FaultCode::from_u8(0x01), FaultCode::Watchdog);
        assert_eq!(FaultCode::from_u8(0x77), FaultCode::Other(0x77));
    }
}
