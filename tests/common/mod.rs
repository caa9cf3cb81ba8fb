//! Helpers shared by the integration tests: run the `heli` binary, write temporary configs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// `heli run --config CONFIG --json --log LOG EXTRA...` started, its output piped.
pub fn spawn_run(config: &str, log: &Path, extra: &[&std::ffi::OsStr]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(["run", "--config", config, "--json", "--log"])
        .arg(log)
        .args(extra)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("heli run starts")
}

/// Waits for a `--json` run: its exit code, its summary, its standard error.
pub fn finish_run(child: Child) -> (Option<i32>, serde_json::Value, String) {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    (out.status.code(), json, stderr)
}

/// The repository root (configs live under it).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `heli` with arguments from the repository root.
pub fn heli(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("the heli binary runs")
}

/// A directory of its own for one test, emptied first.
pub fn scratch(name: &str) -> PathBuf {
    // The tests of one binary run in parallel threads of one process, and a helper may ask
    // for the same name from two of them: a counter keeps every call's directory its own.
    static CALLS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("heli-test-{}-{call}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

/// Writes a config file into a scratch directory and returns its path.
pub fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("config written");
    path
}

/// Every refusal case of the check-config and sim tests: `(config text, a key it names)`.
pub const REFUSED: &[(&str, &str)] = &[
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
    // The extended filter: an unobservable set, bias states beside its thrust factors, a
    // negative thrust noise.
    (
        "[estimator]\nkind = \"ekf\"\n[observer]\nmeasured = [\"p\", \"e\"]\n",
        "observer.measured",
    ),
    (
        "[estimator]\nkind = \"ekf\"\n[observer]\ndisturbances = [\"v_d\"]\npoles = [-150, -155, -130, -135, -140, -145, -1]\n",
        "observer.disturbances",
    ),
    (
        "[estimator]\nkind = \"ekf\"\n[kalman]\nq_thrust = [1e-8, -1e-8]\n",
        "kalman.q_thrust",
    ),
    // Bias states: a pair the measurements cannot tell apart, one without a model, too few
    // poles for the augmented state, the IMU filter (no bias states yet).
    (
        "[estimator]\nkind = \"kalman\"\n[observer]\nmeasured = [\"e\", \"lambda\"]\ndisturbances = [\"v_d\", \"travel\"]\npoles = [-8.0, -9.0, -10.0, -11.0, -30.0, -35.0, -5.0, -6.0]\n",
        "observer.disturbances",
    ),
    (
        "[estimator]\nkind = \"derivative\"\n[observer]\ndisturbances = [\"v_s\"]\npoles = [-150, -155, -130, -135, -140, -145, -1]\n",
        "observer.disturbances",
    ),
    ("[observer]\ndisturbances = [\"v_s\"]\n", "observer.poles"),
    (
        "[estimator]\nkind = \"kalman\"\n[imu]\nuse_in_estimator = true\n[observer]\ndisturbances = [\"v_s\"]\npoles = [-150, -155, -130, -135, -140, -145, -1]\n",
        "observer.disturbances",
    ),
    // Shaping beyond the motors' headroom at hover (2.7 V), a lead past the motors' lag.
    (
        "[shaping]\npitch_v_d_max_v = 3.0\n",
        "shaping.pitch_v_d_max_v",
    ),
    (
        "[shaping]\nelevation_v_s_max_v = -1.0\n",
        "shaping.elevation_v_s_max_v",
    ),
    (
        "[shaping]\nfeedforward_lead_s = 0.5\n",
        "shaping.feedforward_lead_s",
    ),
    ("[observer]\nmotor_lag_s = 0.0\n", "observer.motor_lag_s"),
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
    // Values each key's own range lets through but that cannot fly (reliability issue).
    ("[control]\nmotor_max_v = 0\n", "control.motor_max_v"),
    ("[control]\nmotor_max_v = 3\n", "control.motor_max_v"),
    (
        "[supervisor]\narm_window_s = 1e9\n",
        "supervisor.arm_window_s",
    ),
    (
        "[rig]\nstale_after_ticks = 4000000000\n",
        "rig.stale_after_ticks",
    ),
    ("[plant]\nv_s_star = 1e300\n", "plant.v_s_star"),
    ("[plant]\nk_f = 1e-300\n", "plant.k_f"),
    (
        "[supervisor]\nstall_land_s = 0\n",
        "supervisor.stall_land_s",
    ),
    (
        "[supervisor]\nstall_land_s = 0.2\nstall_cut_s = 0.1\n",
        "supervisor.stall_cut_s",
    ),
];

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[path = "configs.rs"]
pub mod configs;

#[path = "emulator.rs"]
pub mod emulator;

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `(to, trigger)` of each transition in a `heli run --json` summary.
pub fn transitions(s: &serde_json::Value) -> Vec<(String, String)> {
    s["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["to"].as_str().unwrap().to_owned(),
                t["trigger"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

/// `configs/sim.toml` with `extra` appended (e.g. `[[sim.faults]]` tables).
pub fn sim_toml_with(extra: &str) -> String {
    let base = std::fs::read_to_string(root().join("configs/sim.toml")).expect("sim.toml");
    format!("{base}\n{extra}\n")
}

/// A shipped config (`configs/NAME`) with keys set (`Some(value as TOML)`) or removed
/// (`None`), comments kept: `edited("hil-emulated.toml", &[("emulator", "corrupt_every_n",
/// Some("5"))])`.
pub fn edited(name: &str, edits: &[(&str, &str, Option<&str>)]) -> String {
    let text = std::fs::read_to_string(root().join("configs").join(name)).expect("shipped config");
    let mut doc: toml_edit::DocumentMut = text.parse().expect("valid TOML");
    for (section, key, value) in edits {
        let table = doc
            .entry(section)
            .or_insert_with(toml_edit::table)
            .as_table_mut()
            .expect("a table");
        match value {
            Some(v) => {
                let item = format!("x = {v}")
                    .parse::<toml_edit::DocumentMut>()
                    .expect("a TOML value")["x"]
                    .clone();
                table.insert(key, item);
            }
            None => {
                table.remove(key);
            }
        }
    }
    doc.to_string()
}

/// `heli replay LOG --json` through the log's own configuration: asserts that every logged
/// field and event came out bit for bit, and returns the summary.
pub fn assert_replays(log: &Path) -> serde_json::Value {
    let out = heli(&["replay", log.to_str().unwrap(), "--json"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}\n{stdout}");
    let s: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    assert_eq!(s["identical"], true, "{s}");
    assert_eq!(s["ticks_replayed"], s["ticks_logged"], "{s}");
    s
}
