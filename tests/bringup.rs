//! `heli bringup` rehearsed against `heli emulate-rig` over real pseudo-terminals (the I/O board
//! and the IMU), as a lab engineer would before touching a new rig: it must recover what the
//! emulated rig is (its resting pose and its motor constant), and never move a motor or
//! replace a file unasked. Real seconds.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::emulator::Emulator;
use common::{edited, heli, root, scratch, stderr, stdout};

static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The emulated rig: k_f 0.15 N/V (not the 7.3 V hover the host's config assumes), resting
/// at pitch +0.05 rad and elevation -0.52 rad (not the host's 0 and -0.5), equal motors.
const TRUE_K_F: f64 = 0.15;
const TRUE_PITCH_OFFSET: f64 = 0.05;
const TRUE_ELEVATION_OFFSET: f64 = -0.52;

/// The emulator's config (the truth) and the host's (what the engineer knows), in `dir`.
fn configs(dir: &Path) -> (String, PathBuf) {
    let k_f = TRUE_K_F.to_string();
    let rest_e = TRUE_ELEVATION_OFFSET.to_string();
    let rest_p = TRUE_PITCH_OFFSET.to_string();
    let truth = edited(
        "hil-emulated.toml",
        &[
            ("plant", "v_s_star", None),
            ("plant", "k_f", Some(&k_f)),
            ("sim", "rest_elevation_rad", Some(&rest_e)),
            ("sim", "rest_pitch_rad", Some(&rest_p)),
            ("sim", "thrust_front", Some("1.0")),
            ("sim", "thrust_back", Some("1.0")),
        ],
    );
    let truth_path = dir.join("emulated-rig.toml");
    std::fs::write(&truth_path, truth).unwrap();
    let imu = format!("\"{}\"", dir.join("heli-imu").display());
    let host = edited("hil-emulated.toml", &[("imu", "device", Some(&imu))]);
    let host_path = dir.join("new-rig.toml");
    std::fs::write(&host_path, host).unwrap();
    (truth_path.to_str().unwrap().to_owned(), host_path)
}

fn bringup(args: &[&str], config: &Path, port: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_heli"))
        .arg("bringup")
        .args(args)
        .arg("--config")
        .arg(config)
        .arg("--port")
        .arg(port)
        .current_dir(root())
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn key(text: &str, section: &str, key: &str) -> f64 {
    let v: toml::Value = toml::from_str(text).unwrap();
    v[section][key]
        .as_float()
        .unwrap_or_else(|| panic!("{section}.{key}"))
}

#[test]
fn offsets_then_hover_recover_the_emulated_rig_within_2_percent() {
    let _one = exclusive();
    let dir = scratch("bringup-recover");
    let (truth, host) = configs(&dir);
    let imu_link = dir.join("heli-imu");
    let mut emulator =
        Emulator::start_with(&dir, &truth, &["--imu-link", imu_link.to_str().unwrap()]);
    let link = emulator.link.clone();

    // offsets: no motor moves, so no --yes; results into a file of the user's naming.
    let with_offsets = dir.join("with-offsets.toml");
    let out = bringup(
        &["offsets", "--out", with_offsets.to_str().unwrap()],
        &host,
        &link,
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = std::fs::read_to_string(&with_offsets).unwrap();
    let p = key(&text, "encoders", "pitch_offset_rad");
    let e = key(&text, "encoders", "elevation_offset_rad");
    assert!(
        (p - TRUE_PITCH_OFFSET).abs() <= 0.02 * TRUE_PITCH_OFFSET.abs(),
        "pitch offset {p}"
    );
    assert!(
        (e - TRUE_ELEVATION_OFFSET).abs() <= 0.02 * TRUE_ELEVATION_OFFSET.abs(),
        "elevation offset {e}"
    );
    // The rest of the file is the input's, comments included.
    assert!(text.contains("# Hardware-in-the-loop rehearsal"));
    assert!(text.contains("heli bringup offsets"));
    assert!(
        !emulator.seen.iter().any(|l| l.contains("armed at")),
        "{:?}",
        emulator.seen
    );

    // hover with the offsets just found.
    let with_k_f = dir.join("with-k_f.toml");
    let out = bringup(
        &["hover", "--yes", "--out", with_k_f.to_str().unwrap()],
        &with_offsets,
        &link,
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}\n{}",
        stdout(&out),
        stderr(&out)
    );
    let text = std::fs::read_to_string(&with_k_f).unwrap();
    let k_f = key(&text, "plant", "k_f");
    assert!(
        (k_f - TRUE_K_F).abs() <= 0.02 * TRUE_K_F,
        "K_f {k_f}\n{}",
        stdout(&out)
    );
    // Exactly one of k_f and v_s_star: the written file is a valid config.
    let v: toml::Value = toml::from_str(&text).unwrap();
    assert!(v["plant"].get("v_s_star").is_none());
    let check = heli(&["check-config", with_k_f.to_str().unwrap()]);
    assert_eq!(check.status.code(), Some(0), "{}", stderr(&check));
    emulator.wait_for("disarmed at", Duration::from_secs(5));
    let seen = emulator.stop();
    assert!(
        !seen.iter().any(|l| l.contains("watchdog tripped")),
        "{seen:?}"
    );
    eprintln!(
        "offsets p {p} (true {TRUE_PITCH_OFFSET}), e {e} (true {TRUE_ELEVATION_OFFSET}); K_f {k_f} (true {TRUE_K_F})"
    );
}

#[test]
fn moving_steps_refuse_without_yes_and_results_never_replace_a_file() {
    let _one = exclusive();
    let dir = scratch("bringup-refuse");
    let (truth, host) = configs(&dir);
    let emulator = Emulator::start(&dir, &truth);
    let link = emulator.link.clone();
    for step in ["motors", "hover"] {
        let mut args = vec![step];
        let out_file = dir.join("out.toml");
        let out_arg = out_file.to_str().unwrap().to_owned();
        if step == "hover" {
            args.extend(["--out", &out_arg]);
        }
        let out = bringup(&args, &host, &link);
        assert_eq!(out.status.code(), Some(2), "{step}: {}", stderr(&out));
        assert!(stderr(&out).contains("--yes"), "{step}: {}", stderr(&out));
        assert!(!out_file.exists());
    }
    // An existing --out is never replaced without --force.
    let existing = dir.join("existing.toml");
    std::fs::write(&existing, "# mine\n").unwrap();
    let out = bringup(
        &[
            "offsets",
            "--out",
            existing.to_str().unwrap(),
            "--duration",
            "0.2",
        ],
        &host,
        &link,
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--force"), "{}", stderr(&out));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "# mine\n");
    // Nothing was armed by any of them.
    let seen = emulator.stop();
    assert!(!seen.iter().any(|l| l.contains("armed at")), "{seen:?}");

    // motors --yes: four pulses, the board armed and disarmed again, motors 0 at the end.
    let imu_link = dir.join("heli-imu");
    let mut emulator =
        Emulator::start_with(&dir, &truth, &["--imu-link", imu_link.to_str().unwrap()]);
    let out = bringup(&["motors", "--yes"], &host, &emulator.link.clone());
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.matches("motor at 1.5 V").count(), 4, "{text}");
    emulator.wait_for("armed at", Duration::from_secs(2));
    emulator.wait_for("disarmed at", Duration::from_secs(2));
    emulator.stop();
}

#[test]
fn encoders_show_counts_and_angles_on_the_simulated_rig() {
    let out = heli(&["bringup", "encoders", "--duration", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("pitch + is front motor up"), "{text}");
    // Resting on the table: counts near zero (the simulated encoders' noise is 0.3 counts
    // rms), the configured offsets as angles.
    let last = text
        .lines()
        .find(|l| l.starts_with("last: "))
        .expect("a last line");
    let counts: Vec<i64> = last
        .split(' ')
        .zip(last.split(' ').skip(1))
        .filter(|(_, unit)| *unit == "counts")
        .map(|(n, _)| n.parse().unwrap())
        .collect();
    assert_eq!(counts.len(), 3, "{last}");
    assert!(counts.iter().all(|c| c.abs() <= 2), "{last}");
    assert!(text.contains("elevation: seen from -0.50"), "{text}");
    assert!(text.matches(" counts ").count() >= 3, "{text}");
}

#[test]
fn joystick_lists_devices_and_names_the_key_to_set() {
    let out = heli(&["bringup", "joystick"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("[joystick] device is not set"),
        "{}",
        stdout(&out)
    );
    let dir = scratch("bringup-joystick");
    let config = common::write_config(
        &dir,
        "stick.toml",
        "[joystick]\ndevice = \"/dev/input/heli-no-such-stick\"\n",
    );
    let out = heli(&["bringup", "joystick", "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("cannot open the joystick"),
        "{}",
        stderr(&out)
    );
}
