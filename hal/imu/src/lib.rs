//! The lab's IMU (an Arduino with an MPU-9250, on its own serial port): the host-side poller.
//!
//! The protocol (see `heli_protocol::imu`): 115200 baud 8N1; the host writes `'A'`, the board
//! answers 40 bytes, ten little-endian `f32` (accel x, y, z in m/s², gyro x, y, z in rad/s,
//! mag x, y, z in µT, temperature in °C), in the board frame. The reply has no framing.
//!
//! - [`ImuPort`] polls the board over any [`Link`] (a serial port from [`ImuPort::open`], a
//!   pseudo-terminal, a Unix socket pair in tests) without ever blocking: one request
//!   outstanding at a time at [`ImuSettings::request_hz`], replies assembled from whatever
//!   bytes are available, a reply timeout that resynchronises, and the newest reading as a HAL
//!   [`heli_hal::ImuSample`] with its `fresh` flag. A real-time loop calls
//!   [`ImuPort::poll`] once per tick (the serial rig's `read()`).
//!
//! Its peer in tests and rehearsals is the emulated Arduino of `heli-emulators`; this crate
//! knows nothing of the simulator.
//!
//! Nothing allocates per call after construction (fixed buffers); with a real port,
//! `serialport` itself builds an `io::Error` for every read that finds no data, which is outside
//! this crate.

#![deny(unsafe_code)]

mod port;

pub use port::{
    ImuPort, ImuSettings, ImuStats, MAX_ABS_ACCEL_M_PER_S2, MAX_ABS_GYRO_RAD_PER_S, MAX_ABS_MAG_UT,
    TEMPERATURE_RANGE_C, is_plausible,
};

pub use heli_hal_serial::Link;
pub use heli_protocol::imu::{IMU_REPLY_LEN, IMU_REQUEST, ImuReading, imu_reading, imu_sample};
