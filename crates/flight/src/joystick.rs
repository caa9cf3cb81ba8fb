//! The evdev joystick of `[joystick]`: its reader thread for `heli run` and `heli bringup
//! joystick` (the mapping is checked with the config, [`crate::settings::joystick_mapping`]).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use heli_config::Config;
use heli_hal_evdev::EvdevJoystick;
use heli_runtime::clock::MonotonicClock;
use heli_runtime::slot::JoystickSlot;

use crate::{EXIT_RIG_FAULT, Failure, settings};

/// The joystick reader publishes at least this often while the stick is still (the
/// supervisor holds after `joystick_hold_after_s` of silence).
const KEEPALIVE: Duration = Duration::from_millis(100);

/// A running joystick reader.
#[derive(Debug)]
pub struct Reader {
    /// Where the control thread finds the newest sample.
    pub slot: Arc<JoystickSlot>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Reader {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Opens `[joystick] device` and starts its reader thread, or `None` without a device.
///
/// # Errors
/// Exit 2 for a bad mapping, exit 3 when the device cannot be opened (nothing moved).
pub fn start(config: &Config) -> Result<Option<Reader>, Failure> {
    let Some(device) = &config.file.joystick.device else {
        return Ok(None);
    };
    let mapping = settings::joystick_mapping(config)
        .map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
    let joystick = EvdevJoystick::open(device, mapping)
        .map_err(|e| Failure {
            message: format!(
                "{device}: cannot open the joystick ([joystick] device in {}): {e}",
                config.source
            ),
            exit_code: EXIT_RIG_FAULT,
        })?
        .with_keepalive(KEEPALIVE);
    let j = &config.file.joystick;
    let slot = Arc::new(JoystickSlot::default());
    let stop = Arc::new(AtomicBool::new(false));
    let thread = heli_runtime::joystick::spawn_reader(
        joystick,
        settings::joystick_shaping(config),
        Arc::clone(&slot),
        Arc::new(MonotonicClock),
        Duration::from_secs_f64(1.0 / j.poll_hz),
        Arc::clone(&stop),
    )
    .map_err(|e| Failure::internal(format!("cannot start the joystick reader: {e}")))?;
    tracing::info!(device, "joystick connected");
    Ok(Some(Reader {
        slot,
        stop,
        thread: Some(thread),
    }))
}
