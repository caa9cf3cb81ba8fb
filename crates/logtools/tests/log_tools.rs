//! The log tools on logs flown by the simulator and on a hand-made log of a real-time run.

mod common;

use std::io::Write as _;
use std::path::PathBuf;

use common::{fly, fly_bytes, read_bytes, run_like_log, sim_config};
use heli_logtools::{Percentiles, read_csv, summary, write_csv, write_events_csv};
use heli_scenario::Scenario;
use heli_telemetry::TickRecord;

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// Equal bit for bit, except that any NaN equals any NaN (the text has one NaN).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn assert_same_ticks(a: &[TickRecord], b: &[TickRecord]) {
    assert_eq!(a.len(), b.len(), "tick count");
    for (x, y) in a.iter().zip(b) {
        // Every field, integer or float, through the column values and the integer fields
        // themselves (a u64 tick or u32 time past 2^53 would not survive the f64 view).
        assert_eq!(x.tick, y.tick);
        assert_eq!(x.counts, y.counts);
        assert_eq!(x.flags, y.flags);
        assert_eq!(x.state, y.state);
        assert_eq!(x.timing_ns, y.timing_ns);
        for (i, (u, v)) in x.values().iter().zip(y.values()).enumerate() {
            assert!(
                same(*u, v),
                "tick {} column {}: {u:?} became {v:?}",
                x.tick,
                heli_telemetry::COLUMNS[i]
            );
        }
    }
}

#[test]
fn csv_round_trips_every_field_of_every_tick_bit_for_bit() {
    let (_, mut log) = fly(&Scenario::steps(), 8.0);
    assert_eq!(log.ticks.len(), 8000);
    // And the awkward values: signed zero, NaN, infinities, subnormals, extremes.
    let mut odd = TickRecord {
        tick: u64::MAX,
        time_s: -0.0,
        counts: [i32::MIN, i32::MAX, 0],
        measured: [f64::NAN, f64::INFINITY, f64::NEG_INFINITY],
        estimate: [
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::MIN,
            0.1 + 0.2,
            -1e-300,
        ],
        reference: [1.0 / 3.0, f64::EPSILON, f64::NAN, 123_456_789.123_456_79],
        flags: u32::MAX,
        state: u8::MAX,
        timing_ns: [u32::MAX, 0, 1, 2, 3],
        ..TickRecord::default()
    };
    odd.truth[3] = -f64::NAN;
    log.ticks.push(odd);

    let mut text = Vec::new();
    write_csv(&log, &mut text).unwrap();
    let text = String::from_utf8(text).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        heli_telemetry::COLUMNS.join(","),
        "the header row"
    );
    assert_eq!(lines.count(), log.ticks.len());
    assert!(text.contains(",NaN,"), "NaN spelled NaN");

    let back = read_csv(text.as_bytes()).unwrap();
    assert_same_ticks(&log.ticks, &back);
}

#[test]
fn csv_refuses_text_that_is_not_a_tick_csv() {
    assert!(read_csv(&b"a,b,c\n1,2,3\n"[..]).is_err());
    let mut text = Vec::new();
    write_csv(&run_like_log(), &mut text).unwrap();
    let text = String::from_utf8(text).unwrap();
    let broken = text.replacen(",20000,", ",twenty,", 1);
    let e = read_csv(broken.as_bytes()).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("read_ns"), "{e}");
}

#[test]
fn events_csv_has_one_quoted_row_per_event() {
    let log = run_like_log();
    let mut out = Vec::new();
    write_events_csv(&log, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "tick,time_s,event,detail,value");
    assert_eq!(lines.len(), 1 + log.events.len());
    assert_eq!(lines[1], "0,0.0,transition,arming,1.0");
    assert!(
        lines.contains(&"700,0.7,fault,\"pitch encoder frozen, 3 ticks\",0.0"),
        "{text}"
    );
}

