//! `heli`: the controller for the Quanser 3-DOF helicopter lab rig.
//!
//! One binary with subcommands; this file only parses the command line and maps outcomes to
//! the documented exit codes (0 clean, 2 config error, 3 rig fault, 4 internal error).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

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
    Design {
        /// The configuration file (default: configs/sim.toml, built in).
        #[arg(long)]
        config: Option<PathBuf>,
        /// One JSON object instead of tables.
        #[arg(long)]
        json: bool,
    },
    /// Fly the daemon's supervised loop against the simulated rig on a virtual clock (no
    /// sleeping) and print the tracking summary. Exit 3 when a failsafe ended the flight.
    Sim {
        /// The configuration file (default: configs/sim.toml, built in).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulated time, s (default: the scenario's duration).
        #[arg(long)]
        duration: Option<f64>,
        /// A built-in scenario (steps, report, hover) or a scenario file (default: the
        /// config's `[scenario] name`).
        #[arg(long)]
        scenario: Option<String>,
        /// Write the telemetry of every tick to this CBOR log.
        #[arg(long)]
        log: Option<PathBuf>,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Draw the flight's figure (as `heli log plot`) to this PNG at the end.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Land so that the rig is on the table when --duration is up, as `heli run` does.
        #[arg(long)]
        land: bool,
    },
    /// Measure how late this machine wakes a real-time thread, with the control loop's timer
    /// and thread setup (like cyclictest). Exits 1 when the maximum exceeds --max-us.
    Latency {
        /// How long to measure, s.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// SCHED_FIFO priority (0: normal scheduling).
        #[arg(long, default_value_t = 80)]
        priority: u8,
        /// Interval between wake-ups, us.
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
        /// Fail (exit 1) when the maximum latency exceeds this, us.
        #[arg(long)]
        max_us: Option<f64>,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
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
    /// The daemon: the 1 kHz control loop with real-time priority, the supervisor, telemetry
    /// to a log. Runs until SIGTERM or SIGINT (then lands and exits), or for --duration.
    /// Exit status: 0 clean stop, 2 config error (nothing moved), 3 rig fault (motors cut or
    /// a failsafe landing), 4 internal error.
    Run {
        /// The configuration file (default: configs/sim.toml, built in).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run this long, landing included, s (default: until a signal).
        #[arg(long)]
        duration: Option<f64>,
        /// Write the telemetry here (default: [realtime] log_dir with a timestamped name, or none).
        #[arg(long)]
        log: Option<PathBuf>,
        /// References without a joystick: steps, report, hover or a scenario file.
        #[arg(long)]
        scenario: Option<String>,
        /// One JSON summary at exit instead of text.
        #[arg(long)]
        json: bool,
        /// Test hook: the logger thread stalls this long at the start.
        #[arg(long, hide = true)]
        stall_logger_ms: Option<u64>,
        /// Draw the flight's figure (as `heli log plot`) to this PNG at the end.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// The I/O board's serial device, over `[rig] device` (needs `backend = "serial"`).
        #[arg(long)]
        port: Option<String>,
    },
    /// Bring a rig up step by step: joystick, encoders, motors, offsets, hover (see
    /// docs/bringup.md).
    Bringup {
        /// joystick | encoders | motors | offsets | hover.
        #[arg(value_enum)]
        step: BringupStep,
        /// The configuration: the rig to talk to and what is known of it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The I/O board's serial device, over `[rig] device`.
        #[arg(long)]
        port: Option<String>,
        /// Move the motors without asking (motors, hover).
        #[arg(long)]
        yes: bool,
        /// Write the results into a copy of the config here (offsets, hover).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace --out if it exists.
        #[arg(long)]
        force: bool,
        /// How long encoders shows, or offsets averages, s (offsets: 3).
        #[arg(long)]
        duration: Option<f64>,
        /// The motor pulses' voltage, V.
        #[arg(long, default_value_t = 1.5)]
        volts: f64,
    },
    /// Play the I/O board (the simulated rig behind the board protocol, with its watchdog and
    /// the `[emulator]` line faults) on a pseudo-terminal, for `heli run` and `heli bringup`.
    EmulateRig {
        /// The configuration: `[plant]` and `[sim]` are the emulated rig, `[emulator]` its faults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Create a pseudo-terminal pair and print its device (the default without --port).
        #[arg(long)]
        pty: bool,
        /// Make a symbolic link to the pseudo-terminal here (e.g. /tmp/heli-io).
        #[arg(long)]
        link: Option<PathBuf>,
        /// Serve an existing serial port instead (e.g. a USB-serial adapter looped to the lab PC).
        #[arg(long)]
        port: Option<String>,
        /// Also play the lab's IMU on a second pseudo-terminal, with a symbolic link here.
        #[arg(long)]
        imu_link: Option<PathBuf>,
        /// Stop after this long, s (default: until SIGTERM or SIGINT).
        #[arg(long)]
        duration: Option<f64>,
    },
}

