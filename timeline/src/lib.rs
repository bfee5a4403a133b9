//! The Rerun timeline of one or more runs of a flight, from Rust (the Rerun SDK 0.36, `re_sdk`):
//! the camera frames as recorded (JPEG, never re-encoded) with the CBL drawn over them, the
//! estimates, the truth and the thresholds as plots, the commands and the flight's events as
//! a text log, and the failure windows from analysis as ERROR / WARN entries at their start.
//!
//! Entities: `/camera/image` (the first run's frames), `/camera/image/cbl/<run>` (each run's
//! estimated CBL), `/camera/image/cbl/truth` and `/camera/image/cbl/band` (the δθ guides);
//! `/plots/theta/*`, `/plots/d/*`, `/plots/lateral/*`, `/plots/latency/<run>/*`,
//! `/plots/action/<run>`; `/log/events` (events and failure windows) and `/log/commands`
//! (command changes). Timelines: `frame` (sequence), `flight_time` (since takeoff)
//! and `capture` (the capture timestamp). A blueprint lays the views out.
#![deny(missing_docs)]
// Library code reads untrusted flight logs: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::path::{Path, PathBuf};

use analysis::{Flight, FlightMetrics, Severity};
use flightlog::FlightLog;
use flightlog::messages::*;
mod live;

/// The Rerun SDK under the name its documentation uses: `re_sdk` with the archetypes,
/// components and time columns that the `rerun` façade crate re-exports (the façade is not a
/// dependency: it builds its command line's catalog client, OAuth and TLS, which the SDK does
/// not use).
mod rerun {
    pub use re_chunk::TimeColumn;
    pub use re_sdk::*;
    pub use re_sdk_types::archetypes::*;
    pub use re_sdk_types::components::{Color, MediaType, TextLogLevel};
}

pub use live::{LiveOptions, LiveSummary, LiveTap, LiveTarget, LiveView};

use rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical,
};

/// Everything that can go wrong exporting.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading a flight.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// The Rerun SDK.
    #[error("rerun: {0}")]
    Rerun(String),
    /// Reading or analysing a flight.
    #[error(transparent)]
    Analysis(#[from] analysis::Error),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn rr<E: std::fmt::Display>(e: E) -> Error {
    Error::Rerun(e.to_string())
}

/// One run to show: a flight read by analysis, its metrics, and a short label.
pub struct Run<'a> {
    /// Label, e.g. `v1` or the file stem; entity paths use it.
    pub label: String,
    /// The flight.
    pub flight: &'a Flight,
    /// Its metrics (failure windows, thresholds).
    pub metrics: &'a FlightMetrics,
}

/// Where the recording goes.
#[derive(Debug, Clone)]
pub enum Target {
    /// An `.rrd` file (written whole, footer included).
    Save(PathBuf),
    /// A running viewer (`rerun+http://HOST:PORT/proxy`).
    Connect(String),
    /// Standard output (`| rerun -`).
    Stdout,
}

/// What to keep.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Only the failure windows (± `context_s`).
    pub failures_only: bool,
    /// Context around each window, s.
    pub context_s: f64,
}

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Summary {
    /// Camera frames.
    pub images: u64,
    /// CBL overlays (estimated lines, all runs).
    pub overlays: u64,
    /// Text log entries.
    pub log_entries: u64,
    /// Failure windows marked.
    pub failures: u64,
    /// Damage met reading the camera frames (a chunk that fails its CRC, a frame that does
    /// not decode), one line each; those frames are left out.
    pub image_damage: Vec<String>,
}

const COLOURS: [[u8; 3]; 4] = [[25, 118, 210], [211, 47, 47], [56, 142, 60], [245, 124, 0]];
const TRUTH: [u8; 3] = [255, 255, 255];
const BAND: [u8; 3] = [255, 235, 59];

fn colour(i: usize) -> [u8; 3] {
    COLOURS
        .get(i % COLOURS.len())
        .copied()
        .unwrap_or(COLOURS[0])
}

