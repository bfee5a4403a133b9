//! The wire: a ROS 2 participant (domain, network), the QoS profiles rmw uses, topics by their
//! ROS names, and the message types `cbl` sends and takes that the flight log does not define
//! (`geometry_msgs/msg/Twist`, `std_msgs/msg/Empty`).

use std::net::{IpAddr, Ipv4Addr};

use ros2_client::dds::rustdds::{DomainParticipantBuilder, QosPolicies, Topic};
use ros2_client::dds::{Context, Node};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Where on the wire: the ROS 2 domain, and whether discovery stays on loopback.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireOptions {
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain: u16,
    /// Announce and listen on 127.0.0.1 only (peers on this machine); otherwise every
    /// multicast-capable interface, as ROS 2 does.
    pub loopback_only: bool,
    /// A secured graph: the enclave the participant joins with (DDS Security's builtin
    /// plugins); `None` is unsecured.
    pub security: Option<crate::Security>,
}

impl WireOptions {
    /// `domain`, else `ROS_DOMAIN_ID`, else 0; an unusable `ROS_DOMAIN_ID` is an error.
    pub fn domain_from(domain: Option<u16>) -> Result<u16> {
        if let Some(d) = domain {
            return Ok(d);
        }
        match std::env::var("ROS_DOMAIN_ID") {
            Ok(text) if !text.trim().is_empty() => text
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= 232)
                .ok_or_else(|| {
                    Error::Wire(format!(
                        "ROS_DOMAIN_ID={text:?} is not a domain id (0..=232)"
                    ))
                }),
            _ => Ok(0),
        }
    }
}

/// A node on the wire.
pub fn node(options: &WireOptions, name: &str) -> Result<Node> {
    join(options, name).map(|(_, node)| node)
}

/// A node on the wire and the context it lives in (for writers ros2-client does not make).
pub fn join(options: &WireOptions, name: &str) -> Result<(Context, Node)> {
    let mut builder = DomainParticipantBuilder::new(options.domain);
    if options.loopback_only {
        builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    if let Some(security) = &options.security {
        // rmw's file names in the enclave directory; sros2 keys have no password.
        builder = builder.builtin_security(
            ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                &security.enclave_dir,
                String::new(),
            ),
        );
    }
    let participant = builder.build().map_err(|e| match &options.security {
        Some(security) => Error::Security(format!(
            "cannot join DDS domain {} with enclave {} ({}): {e}",
            options.domain,
            security.enclave,
            security.enclave_dir.display()
        )),
        None => Error::Wire(format!("cannot join DDS domain {}: {e}", options.domain)),
    })?;
    let context = Context::from_domain_participant(participant)
        .map_err(|e| Error::Wire(format!("ROS 2 context: {e}")))?;
    let node_name =
        NodeName::new("/", name).map_err(|e| Error::Wire(format!("node name {name:?}: {e}")))?;
    let node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| Error::Wire(format!("ROS 2 node {name}: {e}")))?;
    Ok((context, node))
}

/// A reliable writer whose messages can be waited on until every matched reader has
/// acknowledged them — ros2-client's `Publisher` cannot — for what must reach the vehicle
/// before the process ends (the land, a take-off).
///
/// Its first message is written twice: a reader that has not yet seen a heartbeat of this
/// writer acknowledges a first sample it never delivered. Cyclone DDS starts a volatile
/// reader at the writer's first heartbeat (everything up to its last sequence number is a gap),
/// and RustDDS heartbeats an empty writer only once, when it matches the reader — a datagram
/// that can be lost, or arrive before the reader knows the writer. Once the first copy is
/// acknowledged the reader is in step with the writer, and the second is delivered before it
/// is acknowledged: the driver gets the message once or twice, never not at all.
pub struct AcknowledgedPublisher<M: Serialize + Clone> {
    writer: ros2_client::dds::rustdds::no_key::DataWriterCdr<M>,
    /// Whether a message of this writer was acknowledged: its readers are in step with it.
    in_step: std::sync::atomic::AtomicBool,
    /// Readers matched to this writer, from its last publication-matched status.
    matched: std::sync::atomic::AtomicI32,
}

/// What became of a message sent with [`AcknowledgedPublisher::deliver`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Every matched reader acknowledged it.
    Acknowledged,
    /// No reader of the topic on the graph: nothing was sent (an acknowledgment from no
    /// reader would mean nothing).
    NoReader,
    /// Sent; not acknowledged in time.
    NotAcknowledged,
    /// It could not be written.
    NotSent,
}

impl<M: Serialize + Clone> AcknowledgedPublisher<M> {
    /// A writer on `topic` (ROS name `name`) in `context`'s participant, with `qos` (reliable
    /// for the wait to mean anything).
    pub fn new(context: &Context, topic: &Topic, name: &str, qos: &QosProfile) -> Result<Self> {
        let policies = QosPolicies::from(qos);
        let writer = context
            .domain_participant()
            .create_publisher(&policies)
            .and_then(|p| p.create_datawriter_no_key_cdr::<M>(topic, Some(policies.clone())))
            .map_err(|e| Error::Wire(format!("cannot publish {name}: {e}")))?;
        Ok(Self {
            writer,
            in_step: std::sync::atomic::AtomicBool::new(false),
            matched: std::sync::atomic::AtomicI32::new(0),
        })
    }

