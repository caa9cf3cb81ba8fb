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

#[test]
fn a_busy_serial_port_says_so_and_who_holds_it() {
    use nix::fcntl::{Flock, FlockArg};
    let dir = scratch("busy-port");
    let pty = nix::pty::openpty(None, None).expect("a pseudo-terminal");
    // Not inherited by the programs the other tests start meanwhile (CI once found a `heli`
    // of another test holding this pty too, listed before this process).
    for fd in [&pty.master, &pty.slave] {
        nix::fcntl::fcntl(
            fd,
            nix::fcntl::FcntlArg::F_SETFD(nix::fcntl::FdFlag::FD_CLOEXEC),
        )
        .expect("close-on-exec");
    }
    let path = nix::unistd::ttyname(&pty.slave).expect("its name");
    // Held as another program holding the board would (serialport takes an exclusive flock).
    let _held = Flock::lock(pty.slave, FlockArg::LockExclusiveNonblock).expect("locked");
    let cfg = write_config(
        &dir,
        "busy.toml",
        "[rig]\nbackend = \"serial\"\nconnect_timeout_s = 0.3\n",
    );
    let out = heli(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--port",
        path.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("busy"), "{err}");
    assert!(!err.contains("not found"), "{err}");
    // This process among the holders (all are listed: another may hold it too).
    let holders = err.split_once("held open by ").map_or("", |(_, h)| h);
    assert!(
        holders.contains(&format!("PID {} (", std::process::id())),
        "{err}"
    );
}

#[test]
fn a_signal_while_waiting_for_the_board_exits_0_with_nothing_moved() {
    let dir = scratch("signal-waiting");
    let cfg = write_config(
        &dir,
        "waiting.toml",
        "[rig]\nbackend = \"serial\"\ndevice = \"/dev/heli-not-there\"\nconnect_timeout_s = 30\n",
    );
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_heli"))
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(800));
    let pid = nix::unistd::Pid::from_raw(i32::try_from(child.id()).unwrap());
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("stopped while waiting for the I/O board; nothing moved"),
        "{}",
        stderr(&out)
    );
}
