//! The evdev joystick of `[joystick]`: its mapping (checked with the config) and its reader
//! thread for `heli run`.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use heli_config::{Config, ConfigError};
use heli_control::JoystickShaping;
use heli_hal_evdev::{EvdevJoystick, EvdevMapping, MappingField};
use heli_runtime::clock::MonotonicClock;
use heli_runtime::slot::JoystickSlot;

use crate::{EXIT_RIG_FAULT, Failure};

/// The joystick reader publishes at least this often while the stick is still (the
/// supervisor holds after `joystick_hold_after_s` of silence).
const KEEPALIVE: Duration = Duration::from_millis(100);

/// The button and axis codes `[joystick]` names.
///
/// # Errors
/// An unknown or repeated name, naming its key.
pub fn mapping(config: &Config) -> Result<EvdevMapping, ConfigError> {
    let j = &config.file.joystick;
    EvdevMapping::from_names(
        &j.x_axis,
        &j.y_axis,
        &j.arm_button,
        &j.land_button,
        &j.cut_button,
    )
    .map_err(|e| {
        let key = match e.field() {
            MappingField::XAxis => "joystick.x_axis",
            MappingField::YAxis => "joystick.y_axis",
            MappingField::ArmButton => "joystick.arm_button",
            MappingField::LandButton => "joystick.land_button",
            MappingField::CutButton => "joystick.cut_button",
        };
        config.error(key, e.to_string())
    })
}

/// The dead zone and sign of one axis; the scale into reference units is the control
/// thread's (`x_scale`, `y_scale`).
fn shaping(config: &Config, sign: f64) -> JoystickShaping {
    let dead_zone = config.file.joystick.dead_zone;
    JoystickShaping {
        dead_zone,
        gain: 1.0 / (1.0 - dead_zone),
        scale: 1.0,
        invert: sign < 0.0,
    }
}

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
    let mapping =
        mapping(config).map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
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
        [shaping(config, j.x_sign), shaping(config, j.y_sign)],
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
