//! The joystick reader: a non-real-time thread that polls a [`heli_hal::Joystick`] and hands
//! the latest sample to the control thread through a [`JoystickSlot`]. The control thread
//! never touches the device; a joystick that goes quiet (unplugged, a dead driver) shows as
//! the slot's sample growing old, which the supervisor turns into Hold, then Land.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use heli_control::JoystickShaping;
use heli_hal::Joystick;

use crate::clock::Clock;
use crate::slot::JoystickSlot;

/// Starts the reader: polls every `poll` until `stop` is set or the device reports an error
/// (then it stops publishing; the supervisor sees the silence). Each axis is shaped (dead
/// zone, gain, sign: `shaping = [x, y]`) before it is published.
///
/// # Errors
/// The thread could not be started.
pub fn spawn_reader<J, C>(
    mut joystick: J,
    shaping: [JoystickShaping; 2],
    slot: Arc<JoystickSlot>,
    clock: Arc<C>,
    poll: Duration,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<()>>
where
    J: Joystick + Send + 'static,
    C: Clock + 'static,
{
    std::thread::Builder::new()
        .name("heli-joystick".into())
        .spawn(move || {
            while !stop.load(Ordering::Acquire) {
                match joystick.read() {
                    Ok(Some(raw)) => {
                        let shaped = heli_hal::JoystickSample {
                            x: shaping[0].shape(raw.x),
                            y: shaping[1].shape(raw.y),
                            buttons: raw.buttons,
                        };
                        slot.publish(shaped, clock.now_ns());
                    }
                    Ok(None) => {}
                    Err(e) => {
                        tracing::error!(error = %e, "joystick lost");
                        return;
                    }
                }
                std::thread::sleep(poll);
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MonotonicClock;
    use heli_hal::{ErrorKind, HalError, JoystickSample};

    struct Scripted(Vec<Result<Option<JoystickSample>, HalError>>);

    impl Joystick for Scripted {
        fn read(&mut self) -> Result<Option<JoystickSample>, HalError> {
            if self.0.is_empty() {
                Ok(None)
            } else {
                self.0.remove(0)
            }
        }
    }

    #[test]
    fn samples_reach_the_slot_and_an_error_ends_the_reader() {
        let slot = Arc::new(JoystickSlot::default());
        let stop = Arc::new(AtomicBool::new(false));
        let script = Scripted(vec![
            Ok(Some(JoystickSample {
                x: 0.5,
                y: -0.25,
                buttons: 3,
            })),
            Ok(None),
            Err(HalError::new(ErrorKind::LinkLost, "unplugged")),
        ]);
        let shaping = [
            JoystickShaping::default(),
            JoystickShaping::with_scale(1.0, true),
        ];
        let handle = spawn_reader(
            script,
            shaping,
            Arc::clone(&slot),
            Arc::new(MonotonicClock),
            Duration::from_millis(1),
            Arc::clone(&stop),
        )
        .unwrap();
        handle.join().unwrap();
        let (s, at) = slot.latest().expect("a sample");
        // Dead zone 0.1, then 10/9: 0.5 -> 0.4444; y inverted: -0.25 -> +0.1667.
        assert!(
            (s.x - 0.4 * 10.0 / 9.0).abs() < 1e-12 && (s.y - 0.15 * 10.0 / 9.0).abs() < 1e-12,
            "{s:?}"
        );
        assert_eq!(s.buttons, 3);
        assert!(at > 0);
    }
}
