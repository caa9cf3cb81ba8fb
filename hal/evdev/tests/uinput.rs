//! End to end through the kernel: a `/dev/uinput` virtual joystick, opened with
//! `EvdevJoystick::open`, moved and pressed, then unplugged. Where `/dev/uinput` is missing or
//! cannot be opened (containers, no root), the test says so and passes.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use evdev::uinput::VirtualDevice;
use evdev::{
    AbsInfo, AbsoluteAxisCode, AttributeSet, EventType, InputEvent, KeyCode, UinputAbsSetup,
};
use heli_hal::{ErrorKind, Joystick, JoystickSample, buttons};
use heli_hal_evdev::{EvdevJoystick, EvdevMapping, find_joysticks};

const WAIT: Duration = Duration::from_secs(3);

/// Reads until a sample satisfies `want` (or fails after `WAIT`), as the reader thread
/// would, every few milliseconds.
fn read_until<J: Joystick>(j: &mut J, want: impl Fn(&JoystickSample) -> bool) -> JoystickSample {
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < WAIT {
        if let Some(s) = j.read().expect("joystick read") {
            if want(&s) {
                return s;
            }
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!("no matching sample within {WAIT:?}; last {last:?}");
}

fn virtual_joystick() -> Option<VirtualDevice> {
    let builder = match VirtualDevice::builder() {
        Ok(b) => b,
        Err(e) => {
            eprintln!("skipping: cannot open /dev/uinput: {e}");
            return None;
        }
    };
    let keys: AttributeSet<KeyCode> = [
        KeyCode::BTN_TRIGGER,
        KeyCode::BTN_THUMB,
        KeyCode::BTN_THUMB2,
        KeyCode::BTN_TOP,
    ]
    .into_iter()
    .collect();
    // No fuzz or flat, so the kernel passes every value through unfiltered.
    let x = UinputAbsSetup::new(AbsoluteAxisCode::ABS_X, AbsInfo::new(128, 0, 255, 0, 0, 0));
    let y = UinputAbsSetup::new(
        AbsoluteAxisCode::ABS_Y,
        AbsInfo::new(0, -32768, 32767, 0, 0, 0),
    );
    let device = builder
        .name("heli-evdev test joystick")
        .with_keys(&keys)
        .and_then(|b| b.with_absolute_axis(&x))
        .and_then(|b| b.with_absolute_axis(&y))
        .and_then(|b| b.build())
        .expect("/dev/uinput opened but the virtual joystick could not be created");
    Some(device)
}

/// The virtual device's `/dev/input/eventN`, once it exists (udev or devtmpfs creates it).
fn event_node(device: &mut VirtualDevice) -> Option<PathBuf> {
    let start = Instant::now();
    while start.elapsed() < WAIT {
        let nodes = device
            .enumerate_dev_nodes_blocking()
            .expect("sysfs entry of the virtual joystick");
        if let Some(node) = nodes.filter_map(Result::ok).find(|p| p.exists()) {
            return Some(node);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

#[test]
fn virtual_joystick_end_to_end() {
    if !std::path::Path::new("/dev/uinput").exists() {
        eprintln!("skipping: /dev/uinput does not exist");
        return;
    }
    let Some(mut device) = virtual_joystick() else {
        return;
    };
    let Some(node) = event_node(&mut device) else {
        eprintln!("skipping: the virtual joystick got no /dev/input node (no devtmpfs/udev)");
        return;
    };
    assert!(
        find_joysticks()
            .iter()
            .any(|(p, name)| *p == node && name == "heli-evdev test joystick"),
        "{node:?} not in {:?}",
        find_joysticks()
    );

    let mapping =
        EvdevMapping::from_names("ABS_X", "ABS_Y", "BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB2")
            .unwrap();
    let mut joystick = {
        // udev may still be adjusting the node's permissions right after it appears.
        let start = Instant::now();
        loop {
            match EvdevJoystick::open(node.to_str().unwrap(), mapping) {
                Ok(j) => break j,
                Err(e) if start.elapsed() < WAIT => {
                    eprintln!("retrying open of {node:?}: {e}");
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("cannot open {node:?}: {e}"),
            }
        }
    };
    assert_eq!(joystick.source().name(), Some("heli-evdev test joystick"));

    // The state at open comes first: x at 128 of 0..255, y at 0 of -32768..32767.
    let s = joystick.read().unwrap().expect("the state at open");
    assert!(
        (s.x - 0.5 / 127.5).abs() < 1e-9 && s.y.abs() < 1e-4,
        "{s:?}"
    );
    assert_eq!(s.buttons, 0);
    assert_eq!(joystick.read().unwrap(), None);

    let abs = |code: AbsoluteAxisCode, v| InputEvent::new(EventType::ABSOLUTE.0, code.0, v);
    let key = |code: KeyCode, v| InputEvent::new(EventType::KEY.0, code.0, v);
    device
        .emit(&[
            abs(AbsoluteAxisCode::ABS_X, 255),
            abs(AbsoluteAxisCode::ABS_Y, -32768),
            key(KeyCode::BTN_TRIGGER, 1),
            key(KeyCode::BTN_TOP, 1),
        ])
        .unwrap();
    let s = read_until(&mut joystick, |s| s.buttons != 0);
    assert_eq!(
        s,
        JoystickSample {
            x: 1.0,
            y: -1.0,
            buttons: buttons::ARM
        }
    );

    device
        .emit(&[
            abs(AbsoluteAxisCode::ABS_X, 0),
            key(KeyCode::BTN_TRIGGER, 0),
            key(KeyCode::BTN_THUMB2, 1),
        ])
        .unwrap();
    let s = read_until(&mut joystick, |s| s.buttons & buttons::CUT != 0);
    assert_eq!(
        s,
        JoystickSample {
            x: -1.0,
            y: -1.0,
            buttons: buttons::CUT
        }
    );

    // Unplug: the next reads fail with LinkLost, and keep failing.
    drop(device);
    let start = Instant::now();
    let err = loop {
        match joystick.read() {
            Err(e) => break e,
            Ok(_) if start.elapsed() < WAIT => std::thread::sleep(Duration::from_millis(5)),
            Ok(s) => panic!("still reading after unplug: {s:?}"),
        }
    };
    assert_eq!(err.kind, ErrorKind::LinkLost, "{err}");
    assert_eq!(err.detail, "joystick unplugged");
    assert_eq!(joystick.read().unwrap_err().kind, ErrorKind::LinkLost);
    assert!(joystick.is_lost());
}
