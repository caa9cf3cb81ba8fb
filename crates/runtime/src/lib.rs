//! The real-time daemon's machinery: a fixed-rate control thread on absolute deadlines with
//! real-time priority, lock-free telemetry to a logger thread, the supervisor wired to the
//! engine, housekeeping (systemd notification, status), and latency measurement.
//!
//! Nothing on the tick path allocates, locks, blocks (beyond the rig's own read and write),
//! logs or does file I/O: records cross an `rtrb` ring to the logger thread, which does the
//! writing and the `tracing`.

pub mod clock;
pub mod control;
pub mod daemon;
pub mod histogram;
pub mod joystick;
pub mod latency;
pub mod realtime;
pub mod signals;
pub mod slot;
pub mod ticker;
