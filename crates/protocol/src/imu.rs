//! The lab's IMU side channel: an Arduino with an MPU-9250 on its own serial port.
//!
//! The host sends the single byte [`IMU_REQUEST`] (`'A'`); the Arduino answers exactly
//! [`IMU_REPLY_LEN`] = 40 bytes, ten little-endian `f32`: accel x, y, z (m/s²), gyro x, y, z
//! (rad/s), mag x, y, z (µT), temperature (°C), all in the *board* frame. The reply has no
//! framing, so the host resynchronises by calling [`ImuAssembler::reset`] whenever it sends a
//! request (and on a reply timeout).
//!
//! Helicopter frame: `v_heli = M v_board` with `M = [0 0 1; 0 1 0; -1 0 0]` (accel and gyro;
//! the magnetometer is left in the board frame). In that frame, with the accelerometer reading
//! specific force (aerospace axes, z down, so at rest `a ≈ g (sin θ, -sin φ cos θ, -cos φ cos θ)`):
//! - `pitch φ = atan(a_y / a_z)` (about x), computed as `atan2(a_y·sgn a_z, |a_z|)`, which is
//!   the same value but finite for `a_z = 0`;
//! - `elevation θ = atan(a_x / sqrt(a_y² + a_z²))` (about y), computed as
//!   `atan2(a_x, sqrt(a_y² + a_z²))`;
//! - an accel vector shorter than [`MIN_ACCEL_NORM`] gives `None` (free fall or a dead sensor:
//!   keep the previous estimate).
//!
//! Euler rates (ZYX: travel ψ about z, elevation θ about y, pitch φ about x) from the body rates
//! `ω = (p, q, r)` in the helicopter frame:
//! - `φ̇ = p + (q sin φ + r cos φ) tan θ`
//! - `θ̇ = q cos φ − r sin φ`
//! - `ψ̇ = (q sin φ + r cos φ) / cos θ`
//!
//! For small angles this is `φ̇ ≈ p`, `θ̇ ≈ q`, `ψ̇ ≈ r`. It is singular at `θ = ±90°`
//! (`|cos θ| <` [`MIN_COS_ELEVATION`] gives `None`).

use heli_hal::ImuSample;

/// The byte the host sends to request one reading.
pub const IMU_REQUEST: u8 = b'A';

/// Length of one reply.
pub const IMU_REPLY_LEN: usize = 40;
/// Accel vectors shorter than this (m/s²) give no attitude.
pub const MIN_ACCEL_NORM: f32 = 1.0e-3;
/// Below this `|cos θ|` the Euler-rate transform is singular and [`euler_rates`] gives `None`.
pub const MIN_COS_ELEVATION: f32 = 1.0e-3;

/// `M` in `v_heli = M v_board`.
pub const HELI_FROM_BOARD: [[f32; 3]; 3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];

/// One IMU reply, in the board frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuReading {
    /// Specific force, m/s².
    pub accel: [f32; 3],
    /// Angular rate, rad/s.
    pub gyro: [f32; 3],
    /// Magnetic field, µT.
    pub mag: [f32; 3],
    /// Die temperature, °C.
    pub temperature: f32,
}

/// The HAL's [`ImuSample`] (sensor frame, as delivered) of a reply; `fresh` says whether it
/// arrived since the previous read.
#[must_use]
pub fn imu_sample(r: &ImuReading, fresh: bool) -> ImuSample {
    ImuSample {
        accel_m_per_s2: r.accel,
        gyro_rad_per_s: r.gyro,
        mag_ut: r.mag,
        temperature_c: r.temperature,
        fresh,
    }
}

/// The reply of a HAL [`ImuSample`] (the `fresh` flag is dropped).
#[must_use]
pub fn imu_reading(s: &ImuSample) -> ImuReading {
    ImuReading {
        accel: s.accel_m_per_s2,
        gyro: s.gyro_rad_per_s,
        mag: s.mag_ut,
        temperature: s.temperature_c,
    }
}

/// Why an IMU reply was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImuError {
    /// Value number `index` (0..10, in reply order) is NaN or infinite.
    NonFinite {
        /// Which of the ten values.
        index: u8,
    },
}

impl core::fmt::Display for ImuError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { index } => write!(f, "IMU value {index} is not finite"),
        }
    }
}

impl core::error::Error for ImuError {}

/// Parses one 40-byte reply. Rejects NaN and infinities.
pub fn parse_imu(bytes: &[u8; IMU_REPLY_LEN]) -> Result<ImuReading, ImuError> {
    let mut v = [0f32; 10];
    for (i, (out, chunk)) in v.iter_mut().zip(bytes.chunks_exact(4)).enumerate() {
        let x = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        if !x.is_finite() {
            return Err(ImuError::NonFinite { index: i as u8 });
        }
        *out = x;
    }
    Ok(ImuReading {
        accel: [v[0], v[1], v[2]],
        gyro: [v[3], v[4], v[5]],
        mag: [v[6], v[7], v[8]],
        temperature: v[9],
    })
}

