//! A deterministic synthetic flight, for tests and for the sample in `samples/flights/` until
//! the corridor simulator flies real ones.
//!
//! The vehicle weaves across the corridor (lateral offset a slow sine, yaw a slower one); the
//! estimates are the exact labels plus a fixed-seed error; every fifth frame is left unprocessed
//! and one frame is dropped, so every kind of row exists. Labels use the zero-yaw geometry
//! θ = atan2(h, y) and d = (c_u + f·tan ψ)/W with a 320-px-wide, 90°-HFOV camera at h = 1 m.

use std::f64::consts::FRAC_PI_2;
use std::path::Path;

use crate::messages::*;
use crate::metadata::{FlightInfo, FlightMetadata, RecorderInfo};
use crate::{FlightWriter, Result, WriteSummary, WriterOptions};

/// Start of the synthetic flight clock: 2020-01-01T00:00:00Z in nanoseconds.
pub const EPOCH_NS: u64 = 1_577_836_800_000_000_000;
/// Camera frame period (30 fps).
pub const FRAME_PERIOD_NS: u64 = 33_333_333;
/// Modelled transmission delay of a frame to the ground station.
pub const TRANSMISSION_NS: u64 = 210_000_000;
/// Modelled compute time of the two networks.
pub const COMPUTE_NS: u64 = 80_000_000;

/// The exact state at frame `seq`.
pub fn truth(seq: u64) -> TruthState {
    let t = seq as f64 * FRAME_PERIOD_NS as f64 * 1e-9;
    let y_m = 0.4 * (0.9 * t).sin();
    let yaw_rad = 0.12 * (0.5 * t + 0.3).sin();
    let height_m = 1.0;
    let image_width = 320.0;
    let focal_px = image_width / 2.0; // 90° horizontal field of view
    TruthState {
        header: Header::new(capture_ns(seq), "corridor"),
        frame_seq: seq,
        x_m: 0.6 * t,
        y_m,
        z_m: height_m,
        yaw_rad,
        vx_mps: 0.6,
        vy_mps: 0.36 * (0.9 * t).cos(),
        yaw_rate_radps: 0.06 * (0.5 * t + 0.3).cos(),
        corridor_width_m: 2.4,
        corridor_length_m: 40.0,
        angle_rad: height_m.atan2(y_m),
        distance: (image_width / 2.0 + focal_px * yaw_rad.tan()) / image_width,
    }
}

/// Capture time of frame `seq` on the flight clock.
pub fn capture_ns(seq: u64) -> u64 {
    EPOCH_NS + seq * FRAME_PERIOD_NS
}

