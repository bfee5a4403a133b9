//! Foxglove's image annotations (`foxglove_msgs/msg/ImageAnnotations`, the ROS 2
//! `foxglove_msgs` 2.x layout): the CBL drawn over the camera image, for Foxglove's Image panel
//! — published live by `cbl fly --source ros2:` and added to a flight file by `cbl annotate`
//! ([`annotate`]), whose every other message stays as recorded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::messages::*;
use crate::{Error, FlightLog, PartFile, Result, WriterOptions};

/// The topic of the CBL drawn over the camera image.
pub const ANNOTATIONS_TOPIC: &str = "/cbl/image_annotations";
/// Its type.
pub const ANNOTATIONS_TYPE: &str = "foxglove_msgs/msg/ImageAnnotations";

/// `foxglove_msgs/msg/Point2`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

/// `foxglove_msgs/msg/Color` (each in [0, 1]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// `foxglove_msgs/msg/CircleAnnotation`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct CircleAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub diameter: f64,
    pub thickness: f64,
    pub fill_color: Color,
    pub outline_color: Color,
}

/// `foxglove_msgs/msg/PointsAnnotation` (the definition of ROS 2's `foxglove_msgs` 2.x).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct PointsAnnotation {
    pub timestamp: Time,
    /// 1 points, 2 line loop, 3 line strip, 4 line list.
    pub kind: u8,
    pub points: Vec<Point2>,
    pub outline_color: Color,
    pub outline_colors: Vec<Color>,
    pub fill_color: Color,
    pub thickness: f64,
}

/// `foxglove_msgs/msg/TextAnnotation`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct TextAnnotation {
    pub timestamp: Time,
    pub position: Point2,
    pub text: String,
    pub font_size: f64,
    pub text_color: Color,
    pub background_color: Color,
}

/// `foxglove_msgs/msg/ImageAnnotations`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ImageAnnotations {
    pub circles: Vec<CircleAnnotation>,
    pub points: Vec<PointsAnnotation>,
    pub texts: Vec<TextAnnotation>,
}

const LINE_LIST: u8 = 4;
const BLUE: Color = Color {
    r: 0.1,
    g: 0.46,
    b: 0.82,
    a: 1.0,
};
const YELLOW: Color = Color {
    r: 1.0,
    g: 0.92,
    b: 0.23,
    a: 0.8,
};
const WHITE: Color = Color {
    r: 1.0,
    g: 1.0,
    b: 1.0,
    a: 1.0,
};
const SHADE: Color = Color {
    r: 0.0,
    g: 0.0,
    b: 0.0,
    a: 0.5,
};

/// The CBL drawn over a `width` × `height` frame: the estimated line (blue), the δθ guides
/// (yellow) and a label, stamped `stamp` (the frame's capture). The line as
/// docs/CONVENTIONS.md has it: through the vanishing point (d·W, H/2) at θ from the bottom
/// edge; d = 0.5 when the distance model did not run.
pub fn cbl_annotations(
    estimate: &CblEstimate,
    action: Option<Action>,
    delta_theta_deg: f64,
    (width, height): (f64, f64),
) -> ImageAnnotations {
    let stamp = estimate.header.stamp;
    let d = if estimate.distance_evaluated {
        estimate.distance
    } else {
        0.5
    };
    let segment = |theta: f64| -> Option<[Point2; 2]> {
        cbl_segment(theta, d, width, height).map(|ends| ends.map(|(x, y)| Point2 { x, y }))
    };
    let delta = delta_theta_deg.to_radians();
    let half_pi = std::f64::consts::FRAC_PI_2;
    let mut points = Vec::new();
    let guides: Vec<Point2> = [half_pi - delta, half_pi + delta]
        .into_iter()
        .filter_map(segment)
        .flatten()
        .collect();
    if !guides.is_empty() {
        points.push(PointsAnnotation {
            timestamp: stamp,
            kind: LINE_LIST,
            points: guides,
            outline_color: YELLOW,
            thickness: 1.0,
            ..Default::default()
        });
    }
    if let Some(line) = segment(estimate.angle_rad) {
        points.push(PointsAnnotation {
            timestamp: stamp,
            kind: LINE_LIST,
            points: line.to_vec(),
            outline_color: BLUE,
            thickness: 3.0,
            ..Default::default()
        });
    }
    let mut text = format!("θ {:.1}°", estimate.angle_rad.to_degrees());
    if estimate.distance_evaluated {
        text.push_str(&format!("  d {:.3}", estimate.distance));
    }
    if let Some(a) = action {
        text.push_str(&format!("  {}", a.name()));
    }
    ImageAnnotations {
        circles: Vec::new(),
        points,
        texts: vec![TextAnnotation {
            timestamp: stamp,
            position: Point2 { x: 6.0, y: 16.0 },
            text,
            font_size: 14.0,
            text_color: WHITE,
            background_color: SHADE,
        }],
    }
}

