//! `heli bringup <step>`: from a new rig to a first flight, one step at a time, against the
//! rig the config names (the simulated one, the serial I/O board, or `heli emulate-rig`).
//!
//! - `joystick`: the joysticks found, and the configured one's axes and buttons live;
//! - `encoders`: live counts and angles, to check each axis's sign by moving it by hand;
//! - `motors`: short low-voltage pulses per motor, to check wiring and direction;
//! - `offsets`: the resting pitch and elevation (from the IMU's gravity vector, or with the
//!   arm held level by hand), written as `[encoders]` offsets;
//! - `hover`: the report's identification of `V_s_star` (raise `V_s` slowly until the arm
//!   holds level under elevation control), then `K_f`, written as `[plant] k_f`.
//!
//! A step that moves a motor asks for confirmation on a terminal, or needs `--yes`. Results go
//! to the config file `--out` names, which is never replaced without `--force`.

use std::io::{BufRead, IsTerminal};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

use heli_bringup::{
    BringupError, EncoderWatch, Ended, HoverId, Limits, MotorCheck, MotorName, OffsetsMeasurement,
    Procedure, PulseVerdict,
};
use heli_config::Config;
use heli_engine::EncoderConversion;
use heli_flight::rig::{BackendRig, Purpose};
use heli_flight::{Failure, Preflight, settings};

use super::say;
use heli_runtime::clock::MonotonicClock;
use heli_runtime::signals::StopSignals;
use heli_runtime::ticker::Ticker;

/// A bring-up step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Step {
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

/// `heli bringup`'s arguments.
#[derive(Debug, clap::Args)]
pub struct BringupArgs {
    /// joystick | encoders | motors | offsets | hover.
    #[arg(value_enum)]
    step: Step,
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
    #[arg(long = "duration")]
    duration_s: Option<f64>,
    /// The motor pulses' voltage, V.
    #[arg(long, default_value_t = 1.5)]
    volts: f64,
}

/// Asks on the terminal (`prompt` on stderr) and returns the line typed; without a terminal to
/// ask on, refuses with `refusal` (exit 2).
fn ask(prompt: &str, refusal: String) -> Result<String, Failure> {
    let stdin = std::io::stdin();
    if !stdin.is_terminal() {
        return Err(Failure::usage(refusal));
    }
    super::eprint(prompt);
    let mut line = String::new();
    let _ = stdin.lock().read_line(&mut line);
    Ok(line)
}

/// Asks before moving a motor: `--yes`, or "yes" typed on a terminal.
fn confirm(what: &str, yes: bool) -> Result<(), Failure> {
    if yes {
        return Ok(());
    }
    let line = ask(
        &format!(
            "{what} runs the motors. Clear the propellers, keep a hand on the emergency stop.\nType yes to go on: "
        ),
        format!(
            "heli bringup: {what} moves the motors: refusing without --yes (stdin is not a terminal to ask on)"
        ),
    )?;
    if line.trim() == "yes" {
        Ok(())
    } else {
        Err(Failure::usage("heli bringup: not confirmed; nothing moved"))
    }
}

/// The text the config came from (the built-in default without `--config`).
fn config_text(path: Option<&Path>) -> Result<String, Failure> {
    match path {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| Failure::internal(format!("{}: cannot read: {e}", p.display()))),
        None => Ok(heli_flight::DEFAULT_CONFIG.to_owned()),
    }
}

/// Writes `text` with `edits` (section, key, value) applied to `out`, keeping the comments;
/// refuses to replace a file without `force`, and checks the result parses as a config.
fn write_results(
    source: Option<&Path>,
    out: &Path,
    force: bool,
    edits: &[(&str, &str, Option<toml_edit::Item>)],
    note: &str,
) -> Result<(), Failure> {
    refuse_existing(out, force)?;
    let text = config_text(source)?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e| Failure::internal(format!("cannot edit the config: {e}")))?;
    for (section, key, value) in edits {
        let table = doc
            .entry(section)
            .or_insert_with(toml_edit::table)
            .as_table_mut()
            .ok_or_else(|| Failure::internal(format!("[{section}] is not a table")))?;
        match (value, table.get_mut(key)) {
            // A key that is there keeps its comments: only the value changes.
            (Some(toml_edit::Item::Value(v)), Some(toml_edit::Item::Value(old))) => {
                let decor = old.decor().clone();
                *old = v.clone();
                *old.decor_mut() = decor;
            }
            (Some(v), _) => {
                table.insert(key, v.clone());
            }
            (None, _) => {
                table.remove(key);
            }
        }
    }
    let mut written = doc.to_string();
    written.push_str(&format!("\n# {note}\n"));
    let name = out.display().to_string();
    Config::parse(&written, &name).map_err(|e| Failure::config(&e))?;
    std::fs::write(out, &written)
        .map_err(|e| Failure::internal(format!("{name}: cannot write: {e}")))?;
    Ok(())
}