/// A small deterministic error in [-1, 1] for frame `seq` and channel `k`.
fn wobble(seq: u64, k: u64) -> f64 {
    let mut x = seq.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ k.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 31;
    x = x.wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

enum Item {
    Image(u64, CompressedImage),
    Truth(TruthState),
    Estimate(CblEstimate),
    Command(ControlCommand),
    Timing(StageTiming),
    Event(FlightEvent),
}

/// Writes a synthetic flight of `frames` frames to `path`, flushing every `flush_every`
/// frames (as the recorder does once a second). `image` makes the compressed bytes of each
/// frame from its truth (tests pass any bytes; the sample passes a JPEG encoder).
pub fn write_flight(
    path: &Path,
    frames: u64,
    flush_every: u64,
    options: &WriterOptions,
    mut image: impl FnMut(&TruthState) -> Vec<u8>,
) -> Result<WriteSummary> {
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: "synthetic-0001".into(),
            source: "synthetic".into(),
            vehicle: "none".into(),
            corridor: "synthetic straight corridor, 2.4 m wide, 40 m long".into(),
            seed: "0".into(),
            start_time_ns: EPOCH_NS,
            ..FlightInfo::default()
        },
        pilot: None,
        recorder: RecorderInfo {
            toolkit_version: env!("CARGO_PKG_VERSION").into(),
            git_revision: String::new(),
            ..RecorderInfo::default()
        },
        ..FlightMetadata::default()
    };
    let mut writer = FlightWriter::create_with(path, &metadata, options)?;
    let mut items: Vec<(u64, Item)> = Vec::new();
    items.push((
        EPOCH_NS,
        Item::Event(FlightEvent {
            header: Header::new(EPOCH_NS, ""),
            kind: EventKind::Takeoff,
            ..FlightEvent::default()
        }),
    ));
    let dropped = frames / 2;
    for seq in 0..frames {
        let truth = truth(seq);
        let capture = capture_ns(seq);
        let receive = capture + TRANSMISSION_NS;
        if seq == dropped {
            items.push((
                receive,
                Item::Event(FlightEvent {
                    header: Header::new(receive, ""),
                    kind: EventKind::FrameDropped,
                    has_frame_seq: true,
                    frame_seq: seq,
                    detail: "recorder queue full (synthetic)".into(),
                }),
            ));
        } else {
            let frame = CompressedImage {
                header: Header::new(capture, "camera"),
                format: "jpeg".into(),
                data: image(&truth),
            };
            items.push((receive, Item::Image(seq, frame)));
        }
        items.push((receive, Item::Truth(truth.clone())));
        if seq % 5 == 4 {
            continue; // arrived while the pilot was busy: recorded, not processed
        }
        let angle = truth.angle_rad + 0.02 * wobble(seq, 1);
        let centred = (angle - FRAC_PI_2).abs() <= 5f64.to_radians();
        let distance = if centred {
            truth.distance + 0.01 * wobble(seq, 2)
        } else {
            f64::NAN
        };
        let done = receive + COMPUTE_NS;
        items.push((
            done,
            Item::Estimate(CblEstimate {
                header: Header::new(capture, "camera"),
                frame_seq: seq,
                angle_rad: angle,
                distance_evaluated: centred,
                distance,
            }),
        ));
        let (action, pitch, roll, yaw) = match () {
            _ if !centred && angle < FRAC_PI_2 => (Action::RollRight, 0.0, -0.3, 0.0),
            _ if !centred => (Action::RollLeft, 0.0, 0.3, 0.0),
            _ if (distance - 0.5).abs() <= 0.05 => (Action::Forward, 0.4, 0.0, 0.0),
            _ if distance < 0.45 => (Action::YawLeft, 0.0, 0.0, 0.3),
            _ => (Action::YawRight, 0.0, 0.0, -0.3),
        };
        let decided = done + 1_000_000;
        items.push((
            decided,
            Item::Command(ControlCommand {
                header: Header::new(decided, "base_link"),
                frame_seq: seq,
                action,
                pitch,
                roll,
                yaw,
                out_of_bounds_s: 0.0,
            }),
        ));
        let sent = decided + 500_000;
        let ns = |t: u64| t as i64;
        items.push((
            sent,
            Item::Timing(StageTiming {
                header: Header::new(sent, ""),
                frame_seq: seq,
                capture_ns: ns(capture),
                receive_ns: ns(receive),
                decode_done_ns: ns(receive + 3_000_000),
                preprocess_done_ns: ns(receive + 5_000_000),
                angle_done_ns: ns(receive + 40_000_000),
                distance_done_ns: if centred { ns(done) } else { -1 },
                decided_ns: ns(decided),
                sent_ns: ns(sent),
                measured_decode_ns: -1,
                measured_preprocess_ns: -1,
                measured_angle_ns: -1,
                measured_distance_ns: -1,
                measured_control_ns: -1,
            }),
        ));
    }
    let end = capture_ns(frames) + TRANSMISSION_NS + COMPUTE_NS;
    items.push((
        end,
        Item::Event(FlightEvent {
            header: Header::new(end, ""),
            kind: EventKind::EndOfCorridor,
            has_frame_seq: true,
            frame_seq: frames.saturating_sub(1),
            detail: String::new(),
        }),
    ));
    items.sort_by_key(|(t, _)| *t);
    let flush_period = flush_every.max(1) * FRAME_PERIOD_NS;
    let mut next_flush = EPOCH_NS + flush_period;
    for (t, item) in items {
        if t >= next_flush {
            writer.flush()?;
            next_flush += flush_period;
        }
        match item {
            Item::Image(seq, m) => writer.write_image(t, seq, &m)?,
            Item::Truth(m) => writer.write(t, &m)?,
            Item::Estimate(m) => writer.write(t, &m)?,
            Item::Command(m) => writer.write(t, &m)?,
            Item::Timing(m) => writer.write(t, &m)?,
            Item::Event(m) => writer.write(t, &m)?,
        }
    }
    writer.finish()
}
