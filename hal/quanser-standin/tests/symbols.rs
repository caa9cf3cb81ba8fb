//! The shared libraries `cargo test` builds: `libhil_standin.so` exports every HIL function
//! the host loads, `libhil_standin_partial.so` the same without `hil_watchdog_reload`.
//!
//! Both sit next to this test binary (`target/<profile>/deps/`): cargo builds every crate
//! type of a (dev-)dependency there.

use std::path::PathBuf;

const EXPORTED: [&str; 20] = [
    "hil_open",
    "hil_close",
    "hil_set_card_specific_options",
    "hil_set_analog_output_ranges",
    "hil_set_encoder_quadrature_mode",
    "hil_set_encoder_counts",
    "hil_read_encoder",
    "hil_write_analog",
    "hil_read_write",
    "hil_watchdog_set_analog_expiration_state",
    "hil_watchdog_start",
    "hil_watchdog_reload",
    "hil_watchdog_is_expired",
    "hil_watchdog_clear",
    "hil_watchdog_stop",
    "hil_task_create_encoder_reader",
    "hil_task_start",
    "hil_task_read_encoder",
    "hil_task_stop",
    "hil_task_delete",
];

fn library(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not built next to the test binary",
        path.display()
    );
    path
}

fn u16_at(b: &[u8], o: usize) -> usize {
    usize::from(u16::from_le_bytes(b[o..o + 2].try_into().unwrap()))
}
fn u32_at(b: &[u8], o: usize) -> usize {
    u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize
}
fn u64_at(b: &[u8], o: usize) -> usize {
    u64::from_le_bytes(b[o..o + 8].try_into().unwrap()) as usize
}

/// The defined global symbols of an ELF64 little-endian shared library's `.dynsym`.
fn dynamic_symbols(path: &PathBuf) -> Vec<String> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..4], b"\x7fELF");
    assert_eq!((b[4], b[5]), (2, 1), "ELF64 little-endian");
    let (shoff, shentsize, shnum) = (u64_at(&b, 0x28), u16_at(&b, 0x3a), u16_at(&b, 0x3c));
    let section = |i: usize| {
        let h = shoff + i * shentsize;
        // (type, offset, size, link, entsize)
        (
            u32_at(&b, h + 4),
            u64_at(&b, h + 0x18),
            u64_at(&b, h + 0x20),
            u32_at(&b, h + 0x28),
            u64_at(&b, h + 0x38),
        )
    };
    const SHT_DYNSYM: usize = 11;
    let (_, off, size, link, entsize) = (0..shnum)
        .map(section)
        .find(|s| s.0 == SHT_DYNSYM)
        .expect("a .dynsym section");
    let (_, stroff, ..) = section(link);
    let mut names = Vec::new();
    for sym in (off..off + size).step_by(entsize) {
        let name = u32_at(&b, sym);
        let info = b[sym + 4];
        let shndx = u16_at(&b, sym + 6);
        let global = (info >> 4) == 1 || (info >> 4) == 2;
        if shndx != 0 && global {
            let s = &b[stroff + name..];
            let end = s.iter().position(|&c| c == 0).unwrap();
            names.push(String::from_utf8(s[..end].to_vec()).unwrap());
        }
    }
    names
}

#[test]
fn the_full_library_exports_every_function_and_the_partial_one_lacks_only_the_reload() {
    let full = dynamic_symbols(&library("libhil_standin.so"));
    let partial = dynamic_symbols(&library("libhil_standin_partial.so"));
    for f in EXPORTED.iter().chain(&["msg_get_error_messageA"]) {
        assert!(full.iter().any(|s| s == f), "libhil_standin.so exports {f}");
        let want = *f != "hil_watchdog_reload";
        assert_eq!(
            partial.iter().any(|s| s == f),
            want,
            "libhil_standin_partial.so {} {f}",
            if want { "exports" } else { "lacks" }
        );
    }
}
