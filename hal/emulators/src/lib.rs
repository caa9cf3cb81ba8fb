//! The rig, emulated from the simulated plant, for rehearsing the real backends without the
//! helicopter (`heli emulate-rig`, the serial path's tests).
//!
//! - [`EmulatedBoard`] plays the I/O board on the other end of a [`heli_hal_serial::Link`]:
//!   it answers the handshake, applies motor commands to a [`heli_hal_sim::SimRig`] under the
//!   protocol's [`heli_protocol::BoardWatchdog`], streams `Sample` frames and can inject line
//!   faults ([`BoardFaults`]).
//! - [`ImuEmulator`] plays the lab's Arduino IMU: it answers each `'A'` with one reading of a
//!   plant state given on every call (so one simulated rig drives both), no faster than its
//!   rate, with seeded noise and optional faults ([`ImuFaults`]).
//! - [`EmulatedRig`] runs the two on the program's ticker, with the faults that start after
//!   the host connects (stall, hang-up), reporting what happens as [`EmulatorEvent`]s.
//! - [`EmulatedCard`] plays a Quanser Q8-USB on a Unix socket for the stand-in HIL library
//!   (`heli-hil-standin`): the simulated plant behind its encoders and analog outputs, with
//!   the card's watchdog, its encoder reader task and faults ([`CardFaults`]).
//! - [`Pty`] and [`OwnedLink`]: the pseudo-terminal and the symbolic link an emulator is
//!   found by.
//!
//! The real drivers (`heli-hal-serial`, `heli-hal-imu`) do not depend on this crate or on the
//! simulator; their tests use it as the peer. Nothing allocates per call after construction
//! (fixed buffers).

#![deny(unsafe_code)]

mod board;
mod card;
mod imu;
mod pty;
mod rig;

pub use board::{BoardFaults, BoardStats, DEFAULT_SAMPLE_PERIOD_US, EmulatedBoard};
pub use card::{
    CARD_CHANNELS, CARD_TYPE, CardEnd, CardEvent, CardFaults, CardSettings, CardStats, CardWiring,
    DEFAULT_RANGE_V, EmulatedCard, MAX_TASK_BUFFER,
};
pub use heli_hal_sim::SimImuSettings;
pub use imu::{EmulatorStats, ImuEmulator, ImuFaults};
pub use pty::{LinkError, OwnedLink, Pty};
pub use rig::{EmulatedRig, EmulatedRigSettings, EmulatorEnd, EmulatorError, EmulatorEvent};
