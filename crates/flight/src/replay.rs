//! `heli replay`: a flight's recorded inputs fed back through the same engine and supervisor,
//! tick by tick, on a virtual clock.
//!
//! A log of format version 3 records, per tick, what the supervised step was told (periods,
//! the overrun streak, stop requests, the joystick, a log failure) and what the rig said
//! (counts, the IMU sample, the board's sample time, read and write errors, the line's error
//! rate); its header holds the whole configuration and what the run was asked besides
//! (scenario, duration, whether it started in the air). [`ReplayRig`] plays the rig's part
//! back; [`replay`] rebuilds the flight and steps it through every recorded tick:
//!
//! - with the log's own configuration ([`Mode::Check`]) every record and every state change
//!   must come out bit for bit as logged (the stage timings, which measured the machine, and
//!   the true state, which the rig knew, are not the engine's outputs and are not compared);
//!   the first difference is named by tick and field;
//! - with another configuration ([`Mode::WhatIf`]) the same measurements go through another
//!   estimator or other gains. Open loop: the rig's response to the new commands is not
//!   known, so the measurements stay the logged flight's.

use std::collections::HashMap;

use heli_config::{Config, ConfigFile};
use heli_engine::{JoystickInput, NoClock, StepInputs, SupervisedLoop};
use heli_hal::{
    EncoderCounts, ErrorKind, HalError, ImuSample, JoystickSample, LinkStats, MotorVolts, Rig,
    RigSample,
};
use heli_scenario::Scenario;
use heli_telemetry::{
    COLUMNS, Event, EventRecord, FieldValue, FlightInfo, Log, TickInputs, TickRecord, input_flags,
};

use crate::{EXIT_CONFIG, Failure, Preflight};

/// Exit status of a replay that did not reproduce its log.
pub const EXIT_MISMATCH: u8 = 1;

/// The rig's part of a replay: the recorded sample, errors and line statistics of the tick
/// being replayed.
#[derive(Debug, Clone, Default)]
pub struct ReplayRig {
    counts: EncoderCounts,
    inputs: TickInputs,
    /// The detail of a read or write error at this tick (a fault's, as the log says it).
    error_detail: Option<&'static str>,
    /// Motor commands written this tick (the replay's own).
    pub written: Option<MotorVolts>,
}

impl ReplayRig {
    /// The rig for the recorded tick `record`; `error_detail` is what the rig said of an
    /// error at that tick where the log kept it (a fault event's detail), else the error's
    /// kind names it.
    pub fn load(&mut self, record: &TickRecord, error_detail: Option<&'static str>) {
        self.counts = EncoderCounts {
            travel: record.counts[0],
            pitch: record.counts[1],
            elevation: record.counts[2],
        };
        self.inputs = record.inputs;
        self.error_detail = error_detail;
        self.written = None;
    }

    fn error(&self, code: u8) -> Option<HalError> {
        let kind = ErrorKind::from_code(code)?;
        Some(HalError::new(
            kind,
            self.error_detail.unwrap_or_else(|| kind.as_str()),
        ))
    }
}

impl Rig for ReplayRig {
    fn read(&mut self) -> Result<RigSample, HalError> {
        if let Some(e) = self.error(self.inputs.read_error) {
            return Err(e);
        }
        let n = &self.inputs;
        let imu = (n.flags & input_flags::IMU != 0).then_some(ImuSample {
            accel_m_per_s2: n.imu_accel_m_per_s2,
            gyro_rad_per_s: n.imu_gyro_rad_per_s,
            fresh: n.flags & input_flags::IMU_FRESH != 0,
            ..ImuSample::default()
        });
        Ok(RigSample {
            counts: self.counts,
            imu,
            board_elapsed_us: (n.flags & input_flags::BOARD_TIME != 0)
                .then_some(n.board_elapsed_us),
        })
    }