/// A file that is there is not replaced without `--force`.
fn refuse_existing(out: &Path, force: bool) -> Result<(), Failure> {
    if out.exists() && !force {
        return Err(Failure::usage(format!(
            "{}: exists; refusing to replace it (give --force, or another --out)",
            out.display()
        )));
    }
    Ok(())
}

/// `--out` is given, and does not exist unless `--force`: checked before anything is opened,
/// so a refused file costs no measurement.
fn out_required(args: &BringupArgs) -> Result<(), Failure> {
    match args.out.as_deref() {
        None => Err(Failure::usage(
            "heli bringup: give --out FILE: the results are written to a config file of your naming",
        )),
        Some(out) => refuse_existing(out, args.force),
    }
}

/// Runs `heli bringup`.
pub fn run(args: &BringupArgs) -> Result<(), Failure> {
    let config = heli_flight::load_config(args.config.as_deref())?;
    let preflight = heli_flight::preflight(&config, None)?;
    if matches!(args.step, Step::Offsets | Step::Hover) {
        out_required(args)?;
    }
    if matches!(args.step, Step::Motors | Step::Hover) {
        confirm(
            match args.step {
                Step::Motors => "heli bringup motors",
                _ => "heli bringup hover",
            },
            args.yes,
        )?;
    }
    heli_flight::positive_seconds("--duration", args.duration_s)?;
    let motor_max_v = config.file.control.motor_max_v;
    if !(args.volts.is_finite() && args.volts > 0.0 && args.volts <= motor_max_v) {
        return Err(Failure::usage(format!(
            "--volts must be within (0, {motor_max_v}] V ([control] motor_max_v), got {}",
            args.volts
        )));
    }
    // The first stop request asks a step to finish safely, the second cuts.
    let signals = StopSignals::install()
        .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
    let stop = signals.counter();
    if args.step == Step::Joystick {
        // The joystick alone: no rig needed.
        return joystick(&config, args, &stop);
    }
    // Every exit path, a panic's unwinding too (a closed stdout), stops the motors and
    // disarms the board: the rig's `Drop`.
    let mut rig =
        heli_flight::rig::open(&preflight, args.port.as_deref(), Purpose::Bringup, &stop)?;
    match args.step {
        Step::Joystick => Ok(()),
        Step::Encoders => encoders(&preflight, &mut rig, args, &stop),
        Step::Motors => motors(&preflight, &mut rig, args, &stop),
        Step::Offsets => offsets(&preflight, &mut rig, args, &stop),
        Step::Hover => hover(&preflight, &mut rig, args, &stop),
    }
}

/// Drives `procedure` on the rig at the loop rate with the envelope of `[supervisor]`
/// (`conversion`: counts to radians), printing what `observe` says.
fn drive<P: Procedure>(
    preflight: &Preflight,
    rig: &mut BackendRig,
    conversion: EncoderConversion,
    stop: &AtomicU32,
    procedure: &mut P,
    observe: &mut dyn FnMut(&P, f64),
) -> Result<Ended, BringupError> {
    let mut ticker = Ticker::at_rate_hz(MonotonicClock, preflight.config.file.control_loop.rate_hz);
    heli_bringup::run(
        rig,
        &mut |rig: &mut BackendRig, dt_s| {
            rig.advance(dt_s);
        },
        &mut ticker,
        &Limits {
            conversion,
            envelope: preflight.supervisor.envelope(),
        },
        stop,
        procedure,
        observe,
    )
}

