//! One preflight for every command: a configuration `heli check-config` refuses is refused by
//! `heli run`, `heli sim`, `heli bringup` and `heli emulate-rig` with the same lines and exit 2,
//! before anything moves (no log is created, no rig is opened).

mod common;

use common::{REFUSED, heli, scratch, stderr, write_config};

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
