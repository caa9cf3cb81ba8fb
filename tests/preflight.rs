//! One preflight for every command: a configuration `heli check-config` refuses is refused by
//! `heli run`, `heli sim`, `heli bringup` and `heli emulate-rig` with the same lines and exit 2,
//! before anything moves (no log is created, no rig is opened).

mod common;

use common::{heli, scratch, stderr, write_config};

/// Every refusal case of the check-config and sim tests: `(config text, a key it names)`.
const REFUSED: &[(&str, &str)] = &[
    ("[lqr]\nqq = [1, 2, 3]\n", "lqr.qq"),
    ("[lqr_i]\nq = [1, 2, 3]\n", "lqr_i.q"),
    ("[plant]\nm_c = -1.92\n", "plant.m_c"),
    (
        "[observer]\nmeasured = [\"p\", \"e\"]\n",
        "observer.measured",
    ),
    (
        "[estimator]\nkind = \"kalman\"\n[observer]\nmeasured = [\"p\", \"e\"]\n",
        "observer.measured",
    ),
    ("[observer]\npoles = [-10, -20]\n", "observer.poles"),
    // Observer poles too fast for the loop: once only check-config refused this.
    ("[loop]\nrate_hz = 200\n", "observer.poles"),
    ("[loop]\nrate_hz = 100\n", "observer.poles"),
    ("[control]\nmode = \"lqr-j\"\n", "control.mode"),
    ("[lqr_i]\nr = [0, 0.1]\n", "lqr_i.r"),
    ("[scenario]\nname = \"no-such-scenario\"\n", "scenario.name"),
    (
        "[joystick]\narm_button = \"BTN_NO_SUCH\"\n",
        "joystick.arm_button",
    ),
    (
        "[joystick]\ncut_button = \"BTN_TRIGGER\"\n",
        "joystick.cut_button",
    ),
    ("[rig]\nbackend = \"usb\"\n", "rig.backend"),
    ("[rig]\nwatchdog_ms = 2\n", "rig.watchdog_ms"),
    ("[rig]\nmax_error_rate = 1.5\n", "rig.max_error_rate"),
    ("[imu]\nuse_in_estimator = true\n", "imu.use_in_estimator"),
    (
        "[lqr]\nr = [0, 1]\n[travel]\nk_rp = 1.6\n[supervisor]\nmotor_ramp_s = 0\n",
        "supervisor.motor_ramp_s",
    ),
];

#[test]
fn every_command_refuses_what_check_config_refuses_with_the_same_lines() {
    let dir = scratch("preflight");
    let log = dir.join("never.cbor");
    let log_arg = log.to_str().unwrap();
    for (i, (text, key)) in REFUSED.iter().enumerate() {
        let cfg = write_config(&dir, &format!("bad-{i}.toml"), text);
        let cfg = cfg.to_str().unwrap();
        let check = heli(&["check-config", cfg]);
        assert_eq!(check.status.code(), Some(2), "{text}: {}", stderr(&check));
        let lines = stderr(&check);
        assert!(
            lines.lines().any(|l| l.contains(&format!("key `{key}`"))),
            "{text}: {lines}"
        );
        for args in [
            vec!["run", "--config", cfg, "--duration", "1", "--log", log_arg],
            vec!["sim", "--config", cfg, "--duration", "1", "--log", log_arg],
            vec!["bringup", "encoders", "--config", cfg, "--duration", "1"],
            vec!["emulate-rig", "--config", cfg, "--pty", "--duration", "1"],
        ] {
            let out = heli(&args);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{} with {text}: {}",
                args[0],
                stderr(&out)
            );
            assert_eq!(stderr(&out), lines, "{} with {text}: other lines", args[0]);
            assert!(out.stdout.is_empty(), "{} with {text}: it printed", args[0]);
            assert!(!log.exists(), "{} with {text}: a log was created", args[0]);
        }
    }
}