/// A failed step as the user sees it: the motors were cut (exit 3).
fn cut(step: &str, e: &BringupError, hint: &str) -> Failure {
    let hint = if matches!(e, BringupError::Envelope(_)) {
        hint
    } else {
        ""
    };
    Failure::rig(format!("heli bringup {step}: {e}: motors cut{hint}"))
}

/// Lists the evdev devices with two axes; with `[joystick] device`, shows its axes (as the
/// daemon shapes them: dead zone, sign) and the logical buttons live.
fn joystick(config: &Config, args: &BringupArgs, stop: &AtomicU32) -> Result<(), Failure> {
    let found = heli_hal_evdev::find_joysticks();
    if found.is_empty() {
        say!(
            "no evdev device with two axes found that this user can open (is it plugged in? is the user in the input group?)"
        );
    }
    for (path, name) in &found {
        say!("{}  {name}", path.display());
    }
    let Some(device) = &config.file.joystick.device else {
        say!(
            "[joystick] device is not set in {}: put one of the above (or its /dev/input/by-id/*-event-joystick link) there",
            config.source
        );
        return Ok(());
    };
    let Some(reader) = heli_flight::joystick::start(config)? else {
        return Ok(());
    };
    say!(
        "{device}: move the stick and press the buttons (x: pitch or travel rate, y: elevation rate; arm {}, land {}, cut {}). Ctrl-C ends.",
        config.file.joystick.arm_button,
        config.file.joystick.land_button,
        config.file.joystick.cut_button
    );
    let start = std::time::Instant::now();
    let mut last_line = None;
    while stop.load(Ordering::Relaxed) == 0
        && args
            .duration_s
            .is_none_or(|d| start.elapsed().as_secs_f64() < d)
    {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let Some((s, _)) = reader.slot.latest() else {
            continue;
        };
        let b = |bit: u32, name: &'static str| if s.buttons & bit != 0 { name } else { "" };
        let line = format!(
            "x {:+.2}  y {:+.2}  {} {} {}",
            s.x,
            s.y,
            b(heli_hal::buttons::ARM, "ARM"),
            b(heli_hal::buttons::LAND, "LAND"),
            b(heli_hal::buttons::CUT, "CUT")
        );
        if last_line.as_ref() != Some(&line) {
            say!("{line}");
            last_line = Some(line);
        }
    }
    Ok(())
}

fn encoders(
    preflight: &Preflight,
    rig: &mut BackendRig,
    args: &BringupArgs,
    stop: &AtomicU32,
) -> Result<(), Failure> {
    let terminal = std::io::stderr().is_terminal();
    say!(
        "Move each axis by hand and check its sign: pitch + is front motor up, elevation + is \
         the head up (0 is the arm level), travel + is the way the arm turns when the head \
         pitches front down. Ctrl-C ends."
    );
    let mut watch = EncoderWatch::new(args.duration_s);
    let mut next_line_s = 0.0;
    let conversion = settings::encoder_conversion(&preflight.config);
    drive(preflight, rig, conversion, stop, &mut watch, &mut |w, t| {
        if let Some((c, m)) = w.last()
            && t >= next_line_s
        {
            let text = format!(
                "travel {:+7} counts {:+.3} rad | pitch {:+6} counts {:+.3} rad | elevation {:+6} counts {:+.3} rad",
                c.travel, m.lambda_rad, c.pitch, m.p_rad, c.elevation, m.e_rad
            );
            if terminal {
                super::eprint(&format!("\r\x1b[2K{text}"));
            } else {
                say!("{text}");
            }
            next_line_s = t + if terminal { 0.1 } else { 0.5 };
        }
    })
    .map_err(|e| cut("encoders", &e, ""))?;
    if terminal {
        super::eprint("\n");
    }
    if let Some((c, m)) = watch.last() {
        say!(
            "last: travel {} counts ({:+.4} rad), pitch {} counts ({:+.4} rad), elevation {} counts ({:+.4} rad)",
            c.travel,
            m.lambda_rad,
            c.pitch,
            m.p_rad,
            c.elevation,
            m.e_rad
        );
        let names = ["travel", "pitch", "elevation"];
        for (name, (lo, hi)) in names.iter().zip(watch.range_rad()) {
            say!("{name}: seen from {lo:+.4} to {hi:+.4} rad");
        }
    }
    Ok(())
}

