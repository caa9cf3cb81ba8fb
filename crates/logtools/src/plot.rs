//! The report figure: stacked panels sharing the time axis, drawn to a PNG.
//!
//! Only plotters' bitmap backend is used, and text is drawn with DejaVu Sans embedded in the
//! binary (assets/DejaVuSans.ttf, Bitstream Vera licence), so nothing depends on the fonts or
//! font libraries of the machine.
//!
//! Long logs are down-sampled per series to at most [`MAX_POINTS_PER_SERIES`] points by
//! min/max decimation: the ticks are cut into `MAX_POINTS_PER_SERIES / 3` equal buckets and
//! each bucket keeps its smallest and its largest sample (in time order), so peaks, spikes
//! and the envelope of noise survive, which plain striding would alias away. A bucket with a
//! NaN sample also keeps its first NaN, so that gaps in a signal stay gaps.

use std::fmt;
use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use heli_telemetry::{Log, TickRecord};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The most points drawn per series; longer logs are min/max decimated to this.
pub const MAX_POINTS_PER_SERIES: usize = 4000;

/// DejaVu Sans 2.37, see assets/LICENSE-DejaVu.txt.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family every text in the figure uses (also plotters' default for axis labels).
const FAMILY: &str = "sans-serif";

/// Why a figure could not be drawn.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlotError(pub String);

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PlotError {}

fn err(e: impl fmt::Display) -> PlotError {
    PlotError(e.to_string())
}

fn register_fonts() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError("the embedded font cannot be loaded".into()))
    }
}

const REFERENCE: RGBColor = RGBColor(0, 0, 0);
const RESPONSE: RGBColor = RGBColor(31, 119, 180);
const ESTIMATE: RGBColor = RGBColor(255, 127, 14);
const MEASURED: RGBColor = RGBColor(44, 160, 44);
const FOURTH: RGBColor = RGBColor(148, 103, 189);
const FRONT: RGBColor = RGBColor(214, 39, 40);
const TRANSITION: RGBColor = RGBColor(0, 128, 128);
const FAULT: RGBColor = RGBColor(200, 0, 0);

/// One line of a panel.
struct Line {
    label: String,
    color: RGBColor,
    width: u32,
    /// On the panel's right-hand axis.
    secondary: bool,
    points: Vec<(f64, f64)>,
}

/// One panel of the figure.
struct Panel {
    title: String,
    y_desc: String,
    /// The right-hand axis, for lines with `secondary`.
    y2_desc: Option<String>,
    lines: Vec<Line>,
}

/// A vertical marker line at an event.
struct Marker {
    time_s: f64,
    label: String,
    color: RGBColor,
}

/// Draws the report figure of `log` to a PNG file of `width` x `height` pixels.
///
/// Panels, top to bottom, sharing the time axis: (a) pitch against its reference and the
/// estimate, (b) elevation rate against its reference, (c) elevation, (d) travel and travel
/// rate, (e) motor voltages, (f) the pitch-rate estimate against the true rate (a simulated
/// log) or the estimate minus the measurement of p, e, lambda (a log of the rig). Vertical
/// lines mark state transitions and faults, labelled in the top panel. The response shown is
/// the true state where the log has it, else the measurement.
///
/// # Errors
/// The size is below 400 x 600 or above 16384 x 16384, or the file cannot be drawn or
/// written.
pub fn plot(log: &Log, out_png: &Path, width: u32, height: u32) -> Result<(), PlotError> {
    if !(400..=16384).contains(&width) || !(600..=16384).contains(&height) {
        return Err(PlotError(format!(
            "a figure must be 400 to 16384 pixels wide and 600 to 16384 high, not {width} x {height}"
        )));
    }
    register_fonts()?;
    let root = BitMapBackend::new(out_png, (width, height)).into_drawing_area();
    draw(log, &root, width).map_err(|e| PlotError(format!("{}: {}", out_png.display(), e.0)))?;
    root.present()
        .map_err(|e| PlotError(format!("{}: cannot write the PNG: {e}", out_png.display())))
}