#[test]
fn summary_of_a_sim_log_agrees_with_the_simulator() {
    let scenario = Scenario::report();
    let (sim, log) = fly(&scenario, scenario.duration_s);
    let s = summary(&log);
    assert_eq!(s.ticks, 45_000);
    assert_eq!(s.ticks, sim.ticks);
    assert!((s.duration_s - 45.0).abs() < 1e-9, "{}", s.duration_s);
    assert_eq!(s.source, "sim");
    assert_eq!(s.realtime, None);
    assert_eq!(s.loop_rate_hz, 1000.0);
    assert!(!s.truncated);
    assert_eq!(s.state_source, "truth");
    // The same metrics from the same samples as `heli sim` computes while flying.
    assert_eq!(s.metrics.tracking.pitch, sim.metrics.tracking.pitch);
    assert_eq!(
        s.metrics.tracking.elevation_rate,
        sim.metrics.tracking.elevation_rate
    );
    assert_eq!(
        s.metrics.tracking.pitch.steps.len(),
        3,
        "{:?}",
        s.metrics.tracking.pitch
    );
    assert_eq!(
        s.metrics.tracking.elevation_rate.steps.len(),
        2,
        "the +-0.1 rad/s steps"
    );
    // The scenario's travel-rate step on [12, 20) s: on and off.
    let travel: Vec<(f64, f64)> = s
        .metrics
        .tracking
        .travel_rate
        .steps
        .iter()
        .map(|st| (st.t0, st.target))
        .collect();
    assert_eq!(travel.len(), 2, "{travel:?}");
    assert!((travel[0].0 - 12.0).abs() < 2e-3 && (travel[0].1 - 0.3).abs() < 1e-12);
    assert!((travel[1].0 - 20.0).abs() < 2e-3 && travel[1].1 == 0.0);
    assert_eq!(s.metrics.max_abs_pitch, sim.metrics.max_abs_pitch);
    assert_eq!(s.metrics.max_abs_elevation, sim.metrics.max_abs_elevation);
    assert_eq!(s.metrics.saturated_fraction, sim.metrics.saturated_fraction);
    // The last record's state is the truth before the last step of the plant.
    let last = log.ticks.last().unwrap();
    assert_eq!(s.metrics.final_state, last.truth);
    // A lockstep simulation: no timing, no missed periods; the supervisor's events as the
    // daemon logs them (the report scenario starts on the table: it arms and takes off).
    assert_eq!(s.latency_us, None);
    assert_eq!(s.stage_us, None);
    assert_eq!(
        (s.missed_periods, s.dropped_records, s.tick_gaps),
        (0, 0, 0)
    );
    let states: Vec<&str> = s.transitions.iter().map(|t| t.state.as_str()).collect();
    assert_eq!(states, ["armed", "flying"], "{:?}", s.transitions);
    assert!(s.faults.is_empty());
    assert_eq!(
        s.estimator.as_deref(),
        Some(sim.estimator),
        "one name for the estimator"
    );
    assert_eq!(s.end_reason.as_deref(), Some("duration reached"));

    let json = serde_json::to_value(&s).unwrap();
    assert!(json.get("latency_us").is_none(), "omitted when all zero");
    assert_eq!(json["ticks"], 45_000);
    let text = s.to_text();
    assert!(text.contains("45000 ticks"), "{text}");
    assert!(text.contains("step at  12.00 s"), "{text}");
    assert!(!text.contains("timing"), "{text}");
}