    /// Whether a reader of the topic is matched to this writer (one discovered but not yet
    /// matched would be told nothing, and an acknowledgment from no matched reader means
    /// nothing).
    pub fn has_reader(&self) -> bool {
        use ros2_client::dds::rustdds::{DataWriterStatus, StatusEvented};
        use std::sync::atomic::Ordering;
        while let Some(status) = self.writer.try_recv_status() {
            if let DataWriterStatus::PublicationMatched { current, .. } = status {
                self.matched.store(current.count(), Ordering::Release);
            }
        }
        self.matched.load(Ordering::Acquire) > 0
    }

    /// Waits up to `at_most` for a reader of the topic (calling `idle` meanwhile), sends
    /// `message`, and waits up to `at_most` until every matched reader has acknowledged it —
    /// the first message of this writer twice (see [`AcknowledgedPublisher`]).
    pub fn deliver(
        &self,
        message: M,
        at_most: std::time::Duration,
        idle: &mut dyn FnMut(),
    ) -> Delivery {
        let until = std::time::Instant::now() + at_most;
        while !self.has_reader() {
            if std::time::Instant::now() >= until {
                return Delivery::NoReader;
            }
            idle();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        use std::sync::atomic::Ordering;
        let copies = if self.in_step.load(Ordering::Acquire) {
            1
        } else {
            2
        };
        for _ in 0..copies {
            if self.writer.write(message.clone(), None).is_err() {
                return Delivery::NotSent;
            }
            match self.writer.wait_for_acknowledgments(at_most) {
                Ok(true) => self.in_step.store(true, Ordering::Release),
                _ => return Delivery::NotAcknowledged,
            }
        }
        Delivery::Acknowledged
    }
}

/// How camera frames are taken: best effort (rmw's "sensor data": takes any publisher) or
/// reliable (matches reliable publishers only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraQos {
    /// Best effort, keep last 5, volatile.
    BestEffort,
    /// Reliable, keep last 5, volatile.
    Reliable,
}

/// The camera's QoS profile.
pub fn camera_qos(qos: CameraQos) -> QosProfile {
    let base = QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 });
    match qos {
        CameraQos::BestEffort => base.reliability_best_effort(),
        CameraQos::Reliable => base.reliability_reliable(WhenFull::DEFAULT),
    }
}

/// Commands' QoS profile (rmw's default): reliable, keep last 10, volatile.
pub fn command_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// A topic by its ROS name (`/cmd_vel`) and type (`geometry_msgs`, `Twist`).
pub fn topic(
    node: &Node,
    name: &str,
    (package, type_name): (&str, &str),
    qos: &QosProfile,
) -> Result<Topic> {
    let parsed = Name::parse(name).map_err(|e| Error::Wire(format!("topic {name:?}: {e}")))?;
    node.create_topic(&parsed, MessageTypeName::new(package, type_name), qos)
        .map_err(|e| Error::Wire(format!("topic {name}: {e}")))
}

/// A writer discovered on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeenWriter {
    /// Its GUID, as text (to report each once).
    pub guid: String,
    /// Its DDS type name (`sensor_msgs::msg::dds_::CompressedImage_`).
    pub type_name: String,
    /// Whether it offers reliable delivery (best effort otherwise).
    pub reliable: bool,
}

/// The writers other participants announced on `topic` (a DDS topic name, `rt/…`).
pub fn writers_on(context: &Context, dds_topic: &str) -> Vec<SeenWriter> {
    use ros2_client::dds::rustdds::policy::Reliability;
    context
        .domain_participant()
        .discovered_writers()
        .into_iter()
        .filter(|w| w.publication_topic_data.topic_name == dds_topic)
        .map(|w| SeenWriter {
            guid: format!("{:?}", w.publication_topic_data.key),
            type_name: w.publication_topic_data.type_name.clone(),
            // A writer that says nothing offers the DDS default for writers: reliable.
            reliable: !matches!(
                w.publication_topic_data.reliability,
                Some(Reliability::BestEffort)
            ),
        })
        .collect()
}

/// The DDS name of a ROS type, `sensor_msgs::msg::dds_::CompressedImage_`.
pub fn dds_type_name((package, type_name): (&str, &str)) -> String {
    MessageTypeName::new(package, type_name).dds_msg_type()
}