fn draw<DB: DrawingBackend>(
    log: &Log,
    root: &DrawingArea<DB, Shift>,
    width: u32,
) -> Result<(), PlotError> {
    let scale = (f64::from(width) / 1400.0).clamp(0.7, 3.0);
    let px = |v: f64| (v * scale).round() as u32;
    root.fill(&WHITE).map_err(err)?;
    let ticks = &log.ticks;
    let h = &log.header;
    let duration = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) => b.time_s - a.time_s,
        _ => 0.0,
    };
    let damaged = match log.damage.len() {
        0 => String::new(),
        1 => " (1 damaged region skipped)".into(),
        n => format!(" ({n} damaged regions skipped)"),
    };
    let title = format!(
        "heli flight log: {}, {} source, {} ticks at {} Hz, {:.2} s{}{}",
        if h.program.is_empty() {
            "?"
        } else {
            &h.program
        },
        if h.source.is_empty() { "?" } else { &h.source },
        ticks.len(),
        h.loop_rate_hz,
        duration,
        if log.truncated { " (truncated)" } else { "" },
        damaged
    );
    let body = root
        .titled(&title, (FAMILY, f64::from(px(22.0))))
        .map_err(err)?;

    draw_panels(log, &body, &panels(ticks), scale)
}

/// The panels on `body`, stacked, over the time of `log`'s ticks, with its transitions and
/// faults marked.
fn draw_panels<DB: DrawingBackend>(
    log: &Log,
    body: &DrawingArea<DB, Shift>,
    panels: &[Panel],
    scale: f64,
) -> Result<(), PlotError> {
    let ticks = &log.ticks;
    let x_range = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) if b.time_s > a.time_s => a.time_s..b.time_s,
        (Some(a), _) if a.time_s.is_finite() => a.time_s..a.time_s + 1.0,
        _ => 0.0..1.0,
    };
    let mut markers: Vec<Marker> = log
        .events
        .iter()
        .filter_map(|e| match e.kind.as_str() {
            "transition" => Some(Marker {
                time_s: e.time_s,
                label: e.detail.clone(),
                color: TRANSITION,
            }),
            "fault" => Some(Marker {
                time_s: e.time_s,
                label: format!("fault: {}", e.detail),
                color: FAULT,
            }),
            _ => None,
        })
        .filter(|m| m.time_s.is_finite())
        .collect();
    // Faults over transitions at the same time.
    markers.sort_by_key(|m| m.color == FAULT);

    let areas = body.split_evenly((panels.len(), 1));
    for (k, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        draw_panel(
            area,
            panel,
            x_range.clone(),
            &markers,
            k == 0,
            k + 1 == panels.len(),
            scale,
        )?;
    }
    Ok(())
}

/// Draws a what-if replay of `log` (`heli replay --config`): the logged estimates and motor
/// commands against the replayed ones (`replayed`, one record per logged tick from the
/// first), with the measurements both had, as a PNG of `width` x `height` pixels. `what`
/// names the replay in the title (the configuration, the estimator).
///
/// Panels: (a) pitch, (b) elevation rate, (c) travel rate, (d) front and (e) back motor.
///
/// # Errors
/// As [`plot`].
pub fn plot_replay(
    log: &Log,
    replayed: &[TickRecord],
    what: &str,
    out_png: &Path,
    width: u32,
    height: u32,
) -> Result<(), PlotError> {
    if !(400..=16384).contains(&width) || !(600..=16384).contains(&height) {
        return Err(PlotError(format!(
            "a figure must be 400 to 16384 pixels wide and 600 to 16384 high, not {width} x {height}"
        )));
    }
    register_fonts()?;
    let root = BitMapBackend::new(out_png, (width, height)).into_drawing_area();
    let drawn = (|| {
        let scale = (f64::from(width) / 1400.0).clamp(0.7, 3.0);
        root.fill(&WHITE).map_err(err)?;
        let title = format!(
            "heli replay, open loop (the measurements are the logged flight's): logged ({}) against {what}",
            log.header.estimator.as_deref().unwrap_or("?")
        );
        let body = root
            .titled(&title, (FAMILY, (20.0 * scale).round()))
            .map_err(err)?;
        draw_panels(log, &body, &replay_panels(&log.ticks, replayed), scale)
    })();
    drawn.map_err(|e| PlotError(format!("{}: {}", out_png.display(), e.0)))?;
    root.present()
        .map_err(|e| PlotError(format!("{}: cannot write the PNG: {e}", out_png.display())))
}