/// A `heli bringup` step.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum BringupStep {
    /// The joysticks found, and the configured one's axes and buttons live.
    Joystick,
    /// Live counts and angles, to check each axis's sign by hand.
    Encoders,
    /// Short low-voltage pulses per motor, to check wiring and direction.
    Motors,
    /// The resting pitch and elevation, written as [encoders] offsets.
    Offsets,
    /// The hover voltage V_s_star and from it K_f, written as [plant] k_f.
    Hover,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let outcome = match cli.command {
        Command::Design { config, json } => cmd::design::run(config.as_deref(), json),
        Command::Sim {
            config,
            duration,
            scenario,
            log,
            json,
            plot,
            land,
        } => cmd::sim::run(&cmd::sim::SimArgs {
            config: config.as_deref(),
            duration_s: duration,
            scenario: scenario.as_deref(),
            log: log.as_deref(),
            json,
            plot: plot.as_deref(),
            land,
        }),
        Command::Log { command } => cmd::log::run(&command),
        Command::CheckConfig { file } => cmd::check::run(&file),
        Command::Latency {
            duration,
            priority,
            interval_us,
            max_us,
            json,
        } => cmd::latency::run(&cmd::latency::LatencyArgs {
            duration_s: duration,
            priority,
            interval_us,
            max_us,
            json,
        }),
        Command::Run {
            config,
            duration,
            log,
            scenario,
            json,
            stall_logger_ms,
            plot,
            port,
        } => cmd::run::run(&cmd::run::RunArgs {
            config: config.as_deref(),
            duration_s: duration,
            log: log.as_deref(),
            scenario: scenario.as_deref(),
            json,
            stall_logger_ms,
            plot: plot.as_deref(),
            port: port.as_deref(),
        }),
        Command::EmulateRig {
            config,
            pty,
            link,
            port,
            imu_link,
            duration,
        } => cmd::emulate::run(&cmd::emulate::EmulateArgs {
            config: config.as_deref(),
            pty,
            link: link.as_deref(),
            port: port.as_deref(),
            imu_link: imu_link.as_deref(),
            duration_s: duration,
        }),
        Command::Bringup {
            step,
            config,
            port,
            yes,
            out,
            force,
            duration,
            volts,
        } => cmd::bringup::run(&cmd::bringup::BringupArgs {
            step: match step {
                BringupStep::Joystick => cmd::bringup::Step::Joystick,
                BringupStep::Encoders => cmd::bringup::Step::Encoders,
                BringupStep::Motors => cmd::bringup::Step::Motors,
                BringupStep::Offsets => cmd::bringup::Step::Offsets,
                BringupStep::Hover => cmd::bringup::Step::Hover,
            },
            config: config.as_deref(),
            port: port.as_deref(),
            yes,
            out: out.as_deref(),
            force,
            duration_s: duration,
            volts,
        }),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("{}", failure.message);
            ExitCode::from(failure.exit_code)
        }
    }
}

/// `tracing` to stderr; `RUST_LOG` filters (default: warnings, and the daemon's info).
fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,heli=info,heli_runtime=info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
