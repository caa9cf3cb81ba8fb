//! `heli emulate-rig` as a child process, its event lines on a channel.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::root;

/// The emulator with its stdout lines arriving on a channel.
pub struct Emulator {
    pub child: Child,
    lines: mpsc::Receiver<String>,
    pub seen: Vec<String>,
    pub link: PathBuf,
}

impl Emulator {
    pub fn start(dir: &Path, config: &str) -> Self {
        Self::start_with(dir, config, &[])
    }

    /// With more arguments (e.g. `--imu-link PATH`).
    pub fn start_with(dir: &Path, config: &str, extra: &[&str]) -> Self {
        let link = dir.join("heli-io");
        let mut args: Vec<&std::ffi::OsStr> =
            vec!["--pty".as_ref(), "--link".as_ref(), link.as_os_str()];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        let emulator = Self::spawn(config, &args, link.clone(), "I/O board on");
        assert!(emulator.link.exists(), "the link to the pty exists");
        emulator
    }

    /// `heli emulate-rig --quanser-card SOCKET` (the emulated Q8-USB), once its socket is
    /// there; `link` is the socket's path.
    pub fn start_card(dir: &Path, config: &str, extra: &[&str]) -> Self {
        let socket = dir.join("heli-q8");
        let mut args: Vec<&std::ffi::OsStr> = vec!["--quanser-card".as_ref(), socket.as_os_str()];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        let emulator = Self::spawn(config, &args, socket.clone(), "Q8-USB on");
        let deadline = Instant::now() + Duration::from_secs(10);
        while !emulator.link.exists() {
            assert!(
                Instant::now() < deadline,
                "no socket at {:?}",
                emulator.link
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        emulator
    }

    fn spawn(config: &str, args: &[&std::ffi::OsStr], link: PathBuf, ready: &str) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_heli"))
            .args(["emulate-rig", "--config", config])
            .args(args)
            .current_dir(root())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("heli emulate-rig starts");
        let out: ChildStdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut emulator = Self {
            child,
            lines,
            seen: Vec::new(),
            link,
        };
        emulator.wait_for(ready, Duration::from_secs(10));
        emulator
    }

    /// Waits for a line containing `text`; returns it.
    pub fn wait_for(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(_) => panic!("no line with {text:?} from the emulator: {:?}", self.seen),
            }
        }
    }

    pub fn stop(mut self) -> Vec<String> {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let _ = self.child.wait();
        while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(500)) {
            self.seen.push(line);
        }
        std::mem::take(&mut self.seen)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