/// ROS 2 type names of what goes on the wire.
pub mod types {
    /// `sensor_msgs/msg/CompressedImage`.
    pub const COMPRESSED_IMAGE: (&str, &str) = ("sensor_msgs", "CompressedImage");
    /// `sensor_msgs/msg/Image`.
    pub const IMAGE: (&str, &str) = ("sensor_msgs", "Image");
    /// `geometry_msgs/msg/Twist`.
    pub const TWIST: (&str, &str) = ("geometry_msgs", "Twist");
    /// `std_msgs/msg/Empty`.
    pub const EMPTY: (&str, &str) = ("std_msgs", "Empty");
    /// `crazyflie_interfaces/msg/Hover`: Crazyswarm2's streamed velocity setpoint.
    pub const HOVER: (&str, &str) = ("crazyflie_interfaces", "Hover");
    /// `tello_msgs/msg/TelloResponse`: a Tello's answer to a command.
    pub const TELLO_RESPONSE: (&str, &str) = ("tello_msgs", "TelloResponse");
    /// `cbl_msgs/msg/TruthState`: the simulator's ground truth, as in the flight log.
    pub const TRUTH: (&str, &str) = ("cbl_msgs", "TruthState");
    /// `cbl_msgs/msg/FlightEvent`: the simulator's crash or end of corridor.
    pub const EVENT: (&str, &str) = ("cbl_msgs", "FlightEvent");
}

/// `geometry_msgs/msg/Twist` (and its `Vector3`): the flight log's own, since a shadow flight
/// records the Twists it sees.
pub use flightlog::messages::{Twist, Vector3};

/// `std_msgs/msg/Empty` (CDR needs a byte for an empty struct, as rosidl generates it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Empty {
    structure_needs_at_least_one_member: u8,
}

/// The last sequence number taken from each DDS writer, for the gaps a reader finds in a
/// writer's numbering: samples lost on the wire, or left behind by a keep-last history.
#[derive(Debug, Default)]
pub struct SequenceGaps {
    last: std::collections::BTreeMap<ros2_client::Gid, i64>,
}

/// Samples of one writer that never arrived before the one taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// How many.
    pub lost: u64,
    /// Whether the writer was new to this reader (it numbered its samples from 1).
    pub new_writer: bool,
}

impl SequenceGaps {
    /// Takes `writer`'s sample numbered `sample`: the gap before it, if any. A writer not seen
    /// before counts its first samples as lost when `new_from_one` (the reader was there before
    /// the writer wrote); otherwise nothing it sent before is.
    pub fn take(
        &mut self,
        writer: ros2_client::Gid,
        sample: i64,
        new_from_one: bool,
    ) -> Option<Gap> {
        let (last, new_writer) = match self.last.insert(writer, sample) {
            Some(last) => (last, false),
            None if new_from_one => (0, true),
            None => return None,
        };
        let lost = u64::try_from(sample - last - 1).ok().filter(|&n| n > 0)?;
        Some(Gap { lost, new_writer })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sample_a_writer_skipped_is_counted_once_and_writers_apart() {
        let (a, b) = (
            ros2_client::Gid::from([1; 16]),
            ros2_client::Gid::from([2; 16]),
        );
        let mut gaps = SequenceGaps::default();
        // A writer's first samples lost before the first one taken, then in order, then a gap.
        let lost: Vec<u64> = [(a, 3), (a, 4), (b, 1), (a, 9), (b, 2), (a, 10)]
            .into_iter()
            .map(|(w, n)| gaps.take(w, n, true).map_or(0, |g| g.lost))
            .collect();
        assert_eq!(lost, [2, 0, 0, 4, 0, 0]);
        // A sample again or out of order (neither happens on a reliable reader) loses nothing.
        assert_eq!(gaps.take(a, 10, true), None);
        assert_eq!(gaps.take(a, 7, true), None);
        // A new writer says so; one that was publishing before the reader counts nothing.
        let c = ros2_client::Gid::from([3; 16]);
        assert_eq!(gaps.take(c, 5, false), None);
        let d = ros2_client::Gid::from([4; 16]);
        let gap = Some(Gap {
            lost: 4,
            new_writer: true,
        });
        assert_eq!(gaps.take(d, 5, true), gap);
    }

    #[test]
    fn twist_carries_the_setpoints_as_ardrone_autonomy_reads_them() {
        let t = Twist::from_setpoints(0.3, -0.2, 0.1);
        assert_eq!((t.linear.x, t.linear.y, t.angular.z), (0.3, -0.2, 0.1));
        assert_eq!((t.linear.z, t.angular.x, t.angular.y), (0.0, 0.0, 0.0));
        // CDR: 6 little-endian doubles after the encapsulation header.
        let bytes = flightlog::messages::encode(&t).unwrap();
        assert_eq!(bytes.len(), 4 + 48);
        let empty = flightlog::messages::encode(&Empty::default()).unwrap();
        assert_eq!(empty.len(), 4 + 1);
    }

    #[test]
    fn the_domain_comes_from_the_option_then_ros_domain_id() {
        assert_eq!(WireOptions::domain_from(Some(7)).unwrap(), 7);
    }
}
