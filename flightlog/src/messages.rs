//! Message types of every flight-log topic (docs/FORMAT.md), CDR-encoded as ROS 2 does.
//!
//! Field order and types follow the `.msg` definitions in `msg/` and `ros2/` exactly; the CDR
//! bytes are what a ROS 2 node publishing these types would put on the wire: a 4-byte
//! encapsulation header (little-endian CDR) and the body aligned from there.

use byteorder::{BigEndian, LittleEndian};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use serde_repr::{Deserialize_repr, Serialize_repr};

use crate::{Error, Result};

/// Topic of the camera frames.
pub const TOPIC_IMAGE: &str = "/camera/image/compressed";
/// Topic of the network estimates.
pub const TOPIC_ESTIMATE: &str = "/cbl/estimate";
/// Topic of the controller decisions.
pub const TOPIC_COMMAND: &str = "/cbl/command";
/// Topic of the per-frame stage timings.
pub const TOPIC_TIMING: &str = "/cbl/timing";
/// Topic of flight events.
pub const TOPIC_EVENT: &str = "/cbl/event";
/// Topic of the simulator's ground truth.
pub const TOPIC_TRUTH: &str = "/sim/truth";
/// Topic of the commands a shadow flight saw the vehicle fly (only in shadow flights).
pub const TOPIC_FLOWN_COMMAND: &str = "/cbl/flown_command";

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds to add, in [0, 1e9).
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (saturating outside the `i32` seconds range).
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch (0 for times before it).
    pub fn as_ns(&self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Time the data refers to, on the flight clock.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

impl Header {
    /// A header stamped `ns` on the flight clock, in frame `frame_id`.
    pub fn new(ns: u64, frame_id: &str) -> Self {
        Self {
            stamp: Time::from_ns(ns),
            frame_id: frame_id.to_string(),
        }
    }
}

/// `sensor_msgs/msg/CompressedImage`: one camera frame, JPEG.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// stamp = capture time.
    pub header: Header,
    /// `"jpeg"` or `"png"`.
    pub format: String,
    /// The compressed bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/Image`: an uncompressed image, as ROS 2 camera drivers publish it. Not a
/// topic of the flight log; read from ROS 2 bags by the recorder's bag source.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Image {
    /// stamp = acquisition time.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding, e.g. `rgb8`, `bgr8`, `mono8`.
    pub encoding: String,
    /// Whether multi-byte values are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixels.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `cbl_msgs/msg/CblEstimate`: the networks' output for one processed frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CblEstimate {
    /// stamp = capture time of the frame.
    pub header: Header,
    /// Camera frame sequence number.
    pub frame_seq: u64,
    /// θ in radians, NaN if the model gave no finite answer.
    pub angle_rad: f64,
    /// Whether the distance model ran.
    pub distance_evaluated: bool,
    /// d in [0, 1], NaN when not evaluated.
    pub distance: f64,
}

/// The actions of Algorithm 1 (`ControlCommand.action`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    Serialize_repr,
    Deserialize_repr,
)]
#[repr(u8)]
pub enum Action {
    /// No usable estimate: hold position.
    #[default]
    Hover = 0,
    /// Pitch forward along the corridor.
    Forward = 1,
    /// Turn counter-clockwise.
    YawLeft = 2,
    /// Turn clockwise.
    YawRight = 3,
    /// Move left.
    RollLeft = 4,
    /// Move right.
    RollRight = 5,
    /// Land now.
    Land = 6,
}

impl Action {
    /// Every action, in code order.
    pub const ALL: [Action; 7] = [
        Action::Hover,
        Action::Forward,
        Action::YawLeft,
        Action::YawRight,
        Action::RollLeft,
        Action::RollRight,
        Action::Land,
    ];

    /// The constant's name in the `.msg` file, e.g. `YAW_LEFT`.
    pub fn name(self) -> &'static str {
        match self {
            Action::Hover => "HOVER",
            Action::Forward => "FORWARD",
            Action::YawLeft => "YAW_LEFT",
            Action::YawRight => "YAW_RIGHT",
            Action::RollLeft => "ROLL_LEFT",
            Action::RollRight => "ROLL_RIGHT",
            Action::Land => "LAND",
        }
    }
}

/// `header.frame_id` of a [`ControlCommand`] the ground station sent on its own, not decided
/// on a frame: the hover when a live camera goes silent, the land when it stays silent or
/// when a live flight ends without the vehicle landing. Its `frame_seq` is the last frame
/// received before it; a decision's `frame_id` is `base_link`.
pub const GROUND_STATION_FRAME: &str = "ground_station";

