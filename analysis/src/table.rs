//! The frame table: one row per frame, as a polars DataFrame (`cbl table` exports it).

use polars::prelude::*;

use crate::Result;
use crate::read::{Flight, Frame};

/// The columns of the frame table and what each means (units in the names).
pub const COLUMNS: &[(&str, &str)] = &[
    ("frame_seq", "frame number"),
    ("t_s", "capture time since takeoff, s"),
    ("capture_ns", "capture time, flight clock ns"),
    (
        "arrival_ns",
        "arrival at the ground station, flight clock ns",
    ),
    (
        "image_bytes",
        "size of the compressed image (null: not in the file)",
    ),
    ("dropped", "the recorder dropped the image"),
    ("undecodable", "the pilot could not process the frame"),
    ("processed", "the pilot produced an estimate"),
    ("theta_deg", "estimated θ, degrees (90 on the CBL)"),
    ("d", "estimated d (null: the distance model did not run)"),
    ("action", "the command's action"),
    ("pitch", "pitch setpoint (+ forward)"),
    ("roll", "roll setpoint (+ left)"),
    ("yaw", "yaw setpoint (+ counter-clockwise)"),
    ("out_of_bounds_s", "the land timer when decided, s"),
    ("decided_t_s", "decision time since takeoff, s"),
    ("receive_ns", "stage stamp: received"),
    ("decode_done_ns", "stage stamp: decoded"),
    ("preprocess_done_ns", "stage stamp: preprocessed"),
    ("angle_done_ns", "stage stamp: angle network done"),
    (
        "distance_done_ns",
        "stage stamp: distance network done (null: did not run)",
    ),
    ("decided_ns", "stage stamp: decided"),
    ("sent_ns", "stage stamp: command sent"),
    ("transmission_ms", "capture → received"),
    (
        "queue_ms",
        "received → processing started (the pilot was busy)",
    ),
    ("decode_ms", "decoding"),
    ("preprocess_ms", "preprocessing"),
    ("angle_ms", "angle network"),
    ("distance_ms", "distance network"),
    ("control_ms", "Algorithm 1"),
    ("send_ms", "decided → sent"),
    ("end_to_end_ms", "capture → command sent"),
    ("x_m", "truth: distance along the corridor, m"),
    ("y_m", "truth: lateral offset, m, > 0 left of the CBL"),
    ("yaw_deg", "truth: yaw, degrees, > 0 turned left"),
    ("theta_true_deg", "truth: exact θ, degrees"),
    ("d_true", "truth: exact d"),
    ("corridor_width_m", "truth: corridor width, m"),
];

/// The stage-duration columns, in loop order, and the end-to-end latency.
pub const STAGES: [&str; 9] = [
    "transmission_ms",
    "queue_ms",
    "decode_ms",
    "preprocess_ms",
    "angle_ms",
    "distance_ms",
    "control_ms",
    "send_ms",
    "end_to_end_ms",
];

fn stamp(v: i64) -> Option<i64> {
    (v >= 0).then_some(v)
}

fn ms(later: Option<i64>, earlier: Option<i64>) -> Option<f64> {
    Some((later? - earlier?) as f64 * 1e-6)
}

/// How long decoding took for a frame: measured when recorded, else the modelled time.
fn decode_ns(flight: &Flight, frame: &Frame) -> i64 {
    let measured = frame
        .timing
        .as_ref()
        .map(|t| t.measured_decode_ns)
        .unwrap_or(-1);
    if measured >= 0 {
        return measured;
    }
    flight.metadata.flight.compute.unwrap_or_default().decode_ns as i64
}

/// The stage durations of a frame, ms, in [`STAGES`] order (`None` where a stage did not run
/// or the frame was not processed). Processing started at the decode stamp minus the decode
/// time (measured when recorded, else the modelled one).
pub fn stage_durations_ms(flight: &Flight, frame: &Frame) -> [Option<f64>; 9] {
    let Some(t) = &frame.timing else {
        return [None; 9];
    };
    let (capture, receive) = (stamp(t.capture_ns), stamp(t.receive_ns));
    let (decoded, preprocessed) = (stamp(t.decode_done_ns), stamp(t.preprocess_done_ns));
    let (angle, distance) = (stamp(t.angle_done_ns), stamp(t.distance_done_ns));
    let (decided, sent) = (stamp(t.decided_ns), stamp(t.sent_ns));
    let started = decoded.map(|d| d - decode_ns(flight, frame));
    [
        ms(receive, capture),
        ms(started, receive),
        ms(decoded, started),
        ms(preprocessed, decoded),
        ms(angle, preprocessed),
        ms(distance, angle),
        ms(decided, distance.or(angle)),
        ms(sent, decided),
        ms(sent, capture),
    ]
}

