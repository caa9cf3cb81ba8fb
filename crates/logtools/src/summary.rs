//! What a log says about its run, in numbers: `heli log summary`.

use std::fmt::Write as _;

use ciborium::Value;
use heli_telemetry::{
    Damage, FlightMetrics, FlightStats, Log, Percentiles, TickRecord, Tracking, flags,
};
use serde::Serialize;

/// The summary of a log (`heli log summary --json` prints it).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogSummary {
    /// Format version of the file.
    pub version: u32,
    /// Program and version that wrote it.
    pub program: String,
    /// `"sim"` or `"run"`.
    pub source: String,
    /// Control loop rate from the header, Hz.
    pub loop_rate_hz: f64,
    /// The daemon's real-time setup as its header says (`None` for a simulation).
    pub realtime: Option<String>,
    /// The estimator that flew, as the header names it (`None` from an older writer).
    pub estimator: Option<String>,
    /// Time the ticks cover, s: from the first tick to the end of the last control period
    /// (one period after the last tick's time; 0 without ticks).
    pub duration_s: f64,
    /// Tick records in the file.
    pub ticks: u64,
    /// The file ended inside an entry (version 1) or a block (version 2): the writer was cut
    /// off.
    pub truncated: bool,
    /// Regions of the file skipped because they failed their checks (a damaged version-2
    /// log; version 1 has no checks).
    pub damaged_regions: u64,
    /// Tick records lost in them, as the blocks after them count (a region that runs to the
    /// end of the file has no count: see [`DamageMark::ticks_missing`]).
    pub damaged_ticks_missing: u64,
    /// Events lost in them, likewise.
    pub damaged_events_missing: u64,
    /// Each skipped region: where in the file, and which ticks are missing around it.
    pub damage: Vec<DamageMark>,
    /// Ticks flagged [`flags::DEADLINE_MISSED`].
    pub deadline_missed: u64,
    /// Tick numbers absent from the sequence (records dropped, or lost to damage: see
    /// `damaged_ticks_missing`).
    pub tick_gaps: u64,
    /// Records the writer said it dropped: the sum of the `dropout` events' values.
    pub dropped_records: u64,
    /// Control periods that did not run: a late wake-up skips to the next deadline, so the
    /// loop time jumps by more periods than the tick numbers do (`heli run`'s
    /// `missed_periods`; dropped records leave both gaps alike and do not count).
    pub missed_periods: u64,
    /// The longest time the loop did not run: the most periods one late wake-up skipped, s.
    pub longest_stall_s: f64,
    /// Supervisor state changes, in order.
    pub transitions: Vec<TransitionMark>,
    /// Faults, in order.
    pub faults: Vec<FaultMark>,
    /// Why the run ended (the `end` event), if the log says.
    pub end_reason: Option<String>,
    /// Wake-up latency, us (absent when every record has 0, as a lockstep simulation writes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us: Option<Percentiles>,
    /// Compute time of each stage of the tick, us (absent when all are 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage_us: Option<StageTimes>,
    /// Tracking, extremes, saturation and the final state, by the true state where the log
    /// has it, else the estimate (as `heli sim` and `heli run` summarise).
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    /// Which state the tracking and extremes use: `"truth"`, `"estimate"` or `"mixed"`.
    pub state_source: &'static str,
}

/// A region of the file that failed its checks and was skipped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DamageMark {
    /// Byte offset of its first byte in the file.
    pub offset: u64,
    /// Bytes skipped.
    pub bytes: u64,
    /// Tick records lost, by the next good block's count (`None`: the region runs to the end
    /// of the file, with nothing after it to count by).
    pub ticks_missing: Option<u64>,
    /// Events lost, likewise.
    pub events_missing: Option<u64>,
    /// The last tick read before the region (`None`: it is at the start of the log).
    pub last_tick_before: Option<u64>,
    /// That tick's loop time, s.
    pub last_time_before_s: Option<f64>,
    /// The first tick read after it (`None`: no tick follows).
    pub first_tick_after: Option<u64>,
    /// That tick's loop time, s.
    pub first_time_after_s: Option<f64>,
}

impl From<&Damage> for DamageMark {
    fn from(d: &Damage) -> Self {
        Self {
            offset: d.offset,
            bytes: d.bytes,
            ticks_missing: d.ticks_missing,
            events_missing: d.events_missing,
            last_tick_before: d.last_tick_before.map(|t| t.tick),
            last_time_before_s: d.last_tick_before.map(|t| t.time_s),
            first_tick_after: d.first_tick_after.map(|t| t.tick),
            first_time_after_s: d.first_tick_after.map(|t| t.time_s),
        }
    }
}

