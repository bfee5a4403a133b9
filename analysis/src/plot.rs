//! PNG plots of a flight (plotters, bitmap backend; text in the bundled DejaVu Sans):
//! θ and d over time with the δ bands, the truth and the command as a coloured band; the
//! latency of each stage; the lateral offset against the corridor's walls; and for two runs,
//! both overlaid.

use std::path::{Path, PathBuf};
use std::sync::Once;

use flightlog::messages::Action;
use plotters::prelude::*;

use crate::metrics::{FlightMetrics, Thresholds};
use crate::read::Flight;
use crate::windows::Severity;
use crate::{Error, Result};

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
const W: u32 = 1400;

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

/// The colour of an action in the command band.
pub fn action_colour(a: Action) -> RGBColor {
    match a {
        Action::Forward => RGBColor(76, 175, 80),
        Action::RollLeft => RGBColor(33, 150, 243),
        Action::RollRight => RGBColor(255, 152, 0),
        Action::YawLeft => RGBColor(156, 39, 176),
        Action::YawRight => RGBColor(233, 30, 99),
        Action::Hover => RGBColor(158, 158, 158),
        Action::Land => RGBColor(0, 0, 0),
    }
}

const A_COLOUR: RGBColor = RGBColor(25, 118, 210);
const B_COLOUR: RGBColor = RGBColor(211, 47, 47);
const TRUTH: RGBColor = RGBColor(60, 60, 60);
/// Run B's own truth, when B flew elsewhere (a re-fly).
const TRUTH_B: RGBColor = RGBColor(150, 150, 150);

/// The failure windows as shaded bands from `y_lo` to `y_hi` (red for errors, yellow for
/// warnings), each at least 0.2 % of the time axis wide so short ones stay visible.
fn failure_shading(
    failures: &[(f64, f64, Severity)],
    y_lo: f64,
    y_hi: f64,
    x_max: f64,
) -> Vec<Rectangle<(f64, f64)>> {
    failures
        .iter()
        .map(|&(a, b, sev)| {
            let colour = if sev == Severity::Error {
                RED.mix(0.15)
            } else {
                YELLOW.mix(0.25)
            };
            Rectangle::new(
                [(a, y_lo), (b.max(a + x_max * 0.002), y_hi)],
                colour.filled(),
            )
        })
        .collect()
}

fn err(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |e| Error::Input(format!("{}: cannot draw the plot: {e}", path.display()))
}