/// The CBL in a `width` × `height` image for (θ, d), as docs/CONVENTIONS.md has it: from the
/// vanishing point (d·W, H/2) down to the bottom edge at θ from it (θ = atan2(Δv_up, −Δu)),
/// in pixels from the top-left corner; `None` for a θ or d that is no number or a line that
/// never reaches the bottom edge.
pub fn cbl_segment(theta_rad: f64, d: f64, width: f64, height: f64) -> Option<[(f64, f64); 2]> {
    if !theta_rad.is_finite() || !d.is_finite() || theta_rad.sin() <= 1e-6 {
        return None;
    }
    let (u0, v0) = (d * width, height / 2.0);
    let t = (height - v0) / theta_rad.sin();
    Some([(u0, v0), (u0 + theta_rad.cos() * t, height)])
}

/// What [`annotate`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AnnotateSummary {
    /// The output file.
    pub path: PathBuf,
    /// Messages copied as recorded.
    pub copied: u64,
    /// Annotations added (one per decision with its estimate).
    pub annotations: u64,
    /// Bytes of the annotations' messages (CDR).
    pub annotation_bytes: u64,
    /// The input's and the output's size.
    pub input_bytes: u64,
    /// The output's size.
    pub output_bytes: u64,
    /// Damage met reading the input (copied as far as it goes).
    pub problems: Vec<String>,
}

