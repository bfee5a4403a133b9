//! Reading a flight log for analysis: one pass over every topic, messages joined per frame on
//! `frame_seq`, images counted and timed without decoding their bytes, duplicates and
//! orphans reported rather than silently overwritten.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use flightlog::{Decoded, FlightLog};

use crate::Result;

/// A frame's estimate, compact (no header).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// θ, radians.
    pub angle_rad: f64,
    /// Whether the distance model ran.
    pub distance_evaluated: bool,
    /// d (NaN when not evaluated).
    pub distance: f64,
    /// When it was logged, ns.
    pub log_ns: u64,
}

/// A frame's command, compact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The action.
    pub action: Action,
    /// Pitch setpoint.
    pub pitch: f32,
    /// Roll setpoint.
    pub roll: f32,
    /// Yaw setpoint.
    pub yaw: f32,
    /// The land timer, s.
    pub out_of_bounds_s: f64,
    /// When it was decided (the command's stamp), ns.
    pub decided_ns: u64,
}

impl From<&ControlCommand> for Command {
    fn from(m: &ControlCommand) -> Self {
        Self {
            action: m.action,
            pitch: m.pitch,
            roll: m.roll,
            yaw: m.yaw,
            out_of_bounds_s: m.out_of_bounds_s,
            decided_ns: m.header.stamp.as_ns(),
        }
    }
}

/// A frame's stage stamps (flight clock ns, −1 when the stage did not run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Capture.
    pub capture_ns: i64,
    /// Received.
    pub receive_ns: i64,
    /// Decoded.
    pub decode_done_ns: i64,
    /// Preprocessed.
    pub preprocess_done_ns: i64,
    /// Angle network done.
    pub angle_done_ns: i64,
    /// Distance network done.
    pub distance_done_ns: i64,
    /// Decided.
    pub decided_ns: i64,
    /// Sent.
    pub sent_ns: i64,
    /// Measured decode duration, or −1.
    pub measured_decode_ns: i64,
}

/// A frame's ground truth, compact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Along the corridor, m.
    pub x_m: f64,
    /// Lateral offset, m, > 0 left.
    pub y_m: f64,
    /// Yaw, rad, > 0 left.
    pub yaw_rad: f64,
    /// Exact θ, rad.
    pub angle_rad: f64,
    /// Exact d.
    pub distance: f64,
    /// Corridor width, m.
    pub corridor_width_m: f64,
}

/// One camera frame and everything logged about it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Frame number.
    pub frame_seq: u64,
    /// Capture time (image stamp, else truth stamp, else estimate stamp), flight clock ns.
    pub capture_ns: Option<u64>,
    /// Arrival at the ground station (image log time, else truth log time, else the timing's
    /// receive stamp).
    pub arrival_ns: Option<u64>,
    /// Size of the compressed image, when the image is in the file.
    pub image_bytes: Option<u64>,
    /// The estimate.
    pub estimate: Option<Estimate>,
    /// The command.
    pub command: Option<Command>,
    /// The stage stamps.
    pub timing: Option<Timing>,
    /// Ground truth.
    pub truth: Option<Truth>,
    /// The recorder dropped its image (a `FRAME_DROPPED` event).
    pub dropped: bool,
    /// The pilot could not process it (a `WARNING` event "frame not processed: …").
    pub undecodable: bool,
}

/// Frames as they are met: a vector (frames come nearly in order) and where each sits.
#[derive(Default, Clone)]
struct Frames {
    rows: Vec<Frame>,
    index: std::collections::HashMap<u64, usize>,
}

impl Frames {
    // `at` always names a row: an index entry is made together with its row.
    #[allow(clippy::indexing_slicing)]
    fn get(&mut self, seq: u64) -> &mut Frame {
        let next = self.rows.len();
        let at = *self.index.entry(seq).or_insert(next);
        if at == next {
            self.rows.push(Frame {
                frame_seq: seq,
                ..Frame::default()
            });
        }
        &mut self.rows[at]
    }

