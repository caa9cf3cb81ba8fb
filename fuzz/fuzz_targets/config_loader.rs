//! Any text as a configuration file: parsing never panics, and a configuration that parses
//! goes through the whole gain design (LQR, LQR-I, observer, Kalman filters) without a panic
//! or a hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = heli_config::Config::parse(text, "fuzz.toml") {
        let _ = heli_gains::design(&config);
    }
});