/// Motor pulses: each motor alone at `--volts` for a second, twice, with what the encoders
/// saw.
fn motors(
    preflight: &Preflight,
    rig: &mut BackendRig,
    args: &BringupArgs,
    stop: &AtomicU32,
) -> Result<(), Failure> {
    let mut check = MotorCheck::new(args.volts, 1.0, 1.0);
    let (mut announced, mut judged) = (None, 0);
    let conversion = settings::encoder_conversion(&preflight.config);
    let ended = drive(preflight, rig, conversion, stop, &mut check, &mut |c, t| {
        for r in c.results().skip(judged) {
            judged += 1;
            let dp = r.pitch_change_rad;
            let de = r.elevation_rise_rad;
            match r.verdict {
                PulseVerdict::TooLittle => say!(
                    "  pitch moved {dp:+.3} rad, elevation {de:+.3} rad: too little to tell the direction (expected at low voltage on the table). Watch the propeller: it must blow down."
                ),
                PulseVerdict::Right => say!(
                    "  pitch moved {dp:+.3} rad ({}), elevation {de:+.3} rad: direction right",
                    if dp > 0.0 { "front up" } else { "front down" }
                ),
                PulseVerdict::Wrong => say!(
                    "  pitch moved {dp:+.3} rad, the wrong way: motor wires swapped, propeller reversed, or encoders.pitch_sign wrong"
                ),
            }
        }
        if let Some((k, motor)) = c.pulse_at(t)
            && announced != Some(k)
        {
            announced = Some(k);
            say!(
                "{} motor at {:.1} V for {:.1} s",
                motor.name(),
                c.volts(),
                c.pulse_s()
            );
        }
    })
    .map_err(|e| cut("motors", &e, "; lower --volts"))?;
    if ended == Ended::Stopped {
        say!("stopped: motors 0 V");
        return Ok(());
    }
    let wrong: Vec<&str> = check.wrong().map(MotorName::name).collect();
    if wrong.is_empty() {
        say!("motors: done, motors 0 V");
        Ok(())
    } else {
        Err(Failure::rig(format!(
            "heli bringup motors: the {} motor moved the pitch the wrong way",
            wrong.join(" and ")
        )))
    }
}