/// The inverse of [`parse_imu`] (for emulators and tests).
#[must_use]
pub fn encode_imu(r: &ImuReading) -> [u8; IMU_REPLY_LEN] {
    let v = [
        r.accel[0],
        r.accel[1],
        r.accel[2],
        r.gyro[0],
        r.gyro[1],
        r.gyro[2],
        r.mag[0],
        r.mag[1],
        r.mag[2],
        r.temperature,
    ];
    let mut out = [0u8; IMU_REPLY_LEN];
    for (chunk, x) in out.chunks_exact_mut(4).zip(v) {
        chunk.copy_from_slice(&x.to_le_bytes());
    }
    out
}

/// `M v` with `M =` [`HELI_FROM_BOARD`]: `(v_z, v_y, -v_x)`.
#[must_use]
pub fn remap_to_heli(v: [f32; 3]) -> [f32; 3] {
    let m = &HELI_FROM_BOARD;
    let row = |r: &[f32; 3]| r[0] * v[0] + r[1] * v[1] + r[2] * v[2];
    [row(&m[0]), row(&m[1]), row(&m[2])]
}

/// Accel and gyro in the helicopter frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeliImu {
    /// Specific force in the helicopter frame, m/s².
    pub accel: [f32; 3],
    /// Body rates `(p, q, r)` in the helicopter frame, rad/s.
    pub gyro: [f32; 3],
}

impl ImuReading {
    /// Accel and gyro remapped to the helicopter frame.
    #[must_use]
    pub fn to_heli(&self) -> HeliImu {
        HeliImu {
            accel: remap_to_heli(self.accel),
            gyro: remap_to_heli(self.gyro),
        }
    }
}

/// Pitch and elevation from gravity, radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AccelAttitude {
    /// `atan(a_y / a_z)`, in `[-π/2, π/2]`.
    pub pitch: f32,
    /// `atan(a_x / sqrt(a_y² + a_z²))`, in `[-π/2, π/2]`.
    pub elevation: f32,
}

/// Pitch and elevation from a helicopter-frame accel vector; `None` if it is shorter than
/// [`MIN_ACCEL_NORM`] or not finite. Always finite when `Some`.
#[must_use]
pub fn accel_attitude(a: [f32; 3]) -> Option<AccelAttitude> {
    let [ax, ay, az] = a;
    let yz = libm::sqrtf(ay * ay + az * az);
    let norm = libm::sqrtf(ax * ax + yz * yz);
    if !norm.is_finite() || norm < MIN_ACCEL_NORM || !yz.is_finite() {
        return None;
    }
    let s = if az < 0.0 { -1.0 } else { 1.0 };
    let pitch = libm::atan2f(ay * s, libm::fabsf(az));
    let elevation = libm::atan2f(ax, yz);
    (pitch.is_finite() && elevation.is_finite()).then_some(AccelAttitude { pitch, elevation })
}

/// Euler angle rates, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EulerRates {
    /// `φ̇`
    pub pitch: f32,
    /// `θ̇`
    pub elevation: f32,
    /// `ψ̇`
    pub travel: f32,
}

/// ZYX Euler rates from helicopter-frame body rates `(p, q, r)` at the given pitch φ and
/// elevation θ (see the module docs). `None` near `θ = ±90°` or for non-finite input.
#[must_use]
pub fn euler_rates(gyro: [f32; 3], pitch: f32, elevation: f32) -> Option<EulerRates> {
    let [p, q, r] = gyro;
    let (sp, cp) = (libm::sinf(pitch), libm::cosf(pitch));
    let (st, ct) = (libm::sinf(elevation), libm::cosf(elevation));
    if ct.is_nan() || libm::fabsf(ct) < MIN_COS_ELEVATION {
        return None;
    }
    let k = q * sp + r * cp;
    let out = EulerRates {
        pitch: p + k * st / ct,
        elevation: q * cp - r * sp,
        travel: k / ct,
    };
    (out.pitch.is_finite() && out.elevation.is_finite() && out.travel.is_finite()).then_some(out)
}

/// Collects streamed bytes into 40-byte replies (no allocation).
#[derive(Debug, Clone)]
pub struct ImuAssembler {
    buf: [u8; IMU_REPLY_LEN],
    len: usize,
}

impl Default for ImuAssembler {
    fn default() -> Self {
        Self::new()
    }
}

impl ImuAssembler {
    /// Empty.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            buf: [0; IMU_REPLY_LEN],
            len: 0,
        }
    }

    /// Drops a partial reply: call when sending [`IMU_REQUEST`] and on a reply timeout.
    pub fn reset(&mut self) {
        self.len = 0;
    }

    /// Bytes of the current partial reply.
    #[must_use]
    pub const fn pending(&self) -> usize {
        self.len
    }

    /// Feeds one byte; `Some` when it completes a reply.
    pub fn push(&mut self, byte: u8) -> Option<Result<ImuReading, ImuError>> {
        let slot = self.buf.get_mut(self.len)?;
        *slot = byte;
        self.len += 1;
        if self.len < IMU_REPLY_LEN {
            return None;
        }
        self.len = 0;
        Some(parse_imu(&self.buf))
    }

    /// Feeds a chunk, calling `on_reply` for each completed reply, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_reply: impl FnMut(Result<ImuReading, ImuError>)) {
        for &b in bytes {
            if let Some(r) = self.push(b) {
                on_reply(r);
            }
        }
    }
}
