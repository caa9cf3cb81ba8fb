//! Shared test bench: a `SerialRig` and an `EmulatedBoard` over a Unix socket pair, driven in
//! lockstep with a synthetic board clock (deterministic: no threads after the handshake).

#![allow(dead_code)]

use std::os::unix::net::UnixStream;
use std::time::Duration;

use heli_emulators::{BoardFaults, EmulatedBoard};
use heli_hal::{HalError, Rig, RigSample};
use heli_hal_serial::{SerialRig, SerialSettings};
use heli_hal_sim::{SimRig, SimSettings, Start};
use heli_model::{Params, Plant, Preset, Thrust};

/// Board tick (and sample period) of the bench, µs.
pub const TICK_US: u64 = 1000;

pub fn plant() -> Plant {
    Plant::new(Params::new(Preset::Heli3To10.geometry(), Thrust::HoverVoltage(7.3)).unwrap())
}

/// An ideal (noise-free) rig hovering at the equilibrium, so counts are non-zero and move.
pub fn sim() -> SimRig {
    SimRig::new(
        plant(),
        SimSettings {
            start: Start::Hover,
            ..SimSettings::idealized()
        },
    )
}

pub fn socket_pair() -> (UnixStream, UnixStream) {
    let (a, b) = UnixStream::pair().unwrap();
    a.set_nonblocking(true).unwrap();
    b.set_nonblocking(true).unwrap();
    (a, b)
}

pub struct Bench {
    pub rig: SerialRig<UnixStream>,
    pub board: EmulatedBoard,
    pub board_link: Option<UnixStream>,
    pub now_us: u64,
}

impl Bench {
    pub fn new(faults: BoardFaults, settings: SerialSettings) -> Self {
        let (host, mut board_link) = socket_pair();
        let mut board = EmulatedBoard::new(sim(), faults);
        let mut now_us = 0;
        // The constructor blocks on the handshake: run it in a thread while this one plays the
        // board with the synthetic clock.
        let rig = std::thread::scope(|s| {
            let h = s.spawn(move || {
                let mut rig = SerialRig::new(host, settings)?;
                rig.wait_for_sample(Duration::from_secs(2))?;
                Ok::<_, heli_hal::HalError>(rig)
            });
            while !h.is_finished() {
                now_us += TICK_US;
                board.serve(&mut board_link, now_us).unwrap();
                std::thread::sleep(Duration::from_micros(200));
            }
            h.join().unwrap()
        })
        .unwrap();
        Self {
            rig,
            board,
            board_link: Some(board_link),
            now_us,
        }
    }

    /// One board tick, then one host read.
    pub fn tick(&mut self) -> Result<RigSample, HalError> {
        self.serve();
        self.rig.read()
    }

    /// One board tick only.
    pub fn serve(&mut self) {
        self.now_us += TICK_US;
        let link = self.board_link.as_mut().unwrap();
        self.board.serve(link, self.now_us).unwrap();
    }
}