#[test]
fn summary_counts_a_runs_events_misses_and_latency_percentiles() {
    let log = run_like_log();
    let s = summary(&log);
    assert_eq!(s.ticks, 1000);
    assert!((s.duration_s - 1.005).abs() < 1e-12, "{}", s.duration_s);
    assert_eq!(s.deadline_missed, 5);
    assert_eq!(s.tick_gaps, 3);
    assert_eq!(s.dropped_records, 3);
    // The 2 periods the loop time jumps over that the tick numbers do not (the 3 dropped
    // records leave a gap in both).
    assert_eq!(s.missed_periods, 2);
    let states: Vec<(f64, &str)> = s
        .transitions
        .iter()
        .map(|t| (t.time_s, t.state.as_str()))
        .collect();
    assert_eq!(
        states,
        [(0.0, "arming"), (0.05, "flying"), (0.701, "landing")]
    );
    assert_eq!(s.faults.len(), 1);
    assert_eq!(s.faults[0].time_s, 0.7);
    assert_eq!(s.faults[0].detail, "pitch encoder frozen, 3 ticks");
    assert_eq!(s.end_reason.as_deref(), Some("operator stop"));

    // Wake latencies are 1..=1000 us: nearest-rank percentiles are exact.
    let p = |min, p50, p99, p999, max| Percentiles {
        min,
        p50,
        p99,
        p999,
        max,
        samples: 1000,
    };
    assert_eq!(s.latency_us, Some(p(1.0, 500.0, 990.0, 999.0, 1000.0)));
    let st = s.stage_us.expect("stage times");
    assert_eq!(st.read, p(20.0, 20.0, 20.0, 20.0, 20.0));
    assert_eq!(st.estimate, p(30.0, 30.0, 30.0, 30.0, 30.0));
    assert_eq!(st.control, p(0.001, 0.5, 0.99, 0.999, 1.0));
    // An all-zero stage (never timed) reports zeros over no samples.
    assert_eq!(
        st.write,
        Percentiles {
            samples: 0,
            ..p(0.0, 0.0, 0.0, 0.0, 0.0)
        }
    );
    assert_eq!(st.total, p(50.001, 50.5, 50.99, 50.999, 51.0));

    assert_eq!(s.state_source, "estimate");
    assert_eq!(s.metrics.saturated_fraction, 0.25);
    assert_eq!(s.metrics.tracking.pitch.steps.len(), 1);
    assert!((s.metrics.tracking.pitch.steps[0].t0 - 0.301).abs() < 1e-9);
    assert!(s.metrics.tracking.travel_rate.steps.is_empty());
    assert_eq!(s.metrics.tracking.travel_rate.rms, 0.0);
    assert_eq!(s.metrics.final_state, log.ticks.last().unwrap().estimate);

    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["latency_us"]["p99"], 990.0);
    assert_eq!(json["missed_periods"], 2);
    assert_eq!(json["transitions"][1]["state"], "flying");
    let text = s.to_text();
    for needle in [
        "missed periods 2 (5 deadlines missed, 3 tick numbers absent)",
        "3 records dropped",
        "flying",
        "pitch encoder frozen",
        "wake latency",
        "p99",
        "ended: operator stop",
        "realtime: ok",
    ] {
        assert!(text.contains(needle), "{needle:?} in\n{text}");
    }
}

#[test]
fn a_truncated_file_is_summarised_as_truncated() {
    let (_, bytes) = fly_bytes(&sim_config(), &Scenario::hover(), 2.0);
    let whole = read_bytes(&bytes);
    // Cut inside the last entry (the end event), so inside the last block: the blocks
    // before it are kept, the ticks of the last block (at most 64 entries) are not.
    let path = tmp("truncated.cbor");
    std::fs::File::create(&path)
        .unwrap()
        .write_all(&bytes[..bytes.len() - 7])
        .unwrap();
    let log = heli_telemetry::read_log(&path).unwrap();
    assert!(log.truncated);
    let kept = log.ticks.len();
    assert!(
        kept < 2000 && kept + heli_telemetry::BLOCK_ENTRIES >= 2000,
        "{kept}"
    );
    assert_same_ticks(&log.ticks, &whole.ticks[..kept]);
    let s = summary(&log);
    assert!(s.truncated);
    assert_eq!(s.ticks, kept as u64);
    assert_eq!(s.damaged_regions, 0);
    assert_eq!(s.end_reason, None);
    assert!(s.to_text().contains("TRUNCATED"), "{}", s.to_text());
    assert!(s.to_text().contains("inside a block"), "{}", s.to_text());
    assert_eq!(serde_json::to_value(&s).unwrap()["truncated"], true);
}

#[test]
fn an_empty_log_is_summarised_and_plotted() {
    let mut log = run_like_log();
    log.ticks.clear();
    log.events.clear();
    let s = summary(&log);
    assert_eq!((s.ticks, s.duration_s), (0, 0.0));
    assert!(s.metrics.final_state.iter().all(|v| v.is_nan()));
    let _ = s.to_text();
    let path = tmp("empty.png");
    heli_logtools::plot(&log, &path, 600, 800).unwrap();
    let (w, h, _) = decode(&path);
    assert_eq!((w, h), (600, 800));
}