impl DamageMark {
    /// One line for a person: the missing tick numbers and times, the counts, the bytes.
    fn to_text(&self) -> String {
        let at = |tick: Option<u64>, time: Option<f64>| match (tick, time) {
            (Some(n), Some(t)) => format!("tick {n} ({t:.3} s)"),
            _ => "?".into(),
        };
        let place = match (self.last_tick_before, self.first_tick_after) {
            (Some(b), Some(a)) if a > b.saturating_add(1) => format!(
                "ticks {}-{} ({:.3} s to {:.3} s, between the good ticks {b} and {a})",
                b + 1,
                a - 1,
                self.last_time_before_s.unwrap_or(f64::NAN),
                self.first_time_after_s.unwrap_or(f64::NAN),
            ),
            (Some(_), Some(_)) => format!(
                "between {} and {} (no tick number absent)",
                at(self.last_tick_before, self.last_time_before_s),
                at(self.first_tick_after, self.first_time_after_s)
            ),
            (None, Some(_)) => format!(
                "before {}, the first read",
                at(self.first_tick_after, self.first_time_after_s)
            ),
            (Some(_), None) => format!(
                "after {} to the end",
                at(self.last_tick_before, self.last_time_before_s)
            ),
            (None, None) => "with no tick read on either side".into(),
        };
        let counts = match (self.ticks_missing, self.events_missing) {
            (Some(t), Some(e)) => format!("{t} ticks and {e} events missing"),
            _ => "records missing: unknown (no good block after it)".into(),
        };
        format!(
            "{place}: {counts}; {} bytes at offset {}",
            self.bytes, self.offset
        )
    }
}

/// A supervisor state change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionMark {
    /// Loop time, s.
    pub time_s: f64,
    /// The new state's name.
    pub state: String,
}

/// A detected fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultMark {
    /// Loop time, s.
    pub time_s: f64,
    /// What it was.
    pub detail: String,
}

/// Compute time of the stages of a tick, us.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageTimes {
    /// Reading the rig.
    pub read: Percentiles,
    /// The estimator.
    pub estimate: Percentiles,
    /// The controller.
    pub control: Percentiles,
    /// Writing the motor commands.
    pub write: Percentiles,
    /// The four together.
    pub total: Percentiles,
}

/// Nearest-rank percentiles (the p-quantile of n sorted values is the `ceil(p n)`-th
/// smallest) of durations in ns, reported in us.
fn percentiles(mut v: Vec<u64>) -> Percentiles {
    if v.is_empty() {
        return Percentiles {
            min: 0.0,
            p50: 0.0,
            p99: 0.0,
            p999: 0.0,
            max: 0.0,
            samples: 0,
        };
    }
    v.sort_unstable();
    let n = v.len();
    // Nearest rank in integers: ceil(n num / den), at least 1.
    let rank = |num: usize, den: usize| v[(n * num).div_ceil(den).clamp(1, n) - 1];
    let us = |ns: u64| ns as f64 / 1000.0;
    Percentiles {
        min: us(v[0]),
        p50: us(rank(1, 2)),
        p99: us(rank(99, 100)),
        p999: us(rank(999, 1000)),
        max: us(v[n - 1]),
        samples: n as u64,
    }
}

/// Percentiles of one `timing_ns` column, `None` if it is 0 throughout.
fn timing_column(log: &Log, f: impl Fn(&TickRecord) -> u64) -> Option<Percentiles> {
    let v: Vec<u64> = log.ticks.iter().map(f).collect();
    if v.iter().all(|&x| x == 0) {
        None
    } else {
        Some(percentiles(v))
    }
}

/// The configured control mode, from the config the header carries.
fn control_mode(config: &Value) -> Option<&str> {
    fn field<'a>(v: &'a Value, k: &str) -> Option<&'a Value> {
        v.as_map()?
            .iter()
            .find(|(key, _)| key.as_text() == Some(k))
            .map(|(_, v)| v)
    }
    field(field(config, "control")?, "mode")?.as_text()
}