fn replay_panels(logged: &[TickRecord], replayed: &[TickRecord]) -> Vec<Panel> {
    let replay_line = |label: &str, f: fn(&TickRecord) -> f64| {
        let mut l = line(label, ESTIMATE, series(replayed, f));
        l.width = 1;
        l
    };
    let logged_line = |label: &str, color: RGBColor, f: fn(&TickRecord) -> f64| {
        let mut l = line(label, color, series(logged, f));
        l.width = 1;
        l
    };
    let panel = |title: &str, y_desc: &str, lines: Vec<Line>| Panel {
        title: title.into(),
        y_desc: y_desc.into(),
        y2_desc: None,
        lines,
    };
    vec![
        panel(
            "(a) Pitch: measured, logged estimate, replayed estimate",
            "pitch p (rad)",
            vec![
                logged_line("measured", MEASURED, |t| t.measured[0]),
                logged_line("logged estimate", RESPONSE, |t| t.estimate[0]),
                replay_line("replayed estimate", |t| t.estimate[0]),
            ],
        ),
        panel(
            "(b) Elevation rate: logged and replayed estimates, reference",
            "elevation rate (rad/s)",
            vec![
                logged_line("logged estimate", RESPONSE, |t| t.estimate[3]),
                replay_line("replayed estimate", |t| t.estimate[3]),
                logged_line("reference", REFERENCE, |t| t.reference[1]),
            ],
        ),
        panel(
            "(c) Travel rate: logged and replayed estimates",
            "travel rate (rad/s)",
            vec![
                logged_line("logged estimate", RESPONSE, |t| t.estimate[5]),
                replay_line("replayed estimate", |t| t.estimate[5]),
            ],
        ),
        panel(
            "(d) Front motor V_f: logged and replayed commands",
            "voltage (V)",
            vec![
                logged_line("logged", FRONT, |t| t.v_f),
                replay_line("replayed", |t| t.v_f),
            ],
        ),
        panel(
            "(e) Back motor V_b: logged and replayed commands",
            "voltage (V)",
            vec![
                logged_line("logged", RESPONSE, |t| t.v_b),
                replay_line("replayed", |t| t.v_b),
            ],
        ),
    ]
}

/// `f` of every tick as `(time, value)`, decimated.
fn series(ticks: &[TickRecord], f: impl Fn(&TickRecord) -> f64) -> Vec<(f64, f64)> {
    decimate(
        &ticks.iter().map(|t| (t.time_s, f(t))).collect::<Vec<_>>(),
        MAX_POINTS_PER_SERIES,
    )
}

/// Min/max decimation to at most `max` points (see the module's documentation).
pub(crate) fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max || max < 2 {
        return points.to_vec();
    }
    // At most three points per bucket: the smallest, the largest, a NaN.
    let buckets = (max / 3).max(1);
    let size = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(max);
    for chunk in points.chunks(size) {
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        let mut nan: Option<usize> = None;
        for (i, p) in chunk.iter().enumerate() {
            if p.1.is_nan() {
                nan.get_or_insert(i);
                continue;
            }
            if lo.is_none_or(|j| p.1 < chunk[j].1) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| p.1 > chunk[j].1) {
                hi = Some(i);
            }
        }
        let mut keep: Vec<usize> = [lo, hi, nan].into_iter().flatten().collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|i| chunk[i]));
    }
    out
}

fn any_finite(ticks: &[TickRecord], f: impl Fn(&TickRecord) -> f64) -> bool {
    ticks.iter().any(|t| f(t).is_finite())
}

fn line(label: &str, color: RGBColor, points: Vec<(f64, f64)>) -> Line {
    Line {
        label: label.to_owned(),
        color,
        // Estimates are drawn last and thin, so that what they estimate shows under them.
        width: if color == ESTIMATE { 1 } else { 2 },
        secondary: false,
        points,
    }
}

