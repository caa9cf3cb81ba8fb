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

use std::io::{BufRead, IsTerminal, Write as _};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use heli_config::{Config, RigBackend};
use heli_control::{HoverId, HoverPhase, Measurement};
use heli_engine::EncoderConversion;
use heli_hal::{EncoderCounts, HalError, ImuSample, MotorCommand, Rig, RigSample};
use heli_hal_sim::SimRig;
use heli_runtime::clock::{Clock, MonotonicClock};

use crate::{EXIT_CONFIG, EXIT_RIG_FAULT, Failure};

/// The step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// The joysticks found, and the configured one's axes and buttons live.
    Joystick,
    /// Live counts and angles.
    Encoders,
    /// Motor pulses.
    Motors,
    /// Resting offsets.
    Offsets,
    /// Hover voltage and motor constant.
    Hover,
}

/// The command's arguments.
#[derive(Debug)]
pub struct BringupArgs<'a> {
    /// Which step.
    pub step: Step,
    /// `--config`.
    pub config: Option<&'a Path>,
    /// `--port`.
    pub port: Option<&'a str>,
    /// `--yes`: no confirmation for steps that move a motor.
    pub yes: bool,
    /// `--out`: where results go.
    pub out: Option<&'a Path>,
    /// `--force`: replace `--out` if it exists.
    pub force: bool,
    /// `--duration`, s: how long `encoders` shows, or `offsets` averages.
    pub duration_s: Option<f64>,
    /// `--volts`: the motor pulses' voltage, V.
    pub volts: f64,
}

/// The rig for bring-up: the simulated one stepped in real time, or the I/O board.
enum BringupRig {
    Sim(Box<SimRig>),
    Board(Box<super::rig::BoardRig>),
}

impl BringupRig {
    fn open(config: &Config, port: Option<&str>) -> Result<Self, Failure> {
        match config.file.rig.backend {
            RigBackend::Sim => {
                let plant = config
                    .plant()
                    .map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
                let scenario = heli_scenario::Scenario::hover();
                let mut settings = heli_sim::sim_settings(config, &scenario);
                settings.start = heli_hal_sim::Start::Rest;
                // The simulated rig has its IMU, so that `offsets` works against it too.
                let rig = SimRig::new(plant, settings).with_imu(heli_sim::sim_imu_settings(config));
                Ok(Self::Sim(Box::new(rig)))
            }
            RigBackend::Serial => Ok(Self::Board(Box::new(super::rig::connect_serial(
                config, port,
            )?))),
        }
    }

    /// Moves simulated time on; the board's time moves by itself.
    fn advance(&mut self, dt_s: f64) {
        if let Self::Sim(s) = self {
            s.advance(dt_s);
        }
    }

    fn rig(&mut self) -> &mut dyn Rig {
        match self {
            Self::Sim(s) => s.as_mut(),
            Self::Board(b) => b.as_mut(),
        }
    }
}

impl Drop for BringupRig {
    fn drop(&mut self) {
        let _ = self.rig().stop_motors();
    }
}

/// A fixed-rate loop on the monotonic clock (bring-up is not hard real time: a late tick just
/// runs late).
struct Ticker {
    clock: MonotonicClock,
    period_ns: u64,
    deadline: u64,
    t0: u64,
}

impl Ticker {
    fn new(rate_hz: f64) -> Self {
        let clock = MonotonicClock;
        let now = clock.now_ns();
        Self {
            clock,
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            deadline: now,
            t0: now,
        }
    }

    /// Sleeps to the next period; returns the seconds since the start.
    fn tick(&mut self) -> f64 {
        self.deadline += self.period_ns;
        let now = self.clock.now_ns();
        if self.deadline < now {
            self.deadline = now;
        }
        self.clock.sleep_until_ns(self.deadline);
        (self.clock.now_ns() - self.t0) as f64 * 1e-9
    }

    fn dt_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }
}