    fn write_motors(&mut self, cmd: MotorVolts) -> Result<(), HalError> {
        if self.written.is_none() {
            self.written = Some(cmd);
        }
        match self.error(self.inputs.write_error) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn link_stats(&self) -> Option<LinkStats> {
        Some(LinkStats {
            error_rate: self.inputs.link_error_rate,
            ..LinkStats::default()
        })
    }
}

/// What the step of a recorded tick was told.
pub fn step_inputs(record: &TickRecord) -> StepInputs {
    let n = &record.inputs;
    let joystick = (n.flags & input_flags::JOYSTICK != 0).then_some(JoystickInput {
        sample: (n.flags & input_flags::JOYSTICK_SAMPLE != 0).then_some(JoystickSample {
            x: n.joystick_xy[0],
            y: n.joystick_xy[1],
            buttons: n.joystick_buttons,
        }),
        silence_s: n.joystick_silence_s,
    });
    StepInputs {
        periods: n.periods,
        overrun_streak: n.overrun_streak,
        log_failed: n.flags & input_flags::LOG_FAILED != 0,
        stop_requests: n.stop_requests,
        joystick,
        truth: Some(record.truth),
    }
}

/// Why a log cannot be replayed (exit 2): what it lacks, said for a person.
///
/// # Errors
/// The log is older than format 3, lacks its flight facts, lost records (damage, dropped
/// records, a gap in its ticks) or has none.
pub fn check_replayable(log: &Log, name: &str) -> Result<FlightInfo, Failure> {
    let refuse = |why: String| {
        Err(Failure {
            message: format!("{name}: cannot be replayed: {why}"),
            exit_code: EXIT_CONFIG,
        })
    };
    if log.header.version < 3 {
        return refuse(format!(
            "it is a format-version-{} log ({}), which does not record the inputs of each tick \
             (version 3 does); `heli log summary`, `csv` and `plot` still read it",
            log.header.version, log.header.program
        ));
    }
    let Some(flight) = log.header.flight.clone() else {
        return refuse("its header does not say what the run was asked (`flight`)".into());
    };
    if let Some(d) = log.damage.first() {
        return refuse(format!(
            "{} damaged bytes at offset {} lost records (after tick {}); every tick is needed",
            d.bytes,
            d.offset,
            d.last_tick_before
                .map_or("none".into(), |t| t.tick.to_string())
        ));
    }
    if let Some(e) = log.events.iter().find(|e| e.kind == "dropout") {
        return refuse(format!(
            "the daemon dropped {} records at tick {} (its telemetry ring was full); every \
             tick is needed",
            e.value, e.tick
        ));
    }
    if log.ticks.is_empty() {
        return refuse("it has no tick records".into());
    }
    for (i, t) in log.ticks.iter().enumerate() {
        if t.tick != i as u64 {
            return refuse(format!(
                "its records jump from tick {} to tick {}",
                i.saturating_sub(1),
                t.tick
            ));
        }
    }
    Ok(flight)
}

/// The configuration a log was flown with, from its header.
///
/// # Errors
/// Exit 2: the header's configuration does not read as this program's.
pub fn log_config(log: &Log, name: &str) -> Result<Config, Failure> {
    let source = format!("{name} (the log's configuration)");
    let file: ConfigFile = log.header.config.deserialized().map_err(|e| {
        Failure::usage(format!(
            "{source}: does not read as this program's configuration: {e}"
        ))
    })?;
    Config::from_sections(file, &source).map_err(|e| Failure::config(&e))
}

/// The scenario a log was flown with, from its header.
///
/// # Errors
/// Exit 2: the header's scenario does not parse.
pub fn log_scenario(flight: &FlightInfo, name: &str) -> Result<Scenario, Failure> {
    Scenario::parse(
        &flight.scenario_toml,
        &format!("{name} (the log's scenario {})", flight.scenario_name),
    )
    .map_err(|e| Failure::usage(e.to_string()))
}

/// A log made ready to replay: its flight facts and the flight's preflight, through its own
/// configuration (`what_if` `None`: [`Mode::Check`]) or another ([`Mode::WhatIf`]).
#[derive(Debug, Clone)]
pub struct Prepared {
    /// What the run was asked besides its configuration.
    pub flight: FlightInfo,
    /// The flight's preflight (the log's scenario, the configuration replayed through).
    pub preflight: Preflight,
    /// Check or what-if.
    pub mode: Mode,
}

/// [`check_replayable`], the configuration ([`log_config`] or `what_if`), the scenario
/// ([`log_scenario`]) and the preflight: everything before the first replayed tick.
///
/// # Errors
/// Exit 2: the log cannot be replayed, or the configuration is refused.
pub fn prepare(log: &Log, name: &str, what_if: Option<Config>) -> Result<Prepared, Failure> {
    let flight = check_replayable(log, name)?;
    let scenario = log_scenario(&flight, name)?;
    let (config, mode) = match what_if {
        Some(c) => (c, Mode::WhatIf),
        None => (log_config(log, name)?, Mode::Check),
    };
    let preflight = crate::preflight_with(&config, scenario)?;
    Ok(Prepared {
        flight,
        preflight,
        mode,
    })
}

impl Prepared {
    /// Replays the log it was prepared from.
    pub fn replay(&self, log: &Log) -> Replayed {
        replay(log, &self.flight, &self.preflight, self.mode)
    }
}

/// Whether the replay must reproduce the log or is a what-if.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The log's own configuration: every output must match.
    Check,
    /// Another configuration: the same measurements through it, compared.
    WhatIf,
}