fn panels(ticks: &[TickRecord]) -> Vec<Panel> {
    // The response: the true state where the log has it (simulation), else the measurement.
    let true_p = any_finite(ticks, |t| t.truth[0]);
    let true_p_dot = any_finite(ticks, |t| t.truth[1]);
    let true_e = any_finite(ticks, |t| t.truth[2]);
    let true_e_dot = any_finite(ticks, |t| t.truth[3]);
    let true_l = any_finite(ticks, |t| t.truth[4]);
    let true_l_dot = any_finite(ticks, |t| t.truth[5]);

    // Estimates first, thin, under what they estimate; references last, on top.
    let mut a = vec![line(
        "p estimate",
        ESTIMATE,
        series(ticks, |t| t.estimate[0]),
    )];
    if true_p {
        a.push(line("p (true)", RESPONSE, series(ticks, |t| t.truth[0])));
    } else {
        a.push(line(
            "p (measured)",
            RESPONSE,
            series(ticks, |t| t.measured[0]),
        ));
    }
    a.push(line(
        "reference p_c",
        REFERENCE,
        series(ticks, |t| t.reference[0]),
    ));

    let mut b = vec![line("estimate", ESTIMATE, series(ticks, |t| t.estimate[3]))];
    if true_e_dot {
        b.push(line("true", RESPONSE, series(ticks, |t| t.truth[3])));
    }
    b.push(line(
        "reference",
        REFERENCE,
        series(ticks, |t| t.reference[1]),
    ));

    let mut c = vec![line(
        "e (measured)",
        MEASURED,
        series(ticks, |t| t.measured[1]),
    )];
    if true_e {
        c.push(line("e (true)", RESPONSE, series(ticks, |t| t.truth[2])));
    }
    if any_finite(ticks, |t| t.reference[2]) {
        c.push(line(
            "reference e_c (hold)",
            REFERENCE,
            series(ticks, |t| t.reference[2]),
        ));
    }

    let mut d = if true_l {
        vec![line("λ (true)", RESPONSE, series(ticks, |t| t.truth[4]))]
    } else {
        vec![line(
            "λ (measured)",
            RESPONSE,
            series(ticks, |t| t.measured[2]),
        )]
    };
    let secondary = |mut l: Line| {
        l.secondary = true;
        l
    };
    d.push(secondary(if true_l_dot {
        line(
            "travel rate, true (right)",
            FOURTH,
            series(ticks, |t| t.truth[5]),
        )
    } else {
        line(
            "travel rate, estimate (right)",
            FOURTH,
            series(ticks, |t| t.estimate[5]),
        )
    }));
    d.push(secondary(line(
        "travel-rate reference (right)",
        REFERENCE,
        series(ticks, |t| t.reference[3]),
    )));

    // Thin: the commands of a noisy loop fill the band they move in.
    let thin = |mut l: Line| {
        l.width = 1;
        l
    };
    let e = vec![
        thin(line("V_b (back)", RESPONSE, series(ticks, |t| t.v_b))),
        thin(line("V_f (front)", FRONT, series(ticks, |t| t.v_f))),
    ];

    let f = if true_p_dot {
        Panel {
            title: "(f) Pitch rate: estimate against the true rate".into(),
            y_desc: "pitch rate (rad/s)".into(),
            y2_desc: None,
            lines: vec![
                line("estimate", ESTIMATE, series(ticks, |t| t.estimate[1])),
                line("true", RESPONSE, series(ticks, |t| t.truth[1])),
            ],
        }
    } else {
        Panel {
            title: "(f) Estimate minus measurement".into(),
            y_desc: "residual (rad)".into(),
            y2_desc: None,
            lines: vec![
                line(
                    "p",
                    RESPONSE,
                    series(ticks, |t| t.estimate[0] - t.measured[0]),
                ),
                line(
                    "e",
                    MEASURED,
                    series(ticks, |t| t.estimate[2] - t.measured[1]),
                ),
                line(
                    "λ",
                    FOURTH,
                    series(ticks, |t| t.estimate[4] - t.measured[2]),
                ),
            ],
        }
    };

    vec![
        Panel {
            title: "(a) Pitch".into(),
            y_desc: "pitch p (rad)".into(),
            y2_desc: None,
            lines: a,
        },
        Panel {
            title: "(b) Elevation rate".into(),
            y_desc: "elevation rate (rad/s)".into(),
            y2_desc: None,
            lines: b,
        },
        Panel {
            title: "(c) Elevation".into(),
            y_desc: "elevation e (rad)".into(),
            y2_desc: None,
            lines: c,
        },
        Panel {
            title: "(d) Travel and travel rate".into(),
            y_desc: "travel λ (rad)".into(),
            y2_desc: Some("travel rate (rad/s)".into()),
            lines: d,
        },
        Panel {
            title: "(e) Motor voltages (after saturation)".into(),
            y_desc: "voltage (V)".into(),
            y2_desc: None,
            lines: e,
        },
        f,
    ]
}

/// The range of the finite values of `lines`, padded by 5 %.
fn y_range<'a>(lines: impl Iterator<Item = &'a Line>) -> Range<f64> {
    let (lo, hi) = lines
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return -1.0..1.0;
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        (0.1 * lo.abs()).max(0.1)
    };
    lo - pad..hi + pad
}

/// Decimals for tick labels of an axis spanning `range`: two significant digits of the span.
fn decimals(range: &Range<f64>) -> usize {
    let span = range.end - range.start;
    if span.is_finite() && span > 0.0 {
        (1.0 - span.log10().floor()).clamp(0.0, 9.0) as usize
    } else {
        2
    }
}