/// Width, height and RGB pixels of a PNG.
fn decode(path: &std::path::Path) -> (u32, u32, Vec<[u8; 3]>) {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut decoder = png::Decoder::new(file);
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let samples = info.color_type.samples();
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    let pixels = buf[..info.buffer_size()]
        .chunks(samples)
        .map(|p| {
            if samples >= 3 {
                [p[0], p[1], p[2]]
            } else {
                [p[0]; 3]
            }
        })
        .collect();
    (info.width, info.height, pixels)
}

/// Checks that each of the six panel bands (below the title) is drawn: many colours and
/// enough non-white pixels.
fn assert_panels_have_ink(path: &std::path::Path, width: u32, height: u32) {
    let (w, h, pixels) = decode(path);
    assert_eq!((w, h), (width, height));
    let title = 40.min(height as usize / 20);
    let band = (h as usize - title) / 6;
    for k in 0..6 {
        let rows = title + k * band..title + (k + 1) * band;
        let mut colours = std::collections::HashSet::new();
        let mut ink = 0usize;
        for y in rows {
            for x in 0..w as usize {
                let p = pixels[y * w as usize + x];
                colours.insert(p);
                if p != [255, 255, 255] {
                    ink += 1;
                }
            }
        }
        let fraction = ink as f64 / (band * w as usize) as f64;
        assert!(colours.len() > 30, "panel {k}: {} colours", colours.len());
        assert!(fraction > 0.01, "panel {k}: {fraction} of the pixels drawn");
    }
}

#[test]
fn the_figure_of_a_sim_log_decodes_at_its_size_with_every_panel_drawn() {
    let scenario = Scenario::report();
    let (_, log) = fly(&scenario, scenario.duration_s);
    let path = tmp("report.png");
    heli_logtools::plot(&log, &path, 1400, 1800).unwrap();
    assert_panels_have_ink(&path, 1400, 1800);
}

#[test]
fn the_figure_of_a_run_log_has_markers_and_the_residual_panel() {
    let log = run_like_log();
    let path = tmp("run.png");
    heli_logtools::plot(&log, &path, 900, 1200).unwrap();
    assert_panels_have_ink(&path, 900, 1200);
    // The fault marker's red and the transitions' teal are drawn.
    let (_, _, pixels) = decode(&path);
    assert!(pixels.iter().any(|p| p[0] > 180 && p[1] < 60 && p[2] < 60));
    assert!(
        pixels
            .iter()
            .any(|p| p[0] < 60 && p[1] > 100 && p[2] > 100 && p[1].abs_diff(p[2]) < 20)
    );
}

#[test]
fn the_figure_refuses_a_size_too_small_to_read() {
    let e = heli_logtools::plot(&run_like_log(), &tmp("tiny.png"), 100, 100).unwrap_err();
    assert!(e.to_string().contains("100 x 100"), "{e}");
}

#[test]
fn in_pd_travel_the_pitch_reference_is_the_loops_and_has_no_steps_as_in_heli_sim() {
    let mut config = sim_config();
    config.file.control.mode = heli_config::ControlMode::PdTravel;
    let scenario = Scenario::report();
    let (sim, bytes) = fly_bytes(&config, &scenario, 25.0);
    let log = read_bytes(&bytes);
    let s = summary(&log);
    assert!(s.metrics.tracking.pitch.steps.is_empty());
    // Which matters: the travel loop's pitch command does jump by more than 0.01 rad.
    let column = |f: fn(&TickRecord) -> f64| log.ticks.iter().map(f).collect::<Vec<_>>();
    let jumpy = heli_telemetry::tracking(
        &column(|t| t.time_s),
        &column(|t| t.reference[0]),
        &column(|t| t.truth[0]),
        0.01,
    );
    assert!(!jumpy.steps.is_empty());
    assert_eq!(s.metrics.tracking.pitch, sim.metrics.tracking.pitch);
    assert_eq!(
        s.metrics.tracking.elevation_rate,
        sim.metrics.tracking.elevation_rate
    );
    assert!(!s.metrics.tracking.travel_rate.steps.is_empty());
}

/// Offsets of the frames of a version-2 log (the header's first), found by their sync marker.
fn frame_offsets(bytes: &[u8]) -> Vec<usize> {
    let sync = heli_telemetry::SYNC;
    (0..bytes.len().saturating_sub(sync.len()))
        .filter(|&i| bytes[i..i + sync.len()] == sync)
        .collect()
}