/// A safe entity name from a label.
fn entity(label: &str) -> String {
    let s: String = label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "run".into() } else { s }
}

/// The CBL in the image for (θ, d): through the vanishing point (d·W, H/2), pointing down the
/// image at θ from the bottom edge (docs/CONVENTIONS.md: θ = atan2(Δv_up, −Δu)).
pub fn cbl_segment(theta_rad: f64, d: f64, width: f64, height: f64) -> Option<[[f32; 2]; 2]> {
    flightlog::foxglove::cbl_segment(theta_rad, d, width, height)
        .map(|ends| ends.map(|(u, v)| [u as f32, v as f32]))
}

fn blueprint() -> Blueprint {
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                Spatial2DView::new("camera with the CBL")
                    .with_origin("/camera")
                    .into(),
                Vertical::new([
                    TimeSeriesView::new("θ, degrees")
                        .with_origin("/plots/theta")
                        .into(),
                    TimeSeriesView::new("d").with_origin("/plots/d").into(),
                    TimeSeriesView::new("command")
                        .with_origin("/plots/action")
                        .into(),
                ])
                .into(),
            ])
            .with_column_shares([3.0, 2.0])
            .into(),
            Horizontal::new([
                TimeSeriesView::new("lateral offset (m) and yaw (rad), truth")
                    .with_origin("/plots/lateral")
                    .into(),
                TimeSeriesView::new("latency, ms")
                    .with_origin("/plots/latency")
                    .into(),
                TextLogView::new("events and failure windows")
                    .with_origin("/log/events")
                    .into(),
            ])
            .into(),
        ])
        .with_row_shares([3.0, 2.0]),
    )
}

struct Window {
    spans: Vec<(f64, f64)>,
}

impl Window {
    fn keeps(&self, t: f64) -> bool {
        self.spans.is_empty() || self.spans.iter().any(|(a, b)| t >= *a && t <= *b)
    }
}

/// The frame on screen at flight clock `t_ns`: the last one captured by then.
fn frame_at(flight: &Flight, t_ns: u64) -> u64 {
    let i = flight
        .frames
        .partition_point(|f| f.capture_ns.is_none_or(|c| c <= t_ns));
    i.checked_sub(1)
        .and_then(|i| flight.frames.get(i))
        .map(|f| f.frame_seq)
        .unwrap_or(0)
}

fn secs(flight: &Flight, ns: u64) -> f64 {
    ns.saturating_sub(flight.start_ns) as f64 * 1e-9
}

/// One scalar sample: frame number, s since takeoff, capture ns, value.
type Point = (u64, f64, u64, f64);

/// The static style of a series: its legend name and colour.
fn style(rec: &rerun::RecordingStream, path: &str, name: &str, rgb: [u8; 3]) -> Result<()> {
    rec.log_static(
        path,
        &rerun::SeriesLines::new()
            .with_names([name])
            .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
            .with_widths([1.5f32]),
    )
    .map_err(rr)
}

/// Sends `values` at `times` (s since takeoff, frame numbers, capture ns) to `path`.
fn series(
    rec: &rerun::RecordingStream,
    path: &str,
    points: &[Point],
    name: &str,
    rgb: [u8; 3],
) -> Result<()> {
    if points.is_empty() {
        return Ok(());
    }
    style(rec, path, name, rgb)?;
    let frame = rerun::TimeColumn::new_sequence("frame", points.iter().map(|p| p.0 as i64));
    let flight_time =
        rerun::TimeColumn::new_duration_secs("flight_time", points.iter().map(|p| p.1));
    let capture = rerun::TimeColumn::new_timestamp_nanos_since_epoch(
        "capture",
        points.iter().map(|p| p.2 as i64),
    );
    rec.send_columns(
        path,
        [frame, flight_time, capture],
        rerun::Scalars::new(points.iter().map(|p| p.3))
            .columns_of_unit_batches()
            .map_err(rr)?,
    )
    .map_err(rr)
}