/// `cbl_msgs/msg/ControlCommand`: one decision of the controller (or, with `header.frame_id`
/// [`GROUND_STATION_FRAME`], a command the ground station sent on its own).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ControlCommand {
    /// stamp = decision time.
    pub header: Header,
    /// Frame the decision was taken on.
    pub frame_seq: u64,
    /// The action.
    pub action: Action,
    /// Forward setpoint in [-1, 1].
    pub pitch: f32,
    /// Leftward setpoint in [-1, 1].
    pub roll: f32,
    /// Counter-clockwise setpoint in [-1, 1].
    pub yaw: f32,
    /// Land timer: seconds θ has been out of bounds.
    pub out_of_bounds_s: f64,
}

/// `cbl_msgs/msg/StageTiming`: stage completion stamps of one processed frame.
///
/// Stamps are flight-clock nanoseconds, `-1` when the stage did not run; `measured_*` are host
/// compute durations, `-1` when not measured.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct StageTiming {
    pub header: Header,
    pub frame_seq: u64,
    pub capture_ns: i64,
    pub receive_ns: i64,
    pub decode_done_ns: i64,
    pub preprocess_done_ns: i64,
    pub angle_done_ns: i64,
    pub distance_done_ns: i64,
    pub decided_ns: i64,
    pub sent_ns: i64,
    pub measured_decode_ns: i64,
    pub measured_preprocess_ns: i64,
    pub measured_angle_ns: i64,
    pub measured_distance_ns: i64,
    pub measured_control_ns: i64,
}

/// Kinds of `cbl_msgs/msg/FlightEvent`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    Serialize_repr,
    Deserialize_repr,
)]
#[repr(u8)]
pub enum EventKind {
    /// The vehicle took off / the flight started.
    #[default]
    Takeoff = 1,
    /// The vehicle landed (commanded or at the end).
    Land = 2,
    /// The vehicle touched a wall.
    Crash = 3,
    /// The recorder dropped a frame image because its queue was full.
    FrameDropped = 4,
    /// The vehicle reached the front wall region.
    EndOfCorridor = 5,
    /// The flight reached its time limit.
    Timeout = 6,
    /// An open-loop source ran out of frames.
    SourceEnded = 7,
    /// The flight was interrupted (signal).
    Interrupted = 8,
    /// Anything worth a person's attention that is not one of the above.
    Warning = 9,
    /// A live source's frames stopped (the vehicle was told to hover).
    LinkLost = 10,
    /// A live source's frames came back after a [`EventKind::LinkLost`].
    LinkRestored = 11,
}

impl EventKind {
    /// The constant's name in the `.msg` file, e.g. `FRAME_DROPPED`.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Takeoff => "TAKEOFF",
            EventKind::Land => "LAND",
            EventKind::Crash => "CRASH",
            EventKind::FrameDropped => "FRAME_DROPPED",
            EventKind::EndOfCorridor => "END_OF_CORRIDOR",
            EventKind::Timeout => "TIMEOUT",
            EventKind::SourceEnded => "SOURCE_ENDED",
            EventKind::Interrupted => "INTERRUPTED",
            EventKind::Warning => "WARNING",
            EventKind::LinkLost => "LINK_LOST",
            EventKind::LinkRestored => "LINK_RESTORED",
        }
    }
}

/// `cbl_msgs/msg/FlightEvent`: something that happened once.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FlightEvent {
    /// stamp = when it happened.
    pub header: Header,
    /// What happened.
    pub kind: EventKind,
    /// Whether `frame_seq` is meaningful.
    pub has_frame_seq: bool,
    /// The frame the event belongs to.
    pub frame_seq: u64,
    /// Text for people; may be empty.
    pub detail: String,
}

/// `cbl_msgs/msg/TruthState`: exact simulator state at a frame's capture.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct TruthState {
    pub header: Header,
    pub frame_seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub yaw_rad: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub yaw_rate_radps: f64,
    pub corridor_width_m: f64,
    pub corridor_length_m: f64,
    pub angle_rad: f64,
    pub distance: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: a velocity command. `cbl` uses ardrone_autonomy's meaning
/// (docs/CONVENTIONS.md): `linear.x` pitch forward, `linear.y` roll left, `angular.z` yaw
/// left, each in [−1, 1]; all zero hovers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear part.
    pub linear: Vector3,
    /// Angular part.
    pub angular: Vector3,
}