/// SIGINT/SIGTERM count: the first asks a step to finish safely, the second cuts.
fn stop_requests() -> Result<Arc<AtomicUsize>, Failure> {
    let count = Arc::new(AtomicUsize::new(0));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        let c = Arc::clone(&count);
        // SAFETY-free: signal_hook's low-level register is unsafe; its flag API is not, so
        // count through a counter thread instead.
        let mut signals = signal_hook::iterator::Signals::new([signal])
            .map_err(|e| Failure::internal(format!("cannot watch signals: {e}")))?;
        std::thread::spawn(move || {
            for _ in signals.forever() {
                c.fetch_add(1, Ordering::Relaxed);
            }
        });
    }
    Ok(count)
}

fn rig_fault(what: &str, e: HalError) -> Failure {
    Failure {
        message: format!("heli bringup: {what}: {e} (motors at 0 V)"),
        exit_code: EXIT_RIG_FAULT,
    }
}

/// Asks on the terminal (`prompt` on stderr) and returns the line typed; without a terminal to
/// ask on, refuses with `refusal` (exit 2).
fn ask(prompt: &str, refusal: String) -> Result<String, Failure> {
    let stdin = std::io::stdin();
    if !stdin.is_terminal() {
        return Err(Failure {
            message: refusal,
            exit_code: EXIT_CONFIG,
        });
    }
    eprint!("{prompt}");
    let _ = std::io::stderr().flush();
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
        Err(Failure {
            message: "heli bringup: not confirmed; nothing moved".to_owned(),
            exit_code: EXIT_CONFIG,
        })
    }
}

/// The text the config came from (the built-in default without `--config`).
fn config_text(path: Option<&Path>) -> Result<String, Failure> {
    match path {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| Failure::internal(format!("{}: cannot read: {e}", p.display()))),
        None => Ok(super::DEFAULT_CONFIG.to_owned()),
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
    if out.exists() && !force {
        return Err(Failure {
            message: format!(
                "{}: exists; refusing to replace it (give --force, or another --out)",
                out.display()
            ),
            exit_code: EXIT_CONFIG,
        });
    }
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

/// `--out` is given, and does not exist unless `--force`: checked before anything is opened,
/// so a refused file costs no measurement.
fn out_required(args: &BringupArgs<'_>) -> Result<(), Failure> {
    match args.out {
        None => Err(Failure {
            message: "heli bringup: give --out FILE: the results are written to a config file of your naming"
                .to_owned(),
            exit_code: EXIT_CONFIG,
        }),
        Some(out) if out.exists() && !args.force => Err(Failure {
            message: format!(
                "{}: exists; refusing to replace it (give --force, or another --out)",
                out.display()
            ),
            exit_code: EXIT_CONFIG,
        }),
        Some(_) => Ok(()),
    }
}

/// Runs `heli bringup`.
pub fn run(args: &BringupArgs<'_>) -> Result<(), Failure> {
    let config = super::load_config(args.config)?;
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
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(Failure {
            message: format!("--duration must be a positive number of seconds, got {d}"),
            exit_code: EXIT_CONFIG,
        });
    }
    if !(args.volts.is_finite()
        && args.volts > 0.0
        && args.volts <= config.file.control.motor_max_v)
    {
        return Err(Failure {
            message: format!(
                "--volts must be within (0, {}] V ([control] motor_max_v), got {}",
                config.file.control.motor_max_v, args.volts
            ),
            exit_code: EXIT_CONFIG,
        });
    }
    let stop = stop_requests()?;
    if args.step == Step::Joystick {
        // The joystick alone: no rig needed.
        return joystick(&config, args, &stop);
    }
    let mut rig = BringupRig::open(&config, args.port)?;
    // Every exit path, a panic's unwinding too (a closed stdout), stops the motors and
    // disarms the board: `BringupRig`'s `Drop`.
    match args.step {
        Step::Joystick => Ok(()),
        Step::Encoders => encoders(&config, &mut rig, args, &stop),
        Step::Motors => motors(&config, &mut rig, args, &stop),
        Step::Offsets => offsets(&config, &mut rig, args, &stop),
        Step::Hover => hover(&config, &mut rig, args, &stop),
    }
}