/// Summarises a log.
pub fn summary(log: &Log) -> LogSummary {
    let ticks = &log.ticks;
    let n = ticks.len();
    let period = if log.header.loop_rate_hz.is_finite() && log.header.loop_rate_hz > 0.0 {
        1.0 / log.header.loop_rate_hz
    } else if n >= 2 {
        (ticks[n - 1].time_s - ticks[0].time_s) / (n - 1) as f64
    } else {
        0.0
    };
    let duration_s = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) => b.time_s - a.time_s + period,
        _ => 0.0,
    };

    let deadline_missed = ticks
        .iter()
        .filter(|t| t.flags & flags::DEADLINE_MISSED != 0)
        .count() as u64;
    let tick_gaps: u64 = ticks
        .windows(2)
        .map(|w| w[1].tick.saturating_sub(w[0].tick).saturating_sub(1))
        .sum();
    let mut dropped_records = 0u64;
    let mut transitions = Vec::new();
    let mut faults = Vec::new();
    let mut end_reason = None;
    for e in &log.events {
        match e.kind.as_str() {
            "dropout" if e.value.is_finite() && e.value > 0.0 => {
                dropped_records += e.value.round() as u64;
            }
            "transition" => transitions.push(TransitionMark {
                time_s: e.time_s,
                state: e.detail.clone(),
            }),
            "fault" => faults.push(FaultMark {
                time_s: e.time_s,
                detail: e.detail.clone(),
            }),
            "end" => end_reason = Some(e.detail.clone()),
            _ => {}
        }
    }
    // Periods the loop time jumps over beyond the tick numbers, between each two records.
    let skipped = |w: &[TickRecord]| {
        let periods = ((w[1].time_s - w[0].time_s) / period).round().max(0.0) as u64;
        periods.saturating_sub(w[1].tick.saturating_sub(w[0].tick))
    };
    let (missed_periods, longest_stall_s) = if period > 0.0 {
        (
            ticks.windows(2).map(skipped).sum(),
            ticks.windows(2).map(skipped).max().unwrap_or(0) as f64 * period,
        )
    } else {
        (0, 0.0)
    };

    let latency_us = timing_column(log, |t| u64::from(t.timing_ns[0]));
    let stages = [
        timing_column(log, |t| u64::from(t.timing_ns[1])),
        timing_column(log, |t| u64::from(t.timing_ns[2])),
        timing_column(log, |t| u64::from(t.timing_ns[3])),
        timing_column(log, |t| u64::from(t.timing_ns[4])),
    ];
    let stage_us = if stages.iter().all(Option::is_none) {
        None
    } else {
        let zero = percentiles(Vec::new());
        Some(StageTimes {
            read: stages[0].unwrap_or(zero),
            estimate: stages[1].unwrap_or(zero),
            control: stages[2].unwrap_or(zero),
            write: stages[3].unwrap_or(zero),
            total: percentiles(
                ticks
                    .iter()
                    .map(|t| t.timing_ns[1..].iter().map(|&x| u64::from(x)).sum())
                    .collect(),
            ),
        })
    };

    let has_truth = |t: &TickRecord| t.truth.iter().all(|v| v.is_finite());
    let state_source = if ticks.iter().all(has_truth) && n > 0 {
        "truth"
    } else if ticks.iter().any(|t| t.truth.iter().any(|v| v.is_finite())) {
        "mixed"
    } else {
        "estimate"
    };
    // In pd-travel the pitch reference is the travel loop's output, not a script (as in
    // `heli sim`): none of its moves is a step.
    let pitch_steps = control_mode(&log.header.config) != Some("pd-travel");
    let mut stats = FlightStats::new();
    for t in ticks {
        stats.push(t);
    }

    let damage: Vec<DamageMark> = log.damage.iter().map(DamageMark::from).collect();
    // Saturating: the counts of a crafted file may be anything.
    let total = |f: fn(&DamageMark) -> Option<u64>| {
        damage
            .iter()
            .filter_map(f)
            .fold(0u64, |a, n| a.saturating_add(n))
    };
    let damaged_ticks_missing = total(|d| d.ticks_missing);
    let damaged_events_missing = total(|d| d.events_missing);

    LogSummary {
        version: log.header.version,
        program: log.header.program.clone(),
        source: log.header.source.clone(),
        loop_rate_hz: log.header.loop_rate_hz,
        realtime: log.header.realtime.clone(),
        estimator: log.header.estimator.clone(),
        duration_s,
        ticks: n as u64,
        truncated: log.truncated,
        damaged_regions: damage.len() as u64,
        damaged_ticks_missing,
        damaged_events_missing,
        damage,
        deadline_missed,
        tick_gaps,
        dropped_records,
        missed_periods,
        longest_stall_s,
        transitions,
        faults,
        end_reason,
        latency_us,
        stage_us,
        metrics: stats.finish(pitch_steps),
        state_source,
    }
}