impl Twist {
    /// The Twist of setpoints (pitch forward, roll left, yaw left).
    pub fn from_setpoints(pitch: f64, roll: f64, yaw: f64) -> Self {
        Self {
            linear: Vector3 {
                x: pitch,
                y: roll,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: yaw,
            },
        }
    }

    /// The action of Algorithm 1 this command flies, read the way `cbl` writes one (a
    /// correction may keep some pitch forward): a roll or yaw (|v| ≥ 1e-6) is the correction
    /// — ROLL_LEFT/RIGHT or YAW_LEFT/RIGHT, the larger of the two by its sign; else a pitch
    /// forward is FORWARD; all zero is HOVER. `None` for what Algorithm 1 never commands: a
    /// backward pitch, a climb, sink or tilt (`linear.z`, `angular.x/y`), a NaN.
    pub fn action(&self) -> Option<Action> {
        const ZERO: f64 = 1e-6;
        let (pitch, roll, yaw) = (self.linear.x, self.linear.y, self.angular.z);
        let values = [
            pitch,
            roll,
            yaw,
            self.linear.z,
            self.angular.x,
            self.angular.y,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let other = values[3].abs().max(values[4].abs()).max(values[5].abs());
        if other >= ZERO || pitch <= -ZERO {
            return None;
        }
        Some(if roll.abs() >= ZERO || yaw.abs() >= ZERO {
            match (roll.abs() >= yaw.abs(), roll > 0.0, yaw > 0.0) {
                (true, true, _) => Action::RollLeft,
                (true, false, _) => Action::RollRight,
                (false, _, true) => Action::YawLeft,
                (false, _, false) => Action::YawRight,
            }
        } else if pitch >= ZERO {
            Action::Forward
        } else {
            Action::Hover
        })
    }
}

/// `cbl_msgs/msg/FlownCommand`: a command the vehicle really flew, as a shadow flight saw it
/// on the vehicle's command topics.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FlownCommand {
    /// stamp = arrival on the flight clock.
    pub header: Header,
    /// The last frame received before it arrived (0 before the first).
    pub frame_seq: u64,
    /// A land (`std_msgs/Empty` on the land topic); `twist` is then zero.
    pub land: bool,
    /// The command as received.
    pub twist: Twist,
}

impl FlownCommand {
    /// The action it flies: LAND for a land, else [`Twist::action`].
    pub fn action(&self) -> Option<Action> {
        if self.land {
            Some(Action::Land)
        } else {
            self.twist.action()
        }
    }
}

/// A message type that has a fixed topic in the flight log.
pub trait FlightMessage: Serialize + DeserializeOwned {
    /// Its topic.
    const TOPIC: &'static str;
    /// Its ROS 2 type name, `pkg/msg/Type`.
    const TYPE_NAME: &'static str;
    /// Its header.
    fn header(&self) -> &Header;
}

macro_rules! flight_message {
    ($ty:ty, $topic:expr, $name:literal) => {
        impl FlightMessage for $ty {
            const TOPIC: &'static str = $topic;
            const TYPE_NAME: &'static str = $name;
            fn header(&self) -> &Header {
                &self.header
            }
        }
    };
}

flight_message!(
    CompressedImage,
    TOPIC_IMAGE,
    "sensor_msgs/msg/CompressedImage"
);
flight_message!(CblEstimate, TOPIC_ESTIMATE, "cbl_msgs/msg/CblEstimate");
flight_message!(ControlCommand, TOPIC_COMMAND, "cbl_msgs/msg/ControlCommand");
flight_message!(StageTiming, TOPIC_TIMING, "cbl_msgs/msg/StageTiming");
flight_message!(FlightEvent, TOPIC_EVENT, "cbl_msgs/msg/FlightEvent");
flight_message!(TruthState, TOPIC_TRUTH, "cbl_msgs/msg/TruthState");
flight_message!(
    FlownCommand,
    TOPIC_FLOWN_COMMAND,
    "cbl_msgs/msg/FlownCommand"
);

/// Every topic of the flight log with its type name, in the order `cbl info` lists them.
pub const TOPICS: &[(&str, &str)] = &[
    (CompressedImage::TOPIC, CompressedImage::TYPE_NAME),
    (CblEstimate::TOPIC, CblEstimate::TYPE_NAME),
    (ControlCommand::TOPIC, ControlCommand::TYPE_NAME),
    (StageTiming::TOPIC, StageTiming::TYPE_NAME),
    (FlightEvent::TOPIC, FlightEvent::TYPE_NAME),
    (TruthState::TOPIC, TruthState::TYPE_NAME),
    (FlownCommand::TOPIC, FlownCommand::TYPE_NAME),
];