    fn into_sorted(mut self) -> Vec<Frame> {
        self.rows.sort_unstable_by_key(|f| f.frame_seq);
        self.rows
    }
}

/// A flight event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When, flight clock ns.
    pub t_ns: u64,
    /// What.
    pub kind: EventKind,
    /// The frame it concerns.
    pub frame_seq: Option<u64>,
    /// Details.
    pub detail: String,
}

/// A command the vehicle really flew, as a shadow flight saw it (`/cbl/flown_command`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flown {
    /// Arrival, flight clock ns.
    pub arrival_ns: u64,
    /// A land.
    pub land: bool,
    /// `linear.x`, `linear.y`, `angular.z` of the Twist (pitch forward, roll left, yaw left).
    pub pitch: f64,
    /// Roll left.
    pub roll: f64,
    /// Yaw left.
    pub yaw: f64,
    /// The action of Algorithm 1 it flies (`FlownCommand::action`); `None` when none does.
    pub action: Option<Action>,
}

/// A flight as analysis sees it.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The file.
    pub path: PathBuf,
    /// Its metadata.
    pub metadata: FlightMetadata,
    /// Every frame, in `frame_seq` order.
    pub frames: Vec<Frame>,
    /// Every event, in file order.
    pub events: Vec<Event>,
    /// A shadow flight's flown commands, in arrival order (empty otherwise).
    pub flown: Vec<Flown>,
    /// Commands the ground station sent on its own (`header.frame_id` `ground_station`: a
    /// live link's hover and land when the camera went silent), in time order.
    pub station_commands: Vec<Command>,
    /// Start of the flight (takeoff, else the first capture), ns.
    pub start_ns: u64,
    /// End of the flight (the last event, else the last message), ns.
    pub end_ns: u64,
    /// Damage found (the flight is analysed as far as it goes).
    pub damage: Vec<String>,
    /// Duplicate and orphan records (kept: the first of each duplicate).
    pub anomalies: Vec<String>,
}