/// Renders into an RGB buffer and writes it as PNG through a `.part` file.
fn save(
    path: &Path,
    w: u32,
    h: u32,
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    register_font();
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        draw(root)?;
    }
    let image = image::RgbImage::from_raw(w, h, buffer)
        .ok_or_else(|| Error::Input("plot buffer size mismatch".into()))?;
    let part = flightlog::PartFile::part_path_for(path);
    image
        .save_with_format(&part, image::ImageFormat::Png)
        .map_err(|e| Error::Input(format!("{}: {e}", part.display())))?;
    std::fs::rename(&part, path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

/// One run's series for the θ/d plots.
struct Series {
    label: String,
    colour: RGBColor,
    theta: Vec<(f64, f64)>,
    d: Vec<(f64, f64)>,
    actions: Vec<(f64, Action)>,
}

fn series(flight: &Flight, label: &str, colour: RGBColor) -> Series {
    let s = |ns: u64| ns.saturating_sub(flight.start_ns) as f64 * 1e-9;
    let mut out = Series {
        label: label.into(),
        colour,
        theta: vec![],
        d: vec![],
        actions: vec![],
    };
    for f in &flight.frames {
        let Some(cap) = f.capture_ns else { continue };
        if let Some(e) = &f.estimate {
            if e.angle_rad.is_finite() {
                out.theta.push((s(cap), e.angle_rad.to_degrees()));
            }
            if e.distance_evaluated && e.distance.is_finite() {
                out.d.push((s(cap), e.distance));
            }
        }
        if let Some(c) = &f.command {
            out.actions.push((s(c.decided_ns), c.action));
        }
    }
    // The ground station's own commands (a silent camera's hover and land) flew too.
    for c in &flight.station_commands {
        out.actions.push((s(c.decided_ns), c.action));
    }
    out.actions.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// (time s, value) points.
type Points = Vec<(f64, f64)>;

/// θ (degrees), d and y (m) from the truth, and the corridor width.
fn truth_series(flight: &Flight) -> (Points, Points, Points, f64) {
    let s = |ns: u64| ns.saturating_sub(flight.start_ns) as f64 * 1e-9;
    let (mut theta, mut d, mut y) = (vec![], vec![], vec![]);
    let mut width: f64 = 0.0;
    for f in &flight.frames {
        let (Some(t), Some(cap)) = (&f.truth, f.capture_ns) else {
            continue;
        };
        if t.angle_rad.is_finite() {
            theta.push((s(cap), t.angle_rad.to_degrees()));
        }
        if t.distance.is_finite() {
            d.push((s(cap), t.distance));
        }
        y.push((s(cap), t.y_m));
        width = width.max(t.corridor_width_m);
    }
    (theta, d, y, width)
}

/// θ (top), d (middle) and the command bands (bottom) of one or two runs.
#[allow(clippy::too_many_arguments)]
fn draw_estimates(
    path: &Path,
    runs: &[Series],
    truth: (&Points, &Points),
    truth_b: Option<(&Points, &Points)>,
    t: &Thresholds,
    duration_s: f64,
    failures: &[(f64, f64, Severity)],
    title: &str,
) -> Result<()> {
    let band_h = 40 * runs.len() as u32 + 30;
    let h = 820 + band_h;
    save(path, W, h, |root| {
        let e = err(path);
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let root = root
            .titled(title, ("sans-serif", 22).into_font())
            .map_err(|x| e(x.to_string()))?;
        let (top, rest) = root.split_vertically(400);
        let (mid, bottom) = rest.split_vertically(380);
        let x_max = duration_s.max(1e-3);
        let theta_lo = 90.0 - (t.delta_theta_deg * 4.0).max(15.0);
        let theta_hi = 90.0 + (t.delta_theta_deg * 4.0).max(15.0);
        // θ
        let mut chart = ChartBuilder::on(&top)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .caption(
                format!("θ, degrees (band: 90° ± δθ = {}°)", t.delta_theta_deg),
                ("sans-serif", 18),
            )
            .build_cartesian_2d(0.0..x_max, theta_lo..theta_hi)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("flight time, s")
            .draw()
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series(failure_shading(failures, theta_lo, theta_hi, x_max))
            .map_err(|x| e(x.to_string()))?;
        let band = RGBColor(200, 230, 201).mix(0.6);
        chart
            .draw_series([Rectangle::new(
                [
                    (0.0, 90.0 - t.delta_theta_deg),
                    (x_max, 90.0 + t.delta_theta_deg),
                ],
                band.filled(),
            )])
            .map_err(|x| e(x.to_string()))?;
        if !truth.0.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    truth.0.iter().copied(),
                    TRUTH.stroke_width(2),
                ))
                .map_err(|x| e(x.to_string()))?
                .label("truth")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUTH.stroke_width(2)));
        }
        if let Some((theta_b, _)) = truth_b {
            chart
                .draw_series(LineSeries::new(
                    theta_b
                        .iter()
                        .map(|&(x, y)| (x, y.clamp(theta_lo, theta_hi))),
                    TRUTH_B.stroke_width(2),
                ))
                .map_err(|x| e(x.to_string()))?
                .label("truth of B (it flew elsewhere)")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], TRUTH_B.stroke_width(2)));
        }
        for run in runs {
            let clipped = run
                .theta
                .iter()
                .map(|&(x, y)| (x, y.clamp(theta_lo, theta_hi)));
            chart
                .draw_series(LineSeries::new(clipped, run.colour.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?
                .label(format!("θ {}", run.label))
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], run.colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        // d
        let mut chart = ChartBuilder::on(&mid)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .caption(
                format!(
                    "d (band: 0.5 ± δd = {}; evaluated only when centred)",
                    t.delta_d
                ),
                ("sans-serif", 18),
            )
            .build_cartesian_2d(0.0..x_max, 0.3..0.7)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("flight time, s")
            .draw()
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series([Rectangle::new(
                [(0.0, 0.5 - t.delta_d), (x_max, 0.5 + t.delta_d)],
                band.filled(),
            )])
            .map_err(|x| e(x.to_string()))?;
        if !truth.1.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    truth.1.iter().map(|&(x, y)| (x, y.clamp(0.3, 0.7))),
                    TRUTH.stroke_width(2),
                ))
                .map_err(|x| e(x.to_string()))?;
        }
        if let Some((_, d_b)) = truth_b {
            chart
                .draw_series(LineSeries::new(
                    d_b.iter().map(|&(x, y)| (x, y.clamp(0.3, 0.7))),
                    TRUTH_B.stroke_width(2),
                ))
                .map_err(|x| e(x.to_string()))?;
        }
        for run in runs {
            chart
                .draw_series(
                    run.d
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y.clamp(0.3, 0.7)), 3, run.colour.filled())),
                )
                .map_err(|x| e(x.to_string()))?;
        }
        // Command bands, one row per run.
        let rows = runs.len() as f64;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(20)
            .y_label_area_size(60)
            .caption("command (green FORWARD, blue ROLL_LEFT, orange ROLL_RIGHT, purple YAW_LEFT, pink YAW_RIGHT, grey HOVER, black LAND)", ("sans-serif", 15))
            .build_cartesian_2d(0.0..x_max, 0.0..rows)
            .map_err(|x| e(x.to_string()))?;
        for (i, run) in runs.iter().enumerate() {
            let y0 = rows - 1.0 - i as f64;
            let mut rects = Vec::new();
            for (k, &(start, action)) in run.actions.iter().enumerate() {
                let end = run.actions.get(k + 1).map(|a| a.0).unwrap_or(x_max);
                rects.push(Rectangle::new(
                    [(start, y0 + 0.1), (end, y0 + 0.9)],
                    action_colour(action).filled(),
                ));
            }
            chart.draw_series(rects).map_err(|x| e(x.to_string()))?;
        }
        root.present().map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}