/// The resting offsets: `offset = true angle at rest - encoder angle at rest`, the true angle
/// from the IMU's gravity vector (averaged), or, without an IMU, level by hand.
fn offsets(
    preflight: &Preflight,
    rig: &mut BackendRig,
    args: &BringupArgs,
    stop: &AtomicU32,
) -> Result<(), Failure> {
    let average_s = args.duration_s.unwrap_or(3.0);
    let with_imu = rig.has_imu();
    if !with_imu {
        ask(
            "No IMU: hold the arm level (spirit level on the arm and on the head) and press Enter: ",
            "heli bringup offsets: no IMU on this rig ([imu] device), and no terminal to ask on: hold the arm level by hand and run it on a terminal".to_owned(),
        )?;
    } else {
        say!(
            "Leave the helicopter resting on the table; averaging {average_s:.1} s of the IMU's gravity vector."
        );
    }
    // The encoders without offsets: the offsets are what is measured.
    let mut zero_offsets = settings::encoder_conversion(&preflight.config);
    zero_offsets.offset_rad = [0.0; 3];
    let mut measurement = OffsetsMeasurement::new(average_s, with_imu);
    let ended = drive(
        preflight,
        rig,
        zero_offsets,
        stop,
        &mut measurement,
        &mut |_, _| {},
    )
    .map_err(|e| cut("offsets", &e, ""))?;
    if ended == Ended::Stopped {
        return Err(Failure::usage(
            "heli bringup offsets: stopped; nothing written",
        ));
    }
    let Some(r) = measurement.result() else {
        let why = match rig.imu_report() {
            Some((_, Some(e))) => format!(" (the IMU was lost: {e})"),
            Some((Some(s), None)) => format!(
                " ({} requests, {} replies, {} timeouts, {} bad)",
                s.requests, s.replies, s.timeouts, s.bad_replies
            ),
            _ => String::new(),
        };
        return Err(Failure::rig(format!(
            "heli bringup offsets: only {} IMU readings in {average_s} s: is the IMU answering?{why}",
            measurement.imu_readings()
        )));
    };
    let how = if with_imu {
        format!("IMU gravity vector, {} readings", r.imu_readings)
    } else {
        "held level by hand".to_owned()
    };
    say!(
        "resting: encoders pitch {:+.4} rad, elevation {:+.4} rad (without offsets); true pitch {:+.4} rad, elevation {:+.4} rad ({how})",
        r.encoder_pitch_rad,
        r.encoder_elevation_rad,
        r.true_pitch_rad,
        r.true_elevation_rad
    );
    say!(
        "encoders.pitch_offset_rad = {:.4}\nencoders.elevation_offset_rad = {:.4}",
        r.pitch_offset_rad(),
        r.elevation_offset_rad()
    );
    let out = args.out.as_deref().unwrap_or(Path::new("-"));
    write_results(
        args.config.as_deref(),
        out,
        args.force,
        &[
            (
                "encoders",
                "pitch_offset_rad",
                Some(toml_edit::value(round4(r.pitch_offset_rad()))),
            ),
            (
                "encoders",
                "elevation_offset_rad",
                Some(toml_edit::value(round4(r.elevation_offset_rad()))),
            ),
        ],
        &format!("[encoders] offsets from `heli bringup offsets` ({how})."),
    )?;
    say!("written: {}", out.display());
    Ok(())
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// The hover identification, flown at the loop rate with the envelope checked every tick.
fn hover(
    preflight: &Preflight,
    rig: &mut BackendRig,
    args: &BringupArgs,
    stop: &AtomicU32,
) -> Result<(), Failure> {
    let settings = settings::hover_id_settings(&preflight.config, &preflight.gains);
    let mut id = HoverId::new(settings)
        .map_err(|e| Failure::internal(format!("hover identification: {e}")))?;
    say!(
        "raising V_s from {:.2} V at {:.2} V/s until the arm holds level, then averaging {:.0} s",
        settings.start_v_s,
        settings.ramp_v_per_s,
        settings.measure_s
    );
    let mut phase = id.phase();
    let mut landing_said = false;
    let conversion = heli_flight::settings::encoder_conversion(&preflight.config);
    drive(preflight, rig, conversion, stop, &mut id, &mut |id, _| {
        if stop.load(Ordering::Relaxed) > 0 && !landing_said {
            say!("stop requested: landing (a second request cuts the motors)");
            landing_said = true;
        }
        if id.phase() != phase {
            phase = id.phase();
            say!(
                "{:7.2} s  {}  (V_s {:.3} V, elevation {:+.3} rad)",
                id.time_s(),
                phase.name(),
                id.v_s(),
                id.elevation_rad()
            );
        }
    })
    .map_err(|e| cut("hover", &e, ""))?;
    let r = match id.result() {
        Some(Ok(r)) => r,
        Some(Err(e)) => {
            return Err(Failure::rig(format!(
                "heli bringup hover: {e}; landed, nothing written"
            )));
        }
        None => {
            return Err(Failure::internal(
                "hover identification ended without a result".to_owned(),
            ));
        }
    };
    let k_f = r
        .motor_constant_n_per_v(preflight.gains.plant.params().geometry())
        .ok_or_else(|| {
            Failure::rig(format!(
                "heli bringup hover: V_s_star = {} V gives no K_f",
                r.v_s_star
            ))
        })?;
    say!(
        "V_s_star = {:.4} V (sd {:.3} V over {} ticks, mean elevation {:+.4} rad)\nK_f = {:.5} N/V",
        r.v_s_star,
        r.v_s_sd,
        r.samples,
        r.mean_elevation_rad,
        k_f
    );
    let out = args.out.as_deref().unwrap_or(Path::new("-"));
    write_results(
        args.config.as_deref(),
        out,
        args.force,
        &[
            (
                "plant",
                "k_f",
                Some(toml_edit::value((k_f * 1e5).round() / 1e5)),
            ),
            ("plant", "v_s_star", None),
        ],
        &format!(
            "[plant] k_f from `heli bringup hover`: V_s_star = {:.4} V measured at level.",
            r.v_s_star
        ),
    )?;
    say!("written: {}", out.display());
    Ok(())
}