/// Topics whose channel a file has only when a message is written on them (a shadow flight's
/// flown commands); every other topic's channel is in every file.
pub const OPTIONAL_TOPICS: &[&str] = &[TOPIC_FLOWN_COMMAND];

/// A message of any flight-log topic, decoded: the one dispatch over the topic types that
/// `frames()`, `cat`, analysis and replay share.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Message {
    /// `/camera/image/compressed`.
    Image(CompressedImage),
    /// `/cbl/estimate`.
    Estimate(CblEstimate),
    /// `/cbl/command`.
    Command(ControlCommand),
    /// `/cbl/timing`.
    Timing(StageTiming),
    /// `/cbl/event`.
    Event(FlightEvent),
    /// `/sim/truth`.
    Truth(TruthState),
    /// `/cbl/flown_command` (shadow flights).
    Flown(FlownCommand),
}

impl Message {
    /// The type name a flight-log `topic` holds, or `None` for a topic that is not ours.
    pub fn type_of_topic(topic: &str) -> Option<&'static str> {
        TOPICS.iter().find(|(t, _)| *t == topic).map(|(_, ty)| *ty)
    }

    /// Decodes the CDR bytes of a message on flight-log `topic`. `None`: not one of our topics.
    pub fn decode(topic: &str, data: &[u8]) -> Option<Result<Message>> {
        Some(match topic {
            TOPIC_IMAGE => decode(data).map(Message::Image),
            TOPIC_ESTIMATE => decode(data).map(Message::Estimate),
            TOPIC_COMMAND => decode(data).map(Message::Command),
            TOPIC_TIMING => decode(data).map(Message::Timing),
            TOPIC_EVENT => decode(data).map(Message::Event),
            TOPIC_TRUTH => decode(data).map(Message::Truth),
            TOPIC_FLOWN_COMMAND => decode(data).map(Message::Flown),
            _ => return None,
        })
    }

    /// Its topic.
    pub fn topic(&self) -> &'static str {
        match self {
            Message::Image(_) => TOPIC_IMAGE,
            Message::Estimate(_) => TOPIC_ESTIMATE,
            Message::Command(_) => TOPIC_COMMAND,
            Message::Timing(_) => TOPIC_TIMING,
            Message::Event(_) => TOPIC_EVENT,
            Message::Truth(_) => TOPIC_TRUTH,
            Message::Flown(_) => TOPIC_FLOWN_COMMAND,
        }
    }

    /// Its header.
    pub fn header(&self) -> &Header {
        match self {
            Message::Image(m) => &m.header,
            Message::Estimate(m) => &m.header,
            Message::Command(m) => &m.header,
            Message::Timing(m) => &m.header,
            Message::Event(m) => &m.header,
            Message::Truth(m) => &m.header,
            Message::Flown(m) => &m.header,
        }
    }

    /// The frame it belongs to, for the per-frame topics (an event only when it names one;
    /// an image's frame is its MCAP sequence number, not in the message).
    pub fn frame_seq(&self) -> Option<u64> {
        match self {
            Message::Image(_) => None,
            Message::Estimate(m) => Some(m.frame_seq),
            Message::Command(m) => Some(m.frame_seq),
            Message::Timing(m) => Some(m.frame_seq),
            Message::Event(m) => m.has_frame_seq.then_some(m.frame_seq),
            Message::Truth(m) => Some(m.frame_seq),
            // Several may follow one frame: not a per-frame record.
            Message::Flown(_) => None,
        }
    }
}

const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends `msg` to `out` as ROS 2 CDR (little-endian encapsulation header, then the body).
pub fn encode_into<M: Serialize>(msg: &M, out: &mut Vec<u8>) -> Result<()> {
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<M, LittleEndian, _>(&mut *out, msg).map_err(|e| Error::Encode {
        type_name: std::any::type_name::<M>(),
        reason: e.to_string(),
    })
}