/// The lateral offset (truth) against the walls, failure windows shaded.
fn draw_lateral(
    path: &Path,
    y: &[(f64, f64)],
    width: f64,
    duration_s: f64,
    failures: &[(f64, f64, Severity)],
) -> Result<()> {
    save(path, W, 420, |root| {
        let e = err(path);
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let half = (width / 2.0).max(0.1);
        let x_max = duration_s.max(1e-3);
        let mut chart = ChartBuilder::on(&root)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .caption(
                "lateral offset y (truth), m: > 0 left of the CBL; the walls at ± half the width",
                ("sans-serif", 18),
            )
            .build_cartesian_2d(0.0..x_max, -half * 1.1..half * 1.1)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("flight time, s")
            .y_desc("y, m")
            .draw()
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series(failure_shading(failures, -half * 1.1, half * 1.1, x_max))
            .map_err(|x| e(x.to_string()))?;
        for wall in [-half, half] {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, wall), (x_max, wall)],
                    BLACK.stroke_width(3),
                ))
                .map_err(|x| e(x.to_string()))?;
        }
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (x_max, 0.0)],
                RGBColor(76, 175, 80).stroke_width(1),
            ))
            .map_err(|x| e(x.to_string()))?;
        chart
            .draw_series(LineSeries::new(y.iter().copied(), A_COLOUR.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?;
        root.present().map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}

/// Histograms of the stage latencies (ms), one panel per stage that varies.
fn draw_latency(path: &Path, flight: &Flight) -> Result<()> {
    let mut stages: Vec<(&str, Vec<f64>)> = vec![
        ("transmission", vec![]),
        ("queue", vec![]),
        ("end to end", vec![]),
    ];
    for f in &flight.frames {
        let d = crate::table::stage_durations_ms(flight, f);
        for (slot, value) in stages.iter_mut().zip([d[0], d[1], d[8]]) {
            slot.1.extend(value);
        }
    }
    save(path, W, 420, |root| {
        let e = err(path);
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let panels = root.split_evenly((1, stages.len()));
        for (panel, (name, values)) in panels.iter().zip(&stages) {
            let max = values.iter().copied().fold(1.0f64, f64::max) * 1.05;
            let bins = 40usize;
            let width = max / bins as f64;
            let mut counts = vec![0u32; bins];
            for v in values {
                let i = ((v / width) as usize).min(bins - 1);
                if let Some(count) = counts.get_mut(i) {
                    *count += 1;
                }
            }
            let top = counts.iter().copied().max().unwrap_or(1).max(1);
            let mut chart = ChartBuilder::on(panel)
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(50)
                .caption(
                    format!("{name}, ms ({} frames)", values.len()),
                    ("sans-serif", 17),
                )
                .build_cartesian_2d(0.0..max, 0u32..top + top / 10 + 1)
                .map_err(|x| e(x.to_string()))?;
            chart
                .configure_mesh()
                .x_desc("ms")
                .y_desc("frames")
                .draw()
                .map_err(|x| e(x.to_string()))?;
            chart
                .draw_series(counts.iter().enumerate().map(|(i, c)| {
                    Rectangle::new(
                        [(i as f64 * width, 0), ((i + 1) as f64 * width, *c)],
                        A_COLOUR.mix(0.8).filled(),
                    )
                }))
                .map_err(|x| e(x.to_string()))?;
        }
        root.present().map_err(|x| e(x.to_string()))?;
        Ok(())
    })
}

fn windows_of(m: &FlightMetrics) -> Vec<(f64, f64, Severity)> {
    m.failures
        .iter()
        .map(|w| (w.start_s, w.end_s, w.severity))
        .collect()
}

/// Writes the plots of one flight into `dir`; returns their paths.
pub fn plot_flight(flight: &Flight, metrics: &FlightMetrics, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let stem = flight
        .path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "flight".into());
    let (theta_t, d_t, y, width) = truth_series(flight);
    let failures = windows_of(metrics);
    let mut out = Vec::new();
    let p = dir.join(format!("{stem}-estimates.png"));
    draw_estimates(
        &p,
        &[series(flight, "estimate", A_COLOUR)],
        (&theta_t, &d_t),
        None,
        &metrics.thresholds,
        metrics.duration_s,
        &failures,
        &format!(
            "{} — θ, d and commands (shaded: failure windows)",
            flight.name()
        ),
    )?;
    out.push(p);
    let p = dir.join(format!("{stem}-latency.png"));
    draw_latency(&p, flight)?;
    out.push(p);
    if !y.is_empty() {
        let p = dir.join(format!("{stem}-lateral.png"));
        draw_lateral(&p, &y, width, metrics.duration_s, &failures)?;
        out.push(p);
    }
    Ok(out)
}

/// Writes the overlay of two runs into `dir`; returns its path.
pub fn plot_comparison(
    a: &Flight,
    ma: &FlightMetrics,
    b: &Flight,
    mb: &FlightMetrics,
    dir: &Path,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let (theta_t, d_t, _, _) = truth_series(a);
    // A replay keeps A's frames and truth; a re-fly (or another flight) has its own.
    let (theta_b, d_b, _, _) = truth_series(b);
    let truth_b = (theta_b != theta_t && !theta_b.is_empty()).then_some((&theta_b, &d_b));
    let p = dir.join("compare-estimates.png");
    draw_estimates(
        &p,
        &[
            series(a, &format!("A {}", a.name()), A_COLOUR),
            series(b, &format!("B {}", b.name()), B_COLOUR),
        ],
        (&theta_t, &d_t),
        truth_b,
        &ma.thresholds,
        ma.duration_s.max(mb.duration_s),
        &windows_of(mb),
        &format!(
            "A {} vs B {} (command bands: A above, B below; shaded: B's failure windows)",
            a.name(),
            b.name()
        ),
    )?;
    Ok(p)
}