#[test]
fn a_damaged_log_is_summarised_with_its_damage_and_still_exported_and_plotted() {
    let (_, bytes) = fly_bytes(&sim_config(), &Scenario::steps(), 3.0);
    let whole = read_bytes(&bytes);
    let frames = frame_offsets(&bytes);
    // A byte in the payload of the 20th block.
    let mut copy = bytes.clone();
    copy[frames[20] + heli_telemetry::FRAME_LEN + 50] ^= 0x55;
    let log = read_bytes(&copy);
    assert_eq!(log.damage.len(), 1);
    let missing = whole.ticks.len() - log.ticks.len();
    assert!(missing > 0 && missing <= heli_telemetry::BLOCK_ENTRIES);
    let s = summary(&log);
    assert_eq!(s.damaged_regions, 1);
    assert_eq!(s.damaged_ticks_missing, missing as u64);
    assert_eq!(
        s.tick_gaps, missing as u64,
        "the damage leaves tick numbers absent"
    );
    assert_eq!(s.missed_periods, 0, "and no missed period");
    let d = &s.damage[0];
    assert_eq!(d.offset, frames[20] as u64);
    assert_eq!(d.bytes, (frames[21] - frames[20]) as u64);
    let (before, after) = (d.last_tick_before.unwrap(), d.first_tick_after.unwrap());
    assert_eq!(after - before - 1, missing as u64);
    assert!((d.first_time_after_s.unwrap() - after as f64 * 1e-3).abs() < 1e-9);
    let text = s.to_text();
    for needle in [
        "DAMAGED: 1 region of the file failed its checks and was skipped".to_owned(),
        format!("{missing} ticks and 0 events missing"),
        format!("ticks {}-{}", before + 1, after - 1),
        format!("at offset {}", frames[20]),
    ] {
        assert!(text.contains(&needle), "{needle:?} in\n{text}");
    }
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["damaged_regions"], 1);
    assert_eq!(json["damaged_ticks_missing"], missing as u64);
    assert_eq!(json["damage"][0]["first_tick_after"], after);
    assert_eq!(json["damage"][0]["offset"], frames[20] as u64);

    // The tools use what was read.
    let mut csv = Vec::new();
    write_csv(&log, &mut csv).unwrap();
    assert_same_ticks(&read_csv(&csv[..]).unwrap(), &log.ticks);
    let path = tmp("damaged.png");
    heli_logtools::plot(&log, &path, 900, 1200).unwrap();
    assert_panels_have_ink(&path, 900, 1200);

    // Damage in the last block: it runs to the end, its count unknown.
    let mut copy = bytes.clone();
    let last = *frames.last().unwrap();
    copy[last + heli_telemetry::FRAME_LEN + 3] ^= 0x01;
    let s = summary(&read_bytes(&copy));
    assert_eq!(s.damage[0].ticks_missing, None);
    assert_eq!(s.damaged_ticks_missing, 0);
    let text = s.to_text();
    assert!(text.contains("to the end"), "{text}");
    assert!(text.contains("unknown"), "{text}");
    assert_eq!(s.end_reason, None, "the end event was in the last block");
}

#[test]
fn a_version_1_log_is_still_summarised_exported_and_plotted() {
    let log = read_bytes(include_bytes!("../../telemetry/tests/fixtures/v1-300.cbor"));
    let s = summary(&log);
    assert_eq!(s.version, 1);
    assert_eq!(s.ticks, 300);
    assert!(!s.truncated);
    assert_eq!(s.damaged_regions, 0);
    assert!(s.damage.is_empty());
    assert_eq!(s.end_reason.as_deref(), Some("duration reached"));
    assert_eq!(s.faults.len(), 1);
    assert!(
        s.to_text().contains("format 1: 300 ticks"),
        "{}",
        s.to_text()
    );
    assert!(!s.to_text().contains("DAMAGED"));
    let mut csv = Vec::new();
    write_csv(&log, &mut csv).unwrap();
    assert_same_ticks(&read_csv(&csv[..]).unwrap(), &log.ticks);
    let path = tmp("v1.png");
    heli_logtools::plot(&log, &path, 900, 1200).unwrap();
    let (w, h, _) = decode(&path);
    assert_eq!((w, h), (900, 1200));
}