/// The text-log level of an event.
fn event_level(kind: EventKind) -> &'static str {
    match kind {
        EventKind::Crash => rerun::TextLogLevel::ERROR,
        EventKind::Land
        | EventKind::FrameDropped
        | EventKind::Warning
        | EventKind::LinkLost
        | EventKind::Timeout => rerun::TextLogLevel::WARN,
        _ => rerun::TextLogLevel::INFO,
    }
}

/// An event's line in `/log/events`.
fn event_text(label: &str, kind: EventKind, detail: &str) -> String {
    if detail.is_empty() {
        format!("{label}: {}", kind.name())
    } else {
        format!("{label}: {}: {detail}", kind.name())
    }
}

/// A failure window's entry in `/log/events`, at its start.
fn failure_log(label: &str, w: &analysis::FailureWindow) -> rerun::TextLog {
    let level = match w.severity {
        Severity::Error => rerun::TextLogLevel::ERROR,
        Severity::Warn => rerun::TextLogLevel::WARN,
    };
    rerun::TextLog::new(format!(
        "{label}: FAILURE {} {:.2}–{:.2} s: {}",
        w.kind, w.start_s, w.end_s, w.reason
    ))
    .with_level(level)
}

fn set_time(rec: &rerun::RecordingStream, frame: u64, flight_s: f64, capture_ns: u64) {
    rec.set_time_sequence("frame", frame as i64);
    rec.set_duration_secs("flight_time", flight_s);
    rec.set_timestamp_nanos_since_epoch("capture", capture_ns as i64);
}

