//! Shared test bench: an `ImuPort` and an `ImuEmulator` over a Unix socket pair, driven in
//! lockstep with a synthetic clock (deterministic, no threads).

#![allow(dead_code)]

use std::os::unix::net::UnixStream;

use heli_emulators::{ImuEmulator, ImuFaults, SimImuSettings};
use heli_hal::{HalError, ImuSample};
use heli_hal_imu::{ImuPort, ImuSettings};
use heli_model::State;

/// The emulated Arduino's settings the tests start from: up to 200 readings per second (the
/// `[emulator]` default), the default noise.
pub fn emulator_settings() -> SimImuSettings {
    SimImuSettings {
        rate_hz: 200.0,
        ..SimImuSettings::default()
    }
}

/// Tick of the bench, µs (the control loop's 1 kHz).
pub const TICK_US: u64 = 1000;

pub fn socket_pair() -> (UnixStream, UnixStream) {
    let (a, b) = UnixStream::pair().unwrap();
    a.set_nonblocking(true).unwrap();
    b.set_nonblocking(true).unwrap();
    (a, b)
}

/// A hovering attitude with some motion, for readings that are not trivially zero.
pub fn state() -> State {
    State::new(0.2, 0.3, 0.1, -0.15, 1.0, 0.4)
}

pub struct Bench {
    pub port: ImuPort<UnixStream>,
    pub emu: ImuEmulator,
    pub board_link: Option<UnixStream>,
    pub now_us: u64,
    pub state: State,
}

impl Bench {
    pub fn new(settings: ImuSettings, emu: SimImuSettings, faults: ImuFaults) -> Self {
        let (host, board) = socket_pair();
        Self {
            port: ImuPort::new(host, settings),
            emu: ImuEmulator::new(emu).with_faults(faults),
            board_link: Some(board),
            now_us: 0,
            state: state(),
        }
    }

    /// Defaults, no noise.
    pub fn quiet() -> Self {
        Self::new(
            ImuSettings::default(),
            SimImuSettings {
                accel_noise_m_per_s2: 0.0,
                gyro_noise_rad_per_s: 0.0,
                ..emulator_settings()
            },
            ImuFaults::default(),
        )
    }

    /// One tick: the board serves, then the host polls; time advances by `TICK_US`.
    pub fn tick(&mut self) -> Result<Option<ImuSample>, HalError> {
        self.serve();
        let r = self.port.poll(self.now_us * 1000);
        self.now_us += TICK_US;
        r
    }

    /// The board serves once (at the current time).
    pub fn serve(&mut self) {
        let link = self.board_link.as_mut().unwrap();
        self.emu.serve(link, self.now_us, &self.state).unwrap();
    }

    /// `n` ticks; the samples.
    pub fn run(&mut self, n: usize) -> Vec<Option<ImuSample>> {
        (0..n).map(|_| self.tick().unwrap()).collect()
    }
}