/// Lists the evdev devices with two axes; with `[joystick] device`, shows its axes (as the
/// daemon shapes them: dead zone, sign) and the logical buttons live.
fn joystick(config: &Config, args: &BringupArgs<'_>, stop: &AtomicUsize) -> Result<(), Failure> {
    let found = heli_hal_evdev::find_joysticks();
    if found.is_empty() {
        println!(
            "no evdev device with two axes found that this user can open (is it plugged in? is the user in the input group?)"
        );
    }
    for (path, name) in &found {
        println!("{}  {name}", path.display());
    }
    let Some(device) = &config.file.joystick.device else {
        println!(
            "[joystick] device is not set in {}: put one of the above (or its /dev/input/by-id/*-event-joystick link) there",
            config.source
        );
        return Ok(());
    };
    let Some(reader) = super::joystick::start(config)? else {
        return Ok(());
    };
    println!(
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
            println!("{line}");
            last_line = Some(line);
        }
    }
    Ok(())
}

/// The supervisor's flight envelope (`[supervisor] envelope_*`), checked every tick of a step
/// that moves a motor: outside it, the step ends with the motors cut (exit 3).
fn inside_envelope(
    config: &Config,
    m: &Measurement,
    step: &str,
    hint: &str,
) -> Result<(), Failure> {
    let env = &config.file.supervisor;
    if m.p_rad.abs() > env.envelope_pitch_rad || m.e_rad > env.envelope_elevation_max_rad {
        return Err(Failure {
            message: format!(
                "{step}: the rig left the envelope (pitch {:+.3}, elevation {:+.3} rad): motors cut{hint}",
                m.p_rad, m.e_rad
            ),
            exit_code: EXIT_RIG_FAULT,
        });
    }
    Ok(())
}

fn read(rig: &mut BringupRig, dt_s: f64) -> Result<RigSample, HalError> {
    rig.advance(dt_s);
    rig.rig().read()
}

fn encoders(
    config: &Config,
    rig: &mut BringupRig,
    args: &BringupArgs<'_>,
    stop: &AtomicUsize,
) -> Result<(), Failure> {
    let conv = EncoderConversion::from_config(config);
    let terminal = std::io::stderr().is_terminal();
    println!(
        "Move each axis by hand and check its sign: pitch + is front motor up, elevation + is \
         the head up (0 is the arm level), travel + is the way the arm turns when the head \
         pitches front down. Ctrl-C ends."
    );
    let mut ticker = Ticker::new(config.file.control_loop.rate_hz);
    let mut next_line_s = 0.0;
    let mut last: Option<(EncoderCounts, Measurement)> = None;
    let mut min_max = [(f64::INFINITY, f64::NEG_INFINITY); 3];
    loop {
        let t = ticker.tick();
        if stop.load(Ordering::Relaxed) > 0 || args.duration_s.is_some_and(|d| t >= d) {
            break;
        }
        let sample = read(rig, ticker.dt_s()).map_err(|e| rig_fault("reading the encoders", e))?;
        let m = conv.measure(sample.counts);
        for (k, v) in [m.lambda_rad, m.p_rad, m.e_rad].into_iter().enumerate() {
            min_max[k].0 = min_max[k].0.min(v);
            min_max[k].1 = min_max[k].1.max(v);
        }
        last = Some((sample.counts, m));
        if t >= next_line_s {
            let c = sample.counts;
            let text = format!(
                "travel {:+7} counts {:+.3} rad | pitch {:+6} counts {:+.3} rad | elevation {:+6} counts {:+.3} rad",
                c.travel, m.lambda_rad, c.pitch, m.p_rad, c.elevation, m.e_rad
            );
            if terminal {
                eprint!("\r\x1b[2K{text}");
            } else {
                println!("{text}");
            }
            next_line_s = t + if terminal { 0.1 } else { 0.5 };
        }
    }
    if terminal {
        eprintln!();
    }
    if let Some((c, m)) = last {
        println!(
            "last: travel {} counts ({:+.4} rad), pitch {} counts ({:+.4} rad), elevation {} counts ({:+.4} rad)",
            c.travel, m.lambda_rad, c.pitch, m.p_rad, c.elevation, m.e_rad
        );
        let names = ["travel", "pitch", "elevation"];
        for (name, (lo, hi)) in names.iter().zip(min_max) {
            println!("{name}: seen from {lo:+.4} to {hi:+.4} rad");
        }
    }
    Ok(())
}

