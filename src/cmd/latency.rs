//! `heli latency`: how late this machine wakes a real-time thread, measured with the control
//! loop's own timer and thread setup (a cyclictest for the daemon's conditions).

use std::fmt::Write as _;
use std::sync::Arc;

use heli_runtime::clock::MonotonicClock;
use heli_runtime::realtime::RealtimeSettings;
use serde::Serialize;

use heli_flight::Failure;

/// Exit status when the maximum latency exceeds `--max-us`.
pub const EXIT_TOO_LATE: u8 = 1;

/// `heli latency`'s arguments.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// How long to measure, s.
    #[arg(long = "duration", default_value_t = 10.0)]
    duration_s: f64,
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
}

#[derive(Debug, Serialize)]
struct LatencyJson {
    min_us: f64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    samples: u64,
    missed: u64,
    interval_us: u64,
    realtime: String,
}

/// Runs `heli latency`.
pub fn run(args: &LatencyArgs) -> Result<(), Failure> {
    if !(args.duration_s.is_finite() && args.duration_s > 0.0)
        || args.interval_us == 0
        || args.priority > 99
    {
        return Err(Failure {
            message: "--duration must be positive, --interval-us at least 1, --priority 0..99"
                .to_owned(),
            exit_code: heli_flight::EXIT_CONFIG,
        });
    }
    let settings = RealtimeSettings {
        priority: args.priority,
        cpu: None,
        lock_memory: true,
        prefault_stack_bytes: 256 * 1024,
        cpu_dma_latency_us: Some(0),
    };
    let report = heli_runtime::latency::measure(
        Arc::new(MonotonicClock),
        settings,
        args.duration_s,
        args.interval_us * 1000,
    )
    .map_err(|e| Failure::internal(e.to_string()))?;
    let p = report.histogram.percentiles();
    let out = LatencyJson {
        min_us: p.min,
        p50_us: p.p50,
        p99_us: p.p99,
        p999_us: p.p999,
        max_us: p.max,
        samples: p.samples,
        missed: report.missed,
        interval_us: args.interval_us,
        realtime: report.realtime.status(),
    };
    if args.json {
        let text =
            serde_json::to_string_pretty(&out).map_err(|e| Failure::internal(e.to_string()))?;
        super::print(&format!("{text}\n"))?;
    } else {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "wake-up latency over {} samples at {} us ({}): min {:.1} us, p50 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1}; {} deadlines skipped",
            p.samples,
            args.interval_us,
            out.realtime,
            p.min,
            p.p50,
            p.p99,
            p.p999,
            p.max,
            report.missed
        );
        // Text histogram in powers of two.
        let mut bins = [0u64; 40];
        for (edge_ns, count) in report.histogram.buckets() {
            let us = (edge_ns / 1000).max(1);
            let bin = (63 - us.leading_zeros()) as usize;
            bins[bin.min(39)] += count;
        }
        let top = bins.iter().copied().max().unwrap_or(1).max(1);
        for (bin, &count) in bins.iter().enumerate().filter(|(_, c)| **c > 0) {
            let bar = "#".repeat(((count as f64 / top as f64) * 50.0).ceil() as usize);
            let _ = writeln!(s, "  < {:>8} us {:>9}  {bar}", 1u64 << (bin + 1), count);
        }
        for w in &report.realtime.warnings {
            let _ = writeln!(s, "warning: {w}");
        }
        super::print(&s)?;
    }
    match args.max_us {
        Some(max) if p.max > max => Err(Failure {
            message: format!("heli latency: max {:.1} us exceeds --max-us {max}", p.max),
            exit_code: EXIT_TOO_LATE,
        }),
        _ => Ok(()),
    }
}