/// A tick label with `decimals` decimals, never `-0`.
fn tick_label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_owned(),
        _ => s,
    }
}

/// The runs of finite points of a line: a NaN breaks it.
fn segments(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|s| !s.is_empty())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    x_range: Range<f64>,
    markers: &[Marker],
    label_markers: bool,
    bottom: bool,
    scale: f64,
) -> Result<(), PlotError> {
    let px = |v: f64| (v * scale).round() as u32;
    let font = |size: f64| (FAMILY, f64::from(px(size)));
    let y1 = y_range(panel.lines.iter().filter(|l| !l.secondary));
    let y2 = y_range(panel.lines.iter().filter(|l| l.secondary));
    let (dx, dy1, dy2) = (decimals(&x_range), decimals(&y1), decimals(&y2));
    let fx = move |v: &f64| tick_label(*v, dx);
    let fy1 = move |v: &f64| tick_label(*v, dy1);
    let fy2 = move |v: &f64| tick_label(*v, dy2);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, font(17.0))
        .margin_left(px(10.0))
        .margin_right(px(10.0))
        .margin_top(px(4.0))
        .margin_bottom(px(4.0))
        .x_label_area_size(px(if bottom { 48.0 } else { 26.0 }))
        .y_label_area_size(px(90.0))
        .right_y_label_area_size(px(90.0))
        .build_cartesian_2d(x_range.clone(), y1.clone())
        .map_err(err)?
        .set_secondary_coord(x_range, y2.clone());
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.y_desc.as_str())
        .label_style(font(13.0))
        .axis_desc_style(font(14.0))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_labels(12)
        .y_labels(6)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy1);
    if bottom {
        mesh.x_desc("time (s)");
    }
    mesh.draw().map_err(err)?;
    if let Some(desc) = &panel.y2_desc {
        chart
            .configure_secondary_axes()
            .y_desc(desc.as_str())
            .label_style(font(13.0))
            .axis_desc_style(font(14.0))
            .y_labels(6)
            .y_label_formatter(&fy2)
            .draw()
            .map_err(err)?;
    }

    // Event markers under the data.
    let marker_width = px(1.5).max(1);
    chart
        .draw_series(markers.iter().map(|m| {
            PathElement::new(
                vec![(m.time_s, y1.start), (m.time_s, y1.end)],
                m.color.mix(0.8).stroke_width(marker_width),
            )
        }))
        .map_err(err)?;

    let mut labelled = false;
    for l in &panel.lines {
        let style = l.color.stroke_width(px(f64::from(l.width)).max(1));
        let mut first = true;
        for seg in segments(&l.points) {
            // Each sample-to-sample piece on its own: plotters joins the pieces of a thick
            // polyline with miter joins, which shoot far out of the panel at the sharp turns
            // of a noisy signal.
            let pieces = seg
                .windows(2)
                .map(|w| PathElement::new(vec![w[0], w[1]], style));
            let anno = if l.secondary {
                chart.draw_secondary_series(pieces).map_err(err)?
            } else {
                chart.draw_series(pieces).map_err(err)?
            };
            if first {
                let color = l.color;
                let len = px(22.0) as i32;
                anno.label(l.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + len, y)], color.stroke_width(3))
                });
                first = false;
                labelled = true;
            }
        }
    }

    if label_markers {
        // Labels at the top of the panel, staggered over three rows so that close events
        // stay readable; past 60 events only the lines are drawn.
        let size = px(12.0);
        chart
            .draw_series(markers.iter().take(60).enumerate().map(|(k, m)| {
                EmptyElement::at((m.time_s, y1.end))
                    + Text::new(
                        m.label.clone(),
                        (3, 2 + (k % 3) as i32 * (size as i32 + 2)),
                        (FAMILY, f64::from(size)).into_font().color(&m.color),
                    )
            }))
            .map_err(err)?;
    }

    if labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .margin(px(6.0))
            .label_font(font(13.0))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_extremes_and_the_gaps() {
        let mut points: Vec<(f64, f64)> = (0..100_000)
            .map(|i| (f64::from(i), (f64::from(i) * 0.01).sin()))
            .collect();
        points[12_345].1 = 7.0;
        points[50_000].1 = f64::NAN;
        let d = decimate(&points, 4000);
        assert!(d.len() <= 4000 && d.len() > 2000, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 7.0));
        assert!(d.iter().any(|p| p.1.is_nan()));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        let short: Vec<(f64, f64)> = points[..100].to_vec();
        assert_eq!(decimate(&short, 4000), short);
    }
}