/// The first place a replay differs from its log.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// The tick.
    pub tick: u64,
    /// Its loop time, s.
    pub time_s: f64,
    /// The field (a column's name, or `event`, or `end`).
    pub field: String,
    /// The logged value, as text.
    pub logged: String,
    /// The replayed value, as text.
    pub replayed: String,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {} ({:.3} s): {} logged {}, replayed {}",
            self.tick, self.time_s, self.field, self.logged, self.replayed
        )
    }
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct Replayed {
    /// The replayed records, one per logged tick replayed.
    pub ticks: Vec<TickRecord>,
    /// The replayed state changes and faults, as events.
    pub events: Vec<Event>,
    /// The first difference from the log (fields the engine outputs), if any.
    pub first_mismatch: Option<Mismatch>,
    /// Fields compared.
    pub compared_fields: u64,
    /// The replayed flight ended (the supervisor was done) before the log did, at this tick.
    pub ended_early_at: Option<u64>,
    /// The log has no end event: the run was cut off (killed) before it could write one.
    pub log_cut_off: bool,
    /// The flight as it ended.
    pub flight: SupervisedLoop,
}

/// Columns a replay does not compare: the stage timings (they measured the machine) and the
/// true state (the rig knew it; the replay copies it).
fn compared(column: usize) -> bool {
    let name = COLUMNS[column];
    !(name.starts_with("true_") || name.ends_with("_ns") || name.starts_with("reserved_"))
}

fn same(a: FieldValue, b: FieldValue) -> bool {
    match (a, b) {
        (FieldValue::Int(x), FieldValue::Int(y)) => x == y,
        (FieldValue::Float(x), FieldValue::Float(y)) => x.to_bits() == y.to_bits(),
        _ => false,
    }
}

fn show(v: FieldValue) -> String {
    match v {
        FieldValue::Int(i) => i.to_string(),
        FieldValue::Float(f) => format!("{f:?}"),
    }
}

/// The first field of `replayed` that differs from `logged`, bit for bit.
pub fn first_difference(logged: &TickRecord, replayed: &TickRecord) -> Option<Mismatch> {
    let (a, b) = (logged.fields(), replayed.fields());
    (0..COLUMNS.len())
        .filter(|&i| compared(i))
        .find(|&i| !same(a[i], b[i]))
        .map(|i| Mismatch {
            tick: logged.tick,
            time_s: logged.time_s,
            field: COLUMNS[i].to_owned(),
            logged: show(a[i]),
            replayed: show(b[i]),
        })
}