impl Flight {
    /// Flight time, s.
    pub fn duration_s(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// The controller configuration it was flown with (TOML, from `cbl.pilot`; empty when
    /// the flight does not record one).
    pub fn controller_toml(&self) -> &str {
        self.metadata
            .pilot
            .as_ref()
            .map(|p| p.controller_toml.as_str())
            .unwrap_or_default()
    }

    /// Whether any frame has ground truth.
    pub fn has_truth(&self) -> bool {
        self.frames.iter().any(|f| f.truth.is_some())
    }

    /// The flight's file name.
    pub fn name(&self) -> String {
        self.path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }
}

fn duplicate(anomalies: &mut BTreeMap<&'static str, (u64, u64)>, topic: &'static str, seq: u64) {
    let entry = anomalies.entry(topic).or_insert((0, seq));
    entry.0 += 1;
}

/// Reads `path` for analysis. A damaged file is read as far as it goes (see
/// [`Flight::damage`]); a file that is not a flight log is an error. A flight with ground
/// truth on its frames is read without its images (the truth has each frame's capture and
/// arrival, and the image chunks are skipped through the chunk index): `image_bytes` is then
/// null; [`read_flight_with_images`] reads them too.
pub fn read_flight(path: &Path) -> Result<Flight> {
    read(path, false)
}

/// [`read_flight`], with the images' sizes and stamps whatever the flight has.
pub fn read_flight_with_images(path: &Path) -> Result<Flight> {
    read(path, true)
}

fn read(path: &Path, with_images: bool) -> Result<Flight> {
    let log = FlightLog::open(path)?;
    let metadata = log.metadata();
    let mut builder = FlightBuilder {
        damage: log.problems().iter().map(|p| p.to_string()).collect(),
        ..FlightBuilder::default()
    };
    if !log.integrity().is_complete() && builder.damage.is_empty() {
        builder.damage.push(log.integrity().to_string());
    }
    let per_frame = log
        .message_counts()
        .values()
        .copied()
        .max()
        .unwrap_or(0)
        .min(1 << 24) as usize;
    builder.frames.rows.reserve(per_frame);
    builder.frames.index.reserve(per_frame);
    let truth_count = log
        .our_channel(TOPIC_TRUTH)
        .and_then(|c| log.message_counts().get(&c.id).copied())
        .unwrap_or(0);
    let telemetry = [
        TOPIC_ESTIMATE,
        TOPIC_COMMAND,
        TOPIC_TIMING,
        TOPIC_EVENT,
        TOPIC_TRUTH,
        TOPIC_FLOWN_COMMAND,
    ];
    let topics: Option<&[&str]> = (!with_images && truth_count > 0).then_some(&telemetry);
    for item in log.decoded(topics)? {
        match item {
            Ok(Decoded { raw, message }) => builder.push(raw.log_time_ns, raw.sequence, message),
            Err(e) if e.problem().is_some() => builder.damage.push(e.to_string()),
            Err(e) => return Err(e.into()),
        }
    }
    Ok(builder.finish(path, metadata))
}

/// A [`Flight`] put together message by message, as [`read_flight`] does from a file: what a
/// live view analyses while the flight is still going (`snapshot`) and the reader finishes.
#[derive(Default, Clone)]
pub struct FlightBuilder {
    frames: Frames,
    events: Vec<Event>,
    flown: Vec<Flown>,
    station_commands: Vec<Command>,
    duplicates: BTreeMap<&'static str, (u64, u64)>,
    last_log_ns: u64,
    damage: Vec<String>,
}

impl FlightBuilder {
    /// Takes one message logged at `log_time_ns` (`sequence`: the record's, the frame number
    /// of an image). An image's bytes are only counted.
    pub fn push(&mut self, log_time_ns: u64, sequence: u32, message: Message) {
        let frames = &mut self.frames;
        let duplicates = &mut self.duplicates;
        self.last_log_ns = self.last_log_ns.max(log_time_ns);
        match message {
            Message::Image(image) => {
                let f = frames.get(u64::from(sequence));
                if f.image_bytes.is_some() {
                    duplicate(duplicates, TOPIC_IMAGE, f.frame_seq);
                    return;
                }
                f.image_bytes = Some(image.data.len() as u64);
                let stamp = image.header.stamp.as_ns();
                f.capture_ns = Some(stamp).filter(|t| *t > 0).or(f.capture_ns);
                f.arrival_ns = Some(log_time_ns);
            }
            Message::Estimate(m) => {
                let f = frames.get(m.frame_seq);
                if f.estimate.is_some() {
                    duplicate(duplicates, TOPIC_ESTIMATE, m.frame_seq);
                    return;
                }
                f.capture_ns = f.capture_ns.or(Some(m.header.stamp.as_ns()));
                f.estimate = Some(Estimate {
                    angle_rad: m.angle_rad,
                    distance_evaluated: m.distance_evaluated,
                    distance: m.distance,
                    log_ns: log_time_ns,
                });
            }
            Message::Command(m) if m.header.frame_id == GROUND_STATION_FRAME => {
                self.station_commands.push(Command::from(&m));
            }
            Message::Command(m) => {
                let f = frames.get(m.frame_seq);
                if f.command.is_some() {
                    duplicate(duplicates, TOPIC_COMMAND, m.frame_seq);
                    return;
                }
                f.command = Some(Command::from(&m));
            }
            Message::Timing(m) => {
                let f = frames.get(m.frame_seq);
                if f.timing.is_some() {
                    duplicate(duplicates, TOPIC_TIMING, m.frame_seq);
                    return;
                }
                f.arrival_ns = f.arrival_ns.or(u64::try_from(m.receive_ns).ok());
                f.timing = Some(Timing {
                    capture_ns: m.capture_ns,
                    receive_ns: m.receive_ns,
                    decode_done_ns: m.decode_done_ns,
                    preprocess_done_ns: m.preprocess_done_ns,
                    angle_done_ns: m.angle_done_ns,
                    distance_done_ns: m.distance_done_ns,
                    decided_ns: m.decided_ns,
                    sent_ns: m.sent_ns,
                    measured_decode_ns: m.measured_decode_ns,
                });
            }
            Message::Truth(m) => {
                let f = frames.get(m.frame_seq);
                if f.truth.is_some() {
                    duplicate(duplicates, TOPIC_TRUTH, m.frame_seq);
                    return;
                }
                if f.image_bytes.is_none() {
                    f.capture_ns = Some(m.header.stamp.as_ns());
                    f.arrival_ns = Some(log_time_ns);
                }
                f.truth = Some(Truth {
                    x_m: m.x_m,
                    y_m: m.y_m,
                    yaw_rad: m.yaw_rad,
                    angle_rad: m.angle_rad,
                    distance: m.distance,
                    corridor_width_m: m.corridor_width_m,
                });
            }
            Message::Event(m) => {
                let seq = m.has_frame_seq.then_some(m.frame_seq);
                if let Some(seq) = seq {
                    match m.kind {
                        EventKind::FrameDropped => frames.get(seq).dropped = true,
                        EventKind::Warning if m.detail.starts_with("frame not processed") => {
                            frames.get(seq).undecodable = true
                        }
                        _ => {}
                    }
                }
                self.events.push(Event {
                    t_ns: log_time_ns,
                    kind: m.kind,
                    frame_seq: seq,
                    detail: m.detail,
                });
            }
            Message::Flown(m) => self.flown.push(Flown {
                arrival_ns: m.header.stamp.as_ns(),
                land: m.land,
                pitch: m.twist.linear.x,
                roll: m.twist.linear.y,
                yaw: m.twist.angular.z,
                action: m.action(),
            }),
        }
    }

