//! `heli`: the controller for the Quanser 3-DOF helicopter lab rig.
//!
//! One binary with subcommands; this file only parses the command line and maps outcomes to
//! the documented exit codes (0 clean, 2 config error, 3 rig fault, 4 internal error).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod logging;

#[derive(Debug, Parser)]
#[command(
    name = "heli",
    version,
    about = "Controller for the Quanser 3-DOF helicopter lab rig"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the design a configuration implies: plant constants, linear model, LQR and
    /// LQR-I gains with their poles, feed-forward, observer gain, PD and travel gains.
    Design(cmd::design::DesignArgs),
    /// Fly the daemon's supervised loop against the simulated rig on a virtual clock (no
    /// sleeping) and print the tracking summary. Exit 3 when a failsafe ended the flight.
    Sim(cmd::sim::SimArgs),
    /// Measure how late this machine wakes a real-time thread, with the control loop's timer
    /// and thread setup (like cyclictest). Exits 1 when the maximum exceeds --max-us.
    Latency(cmd::latency::LatencyArgs),
    /// Check a configuration completely without touching any hardware: parsing, ranges, the
    /// designs, the estimator at the loop rate. Exit 0, or 2 with one line per problem.
    CheckConfig {
        /// The configuration file.
        file: PathBuf,
    },
    /// Read a flight log back: a summary, CSV export, the report figure.
    Log {
        #[command(subcommand)]
        command: cmd::log::LogCommand,
    },
    /// Feed a log's recorded inputs through the engine and supervisor again, tick by tick:
    /// with the log's own configuration every output must come out bit for bit as logged
    /// (exit 0, or 1 naming the first tick and field that differs); with --config another
    /// configuration's what-if, open loop. Exit 2 when the log cannot be replayed.
    Replay(cmd::replay::ReplayArgs),
    /// The daemon: the 1 kHz control loop with real-time priority, the supervisor, telemetry
    /// to a log. Runs until SIGTERM or SIGINT (then lands and exits), or for --duration.
    /// Exit status: 0 clean stop, 2 config error (nothing moved), 3 rig fault (motors cut or
    /// a failsafe landing), 4 internal error.
    Run(cmd::run::RunArgs),
    /// Bring a rig up step by step: joystick, encoders, motors, offsets, hover (see
    /// docs/bringup.md).
    Bringup(cmd::bringup::BringupArgs),
    /// Play the I/O board (the simulated rig behind the board protocol, with its watchdog and
    /// the `[emulator]` line faults) on a pseudo-terminal, for `heli run` and `heli bringup`.
    EmulateRig(cmd::emulate::EmulateArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    logging::init();
    let outcome = match &cli.command {
        Command::Design(args) => cmd::design::run(args),
        Command::Sim(args) => cmd::sim::run(args),
        Command::Log { command } => cmd::log::run(command),
        Command::CheckConfig { file } => cmd::check::run(file),
        Command::Latency(args) => cmd::latency::run(args),
        Command::Run(args) => cmd::run::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::EmulateRig(args) => cmd::emulate::run(args),
        Command::Bringup(args) => cmd::bringup::run(args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            cmd::eprint(&logging::as_error(&format!("{}\n", failure.message)));
            ExitCode::from(failure.exit_code)
        }
    }
}