/// A string that lives for the program: the rig's error details are `&'static str`, and a
/// replay gives them back from the log. Each distinct text is leaked once (a log has a few).
fn interned(cache: &mut HashMap<String, &'static str>, text: &str) -> &'static str {
    if let Some(s) = cache.get(text) {
        return s;
    }
    let s: &'static str = Box::leak(text.to_owned().into_boxed_str());
    cache.insert(text.to_owned(), s);
    s
}

/// Replays `log` through the flight `preflight` builds (with the log's duration and start
/// from `flight`): every recorded tick's inputs into one supervised step, on a virtual clock.
/// In [`Mode::Check`] the outputs are compared with the log's as they come. Stops at the
/// log's last tick, or where the replayed flight ends.
pub fn replay(log: &Log, flight_info: &FlightInfo, preflight: &Preflight, mode: Mode) -> Replayed {
    let mut flight = preflight.flight(flight_info.duration_s, flight_info.in_flight);
    let mut rig = ReplayRig::default();
    let mut details = HashMap::new();
    let mut faults: HashMap<u64, &'static str> = HashMap::new();
    for e in log.events.iter().filter(|e| e.kind == "fault") {
        let detail = interned(&mut details, &e.detail);
        faults.entry(e.tick).or_insert(detail);
    }
    let mut logged_events = log
        .events
        .iter()
        .filter(|e| e.kind == "transition" || e.kind == "fault")
        .peekable();
    let mut out = Progress {
        ticks: Vec::with_capacity(log.ticks.len()),
        events: Vec::new(),
        first_mismatch: None,
        compared_fields: 0,
        ended_early_at: None,
    };
    let check = mode == Mode::Check;
    let per_tick = (0..COLUMNS.len()).filter(|&i| compared(i)).count() as u64;
    for (i, logged) in log.ticks.iter().enumerate() {
        rig.load(logged, faults.get(&logged.tick).copied());
        let outcome = flight.step(&mut rig, &step_inputs(logged), &mut NoClock);
        let mut record = outcome.record;
        // Not the engine's: the machine's timings (the replay has none) and the rig's truth.
        record.timing_ns = logged.timing_ns;
        if let Some(e) = outcome.event {
            out.events.push(e);
        }
        if check {
            out.compared_fields += per_tick;
            if let Some(m) = first_difference(logged, &record) {
                mismatch(&mut out, m);
            }
            // The state changes of this tick, as the log has them.
            while let Some(e) = logged_events.next_if(|e| e.tick < logged.tick) {
                mismatch(&mut out, not_replayed(e));
            }
            let logged_event = logged_events.next_if(|e| e.tick == logged.tick);
            let replayed_event = outcome.event;
            let describe = |e: Option<(&str, &str, f64, f64)>| {
                e.map_or("none".into(), |(kind, detail, time_s, value)| {
                    format!("{kind} {detail} ({time_s:?}, value {value:?})")
                })
            };
            let logged_event =
                logged_event.map(|e| (e.kind.as_str(), e.detail.as_str(), e.time_s, e.value));
            let replayed_event =
                replayed_event.map(|e| (e.kind.name(), e.detail, e.time_s, e.value));
            let equal = match (logged_event, replayed_event) {
                (None, None) => true,
                (Some(a), Some(b)) => {
                    a.0 == b.0
                        && a.1 == b.1
                        && a.2.to_bits() == b.2.to_bits()
                        && a.3.to_bits() == b.3.to_bits()
                }
                _ => false,
            };
            out.compared_fields += 1;
            if !equal {
                mismatch(
                    &mut out,
                    Mismatch {
                        tick: logged.tick,
                        time_s: logged.time_s,
                        field: "event".into(),
                        logged: describe(logged_event),
                        replayed: describe(replayed_event),
                    },
                );
            }
        }
        out.ticks.push(record);
        if outcome.done {
            if i + 1 < log.ticks.len() {
                out.ended_early_at = Some(logged.tick);
                if check {
                    let last = log.ticks.last().map_or(0, |t| t.tick);
                    mismatch(
                        &mut out,
                        Mismatch {
                            tick: logged.tick,
                            time_s: logged.time_s,
                            field: "end".into(),
                            logged: format!("the flight goes on to tick {last}"),
                            replayed: "the flight ends here".into(),
                        },
                    );
                }
            }
            break;
        }
    }
    if check && out.first_mismatch.is_none() {
        if let Some(e) = logged_events.next() {
            mismatch(&mut out, not_replayed(e));
        }
        // The end event: the supervisor's cause, the longest stall.
        if let Some(end) = log.events.iter().rev().find(|e| e.kind == "end") {
            let replayed = flight.end_event("");
            let cause_matches = flight
                .supervisor()
                .cause()
                .is_none_or(|c| c.name() == end.detail);
            out.compared_fields += 1;
            if !cause_matches
                || replayed.value.to_bits() != end.value.to_bits()
                || replayed.tick != end.tick
            {
                mismatch(
                    &mut out,
                    Mismatch {
                        tick: end.tick,
                        time_s: end.time_s,
                        field: "end".into(),
                        logged: format!(
                            "tick {}: {} (longest stall {:?} s)",
                            end.tick, end.detail, end.value
                        ),
                        replayed: format!(
                            "tick {}: {} (longest stall {:?} s)",
                            replayed.tick,
                            if replayed.detail.is_empty() {
                                "no cause"
                            } else {
                                replayed.detail
                            },
                            replayed.value
                        ),
                    },
                );
            }
        }
    }
    Replayed {
        ticks: out.ticks,
        events: out.events,
        first_mismatch: out.first_mismatch,
        compared_fields: out.compared_fields,
        ended_early_at: out.ended_early_at,
        log_cut_off: !log.events.iter().any(|e| e.kind == "end"),
        flight,
    }
}

/// A replay as it goes.
struct Progress {
    ticks: Vec<TickRecord>,
    events: Vec<Event>,
    first_mismatch: Option<Mismatch>,
    compared_fields: u64,
    ended_early_at: Option<u64>,
}

/// A logged state change the replay did not make.
fn not_replayed(e: &EventRecord) -> Mismatch {
    Mismatch {
        tick: e.tick,
        time_s: e.time_s,
        field: "event".into(),
        logged: format!("{} {}", e.kind, e.detail),
        replayed: "none".into(),
    }
}

/// Keeps the first mismatch.
fn mismatch(out: &mut Progress, m: Mismatch) {
    if out.first_mismatch.is_none() {
        out.first_mismatch = Some(m);
    }
}

/// How the replayed commands and estimates differ from the logged ones: root mean square and
/// largest absolute difference per signal.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// The signal (a column's name).
    pub signal: &'static str,
    /// RMS of replayed - logged.
    pub rms: f64,
    /// Largest |replayed - logged|.
    pub max_abs: f64,
}