/// The frame table of `flight`.
pub fn frame_table(flight: &Flight) -> Result<DataFrame> {
    let frames = &flight.frames;
    let n = frames.len();
    let start = flight.start_ns as i64;
    let since = |t: Option<i64>| t.map(|t| (t - start) as f64 * 1e-9);
    macro_rules! col {
        ($name:expr, $f:expr) => {
            Column::new($name.into(), frames.iter().map($f).collect::<Vec<_>>())
        };
    }
    let capture = |f: &Frame| f.capture_ns.map(|t| t as i64);
    let timing = |f: &Frame, get: fn(&crate::read::Timing) -> i64| {
        f.timing.as_ref().and_then(|t| stamp(get(t)))
    };
    fn estimate(f: &Frame) -> Option<&crate::read::Estimate> {
        f.estimate.as_ref()
    }
    fn truth(f: &Frame) -> Option<&crate::read::Truth> {
        f.truth.as_ref()
    }
    let columns = vec![
        col!("frame_seq", |f| f.frame_seq),
        col!("t_s", |f| since(capture(f))),
        col!("capture_ns", capture),
        col!("arrival_ns", |f| f.arrival_ns.map(|t| t as i64)),
        col!("image_bytes", |f| f.image_bytes),
        col!("dropped", |f| f.dropped),
        col!("undecodable", |f| f.undecodable),
        col!("processed", |f| f.estimate.is_some()),
        col!("theta_deg", |f| estimate(f)
            .map(|e| e.angle_rad.to_degrees())),
        col!("d", |f| estimate(f)
            .filter(|e| e.distance_evaluated)
            .map(|e| e.distance)),
        col!("action", |f| f.command.as_ref().map(|c| c.action.name())),
        col!("pitch", |f| f.command.as_ref().map(|c| f64::from(c.pitch))),
        col!("roll", |f| f.command.as_ref().map(|c| f64::from(c.roll))),
        col!("yaw", |f| f.command.as_ref().map(|c| f64::from(c.yaw))),
        col!("out_of_bounds_s", |f| f
            .command
            .as_ref()
            .map(|c| c.out_of_bounds_s)),
        col!("decided_t_s", |f| since(
            f.command.as_ref().map(|c| c.decided_ns as i64)
        )),
        col!("receive_ns", |f| timing(f, |t| t.receive_ns)),
        col!("decode_done_ns", |f| timing(f, |t| t.decode_done_ns)),
        col!("preprocess_done_ns", |f| timing(f, |t| t
            .preprocess_done_ns)),
        col!("angle_done_ns", |f| timing(f, |t| t.angle_done_ns)),
        col!("distance_done_ns", |f| timing(f, |t| t.distance_done_ns)),
        col!("decided_ns", |f| timing(f, |t| t.decided_ns)),
        col!("sent_ns", |f| timing(f, |t| t.sent_ns)),
        col!("transmission_ms", |f| stage_durations_ms(flight, f)[0]),
        col!("queue_ms", |f| stage_durations_ms(flight, f)[1]),
        col!("decode_ms", |f| stage_durations_ms(flight, f)[2]),
        col!("preprocess_ms", |f| stage_durations_ms(flight, f)[3]),
        col!("angle_ms", |f| stage_durations_ms(flight, f)[4]),
        col!("distance_ms", |f| stage_durations_ms(flight, f)[5]),
        col!("control_ms", |f| stage_durations_ms(flight, f)[6]),
        col!("send_ms", |f| stage_durations_ms(flight, f)[7]),
        col!("end_to_end_ms", |f| stage_durations_ms(flight, f)[8]),
        col!("x_m", |f| truth(f).map(|t| t.x_m)),
        col!("y_m", |f| truth(f).map(|t| t.y_m)),
        col!("yaw_deg", |f| truth(f).map(|t| t.yaw_rad.to_degrees())),
        col!("theta_true_deg", |f| truth(f)
            .map(|t| t.angle_rad.to_degrees())),
        col!("d_true", |f| truth(f).map(|t| t.distance)),
        col!("corridor_width_m", |f| truth(f).map(|t| t.corridor_width_m)),
    ];
    Ok(DataFrame::new(n, columns)?)
}

/// The frame table for export: the truth columns are left out when the flight has no truth
/// (absent, not zero).
pub fn export_table(flight: &Flight) -> Result<DataFrame> {
    let df = frame_table(flight)?;
    if flight.has_truth() {
        return Ok(df);
    }
    Ok(df.drop_many([
        "x_m",
        "y_m",
        "yaw_deg",
        "theta_true_deg",
        "d_true",
        "corridor_width_m",
    ]))
}

/// Writes `table` to `path` as Parquet (`.parquet`) or CSV (anything else), through a
/// `.part` file renamed into place.
pub fn write_table(table: &mut DataFrame, path: &std::path::Path) -> Result<()> {
    let part = flightlog::PartFile::part_path_for(path);
    let io = |e: std::io::Error| crate::Error::Io {
        path: part.clone(),
        source: e,
    };
    // Buffered: both writers make many small writes.
    let mut file = std::io::BufWriter::new(std::fs::File::create(&part).map_err(io)?);
    let parquet = path.extension().is_some_and(|e| e == "parquet");
    let result = if parquet {
        ParquetWriter::new(&mut file).finish(table).map(|_| ())
    } else {
        CsvWriter::new(&mut file).include_header(true).finish(table)
    };
    let result = result
        .and_then(|()| std::io::Write::flush(&mut file).map_err(polars::error::PolarsError::from));
    drop(file);
    if let Err(e) = result {
        let _ = std::fs::remove_file(&part);
        return Err(e.into());
    }
    std::fs::rename(&part, path).map_err(|e| crate::Error::Io {
        path: path.to_path_buf(),
        source: e,
    })
}