/// Motor pulses: each motor alone at `--volts` for a second, twice, with what the encoders
/// saw.
fn motors(
    config: &Config,
    rig: &mut BringupRig,
    args: &BringupArgs<'_>,
    stop: &AtomicUsize,
) -> Result<(), Failure> {
    let conv = EncoderConversion::from_config(config);
    let mut ticker = Ticker::new(config.file.control_loop.rate_hz);
    let dt = ticker.dt_s();
    let first = read(rig, 0.0).map_err(|e| rig_fault("reading the encoders", e))?;
    let rest = conv.measure(first.counts);
    rig.rig()
        .set_armed(true)
        .map_err(|e| rig_fault("arming the board", e))?;
    // (motor name, front V, back V, the pitch direction a correctly wired motor gives)
    let pulses = [
        ("front", args.volts, 0.0, 1.0),
        ("back", 0.0, args.volts, -1.0),
        ("front", args.volts, 0.0, 1.0),
        ("back", 0.0, args.volts, -1.0),
    ];
    let pulse_s = 1.0;
    let pause_s = 1.0;
    let mut wrong = Vec::new();
    for (name, front, back, expect) in pulses {
        println!(
            "{name} motor at {:.1} V for {pulse_s:.1} s",
            front.max(back)
        );
        let (mut dp_max, mut dp_min, mut de_max) = (0.0f64, 0.0f64, 0.0f64);
        let start = ticker.tick();
        loop {
            let t = ticker.tick() - start;
            if t >= pulse_s + pause_s {
                break;
            }
            if stop.load(Ordering::Relaxed) > 0 {
                println!("stopped: motors 0 V");
                return Ok(());
            }
            let s = read(rig, dt).map_err(|e| rig_fault("during the pulse", e))?;
            let m = conv.measure(s.counts);
            inside_envelope(config, &m, "heli bringup motors", "; lower --volts")?;
            dp_max = dp_max.max(m.p_rad - rest.p_rad);
            dp_min = dp_min.min(m.p_rad - rest.p_rad);
            de_max = de_max.max(m.e_rad - rest.e_rad);
            let cmd = if t < pulse_s {
                MotorCommand::new(front, back)
            } else {
                MotorCommand::ZERO
            };
            rig.rig()
                .write_motors(cmd)
                .map_err(|e| rig_fault("writing the motors", e))?;
        }
        let dp = if dp_max >= -dp_min { dp_max } else { dp_min };
        if dp.abs() < 0.01 {
            println!(
                "  pitch moved {dp:+.3} rad, elevation {de_max:+.3} rad: too little to tell the direction (expected at low voltage on the table). Watch the propeller: it must blow down."
            );
        } else if dp.signum() == expect {
            println!(
                "  pitch moved {dp:+.3} rad ({}), elevation {de_max:+.3} rad: direction right",
                if expect > 0.0 {
                    "front up"
                } else {
                    "front down"
                }
            );
        } else {
            println!(
                "  pitch moved {dp:+.3} rad, the wrong way: motor wires swapped, propeller reversed, or encoders.pitch_sign wrong"
            );
            wrong.push(name);
        }
    }
    rig.rig()
        .stop_motors()
        .map_err(|e| rig_fault("stopping the motors", e))?;
    if wrong.is_empty() {
        println!("motors: done, motors 0 V");
        Ok(())
    } else {
        Err(Failure {
            message: format!(
                "heli bringup motors: the {} motor moved the pitch the wrong way",
                wrong.join(" and ")
            ),
            exit_code: EXIT_RIG_FAULT,
        })
    }
}

/// Pitch and elevation of gravity as the IMU sees it (helicopter frame).
fn imu_attitude(imu: &ImuSample) -> Option<(f64, f64)> {
    let a = heli_protocol::imu::remap_to_heli(imu.accel_m_per_s2);
    heli_protocol::imu::accel_attitude(a)
        .map(|att| (f64::from(att.pitch), f64::from(att.elevation)))
}