fn tracking_text(out: &mut String, name: &str, unit: &str, t: &Tracking) {
    out.push_str(&t.to_text(name, unit));
}

fn percentiles_text(out: &mut String, name: &str, p: &Percentiles) {
    let _ = writeln!(
        out,
        "  {name:<14} min {:9.1}  p50 {:9.1}  p99 {:9.1}  p99.9 {:9.1}  max {:9.1}",
        p.min, p.p50, p.p99, p.p999, p.max
    );
}

impl LogSummary {
    /// The summary as text for a person.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "log from {} ({}), format {}: {} ticks at {} Hz, {:.3} s{}",
            if self.program.is_empty() {
                "an unnamed program"
            } else {
                &self.program
            },
            if self.source.is_empty() {
                "unknown source"
            } else {
                &self.source
            },
            self.version,
            self.ticks,
            self.loop_rate_hz,
            self.duration_s,
            match (self.truncated, self.version) {
                (false, _) => "",
                (true, 0 | 1) => "  (TRUNCATED: the file ends inside a record)",
                (true, _) => "  (TRUNCATED: the file ends inside a block, whose records are lost)",
            }
        );
        if !self.damage.is_empty() {
            let unknown = self.damage.iter().any(|d| d.ticks_missing.is_none());
            let _ = writeln!(
                out,
                "DAMAGED: {} region{} of the file failed {} checks and {} skipped: {} ticks and \
                 {} events missing{}",
                self.damaged_regions,
                if self.damaged_regions == 1 { "" } else { "s" },
                if self.damaged_regions == 1 {
                    "its"
                } else {
                    "their"
                },
                if self.damaged_regions == 1 {
                    "was"
                } else {
                    "were"
                },
                self.damaged_ticks_missing,
                self.damaged_events_missing,
                if unknown {
                    ", and an unknown number at the end"
                } else {
                    ""
                }
            );
            for d in &self.damage {
                let _ = writeln!(out, "  {}", d.to_text());
            }
        }
        if let Some(estimator) = &self.estimator {
            let _ = writeln!(out, "estimator: {estimator}");
        }
        if let Some(rt) = &self.realtime {
            let _ = writeln!(out, "{rt}");
        }
        let _ = writeln!(
            out,
            "missed periods {} ({} deadlines missed, {} tick numbers absent), longest stall {:.1} ms, {} records dropped",
            self.missed_periods,
            self.deadline_missed,
            self.tick_gaps,
            1e3 * self.longest_stall_s,
            self.dropped_records
        );
        if let Some(reason) = &self.end_reason {
            let _ = writeln!(out, "ended: {reason}");
        }
        if !self.transitions.is_empty() {
            let _ = writeln!(out, "state transitions:");
            for t in &self.transitions {
                let _ = writeln!(out, "  {:9.3} s  {}", t.time_s, t.state);
            }
        }
        if !self.faults.is_empty() {
            let _ = writeln!(out, "faults:");
            for f in &self.faults {
                let _ = writeln!(out, "  {:9.3} s  {}", f.time_s, f.detail);
            }
        }
        if self.latency_us.is_some() || self.stage_us.is_some() {
            let _ = writeln!(out, "timing (us):");
            if let Some(p) = &self.latency_us {
                percentiles_text(&mut out, "wake latency", p);
            }
            if let Some(s) = &self.stage_us {
                percentiles_text(&mut out, "read", &s.read);
                percentiles_text(&mut out, "estimate", &s.estimate);
                percentiles_text(&mut out, "control", &s.control);
                percentiles_text(&mut out, "write", &s.write);
                percentiles_text(&mut out, "compute total", &s.total);
            }
        }
        let _ = writeln!(
            out,
            "tracking ({} state against the references):",
            self.state_source
        );
        tracking_text(&mut out, "pitch", "rad", &self.metrics.tracking.pitch);
        tracking_text(
            &mut out,
            "elevation rate",
            "rad/s",
            &self.metrics.tracking.elevation_rate,
        );
        tracking_text(
            &mut out,
            "travel rate",
            "rad/s",
            &self.metrics.tracking.travel_rate,
        );
        let _ = writeln!(
            out,
            "max |pitch| {:.3} rad, max |elevation| {:.3} rad, saturated {:.1} % of ticks",
            self.metrics.max_abs_pitch,
            self.metrics.max_abs_elevation,
            100.0 * self.metrics.saturated_fraction
        );
        let _ = writeln!(out, "{}", self.metrics.final_state_text());
        out
    }
}
