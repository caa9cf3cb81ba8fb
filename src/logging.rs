//! `tracing` to stderr, as text wherever it goes: a terminal, a file, or the systemd journal.
//!
//! `RUST_LOG` filters (default: warnings, and the daemon's info).
//! - Colours only on a terminal, and not with `NO_COLOR` set. Under systemd stderr is the
//!   journal, where a colour's escape sequences make journald keep the line as bytes (its
//!   MESSAGE an array of numbers in `journalctl -o json`, the escapes printed raw by
//!   `journalctl`); a log redirected to a file should read as text.
//! - Into the journal, each line starts with its syslog priority (`<3>` an error, `<4>` a
//!   warning, `<6>` information, `<7>` debug), which journald takes off and keeps as the
//!   line's priority (`SyslogLevelPrefix=`, on by default): `journalctl -u heli -p warning`
//!   shows the warnings and faults alone. And no time stamp: the journal stamps every line.
//! - A command's failure (the message before exit 2, 3 or 4: a refused configuration, a rig
//!   fault, an internal error) goes to the journal at priority err, every line of it
//!   ([`as_error`]): `journalctl -u heli -p err` says why the service stopped.

use std::borrow::Cow;
use std::fmt;
use std::io::IsTerminal as _;
use std::sync::OnceLock;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// Installs the subscriber (once; a second call does nothing).
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,heli=info,heli_runtime=info"));
    let colour = std::io::stderr().is_terminal()
        && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    let fmt = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .with_target(false);
    let _ = if stderr_is_journal() {
        let line = tracing_subscriber::fmt::format()
            .without_time()
            .with_target(false)
            .with_ansi(false);
        fmt.event_format(SyslogPriority(line)).try_init()
    } else {
        fmt.try_init()
    };
}

/// Whether stderr is the systemd journal's stream: systemd sets `JOURNAL_STREAM` to the
/// device and inode of a service's journal stream (`systemd.exec(5)`), and they are stderr's
/// own only if nothing redirected it since. Looked at once.
fn stderr_is_journal() -> bool {
    static JOURNAL: OnceLock<bool> = OnceLock::new();
    *JOURNAL.get_or_init(|| {
        use std::os::unix::fs::MetadataExt as _;
        let Ok(stream) = std::env::var("JOURNAL_STREAM") else {
            return false;
        };
        std::fs::metadata("/proc/self/fd/2").is_ok_and(|m| names_stream(&stream, m.dev(), m.ino()))
    })
}

/// `text` for stderr as an error: into the journal, each of its lines at priority err (the
/// `<3>` journald takes off); anywhere else, as it is.
pub fn as_error(text: &str) -> Cow<'_, str> {
    if stderr_is_journal() {
        Cow::Owned(with_priority(text, syslog_priority(Level::ERROR)))
    } else {
        Cow::Borrowed(text)
    }
}

/// Every line of `text` with `<priority>` in front (a last line break ends the last line; it
/// does not start another).
fn with_priority(text: &str, priority: u8) -> String {
    let mut out = String::with_capacity(text.len() + 8);
    // (Writing to a `String` does not fail.)
    let _ = write_with_priority(&mut out, text, priority);
    out
}

/// [`with_priority`] written to `out`.
fn write_with_priority(out: &mut impl fmt::Write, text: &str, priority: u8) -> fmt::Result {
    for line in text.split_inclusive('\n') {
        write!(out, "<{priority}>{line}")?;
    }
    Ok(())
}

/// Whether a `JOURNAL_STREAM` value, `DEVICE:INODE` in decimal, names this device and inode.
fn names_stream(journal_stream: &str, dev: u64, ino: u64) -> bool {
    journal_stream
        .split_once(':')
        .is_some_and(|(d, i)| d.parse() == Ok(dev) && i.parse() == Ok(ino))
}

/// The syslog priority of a `tracing` level (RFC 5424's numbers, as journald reads them).
fn syslog_priority(level: Level) -> u8 {
    match level {
        Level::ERROR => 3,
        Level::WARN => 4,
        Level::INFO => 6,
        Level::DEBUG | Level::TRACE => 7,
    }
}

/// A line format with the event's syslog priority in front of each line, `<N>`.
struct SyslogPriority<F>(F);

impl<S, N, F> FormatEvent<S, N> for SyslogPriority<F>
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
    F: FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        // Formatted first, then every line prefixed: a message of several lines reaches the
        // journal as several entries, each at the event's priority.
        let mut text = String::new();
        self.0.format_event(ctx, Writer::new(&mut text), event)?;
        write_with_priority(
            &mut writer,
            &text,
            syslog_priority(*event.metadata().level()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_map_to_the_syslog_priorities_journald_reads() {
        assert_eq!(syslog_priority(Level::ERROR), 3);
        assert_eq!(syslog_priority(Level::WARN), 4);
        assert_eq!(syslog_priority(Level::INFO), 6);
        assert_eq!(syslog_priority(Level::DEBUG), 7);
        assert_eq!(syslog_priority(Level::TRACE), 7);
    }

    #[test]
    fn every_line_of_an_error_gets_the_priority() {
        assert_eq!(
            with_priority(
                "config.toml: [lqr] q: must be positive\nconfig.toml: [sim] seed: not a number\n",
                3
            ),
            "<3>config.toml: [lqr] q: must be positive\n<3>config.toml: [sim] seed: not a number\n"
        );
        assert_eq!(with_priority("one line", 3), "<3>one line");
        assert_eq!(with_priority("", 3), "");
        assert_eq!(with_priority("a\n\nb\n", 4), "<4>a\n<4>\n<4>b\n");
    }

    #[test]
    fn every_line_of_an_event_starts_with_its_priority() {
        use std::sync::{Arc, Mutex};
        #[derive(Clone, Default)]
        struct Sink(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Sink {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let sink = Sink::default();
        let writer = sink.clone();
        let line = tracing_subscriber::fmt::format()
            .without_time()
            .with_target(false)
            .with_ansi(false);
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .event_format(SyslogPriority(line))
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            tracing::warn!("the rig is slow\nFix: check the cable");
            tracing::info!(time_s = 1.5, "state");
        });
        let out = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        assert_eq!(
            out, "<4> WARN the rig is slow\n<4>Fix: check the cable\n<6> INFO state time_s=1.5\n",
            "{out:?}"
        );
    }

    #[test]
    fn the_journal_stream_is_named_by_device_and_inode() {
        assert!(names_stream("25:40712", 25, 40712));
        assert!(!names_stream("25:40713", 25, 40712));
        assert!(!names_stream("26:40712", 25, 40712));
        for bad in ["", "25", "25:", ":40712", "25:40712:1", "x:y"] {
            assert!(!names_stream(bad, 25, 40712), "{bad:?}");
        }
    }
}