/// The resting offsets: `offset = true angle at rest - encoder angle at rest`, the true angle
/// from the IMU's gravity vector (averaged), or, without an IMU, level by hand.
fn offsets(
    config: &Config,
    rig: &mut BringupRig,
    args: &BringupArgs<'_>,
    stop: &AtomicUsize,
) -> Result<(), Failure> {
    let mut zero_offsets = config.clone();
    zero_offsets.file.encoders.pitch_offset_rad = 0.0;
    zero_offsets.file.encoders.elevation_offset_rad = 0.0;
    let conv = EncoderConversion::from_config(&zero_offsets);
    let average_s = args.duration_s.unwrap_or(3.0);
    let mut ticker = Ticker::new(config.file.control_loop.rate_hz);
    let dt = ticker.dt_s();
    read(rig, 0.0).map_err(|e| rig_fault("reading the encoders", e))?;
    let with_imu = match rig {
        BringupRig::Sim(_) => true,
        BringupRig::Board(b) => b.imu_stats().is_some(),
    };
    if !with_imu {
        ask(
            "No IMU: hold the arm level (spirit level on the arm and on the head) and press Enter: ",
            "heli bringup offsets: no IMU on this rig ([imu] device), and no terminal to ask on: hold the arm level by hand and run it on a terminal".to_owned(),
        )?;
    } else {
        println!(
            "Leave the helicopter resting on the table; averaging {average_s:.1} s of the IMU's gravity vector."
        );
    }
    let (mut enc_p, mut enc_e, mut n_enc) = (0.0, 0.0, 0u64);
    let (mut imu_p, mut imu_e, mut n_imu) = (0.0, 0.0, 0u64);
    let start = ticker.tick();
    while ticker.tick() - start < average_s {
        if stop.load(Ordering::Relaxed) > 0 {
            return Err(Failure {
                message: "heli bringup offsets: stopped; nothing written".to_owned(),
                exit_code: EXIT_CONFIG,
            });
        }
        let s = read(rig, dt).map_err(|e| rig_fault("reading the encoders", e))?;
        let m = conv.measure(s.counts);
        enc_p += m.p_rad;
        enc_e += m.e_rad;
        n_enc += 1;
        if let Some(imu) = s.imu.filter(|i| i.fresh)
            && let Some((p, e)) = imu_attitude(&imu)
        {
            imu_p += p;
            imu_e += e;
            n_imu += 1;
        }
    }
    let (enc_p, enc_e) = (enc_p / n_enc.max(1) as f64, enc_e / n_enc.max(1) as f64);
    let (true_p, true_e, how) = if with_imu {
        if n_imu < 10 {
            let why = match rig {
                BringupRig::Board(b) => match (b.imu_lost(), b.imu_stats()) {
                    (Some(e), _) => format!(" (the IMU was lost: {e})"),
                    (None, Some(s)) => format!(
                        " ({} requests, {} replies, {} timeouts, {} bad)",
                        s.requests, s.replies, s.timeouts, s.bad_replies
                    ),
                    (None, None) => String::new(),
                },
                BringupRig::Sim(_) => String::new(),
            };
            return Err(Failure {
                message: format!(
                    "heli bringup offsets: only {n_imu} IMU readings in {average_s} s: is the IMU answering?{why}"
                ),
                exit_code: EXIT_RIG_FAULT,
            });
        }
        (
            imu_p / n_imu as f64,
            imu_e / n_imu as f64,
            format!("IMU gravity vector, {n_imu} readings"),
        )
    } else {
        (0.0, 0.0, "held level by hand".to_owned())
    };
    let pitch_offset = true_p - enc_p;
    let elevation_offset = true_e - enc_e;
    println!(
        "resting: encoders pitch {enc_p:+.4} rad, elevation {enc_e:+.4} rad (without offsets); true pitch {true_p:+.4} rad, elevation {true_e:+.4} rad ({how})"
    );
    println!(
        "encoders.pitch_offset_rad = {pitch_offset:.4}\nencoders.elevation_offset_rad = {elevation_offset:.4}"
    );
    let out = args.out.unwrap_or(Path::new("-"));
    write_results(
        args.config,
        out,
        args.force,
        &[
            (
                "encoders",
                "pitch_offset_rad",
                Some(toml_edit::value(round4(pitch_offset))),
            ),
            (
                "encoders",
                "elevation_offset_rad",
                Some(toml_edit::value(round4(elevation_offset))),
            ),
        ],
        &format!("[encoders] offsets from `heli bringup offsets` ({how})."),
    )?;
    println!("written: {}", out.display());
    Ok(())
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// The hover identification, flown at the loop rate with the envelope checked every tick.
fn hover(
    config: &Config,
    rig: &mut BringupRig,
    args: &BringupArgs<'_>,
    stop: &AtomicUsize,
) -> Result<(), Failure> {
    let gains = heli_gains::design(config).map_err(|e| Failure::config(&e))?;
    let settings = heli_engine::bringup::hover_id_settings(config, &gains);
    let mut id = HoverId::new(settings)
        .map_err(|e| Failure::internal(format!("hover identification: {e}")))?;
    let conv = EncoderConversion::from_config(config);
    let mut ticker = Ticker::new(config.file.control_loop.rate_hz);
    let dt = ticker.dt_s();
    read(rig, 0.0).map_err(|e| rig_fault("reading the encoders", e))?;
    rig.rig()
        .set_armed(true)
        .map_err(|e| rig_fault("arming the board", e))?;
    println!(
        "raising V_s from {:.2} V at {:.2} V/s until the arm holds level, then averaging {:.0} s",
        settings.start_v_s, settings.ramp_v_per_s, settings.measure_s
    );
    let mut phase = id.phase();
    let mut landing_asked = false;
    while id.phase() != HoverPhase::Done {
        ticker.tick();
        let stops = stop.load(Ordering::Relaxed);
        if stops >= 2 {
            return Err(Failure {
                message: "heli bringup hover: second stop request: motors cut".to_owned(),
                exit_code: EXIT_RIG_FAULT,
            });
        }
        if stops == 1 && !landing_asked {
            println!("stop requested: landing (a second request cuts the motors)");
            id.abort();
            landing_asked = true;
        }
        let s = read(rig, dt).map_err(|e| rig_fault("in flight", e))?;
        let m = conv.measure(s.counts);
        inside_envelope(config, &m, "heli bringup hover", "")?;
        let v = id.step(&m);
        rig.rig()
            .write_motors(MotorCommand::new(v.front, v.back))
            .map_err(|e| rig_fault("writing the motors", e))?;
        if id.phase() != phase {
            phase = id.phase();
            println!(
                "{:7.2} s  {}  (V_s {:.3} V, elevation {:+.3} rad)",
                id.time_s(),
                phase.name(),
                id.v_s(),
                m.e_rad
            );
        }
    }
    rig.rig()
        .stop_motors()
        .map_err(|e| rig_fault("stopping the motors", e))?;
    let r = match id.result() {
        Some(Ok(r)) => r,
        Some(Err(e)) => {
            return Err(Failure {
                message: format!("heli bringup hover: {e}; landed, nothing written"),
                exit_code: EXIT_RIG_FAULT,
            });
        }
        None => {
            return Err(Failure::internal(
                "hover identification ended without a result".to_owned(),
            ));
        }
    };
    let plant = &gains.plant;
    let k_f = plant.params().geometry().hover_torque_nm() / (plant.params().l_h * r.v_s_star);
    println!(
        "V_s_star = {:.4} V (sd {:.3} V over {} ticks, mean elevation {:+.4} rad)\nK_f = {:.5} N/V",
        r.v_s_star, r.v_s_sd, r.samples, r.mean_elevation_rad, k_f
    );
    let out = args.out.unwrap_or(Path::new("-"));
    write_results(
        args.config,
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
    println!("written: {}", out.display());
    Ok(())
}