/// Copies the flight at `input` to `output` with `/cbl/image_annotations` added: for every
/// decision, the CBL of its frame's estimate, the δθ guides of the flight's controller and a
/// label (θ, d, the action), stamped with the frame's capture and logged with the decision.
/// Every message, metadata record and attachment of the input is copied byte for byte, so the
/// copy replays, re-flies and analyses as the input does (readers leave out a topic that is
/// not theirs). `frame_size` reads a frame's width and height (the first frame that has one
/// sets the size; 320 × 180 without frames).
pub fn annotate(
    input: &Path,
    output: &Path,
    frame_size: &dyn Fn(&CompressedImage) -> Option<(u32, u32)>,
) -> Result<AnnotateSummary> {
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize())
        && a == b
    {
        return Err(Error::Unreadable {
            path: output.to_path_buf(),
            reason: "the output would overwrite the input; name another file".to_string(),
        });
    }
    let log = FlightLog::open(input)?;
    if log.channel_by_topic(ANNOTATIONS_TOPIC).is_some() {
        return Err(Error::Unreadable {
            path: input.to_path_buf(),
            reason: format!("already has {ANNOTATIONS_TOPIC}"),
        });
    }
    let delta_theta_deg = log
        .metadata()
        .pilot
        .as_ref()
        .and_then(|p| p.controller_toml.parse::<toml::Table>().ok())
        .and_then(|t| t.get("delta_theta_deg").and_then(|v| v.as_float()))
        .unwrap_or(5.0);
    let (part, file) = PartFile::create(output)?;
    let part_path = part.part_path().to_path_buf();
    let mcap_err = |source| Error::mcap(&part_path, source);
    let mut writer = WriterOptions::default()
        .mcap()
        .create(file)
        .map_err(mcap_err)?;
    crate::recover::copy_records(&log, &mut writer, &part_path)?;
    let definition =
        crate::schema::full_definition(ANNOTATIONS_TYPE).ok_or_else(|| Error::Encode {
            type_name: "ImageAnnotations",
            reason: "no ros2msg definition".into(),
        })?;
    let schema_id = writer
        .add_schema(
            ANNOTATIONS_TYPE,
            crate::schema::SCHEMA_ENCODING,
            definition.as_bytes(),
        )
        .map_err(mcap_err)?;
    let channel_id = writer
        .add_channel(schema_id, ANNOTATIONS_TOPIC, "cdr", &BTreeMap::new())
        .map_err(mcap_err)?;
    for info in log.attachments() {
        let a = log.read_attachment(info)?;
        writer
            .attach(&mcap::Attachment {
                log_time: a.info.log_time_ns,
                create_time: a.info.create_time_ns,
                name: a.info.name,
                media_type: a.info.media_type,
                data: a.data.into(),
            })
            .map_err(mcap_err)?;
    }
    // A topic holding another type is copied as it is (nothing of it is lost; it is only not
    // annotated); damage and a truncated input are what the copy reports.
    let mut problems: Vec<String> = log
        .problems()
        .iter()
        .filter(|p| p.kind != crate::ProblemKind::SchemaMismatch)
        .map(|p| p.to_string())
        .collect();
    // A summary lost or damaged costs nothing (the copy has its own); a data section cut
    // short is the end of what could be copied.
    if matches!(log.integrity(), crate::Integrity::Truncated { .. }) && problems.is_empty() {
        problems.push(log.integrity().to_string());
    }
    let mut size: Option<(f64, f64)> = None;
    let mut estimates: BTreeMap<u64, CblEstimate> = BTreeMap::new();
    let (mut copied, mut annotations, mut annotation_bytes) = (0u64, 0u64, 0u64);
    let mut scratch = Vec::new();
    for item in log.messages(None)? {
        let raw = match item {
            Ok(raw) => raw,
            Err(e @ Error::At { .. }) => {
                problems.push(e.to_string());
                continue;
            }
            Err(e) => return Err(e),
        };
        let header = mcap::records::MessageHeader {
            channel_id: raw.channel_id,
            sequence: raw.sequence,
            log_time: raw.log_time_ns,
            publish_time: raw.publish_time_ns,
        };
        writer
            .write_to_known_channel(&header, &raw.data)
            .map_err(mcap_err)?;
        copied += 1;
        let decision = match log.decode(&raw) {
            Some(Ok(Message::Image(image))) => {
                if size.is_none() {
                    size = frame_size(&image).map(|(w, h)| (f64::from(w), f64::from(h)));
                }
                continue;
            }
            Some(Ok(Message::Estimate(e))) => {
                // Only the newest few wait for their decision.
                while estimates.len() > 64 {
                    estimates.pop_first();
                }
                estimates.insert(e.frame_seq, e);
                continue;
            }
            Some(Ok(Message::Command(c))) if c.header.frame_id != GROUND_STATION_FRAME => c,
            _ => continue,
        };
        let Some(estimate) = estimates.remove(&decision.frame_seq) else {
            continue;
        };
        let drawn = cbl_annotations(
            &estimate,
            Some(decision.action),
            delta_theta_deg,
            size.unwrap_or((320.0, 180.0)),
        );
        scratch.clear();
        encode_into(&drawn, &mut scratch)?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: decision.frame_seq as u32,
            log_time: raw.log_time_ns,
            publish_time: estimate.header.stamp.as_ns(),
        };
        writer
            .write_to_known_channel(&header, &scratch)
            .map_err(mcap_err)?;
        annotations += 1;
        annotation_bytes += scratch.len() as u64;
    }
    writer.finish().map_err(mcap_err)?;
    let file = writer.into_inner();
    let path = part.commit(file)?;
    let size_of = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    problems.sort();
    problems.dedup();
    Ok(AnnotateSummary {
        output_bytes: size_of(&path),
        input_bytes: size_of(input),
        path,
        copied,
        annotations,
        annotation_bytes,
        problems,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cbl_is_drawn_from_the_vanishing_point_down() {
        let e = CblEstimate {
            header: Header::new(1_500_000_000, "camera"),
            frame_seq: 3,
            angle_rad: 100f64.to_radians(),
            distance_evaluated: true,
            distance: 0.4,
        };
        let a = cbl_annotations(&e, Some(Action::RollLeft), 5.0, (320.0, 180.0));
        let line = &a.points[1];
        assert_eq!(line.kind, LINE_LIST);
        assert_eq!(line.timestamp, e.header.stamp);
        let [p0, p1] = [line.points[0], line.points[1]];
        assert!((p0.x - 128.0).abs() < 1e-9 && (p0.y - 90.0).abs() < 1e-9);
        // θ > 90°: the line leans left going down (cos θ < 0), reaching the bottom edge.
        assert!(p1.x < p0.x && (p1.y - 180.0).abs() < 1e-9);
        assert_eq!(a.points[0].points.len(), 4, "two guides");
        assert!(a.texts[0].text.contains("ROLL_LEFT"), "{}", a.texts[0].text);
        // A θ that is no number draws the guides and the label only.
        let none = cbl_annotations(
            &CblEstimate {
                angle_rad: f64::NAN,
                ..e
            },
            None,
            5.0,
            (320.0, 180.0),
        );
        assert_eq!(none.points.len(), 1);
    }

    #[test]
    fn the_schema_is_complete() {
        let text = crate::schema::full_definition(ANNOTATIONS_TYPE).unwrap();
        for t in [
            "MSG: foxglove_msgs/CircleAnnotation",
            "MSG: foxglove_msgs/PointsAnnotation",
            "MSG: foxglove_msgs/TextAnnotation",
            "MSG: foxglove_msgs/Point2",
            "MSG: foxglove_msgs/Color",
            "MSG: builtin_interfaces/Time",
        ] {
            assert!(text.contains(t), "{t} missing:\n{text}");
        }
    }
}
