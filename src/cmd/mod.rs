//! The subcommands: arguments in, printing out; the flight itself is built by `heli-flight`.

pub mod bringup;
pub mod check;
pub mod design;
pub mod emulate;
pub mod latency;
pub mod log;
pub mod replay;
pub mod run;
pub mod sim;

use std::io::Write as _;
use std::path::Path;

use heli_flight::Failure;

/// Writes to standard output without panicking: a closed pipe (`heli run | true`) or a full
/// disk is an error the command reports (exit 4 unless a rig fault outranks it).
pub fn print(text: &str) -> Result<(), Failure> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| Failure::internal(format!("cannot write to standard output: {e}")))
}

/// Writes to standard error, best effort: a closed terminal or a full disk loses the text,
/// never the process.
pub fn eprint(text: &str) {
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(text.as_bytes()).and_then(|()| err.flush());
}

/// `println!` for the live lines of a command (bring-up's): best effort, never a panic.
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = $crate::cmd::print(&format!("{}\n", format_args!($($t)*)));
    }};
}
pub(crate) use say;

/// `--log F.mcap` (`heli run`, `heli sim`): the flight's CBOR log, the replay format, goes to
/// `F.cbor` beside it (kept: it is also what a run that is cut off leaves), and `F.mcap` is
/// exported from it when the run ends. Any other name is the CBOR log itself. Returns the
/// CBOR log's path and the MCAP file's, if one is asked for.
pub fn split_mcap(log: Option<&Path>) -> (Option<std::path::PathBuf>, Option<std::path::PathBuf>) {
    match log {
        Some(p)
            if p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap")) =>
        {
            (Some(p.with_extension("cbor")), Some(p.to_owned()))
        }
        other => (other.map(Path::to_owned), None),
    }
}

/// Refuses an MCAP `--log` that would destroy something: an existing file that is not an
/// MCAP file (an MCAP file is replaced: a new run, the same name).
pub fn check_mcap_path(path: &Path) -> Result<(), Failure> {
    let Ok(meta) = std::fs::metadata(path) else {
        return Ok(());
    };
    let mut head = [0u8; 8];
    let is_mcap = meta.is_file()
        && std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
            .is_ok()
        && head == *b"\x89MCAP0\r\n";
    if meta.len() > 0 && !is_mcap {
        return Err(Failure::usage(format!(
            "{}: exists and is not an MCAP file; refusing to replace it (give another --log)",
            path.display()
        )));
    }
    Ok(())
}

/// Exports the CBOR log at `cbor` as the MCAP file `mcap` (as `heli log mcap` does).
pub fn export_mcap(cbor: &Path, mcap: &Path) -> Result<(), Failure> {
    let log = log::read(cbor)?;
    heli_logtools::write_mcap(&log, log::create(mcap)?).map_err(|e| log::write_failure(mcap, &e))
}

/// Draws a log's figure (the `heli log plot` figure) to a PNG.
pub fn plot_log(log: &Path, png: &Path) -> Result<(), Failure> {
    let read = heli_telemetry::read_log(log)
        .map_err(|e| Failure::internal(format!("{}: {e}", log.display())))?;
    heli_logtools::plot(&read, png, 1400, 1800)
        .map_err(|e| Failure::internal(format!("{}: cannot draw the plot: {e}", png.display())))
}

/// Draws the plot of a run that kept its log at `log` (removing the log afterwards when it
/// was a temporary one).
pub fn plot_and_clean(
    plot: Option<&Path>,
    log: Option<&Path>,
    temporary: bool,
) -> Result<(), Failure> {
    let (Some(plot), Some(log)) = (plot, log) else {
        return Ok(());
    };
    let drawn = plot_log(log, plot);
    if temporary {
        let _ = std::fs::remove_file(log);
    }
    drawn
}

/// The most severe of a flight's own failure and what failed after it, by the exit codes'
/// precedence: a rig fault (3) over an internal, log or output error (4) over the rest. Every
/// message is kept, the flight's first. `None`: all went well.
pub fn settle(flight: Option<Failure>, later: Vec<Failure>) -> Option<Failure> {
    let rank = |code: u8| match code {
        heli_flight::EXIT_RIG_FAULT => 3,
        heli_flight::EXIT_INTERNAL => 2,
        0 => 0,
        _ => 1,
    };
    let all: Vec<Failure> = flight.into_iter().chain(later).collect();
    let worst = all.iter().map(|f| f.exit_code).max_by_key(|&c| rank(c))?;
    Some(Failure {
        message: all
            .iter()
            .map(|f| f.message.as_str())
            .collect::<Vec<_>>()
            .join("\n"),
        exit_code: worst,
    })
}

/// The end of `heli run` and `heli sim`: the flight's own failure (a fault, exit 3), what
/// failed after it (`later`: the log, the plot), then the summary printed (JSON or text), its
/// `exit_code` set to the status the process exits with, by [`settle`]'s precedence.
pub fn conclude<S: serde::Serialize>(
    command: &str,
    summary: &mut S,
    ending: fn(&mut S) -> &mut heli_flight::report::Ending,
    to_text: fn(&S) -> String,
    json: bool,
    mut later: Vec<Failure>,
) -> Result<(), Failure> {
    let own = ending(summary);
    let flight = (own.exit_code != 0).then(|| Failure {
        message: format!("{command}: {} (motors at 0 V)", own.exit_reason),
        exit_code: own.exit_code,
    });
    own.exit_code = settle(flight.clone(), later.clone()).map_or(0, |f| f.exit_code);
    let text = if json {
        serde_json::to_string_pretty(summary)
            .map(|t| t + "\n")
            .map_err(|e| Failure::internal(format!("cannot encode the summary: {e}")))
    } else {
        Ok(to_text(summary))
    };
    if let Err(f) = text.and_then(|t| print(&t)) {
        later.push(f);
    }
    settle(flight, later).map_or(Ok(()), Err)
}
