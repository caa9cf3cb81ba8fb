//! Bring-up: from a new rig to a first flight, one step at a time.
//!
//! Each step is a pure state machine, a [`Procedure`], told each tick's sample and measured
//! angles and answering with the motor voltages (or that it is done):
//! - [`EncoderWatch`]: live counts and angles, the range each axis was seen over (the axes
//!   are moved by hand to check their signs);
//! - [`MotorCheck`]: short low-voltage pulses per motor, and which way each moved the pitch;
//! - [`OffsetsMeasurement`]: the resting pitch and elevation, from the IMU's gravity vector
//!   (or with the arm held level by hand), as `[encoders]` offsets;
//! - [`HoverId`]: the report's identification of `V_s_star` (raise `V_s` slowly until the arm
//!   holds level under elevation control), and from it `K_f`.
//!
//! [`run`] drives any of them against a rig on the program's ticker (a manual clock in
//! tests): it arms the rig for a step that moves the motors and checks the supervisor's own
//! flight envelope every tick (outside it the motors are cut), turns the first stop request
//! into the step's safe finish and the second into a cut, and stops the motors on every way
//! out. The binary keeps the prompts, the printing and writing results into the config.

#![deny(unsafe_code)]

mod encoders;
mod hover;
mod motors;
mod offsets;

use std::sync::atomic::{AtomicU32, Ordering};

use heli_control::Measurement;
use heli_engine::EncoderConversion;
use heli_engine::supervisor::Envelope;
use heli_hal::{HalError, MotorVolts, Rig, RigSample};
use heli_runtime::clock::Clock;
use heli_runtime::ticker::{RigPacer, Ticker};

pub use encoders::EncoderWatch;
pub use hover::{HoverId, HoverIdError, HoverIdSettings, HoverPhase, HoverResult};
pub use motors::{MotorCheck, MotorName, PulseResult, PulseVerdict};
pub use offsets::{OffsetsMeasurement, OffsetsResult};

/// A bring-up step as a state machine (see the crate docs).
pub trait Procedure {
    /// Whether the step drives the motors: the rig is armed for it and the envelope is
    /// checked on every tick.
    fn moves_motors(&self) -> bool;

    /// One tick, `t_s` after the first (which is at 0), with the rig's sample and its measured
    /// angles: the motor voltages to write, or `None` once the step is done (nothing is
    /// written then).
    fn step(&mut self, t_s: f64, sample: &RigSample, measured: &Measurement) -> Option<MotorVolts>;

    /// The first stop request (Ctrl-C, SIGTERM): `true` if the step finishes safely by itself
    /// (a landing) and goes on being stepped, `false` if it ends now.
    fn stop(&mut self) -> bool;
}

/// How [`run`] ended without an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The step finished.
    Finished,
    /// A stop request ended a step that does not land.
    Stopped,
}

/// Why [`run`] ended with the motors cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BringupError {
    /// The rig failed; `during` says at what.
    Rig {
        /// "reading the rig", "writing the motors", "arming the rig".
        during: &'static str,
        /// What the rig said.
        error: HalError,
    },
    /// The rig left the flight envelope at these angles.
    Envelope(Measurement),
    /// A second stop request.
    SecondStop,
}

impl std::fmt::Display for BringupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BringupError::Rig { during, error } => write!(f, "{during}: {error}"),
            BringupError::Envelope(m) => write!(
                f,
                "the rig left the envelope (pitch {:+.3}, elevation {:+.3} rad)",
                m.p_rad, m.e_rad
            ),
            BringupError::SecondStop => f.write_str("second stop request"),
        }
    }
}

impl std::error::Error for BringupError {}

/// What [`run`] is given besides the rig and the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Counts to radians.
    pub conversion: EncoderConversion,
    /// The supervisor's flight envelope, checked on every tick of a step that moves the
    /// motors.
    pub envelope: Envelope,
}

/// Drives `procedure` against `rig` at every tick of `ticker` until it is done (see the
/// crate docs). `advance` moves a simulated rig's time on by the given seconds before each
/// read (a real rig's time moves by itself: pass a closure that does nothing). `observe` is
/// called after every tick with the step and the tick's time, s (for live lines).
///
/// # Errors
/// The rig failed, left the envelope, or a second stop request came: the motors are cut
/// (as on every other way out).
pub fn run<R, C, P>(
    rig: &mut R,
    advance: &mut dyn FnMut(&mut R, f64),
    ticker: &mut Ticker<C>,
    limits: &Limits,
    stop_requests: &AtomicU32,
    procedure: &mut P,
    observe: &mut dyn FnMut(&P, f64),
) -> Result<Ended, BringupError>
where
    R: Rig + ?Sized,
    C: Clock,
    P: Procedure,
{
    let mut drive = || -> Result<Ended, BringupError> {
        let period_ns = ticker.period_ns();
        let mut stopping = false;
        let mut armed = false;
        let mut last_index = None;
        // A rig on its own hardware clock (a card's encoder task) paces the steps instead.
        let paced = rig.paces_loop();
        let mut pacer = RigPacer::new(period_ns);
        loop {
            let wake = if paced {
                rig.wait_for_sample();
                pacer.wake(ticker.clock().now_ns())
            } else {
                ticker.wait()
            };
            let t_s = wake.time_s(period_ns);
            let requests = stop_requests.load(Ordering::Relaxed);
            if requests >= 2 && procedure.moves_motors() {
                return Err(BringupError::SecondStop);
            }
            if requests >= 1 && !stopping {
                stopping = true;
                if !procedure.stop() {
                    return Ok(Ended::Stopped);
                }
            }
            let elapsed_s =
                last_index.map_or(0.0, |i| (wake.index - i) as f64 * period_ns as f64 * 1e-9);
            last_index = Some(wake.index);
            advance(rig, elapsed_s);
            let sample = rig.read().map_err(|error| BringupError::Rig {
                during: "reading the rig",
                error,
            })?;
            let measured = limits.conversion.measure(sample.counts);
            if procedure.moves_motors() {
                if !limits.envelope.contains(&measured) {
                    return Err(BringupError::Envelope(measured));
                }
                if !armed {
                    rig.set_armed(true).map_err(|error| BringupError::Rig {
                        during: "arming the rig",
                        error,
                    })?;
                    armed = true;
                }
            }
            let command = procedure.step(t_s, &sample, &measured);
            observe(procedure, t_s);
            let Some(command) = command else {
                return Ok(Ended::Finished);
            };
            if procedure.moves_motors() {
                rig.write_motors(command)
                    .map_err(|error| BringupError::Rig {
                        during: "writing the motors",
                        error,
                    })?;
            }
        }
    };
    let result = drive();
    // Every way out: 0 V and, for a rig with its own arming, disarmed. A step that never
    // moved a motor has nothing to fail at here.
    let stopped = rig.stop_motors();
    match (result, stopped) {
        (Ok(_), Err(error)) if procedure.moves_motors() => Err(BringupError::Rig {
            during: "stopping the motors",
            error,
        }),
        (result, _) => result,
    }
}