/// Writes the timeline of `runs` (the first run's frames are the camera) to `target`.
pub fn export(runs: &[Run<'_>], target: &Target, options: &Options) -> Result<Summary> {
    let Some(first) = runs.first() else {
        return Err(Error::Rerun("no run to export".into()));
    };
    let builder = rerun::RecordingStreamBuilder::new("cbl")
        .recording_name(first.flight.name())
        .with_blueprint(blueprint());
    let part = match target {
        Target::Save(path) => Some(flightlog::PartFile::part_path_for(path)),
        _ => None,
    };
    let rec = match target {
        Target::Save(_) => builder.save(part.clone().unwrap_or_default()).map_err(rr)?,
        Target::Connect(url) => builder.connect_grpc_opts(url.clone()).map_err(rr)?,
        Target::Stdout => builder.stdout().map_err(rr)?,
    };
    let summary = log_runs(&rec, runs, options);
    // The footer is written when every clone of the stream is gone.
    rec.flush_blocking().map_err(rr)?;
    drop(rec);
    if let (Some(part), Target::Save(path)) = (&part, target) {
        if summary.is_err() {
            let _ = std::fs::remove_file(part);
        } else {
            std::fs::rename(part, path).map_err(|e| {
                Error::Rerun(format!("{}: cannot rename into place: {e}", path.display()))
            })?;
        }
    }
    summary
}

fn log_runs(rec: &rerun::RecordingStream, runs: &[Run<'_>], options: &Options) -> Result<Summary> {
    let mut summary = Summary::default();
    let Some(first) = runs.first() else {
        return Ok(summary);
    };
    let window = Window {
        spans: if options.failures_only {
            runs.iter()
                .flat_map(|r| r.metrics.failures.iter())
                .map(|w| (w.start_s - options.context_s, w.end_s + options.context_s))
                .collect()
        } else {
            Vec::new()
        },
    };

    // Camera frames, as recorded.
    let (mut width, mut height) = (320.0f64, 180.0f64);
    let log = FlightLog::open(&first.flight.path)?;
    let mut sized = false;
    for item in log.decoded(Some(&[TOPIC_IMAGE]))? {
        let (raw, image) = match item {
            Ok(flightlog::Decoded {
                raw,
                message: flightlog::messages::Message::Image(image),
            }) => (raw, image),
            Ok(_) => continue,
            Err(e) if e.problem().is_some() => {
                summary.image_damage.push(e.to_string());
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let capture = image.header.stamp.as_ns();
        let t = secs(first.flight, capture);
        if !window.keeps(t) {
            continue;
        }
        if !sized
            && let Ok((w, h)) = image::ImageReader::new(std::io::Cursor::new(&image.data))
                .with_guessed_format()
                .map_err(|e| e.to_string())
                .and_then(|r| r.into_dimensions().map_err(|e| e.to_string()))
        {
            (width, height) = (f64::from(w), f64::from(h));
            sized = true;
        }
        set_time(rec, u64::from(raw.sequence), t, capture);
        let media = if image.format.to_ascii_lowercase().contains("png") {
            rerun::MediaType::PNG
        } else {
            rerun::MediaType::JPEG
        };
        rec.log(
            "camera/image",
            &rerun::EncodedImage::new(image.data).with_media_type(media),
        )
        .map_err(rr)?;
        summary.images += 1;
    }

    // The CBL over the frames: each run's estimate, the truth, the δθ guides.
    let delta = first.metrics.thresholds.delta_theta_deg.to_radians();
    for (i, run) in runs.iter().enumerate() {
        let name = entity(&run.label);
        let rgb = colour(i);
        for f in &run.flight.frames {
            let (Some(e), Some(cap)) = (&f.estimate, f.capture_ns) else {
                continue;
            };
            let t = secs(run.flight, cap);
            if !window.keeps(t) {
                continue;
            }
            set_time(rec, f.frame_seq, t, cap);
            let d = if e.distance_evaluated {
                e.distance
            } else {
                0.5
            };
            if let Some(seg) = cbl_segment(e.angle_rad, d, width, height) {
                rec.log(
                    format!("camera/image/cbl/{name}"),
                    &rerun::LineStrips2D::new([seg])
                        .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                        .with_radii([1.5f32])
                        .with_labels([format!("{} θ {:.1}°", run.label, e.angle_rad.to_degrees())]),
                )
                .map_err(rr)?;
                summary.overlays += 1;
            }
            if i == 0 {
                let guides: Vec<[[f32; 2]; 2]> = [
                    std::f64::consts::FRAC_PI_2 - delta,
                    std::f64::consts::FRAC_PI_2 + delta,
                ]
                .iter()
                .filter_map(|a| cbl_segment(*a, d, width, height))
                .collect();
                rec.log(
                    "camera/image/cbl/band",
                    &rerun::LineStrips2D::new(guides)
                        .with_colors([rerun::Color::from_rgb(BAND[0], BAND[1], BAND[2])])
                        .with_radii([0.5f32]),
                )
                .map_err(rr)?;
                if let Some(truth) = &f.truth
                    && let Some(seg) = cbl_segment(truth.angle_rad, truth.distance, width, height)
                {
                    rec.log(
                        "camera/image/cbl/truth",
                        &rerun::LineStrips2D::new([seg])
                            .with_colors([rerun::Color::from_rgb(TRUTH[0], TRUTH[1], TRUTH[2])])
                            .with_radii([1.0f32]),
                    )
                    .map_err(rr)?;
                }
            }
        }
    }

    // Plots, in bulk.
    for (i, run) in runs.iter().enumerate() {
        let name = entity(&run.label);
        let rgb = colour(i);
        let fl = run.flight;
        let keep = |cap: u64| window.keeps(secs(fl, cap));
        let mut theta = Vec::new();
        let mut d = Vec::new();
        let mut action = Vec::new();
        // Every stage but `send` (always 0 here), by the names of analysis::STAGES.
        let mut latency: Vec<(&str, Vec<Point>)> = analysis::STAGES
            .iter()
            .map(|s| (s.trim_end_matches("_ms"), Vec::new()))
            .collect();
        for f in &fl.frames {
            let Some(cap) = f.capture_ns.filter(|c| keep(*c)) else {
                continue;
            };
            let t = secs(fl, cap);
            if let Some(e) = &f.estimate {
                theta.push((f.frame_seq, t, cap, e.angle_rad.to_degrees()));
                if e.distance_evaluated {
                    d.push((f.frame_seq, t, cap, e.distance));
                }
            }
            if let Some(c) = &f.command {
                let code = Action::ALL.iter().position(|a| *a == c.action).unwrap_or(0) as f64;
                action.push((f.frame_seq, t, cap, code));
            }
            for (slot, v) in latency.iter_mut().zip(analysis::stage_durations_ms(fl, f)) {
                slot.1.extend(v.map(|v| (f.frame_seq, t, cap, v)));
            }
        }
        series(
            rec,
            &format!("plots/theta/{name}"),
            &theta,
            &format!("θ {}", run.label),
            rgb,
        )?;
        series(
            rec,
            &format!("plots/d/{name}"),
            &d,
            &format!("d {}", run.label),
            rgb,
        )?;
        series(
            rec,
            &format!("plots/action/{name}"),
            &action,
            &format!("action {} (0 HOVER … 6 LAND)", run.label),
            rgb,
        )?;
        for (stage, points) in latency.iter().filter(|(s, _)| *s != "send") {
            series(
                rec,
                &format!("plots/latency/{name}/{stage}"),
                points,
                &format!("{stage} {}", run.label),
                rgb,
            )?;
        }
        if i == 0 {
            let t = &run.metrics.thresholds;
            let mut truth_theta = Vec::new();
            let mut truth_d = Vec::new();
            let mut y = Vec::new();
            let mut yaw = Vec::new();
            let mut walls = (Vec::new(), Vec::new());
            for f in &fl.frames {
                let (Some(tr), Some(cap)) = (&f.truth, f.capture_ns.filter(|c| keep(*c))) else {
                    continue;
                };
                let ts = secs(fl, cap);
                truth_theta.push((f.frame_seq, ts, cap, tr.angle_rad.to_degrees()));
                truth_d.push((f.frame_seq, ts, cap, tr.distance));
                y.push((f.frame_seq, ts, cap, tr.y_m));
                yaw.push((f.frame_seq, ts, cap, tr.yaw_rad));
                walls
                    .0
                    .push((f.frame_seq, ts, cap, tr.corridor_width_m / 2.0));
                walls
                    .1
                    .push((f.frame_seq, ts, cap, -tr.corridor_width_m / 2.0));
            }
            // A constant line at each processed frame's time.
            let band =
                |v: f64| -> Vec<Point> { theta.iter().map(|p| (p.0, p.1, p.2, v)).collect() };
            series(
                rec,
                "plots/theta/truth",
                &truth_theta,
                "θ truth",
                [90, 90, 90],
            )?;
            series(
                rec,
                "plots/theta/band_high",
                &band(90.0 + t.delta_theta_deg),
                "90° + δθ",
                [160, 160, 160],
            )?;
            series(
                rec,
                "plots/theta/band_low",
                &band(90.0 - t.delta_theta_deg),
                "90° − δθ",
                [160, 160, 160],
            )?;
            series(rec, "plots/d/truth", &truth_d, "d truth", [90, 90, 90])?;
            series(
                rec,
                "plots/d/band_high",
                &band(0.5 + t.delta_d),
                "0.5 + δd",
                [160, 160, 160],
            )?;
            series(
                rec,
                "plots/d/band_low",
                &band(0.5 - t.delta_d),
                "0.5 − δd",
                [160, 160, 160],
            )?;
            series(rec, "plots/lateral/y", &y, "y (truth), m, > 0 left", rgb)?;
            series(
                rec,
                "plots/lateral/yaw",
                &yaw,
                "yaw (truth), rad, > 0 left",
                [255, 193, 7],
            )?;
            series(
                rec,
                "plots/lateral/left_wall",
                &walls.0,
                "left wall",
                [230, 230, 230],
            )?;
            series(
                rec,
                "plots/lateral/right_wall",
                &walls.1,
                "right wall",
                [230, 230, 230],
            )?;
        }
    }

    // The text log: command changes, events, failure windows.
    for run in runs {
        let fl = run.flight;
        let mut last: Option<Action> = None;
        for f in &fl.frames {
            let (Some(c), Some(cap)) = (&f.command, f.capture_ns) else {
                continue;
            };
            if last == Some(c.action) {
                continue;
            }
            last = Some(c.action);
            let t = secs(fl, c.decided_ns);
            if !window.keeps(t) {
                continue;
            }
            set_time(rec, f.frame_seq, t, cap);
            rec.log(
                "log/commands",
                &rerun::TextLog::new(format!("{}: {}", run.label, c.action.name()))
                    .with_level(rerun::TextLogLevel::DEBUG),
            )
            .map_err(rr)?;
            summary.log_entries += 1;
        }
        for e in &fl.events {
            let t = secs(fl, e.t_ns);
            if !window.keeps(t) {
                continue;
            }
            let level = event_level(e.kind);
            let frame = e.frame_seq.unwrap_or_else(|| frame_at(fl, e.t_ns));
            rec.set_time_sequence("frame", frame as i64);
            rec.set_duration_secs("flight_time", t);
            rec.set_timestamp_nanos_since_epoch("capture", e.t_ns as i64);
            rec.log(
                "log/events",
                &rerun::TextLog::new(event_text(&run.label, e.kind, &e.detail)).with_level(level),
            )
            .map_err(rr)?;
            summary.log_entries += 1;
        }
        for w in &run.metrics.failures {
            let frame = fl
                .frames
                .iter()
                .find(|f| f.capture_ns.is_some_and(|c| secs(fl, c) >= w.start_s))
                .map(|f| f.frame_seq)
                .unwrap_or(0);
            rec.set_time_sequence("frame", frame as i64);
            rec.set_duration_secs("flight_time", w.start_s);
            rec.set_timestamp_nanos_since_epoch(
                "capture",
                (fl.start_ns as f64 + w.start_s * 1e9) as i64,
            );
            rec.log("log/events", &failure_log(&run.label, w))
                .map_err(rr)?;
            summary.log_entries += 1;
            summary.failures += 1;
        }
    }
    Ok(summary)
}

/// The default `.rrd` path beside a flight: `NAME.rrd`.
pub fn rrd_beside(flight: &Path) -> PathBuf {
    flight.with_extension("rrd")
}

/// The label of the run read from `path`: its file stem (`run` when it has none).
pub fn run_label(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into())
}

/// Reads and analyses the flights at `paths` (each with its own thresholds) and saves their
/// timeline, overlaid in that order (the first one's frames are the camera), to `rrd`.
pub fn save_flights(paths: &[&Path], rrd: &Path) -> Result<Summary> {
    let loaded = paths
        .iter()
        .map(|path| analysis::analyze_file(path, &[]))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let runs: Vec<Run<'_>> = paths
        .iter()
        .zip(&loaded)
        .map(|(path, (flight, metrics))| Run {
            label: run_label(path),
            flight,
            metrics,
        })
        .collect();
    export(&runs, &Target::Save(rrd.to_path_buf()), &Options::default())
}

/// Writes `FLIGHT.rrd` beside a flight just written (`cbl fly --rerun`).
pub fn write_beside(flight: &Path) -> Result<PathBuf> {
    let rrd = rrd_beside(flight);
    save_flights(&[flight], &rrd)?;
    Ok(rrd)
}

/// Writes `OUTPUT.rrd` beside a replay's output with its source overlaid, the source first: its
/// frames are the camera, as a replay may leave them out (`cbl replay --rerun`).
pub fn write_overlay(output: &Path, source: &Path) -> Result<PathBuf> {
    let rrd = rrd_beside(output);
    save_flights(&[source, output], &rrd)?;
    Ok(rrd)
}