/// `msg` as ROS 2 CDR bytes.
pub fn encode<M: Serialize>(msg: &M) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// The `header.stamp` of a CDR message that starts with a `std_msgs/Header` (every message
/// here does), read without decoding the rest: e.g. an image's capture time without copying
/// its bytes. `None` when the data is too short or its encapsulation is unknown.
pub fn peek_stamp_ns(data: &[u8]) -> Option<u64> {
    let (kind, rest) = data.split_first_chunk::<4>()?;
    let (sec, rest) = rest.split_first_chunk::<4>()?;
    let (nanosec, _) = rest.split_first_chunk::<4>()?;
    let time = match kind[1] {
        0x01 => Time {
            sec: i32::from_le_bytes(*sec),
            nanosec: u32::from_le_bytes(*nanosec),
        },
        0x00 => Time {
            sec: i32::from_be_bytes(*sec),
            nanosec: u32::from_be_bytes(*nanosec),
        },
        _ => return None,
    };
    Some(time.as_ns())
}

/// Decodes ROS 2 CDR bytes (either byte order) into `M`.
pub fn decode<M: DeserializeOwned>(data: &[u8]) -> Result<M> {
    let fail = |reason: String| Error::Decode {
        type_name: std::any::type_name::<M>(),
        reason,
    };
    let (header, body) = data
        .split_first_chunk::<4>()
        .ok_or_else(|| fail(format!("{} bytes, shorter than the CDR header", data.len())))?;
    let result = match header[..2] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<M, BigEndian>(body),
        _ => {
            return Err(fail(format!(
                "encapsulation {:02x}{:02x} is not plain CDR",
                header[0], header[1]
            )));
        }
    };
    result.map(|(msg, _)| msg).map_err(|e| fail(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(ns: u64, frame: &str) -> Header {
        Header::new(ns, frame)
    }

    #[test]
    fn a_twist_reads_back_as_the_action_cbl_sent() {
        let t = Twist::from_setpoints;
        assert_eq!(t(0.0, 0.0, 0.0).action(), Some(Action::Hover));
        assert_eq!(t(0.3, 0.0, 0.0).action(), Some(Action::Forward));
        // A correction with pitch kept (samples/configs/tuned.toml) is the correction.
        assert_eq!(t(0.3, 0.1, 0.0).action(), Some(Action::RollLeft));
        assert_eq!(t(0.3, -0.02, 0.0).action(), Some(Action::RollRight));
        assert_eq!(t(0.0, 0.0, 0.5).action(), Some(Action::YawLeft));
        assert_eq!(t(0.3, 0.0, -0.5).action(), Some(Action::YawRight));
        assert_eq!(t(0.0, 0.1, -0.5).action(), Some(Action::YawRight));
        // What Algorithm 1 never sends.
        assert_eq!(t(-0.3, 0.0, 0.0).action(), None);
        assert_eq!(t(f64::NAN, 0.0, 0.0).action(), None);
        let mut climb = t(0.3, 0.0, 0.0);
        climb.linear.z = 0.2;
        assert_eq!(climb.action(), None);
        let land = FlownCommand {
            land: true,
            ..FlownCommand::default()
        };
        assert_eq!(land.action(), Some(Action::Land));
    }

    /// Round trip through CDR, compared on the bytes so NaN payloads count too.
    #[test]
    fn the_stamp_is_read_without_decoding_the_rest() {
        let image = CompressedImage {
            header: Header::new(1_577_836_800_123_456_789, "camera"),
            format: "jpeg".into(),
            data: vec![7; 100],
        };
        let bytes = encode(&image).unwrap();
        assert_eq!(peek_stamp_ns(&bytes), Some(1_577_836_800_123_456_789));
        assert_eq!(peek_stamp_ns(&bytes[..10]), None);
    }

    fn round_trip<M: FlightMessage + std::fmt::Debug>(msg: &M) -> M {
        let bytes = encode(msg).unwrap();
        let back: M = decode(&bytes).unwrap();
        assert_eq!(encode(&back).unwrap(), bytes, "{msg:?}");
        back
    }

    #[test]
    fn every_message_type_round_trips() {
        let image = CompressedImage {
            header: header(1_500_000_001, "camera"),
            format: "jpeg".into(),
            data: vec![0xff, 0xd8, 1, 2, 3, 0xff, 0xd9],
        };
        assert_eq!(round_trip(&image), image);
        let empty = CompressedImage::default();
        assert_eq!(round_trip(&empty), empty);

        let estimate = CblEstimate {
            header: header(7, ""),
            frame_seq: u64::MAX,
            angle_rad: f64::NAN,
            distance_evaluated: false,
            distance: f64::NAN,
        };
        let back = round_trip(&estimate);
        assert!(back.angle_rad.is_nan() && back.distance.is_nan());
        assert_eq!(back.frame_seq, u64::MAX);

        for action in Action::ALL {
            let cmd = ControlCommand {
                header: header(9, "base_link"),
                frame_seq: 3,
                action,
                pitch: 1.0,
                roll: -0.25,
                yaw: f32::NAN,
                out_of_bounds_s: 0.99,
            };
            let back = round_trip(&cmd);
            assert_eq!(back.action, action);
            assert!(back.yaw.is_nan());
        }

        let timing = StageTiming {
            header: header(10, "x"),
            frame_seq: 1,
            capture_ns: 1,
            receive_ns: 2,
            decode_done_ns: 3,
            preprocess_done_ns: 4,
            angle_done_ns: 5,
            distance_done_ns: -1,
            decided_ns: 6,
            sent_ns: 7,
            measured_decode_ns: -1,
            measured_preprocess_ns: i64::MAX,
            measured_angle_ns: i64::MIN,
            measured_distance_ns: 0,
            measured_control_ns: 12,
        };
        assert_eq!(round_trip(&timing), timing);

        let event = FlightEvent {
            header: header(11, ""),
            kind: EventKind::FrameDropped,
            has_frame_seq: true,
            frame_seq: 42,
            detail: "queue full (64 frames) — ünïcode".into(),
        };
        assert_eq!(round_trip(&event), event);
        let no_detail = FlightEvent::default();
        assert_eq!(round_trip(&no_detail), no_detail);

        let truth = TruthState {
            header: header(12, "corridor"),
            frame_seq: 5,
            x_m: 1.0,
            y_m: -0.3,
            z_m: 1.0,
            yaw_rad: 0.1,
            vx_mps: 0.5,
            vy_mps: f64::NEG_INFINITY,
            yaw_rate_radps: 0.0,
            corridor_width_m: 2.4,
            corridor_length_m: 40.0,
            angle_rad: std::f64::consts::FRAC_PI_2,
            distance: f64::NAN,
        };
        round_trip(&truth);
    }

    #[test]
    fn cdr_layout_matches_ros2() {
        // Header{stamp{sec=1,nanosec=2}, frame_id=""} then frame_seq u64 aligned to 8.
        let estimate = CblEstimate {
            header: Header::new(1_000_000_002, ""),
            frame_seq: 3,
            angle_rad: 0.0,
            distance_evaluated: true,
            distance: 0.0,
        };
        let bytes = encode(&estimate).unwrap();
        let expected_prefix: &[u8] = &[
            0, 1, 0, 0, // encapsulation: CDR little-endian
            1, 0, 0, 0, // sec
            2, 0, 0, 0, // nanosec
            1, 0, 0, 0, 0, // frame_id: length 1, NUL
            0, 0, 0, // padding to 8 (offset 13 -> 16)
            3, 0, 0, 0, 0, 0, 0, 0, // frame_seq
        ];
        assert_eq!(&bytes[..expected_prefix.len()], expected_prefix);
        assert_eq!(bytes.len(), 4 + 16 + 8 + 8 + 1 + 7 + 8);
    }

    #[test]
    fn big_endian_cdr_decodes() {
        let time = Time { sec: 5, nanosec: 6 };
        let mut bytes = vec![0, 0, 0, 0];
        cdr_encoding::to_writer::<_, BigEndian, _>(&mut bytes, &time).unwrap();
        assert_eq!(decode::<Time>(&bytes).unwrap(), time);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(decode::<CblEstimate>(&[]).is_err());
        assert!(decode::<CblEstimate>(&[0, 1, 0, 0, 1]).is_err());
        assert!(decode::<CblEstimate>(&[9, 9, 0, 0, 1, 2, 3, 4]).is_err());
        let mut bad_action = encode(&ControlCommand::default()).unwrap();
        bad_action[4 + 16 + 8] = 200;
        assert!(decode::<ControlCommand>(&bad_action).is_err());
        let mut huge_string = encode(&FlightEvent::default()).unwrap();
        let len = huge_string.len();
        huge_string[len - 5..len - 1].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<FlightEvent>(&huge_string).is_err());
    }

    #[test]
    fn time_conversions() {
        assert_eq!(Time::from_ns(1_234_567_890_123).as_ns(), 1_234_567_890_123);
        assert_eq!(
            Time::from_ns(2_500_000_000),
            Time {
                sec: 2,
                nanosec: 500_000_000
            }
        );
        assert_eq!(
            Time {
                sec: -1,
                nanosec: 0
            }
            .as_ns(),
            0
        );
    }
}