    /// The frame `frame_seq` as put together so far.
    pub fn frame(&self, frame_seq: u64) -> Option<&Frame> {
        self.frames
            .index
            .get(&frame_seq)
            .and_then(|&i| self.frames.rows.get(i))
    }

    /// The flight so far, named `path` (the builder goes on taking messages).
    pub fn snapshot(&self, path: &Path, metadata: FlightMetadata) -> Flight {
        self.clone().finish(path, metadata)
    }

    /// The flight, named `path`.
    pub fn finish(self, path: &Path, metadata: FlightMetadata) -> Flight {
        let FlightBuilder {
            frames,
            events,
            mut flown,
            mut station_commands,
            duplicates,
            last_log_ns,
            mut damage,
        } = self;
        let mut anomalies: Vec<String> = duplicates
            .iter()
            .map(|(topic, (n, first))| {
                format!(
                    "{n} duplicate {topic} records (first for frame {first}); the first of each kept"
                )
            })
            .collect();
        let has_frames = frames
            .rows
            .iter()
            .any(|f| f.image_bytes.is_some() || f.truth.is_some());
        if has_frames {
            let orphans: Vec<u64> = frames
                .rows
                .iter()
                .filter(|f| {
                    f.image_bytes.is_none()
                        && f.truth.is_none()
                        && !f.dropped
                        && f.estimate.is_some()
                })
                .map(|f| f.frame_seq)
                .collect();
            if let Some(first) = orphans.first() {
                anomalies.push(format!(
                    "{} estimates for frames with neither image nor truth (first: frame {first})",
                    orphans.len()
                ));
            }
        }
        let start_ns = events
            .iter()
            .find(|e| e.kind == EventKind::Takeoff)
            .map(|e| e.t_ns)
            .or_else(|| frames.rows.iter().filter_map(|f| f.capture_ns).min())
            .unwrap_or(metadata.flight.start_time_ns);
        let end_ns = events
            .iter()
            .map(|e| e.t_ns)
            .max()
            .unwrap_or(0)
            .max(last_log_ns)
            .max(start_ns);
        damage.sort();
        damage.dedup();
        flown.sort_by_key(|f: &Flown| f.arrival_ns);
        station_commands.sort_by_key(|c: &Command| c.decided_ns);
        Flight {
            path: path.to_path_buf(),
            metadata,
            frames: frames.into_sorted(),
            events,
            flown,
            station_commands,
            start_ns,
            end_ns,
            damage,
            anomalies,
        }
    }
}
