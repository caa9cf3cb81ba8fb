//! `heli check-config`: every problem found before anything moves, one line each, naming the
//! file and the key.

mod common;

use common::{heli, scratch, stderr, stdout, write_config};

fn check(text: &str) -> (Option<i32>, String, String) {
    let dir = scratch("check");
    let cfg = write_config(&dir, "rig.toml", text);
    let out = heli(&["check-config", cfg.to_str().unwrap()]);
    (out.status.code(), stdout(&out), stderr(&out))
}

#[test]
fn every_shipped_config_checks_out() {
    for entry in std::fs::read_dir(common::root().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let out = heli(&["check-config", path.to_str().unwrap()]);
            assert_eq!(
                out.status.code(),
                Some(0),
                "{}: {}",
                path.display(),
                stderr(&out)
            );
            assert!(stdout(&out).contains(": ok:"), "{}", stdout(&out));
        }
    }
}

#[test]
fn each_bad_config_gives_exit_2_and_a_line_naming_the_key() {
    for &(text, key) in common::REFUSED {
        let (code, out, err) = check(text);
        assert_eq!(code, Some(2), "{text}: {out} {err}");
        assert!(
            err.lines()
                .any(|l| l.contains("rig.toml") && l.contains(&format!("key `{key}`"))),
            "{text}: {err}"
        );
        assert!(out.is_empty());
    }
}

#[test]
fn several_problems_are_all_reported() {
    let (code, _, err) =
        check("[lqr]\nr = [0, 1]\n[travel]\nk_rp = 1.6\n[supervisor]\nmotor_ramp_s = 0\n");
    assert_eq!(code, Some(2));
    for key in ["lqr.r", "travel.k_rp", "supervisor.motor_ramp_s"] {
        assert!(err.contains(&format!("key `{key}`")), "{key}: {err}");
    }
    assert!(err.lines().count() >= 3, "{err}");
}

#[test]
fn plots_come_with_sim_and_run() {
    let dir = scratch("plots");
    let png = dir.join("sim.png");
    let out = heli(&[
        "sim",
        "--scenario",
        "steps",
        "--duration",
        "8",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // Width and height from the IHDR chunk: the log plot's default size.
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), (1400, 1800));
}

#[test]
fn a_missing_serial_device_or_joystick_is_a_rig_fault_before_anything_moves() {
    let dir = scratch("missing-devices");
    let serial = write_config(
        &dir,
        "serial.toml",
        "[rig]\nbackend = \"serial\"\ndevice = \"/dev/heli-no-such-board\"\nconnect_timeout_s = 0.3\n",
    );
    let out = heli(&[
        "run",
        "--config",
        serial.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("/dev/heli-no-such-board: the I/O board did not answer"),
        "{}",
        stderr(&out)
    );
    let joystick = write_config(
        &dir,
        "joystick.toml",
        "[joystick]\ndevice = \"/dev/input/heli-no-such-joystick\"\n",
    );
    let out = heli(&[
        "run",
        "--config",
        joystick.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("cannot open the joystick"),
        "{}",
        stderr(&out)
    );
    // --port belongs to the serial backend.
    let out = heli(&["run", "--port", "/dev/ttyUSB0", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("key `rig.backend`"),
        "{}",
        stderr(&out)
    );
}