/// The signals a what-if compares, by column.
pub const COMPARED_SIGNALS: [&str; 10] = [
    "est_p",
    "est_p_dot",
    "est_e",
    "est_e_dot",
    "est_lambda",
    "est_lambda_dot",
    "v_s",
    "v_d",
    "v_f",
    "v_b",
];

/// [`Difference`]s of [`COMPARED_SIGNALS`] over the ticks both have (non-finite values
/// skipped).
pub fn differences(logged: &[TickRecord], replayed: &[TickRecord]) -> Vec<Difference> {
    let columns =
        COMPARED_SIGNALS.map(|signal| COLUMNS.iter().position(|c| *c == signal).unwrap_or(0));
    let mut sums = [(0.0f64, 0u64, 0.0f64); COMPARED_SIGNALS.len()];
    for (a, b) in logged.iter().zip(replayed) {
        let (a, b) = (a.values(), b.values());
        for (sum, &col) in sums.iter_mut().zip(&columns) {
            let d = b[col] - a[col];
            if d.is_finite() {
                sum.0 += d * d;
                sum.1 += 1;
                sum.2 = sum.2.max(d.abs());
            }
        }
    }
    COMPARED_SIGNALS
        .iter()
        .zip(sums)
        .map(|(&signal, (sum, n, max_abs))| Difference {
            signal,
            rms: if n > 0 { (sum / n as f64).sqrt() } else { 0.0 },
            max_abs,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use heli_telemetry::{LogWriter, read_log_from};

    use super::*;
    use crate::sim::{SimOptions, simulate};

    fn sim_config(extra: &str) -> Config {
        Config::parse(
            &format!("{}\n{extra}", crate::DEFAULT_CONFIG),
            "configs/sim.toml",
        )
        .unwrap()
    }

    /// A lockstep flight's log, read back.
    fn flown(config: &Config, scenario: &str, duration_s: f64) -> Log {
        let p = crate::preflight(config, Some(scenario)).unwrap();
        let info = p.run_info(
            "sim",
            Some(duration_s),
            crate::rig::sim_starts_in_flight(&p),
        );
        let mut w = LogWriter::new(Vec::new(), &info, &p.config).unwrap();
        simulate(
            &p,
            SimOptions {
                duration_s,
                land_at_end: true,
                log: Some(&mut w),
                progress: None,
            },
        )
        .unwrap();
        read_log_from(&w.finish().unwrap()[..]).unwrap()
    }

    #[test]
    fn a_log_replays_through_its_own_config_bit_for_bit() {
        let config = sim_config("");
        let log = flown(&config, "report", 14.0);
        let prepared = prepare(&log, "t", None).unwrap();
        assert_eq!(prepared.mode, Mode::Check);
        assert_eq!(prepared.preflight.config.file, config.file);
        assert_eq!(prepared.flight.scenario_name, "report");
        let r = prepared.replay(&log);
        assert_eq!(r.first_mismatch, None);
        assert_eq!(r.ticks.len(), log.ticks.len());
        assert!(!r.log_cut_off);
        // Every transition came back: arming, flying, landing, disarmed.
        assert_eq!(
            r.events.len(),
            log.events.iter().filter(|e| e.kind == "transition").count()
        );
        assert!(r.events.len() >= 4, "{:?}", r.events);
    }

    #[test]
    fn one_flipped_count_is_named_by_its_tick_and_field() {
        let log = flown(&sim_config(""), "steps", 6.0);
        for (k, axis) in [(3210, 1), (4000, 0), (1, 2)] {
            let mut bad = log.clone();
            bad.ticks[k].counts[axis] += 1;
            let r = prepare(&bad, "t", None).unwrap().replay(&bad);
            let m = r.first_mismatch.expect("the flipped count is found");
            assert_eq!(m.tick, k as u64, "{m}");
            // The measurement of that axis is the first output that differs.
            assert_eq!(m.field, ["lambda", "p", "e"][axis], "{m}");
        }
    }

    #[test]
    fn a_changed_output_or_event_is_named_too() {
        let log = flown(&sim_config(""), "steps", 4.0);
        let mut bad = log.clone();
        bad.ticks[2500].v_f = f64::from_bits(bad.ticks[2500].v_f.to_bits() ^ 1);
        let m = prepare(&bad, "t", None)
            .unwrap()
            .replay(&bad)
            .first_mismatch;
        let m = m.unwrap();
        assert_eq!((m.tick, m.field.as_str()), (2500, "v_f"), "{m}");
        let mut bad = log.clone();
        let landing = bad
            .events
            .iter_mut()
            .find(|e| e.detail == "landing")
            .unwrap();
        landing.tick += 1;
        let tick = landing.tick - 1;
        let m = prepare(&bad, "t", None)
            .unwrap()
            .replay(&bad)
            .first_mismatch;
        let m = m.unwrap();
        assert_eq!((m.tick, m.field.as_str()), (tick, "event"), "{m}");
    }

    #[test]
    fn logs_that_cannot_be_replayed_say_why() {
        let log = flown(&sim_config(""), "steps", 2.0);
        let why = |log: &Log| check_replayable(log, "f.cbor").unwrap_err();
        let mut old = log.clone();
        old.header.version = 2;
        let f = why(&old);
        assert_eq!(f.exit_code, EXIT_CONFIG);
        assert!(f.message.contains("format-version-2"), "{}", f.message);
        assert!(f.message.contains("summary"), "{}", f.message);
        let mut dropped = log.clone();
        dropped.events.push(EventRecord {
            tick: 100,
            time_s: 0.1,
            kind: "dropout".into(),
            detail: "telemetry ring full: records dropped".into(),
            value: 3.0,
        });
        assert!(
            why(&dropped)
                .message
                .contains("dropped 3 records at tick 100")
        );
        let mut gap = log.clone();
        gap.ticks.remove(700);
        assert!(why(&gap).message.contains("jump from tick 699 to tick 701"));
        let mut none = log.clone();
        none.header.flight = None;
        assert!(why(&none).message.contains("flight"));
    }

    #[test]
    fn a_what_if_feeds_the_same_measurements_through_another_estimator() {
        let log = flown(&sim_config(""), "steps", 10.0);
        // The other estimator: the Luenberger observer without bias states.
        let mut other = sim_config("");
        other.file.estimator.kind = heli_config::EstimatorKind::Luenberger;
        other.file.observer.disturbances.clear();
        other.file.observer.poles.truncate(6);
        let prepared = prepare(&log, "t", Some(other)).unwrap();
        assert_eq!(prepared.mode, Mode::WhatIf);
        let r = prepared.replay(&log);
        assert_eq!(r.first_mismatch, None, "a what-if is not compared");
        assert_eq!(r.ticks.len(), log.ticks.len());
        // The measurements are the log's; the estimates and commands are the observer's.
        for (a, b) in log.ticks.iter().zip(&r.ticks) {
            assert_eq!(a.counts, b.counts);
            assert_eq!(a.measured.map(f64::to_bits), b.measured.map(f64::to_bits));
        }
        let d = differences(&log.ticks, &r.ticks);
        let rms = |s: &str| d.iter().find(|d| d.signal == s).unwrap().rms;
        assert!(rms("est_e_dot") > 1e-4, "{d:?}");
        assert!(rms("v_f") > 1e-3, "{d:?}");
        // ... but close: both estimate the same flight.
        assert!(rms("est_p") < 0.01, "{d:?}");
        // Through the log's own configuration nothing differs.
        let own = prepare(&log, "t", None).unwrap().replay(&log);
        assert!(
            differences(&log.ticks, &own.ticks)
                .iter()
                .all(|d| d.max_abs == 0.0)
        );
    }

    /// A flight stepped as the daemon steps it, with what only a daemon sees: a scripted
    /// joystick (axes and the land button), late wake-ups skipping periods, a stop request.
    #[test]
    fn a_joystick_flight_with_late_wake_ups_and_a_signal_replays_bit_for_bit() {
        use heli_engine::{JoystickInput, NoClock, StepInputs};
        use heli_telemetry::{Entry, read_log_from};
        let config = sim_config("");
        let p = crate::preflight(&config, Some("hover")).unwrap();
        let mut rig = crate::rig::sim_rig(&p, crate::rig::Purpose::Flight);
        let in_flight = crate::rig::starts_in_flight(&rig);
        let mut flight = p.flight(Some(12.0), in_flight);
        let info = p.run_info("run", Some(12.0), in_flight);
        let mut w = LogWriter::new(Vec::new(), &info, &p.config).unwrap();
        let dt = flight.period_s();
        let mut streak = 0;
        for k in 0u64..20_000 {
            // Every 997th wake-up is 3 periods late.
            let periods = if k > 0 && k % 997 == 0 { 3 } else { 1 };
            streak = if periods > 1 { streak + periods - 1 } else { 0 };
            if k > 0 {
                rig.advance(f64::from(periods) * dt);
            }
            let t = flight.time_s() + if k > 0 { f64::from(periods) * dt } else { 0.0 };
            // The stick moves from 2 s; the pilot lets go of it at 7 s (silence grows).
            let joystick = JoystickInput {
                sample: (t >= 2.0).then(|| JoystickSample {
                    x: 0.5 * (t - 2.0).sin(),
                    y: if t < 4.0 { 0.3 } else { -0.2 },
                    buttons: 0,
                }),
                silence_s: if t < 7.0 { 0.004 } else { t - 7.0 },
            };
            let mut truth = [0.0; 6];
            truth.copy_from_slice(rig.state().as_slice());
            let out = flight.step(
                &mut rig,
                &StepInputs {
                    periods,
                    overrun_streak: streak,
                    log_failed: false,
                    stop_requests: u32::from(t >= 9.0),
                    joystick: Some(joystick),
                    truth: Some(truth),
                },
                &mut NoClock,
            );
            if let Some(e) = out.event {
                w.write(&Entry::Event(e)).unwrap();
            }
            w.write(&Entry::Tick(out.record)).unwrap();
            if out.done {
                break;
            }
        }
        w.write(&Entry::Event(flight.end_event("stopped"))).unwrap();
        let log = read_log_from(&w.finish().unwrap()[..]).unwrap();
        // The joystick flew (its references reached the controller), late wake-ups were
        // recorded, and something ended the flight.
        assert!(log.ticks.iter().any(|t| t.reference[0].abs() > 0.1));
        assert!(log.ticks.iter().any(|t| t.inputs.periods == 3));
        assert!(
            log.ticks
                .iter()
                .all(|t| t.inputs.flags & input_flags::JOYSTICK != 0)
        );
        assert!(
            log.events.iter().any(|e| e.detail == "landing"),
            "{:?}",
            log.events
        );
        let r = prepare(&log, "t", None).unwrap().replay(&log);
        assert_eq!(r.first_mismatch, None);
        assert_eq!(r.ticks.len(), log.ticks.len());
        // Without the joystick's inputs the replay would differ: the inputs carry it.
        let mut no_stick = log.clone();
        for t in &mut no_stick.ticks {
            t.inputs.flags &= !input_flags::JOYSTICK_SAMPLE;
        }
        let m = prepare(&no_stick, "t", None)
            .unwrap()
            .replay(&no_stick)
            .first_mismatch
            .unwrap();
        assert!(m.time_s >= 2.0, "{m}");
    }

    #[test]
    fn the_header_keeps_the_config_and_the_scenario_exactly() {
        let mut config = sim_config("");
        config.file.estimator.kind = heli_config::EstimatorKind::Kalman;
        config.file.sim.seed = 99;
        let log = flown(&config, "report", 0.5);
        assert_eq!(log_config(&log, "t").unwrap().file, config.file);
        let flight = check_replayable(&log, "t").unwrap();
        assert_eq!(
            log_scenario(&flight, "t").unwrap(),
            Scenario::load("report").unwrap()
        );
        assert_eq!(flight.duration_s, Some(0.5));
    }
}
