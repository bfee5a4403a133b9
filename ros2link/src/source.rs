//! A live camera on a ROS 2 topic as a [`flightloop::Source`], and the vehicle's command topics
//! as where its decisions go.

use std::collections::BTreeMap;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use flightlog::messages::{
    Action, CompressedImage, ControlCommand, EventKind, FlightEvent, FlownCommand,
    GROUND_STATION_FRAME, Header, Image, Time, TruthState,
};
use flightlog::metadata::FlightInfo;
use flightloop::{LinkLoss, Source, SourceFrame, SourceStatus};
use pilot::Decision;
use ros2_client::dds::rustdds::TopicDescription;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, Node, Subscription};

use crate::driver::{Driver, Outcome};
use crate::vehicle::{CommandOutput, VehicleProfile};
use crate::wire::{self, CameraQos, Empty, Gap, Twist, WireOptions, types};
use crate::{Error, Result};

/// The words every lost-frames WARNING has (`cbl fly` prints their total once, not each).
pub const FRAMES_LOST: &str = "frames lost before they were taken";

/// The largest frame taken, bytes (8 MiB: a 1080p rgb8 Image is 6.2 MB); bigger ones are
/// dropped with a warning.
pub const MAX_FRAME_BYTES: usize = 8 << 20;

/// What the camera topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraType {
    /// `sensor_msgs/msg/CompressedImage` (JPEG or PNG).
    Compressed,
    /// `sensor_msgs/msg/Image` (rgb8, bgr8 or mono8), recorded as PNG.
    Raw,
}

impl CameraType {
    /// The type a topic name suggests: `…/compressed` is compressed, anything else raw.
    pub fn for_topic(topic: &str) -> Self {
        if topic.trim_end_matches('/').ends_with("/compressed") {
            CameraType::Compressed
        } else {
            CameraType::Raw
        }
    }

    /// The ROS 2 type name, `sensor_msgs/msg/CompressedImage`.
    pub fn ros_name(self) -> &'static str {
        match self {
            CameraType::Compressed => "sensor_msgs/msg/CompressedImage",
            CameraType::Raw => "sensor_msgs/msg/Image",
        }
    }
}

/// Where a live flight's frames come from and its commands go.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// Domain and network.
    pub wire: WireOptions,
    /// The camera topic.
    pub camera_topic: String,
    /// What it carries.
    pub camera_type: CameraType,
    /// How frames are taken.
    pub camera_qos: CameraQos,
    /// The vehicle's driver: where commands go, how it lands and takes off.
    pub vehicle: VehicleProfile,
    /// Take off (the profile's way) once the camera is up, and fly from the first frame after.
    pub takeoff: bool,
    /// For a take-off on a topic: how long the vehicle is given to climb.
    pub takeoff_settle: Duration,
    /// A shadow flight: publish nothing; record the Twists another navigator sends on
    /// `shadow_cmd_topic` (default: the profile's command topic) and the lands on the
    /// profile's land topic beside this pilot's own decisions.
    pub shadow: bool,
    /// The Twists a shadow flight watches (`None`: the profile's command topic).
    pub shadow_cmd_topic: Option<String>,
    /// Ground truth of a simulator served on the wire (`cbl sim serve`), recorded when present.
    pub truth_topic: String,
    /// Crash and end of corridor of a simulator served on the wire.
    pub event_topic: String,
    /// How long to wait for the first frame.
    pub wait: Duration,
    /// After this long without a frame the vehicle is told to hover…
    pub link_timeout: Duration,
    /// …and after this much longer, to land; the flight ends.
    pub land_after: Duration,
}

impl LinkOptions {
    /// The defaults for a camera topic: the generic vehicle (commands on `/cmd_vel`, land on
    /// `/land`), no take-off, the simulator's truth and events on `/cbl/sim/truth` and
    /// `/cbl/sim/event`, best effort, 10 s for the first frame, hover after 1 s of silence and
    /// land 2 s later.
    pub fn new(camera_topic: &str, wire: WireOptions) -> Self {
        let vehicle = VehicleProfile::generic();
        Self {
            wire,
            camera_topic: camera_topic.to_string(),
            camera_type: CameraType::for_topic(camera_topic),
            camera_qos: CameraQos::BestEffort,
            vehicle,
            takeoff: false,
            takeoff_settle: Duration::from_secs(5),
            shadow: false,
            shadow_cmd_topic: None,
            truth_topic: crate::TRUTH_TOPIC.into(),
            event_topic: crate::EVENT_TOPIC.into(),
            wait: Duration::from_secs(10),
            link_timeout: Duration::from_secs(1),
            land_after: Duration::from_secs(2),
        }
    }
}

/// Where commands go — or, in a shadow flight, where the flown ones come from.
enum Commands {
    // Boxed: readers and writers are large, and of different sizes.
    Sent(Box<Driver>),
    Watched {
        cmd: Box<Subscription<Twist>>,
        /// Only a land on a topic can be watched.
        land: Option<Box<Subscription<Empty>>>,
        flown: Vec<FlownCommand>,
    },
}

enum Camera {
    Compressed(Subscription<CompressedImage>),
    Raw(Subscription<Image>),
}

/// The wall clock as flight time: ns since the UNIX epoch, as ROS 2 stamps are.
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// When DDS received a sample, ns since the UNIX epoch (now, when it does not say).
fn received_ns(info: &ros2_client::MessageInfo) -> u64 {
    info.received_timestamp()
        .and_then(|t| u64::try_from(t.to_nanos()).ok())
        .filter(|t| *t > 0)
        .unwrap_or_else(wall_ns)
}

fn stamp_ns(t: &Time) -> u64 {
    u64::try_from(t.sec).unwrap_or(0) * 1_000_000_000 + u64::from(t.nanosec)
}

/// A first frame older than this at its arrival was stamped on another clock (a companion
/// computer that never set its time, a laptop hours off), not late: the flight's time (its
/// start, `--duration`, the decisions' times) is this machine's, so that camera's frames are
/// taken as captured on arrival — else the flight would end at once, its time limit long past.
const CLOCKS_APART_NS: u64 = 10_000_000_000;

/// The camera's clock against this machine's, as its first frame showed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CameraClock {
    /// The same clock, give or take latency.
    Same,
    /// Behind by more than [`CLOCKS_APART_NS`]: every frame taken as captured on arrival.
    Behind,
}

const CAMERA: Token = Token(0);

/// How long the driver's services are given to be discovered once its camera is.
const SERVICE_DISCOVERY_WAIT: Duration = Duration::from_secs(1);

/// A camera on a ROS 2 topic, with the command topics of the vehicle it flies on.
pub struct Ros2Source {
    // Declared first: dropped before the node they belong to.
    camera: Camera,
    truth: Subscription<TruthState>,
    events: Subscription<FlightEvent>,
    commands: Commands,
    // Held, not read: the participant lives as long as its readers and writers.
    _node: Node,
    context: Context,
    /// The camera topic's DDS name and type, to check the writers discovered on it.
    camera_dds: (String, String),
    /// Writers on the camera topic already reported as not matching.
    reported_writers: std::collections::BTreeSet<String>,
    writers_checked_at: Option<Instant>,
    poll: Poll,
    options: LinkOptions,
    seq: u64,
    first: Option<SourceFrame>,
    last_stamp_ns: Option<u64>,
    /// Whether the camera is on this machine's clock, as its first frame showed; `None` until
    /// a frame is taken.
    camera_clock: Option<CameraClock>,
    /// The last DDS sequence number taken from each camera publisher: a gap is frames lost
    /// before `cbl` took them (on the wire, or pushed out of the reader's keep-last history).
    sample_gaps: wire::SequenceGaps,
    /// How the land went, once it was sent: the vehicle is not told twice.
    landing: Option<Outcome>,
    /// What the take-off came to (`--takeoff`).
    takeoff: Option<String>,
    /// Frames taken and lost, for the loss rate.
    loss: std::sync::Arc<LinkLoss>,
    last_frame_at: Instant,
    truths: BTreeMap<u64, TruthState>,
    status: SourceStatus,
    damage: Vec<String>,
    link_events: Vec<FlightEvent>,
    /// Commands sent on the link's own account (hover, land), for `/cbl/command`.
    own_commands: Vec<ControlCommand>,
    start_ns: u64,
}

impl Ros2Source {
    /// Joins the wire and waits up to `options.wait` for the first frame; no frame is an
    /// error that says what to check.
    pub fn connect(options: LinkOptions) -> Result<Self> {
        let (context, mut node) = wire::join(&options.wire, "cbl_pilot")?;
        let camera_qos = wire::camera_qos(options.camera_qos);
        let command_qos = wire::command_qos();
        let event_qos = wire::command_qos();
        let (pkg, name) = match options.camera_type {
            CameraType::Compressed => types::COMPRESSED_IMAGE,
            CameraType::Raw => types::IMAGE,
        };
        let camera_topic = wire::topic(&node, &options.camera_topic, (pkg, name), &camera_qos)?;
        let camera_dds = (
            TopicDescription::name(&camera_topic),
            wire::dds_type_name((pkg, name)),
        );
        let sub_err = |what: &str, e: &dyn std::fmt::Display| {
            Error::Wire(format!("cannot subscribe {what}: {e}"))
        };
        let mut camera = match options.camera_type {
            CameraType::Compressed => Camera::Compressed(
                node.create_subscription(&camera_topic, Some(camera_qos.clone()))
                    .map_err(|e| sub_err(&options.camera_topic, &e))?,
            ),
            CameraType::Raw => Camera::Raw(
                node.create_subscription(&camera_topic, Some(camera_qos.clone()))
                    .map_err(|e| sub_err(&options.camera_topic, &e))?,
            ),
        };
        let truth_topic = wire::topic(&node, &options.truth_topic, types::TRUTH, &camera_qos)?;
        let truth = node
            .create_subscription(&truth_topic, Some(camera_qos.clone()))
            .map_err(|e| sub_err(&options.truth_topic, &e))?;
        let event_topic = wire::topic(&node, &options.event_topic, types::EVENT, &event_qos)?;
        let events = node
            .create_subscription(&event_topic, Some(event_qos.clone()))
            .map_err(|e| sub_err(&options.event_topic, &e))?;
        let commands = if options.shadow {
            // Reliable readers match reliable writers only; best effort takes every writer
            // (a navigator may publish either), as the camera's default does.
            let watch_qos = wire::camera_qos(CameraQos::BestEffort);
            let cmd_name = match (&options.shadow_cmd_topic, &options.vehicle.command) {
                (Some(topic), _) => topic.clone(),
                (None, CommandOutput::Twist { topic, .. }) => topic.clone(),
                (None, CommandOutput::Hover { .. }) => {
                    return Err(Error::Wire(format!(
                        "a shadow flight watches Twists; a {} is flown with \
                         crazyflie_interfaces/msg/Hover (--shadow-cmd-topic names a Twist topic)",
                        options.vehicle.vehicle.name()
                    )));
                }
            };
            let cmd_topic = wire::topic(&node, &cmd_name, types::TWIST, &command_qos)?;
            let land = match options.vehicle.land.topic() {
                Some(name) => {
                    let topic = wire::topic(&node, name, types::EMPTY, &command_qos)?;
                    Some(Box::new(
                        node.create_subscription(&topic, Some(watch_qos.clone()))
                            .map_err(|e| sub_err(name, &e))?,
                    ))
                }
                None => None,
            };
            Commands::Watched {
                cmd: Box::new(
                    node.create_subscription(&cmd_topic, Some(watch_qos))
                        .map_err(|e| sub_err(&cmd_name, &e))?,
                ),
                land,
                flown: Vec::new(),
            }
        } else {
            Commands::Sent(Box::new(Driver::new(
                &context,
                &mut node,
                &options.vehicle,
                options.takeoff,
            )?))
        };
        let poll = Poll::new().map_err(|e| Error::Wire(format!("poll: {e}")))?;
        let registered = match &mut camera {
            Camera::Compressed(s) => poll.registry().register(s, CAMERA, Interest::READABLE),
            Camera::Raw(s) => poll.registry().register(s, CAMERA, Interest::READABLE),
        };
        registered.map_err(|e| Error::Wire(format!("poll: {e}")))?;
        let mut source = Self {
            camera,
            truth,
            events,
            commands,
            _node: node,
            context,
            camera_dds,
            reported_writers: Default::default(),
            writers_checked_at: None,
            poll,
            seq: 0,
            first: None,
            last_stamp_ns: None,
            camera_clock: None,
            sample_gaps: Default::default(),
            landing: None,
            takeoff: None,
            loss: Default::default(),
            last_frame_at: Instant::now(),
            truths: BTreeMap::new(),
            status: SourceStatus::Flying,
            damage: Vec::new(),
            link_events: Vec::new(),
            own_commands: Vec::new(),
            start_ns: 0,
            options,
        };
        let mut first = source.wait_first_frame()?;
        if let Commands::Sent(driver) = &source.commands {
            // The driver's services may be discovered a moment after its camera.
            let until = Instant::now() + SERVICE_DISCOVERY_WAIT;
            let mut missing = driver.missing_services();
            while !missing.is_empty() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(20));
                missing = driver.missing_services();
            }
            if !missing.is_empty() {
                let detail = format!(
                    "no server of {} on the graph: a land would be retried, then given up \
                     (is the {} driver running, on this domain, with --rmw {}?)",
                    missing.join(", "),
                    source.options.vehicle.vehicle.name(),
                    source.options.vehicle.rmw.name()
                );
                source.event(EventKind::Warning, detail);
            }
        }
        if source.options.takeoff {
            let settle = source.options.takeoff_settle;
            let done = match &mut source.commands {
                Commands::Sent(driver) => driver.takeoff(settle),
                Commands::Watched { .. } => Err("a shadow flight sends nothing".into()),
            };
            match done {
                Ok(detail) => source.takeoff = Some(detail),
                Err(why) => {
                    // It may be off the ground all the same: told to land before giving up.
                    let landed = match &mut source.commands {
                        Commands::Sent(driver) => driver.land(),
                        Commands::Watched { .. } => Outcome {
                            confirmed: false,
                            detail: "nothing sent (a shadow flight)".into(),
                        },
                    };
                    return Err(Error::Wire(format!(
                        "take-off not confirmed, the flight does not start: {why}; land sent: {}",
                        landed.detail
                    )));
                }
            }
            // Frames from the ground and the climb are not the flight's.
            source.discard_frames();
            first = source.wait_first_frame()?;
            first.seq = 0;
            source.seq = 1;
        }
        source.start_ns = first.capture_ns;
        source.first = Some(first);
        Ok(source)
    }

    /// Waits up to `options.wait` for a frame; none is an error that says what to check.
    fn wait_first_frame(&mut self) -> Result<SourceFrame> {
        let deadline = Instant::now() + self.options.wait;
        loop {
            if let Some(frame) = self.take_frame()? {
                return Ok(frame);
            }
            let now = Instant::now();
            if now >= deadline {
                let mismatched = self.mismatched_writers(true);
                let why = if mismatched.is_empty() {
                    format!(
                        "is the camera publishing (`ros2 topic info -v {}`), on this domain \
                         (ROS_DOMAIN_ID), with a QoS this subscription takes (--qos \
                         best_effort takes any)?",
                        self.options.camera_topic
                    )
                } else {
                    mismatched.join("; ")
                };
                return Err(Error::NoFrames(format!(
                    "no frame on {} ({}) within {:.1} s, domain {}: {why}",
                    self.options.camera_topic,
                    self.options.camera_type.ros_name(),
                    self.options.wait.as_secs_f64(),
                    self.options.wire.domain,
                )));
            }
            self.wait(deadline - now);
        }
    }

    /// Drops every frame that has arrived, keeping the stamps and sequence numbers they end
    /// on (so they count neither as lost nor as out of order).
    fn discard_frames(&mut self) {
        loop {
            let taken = match &self.camera {
                Camera::Compressed(s) => s.take().map(|m| m.map(|(m, i)| (m.header, i))),
                Camera::Raw(s) => s.take().map(|m| m.map(|(m, i)| (m.header, i))),
            };
            match taken {
                Ok(Some((header, info))) => {
                    // Numbers taken, not frames lost.
                    let _ =
                        self.sample_gaps
                            .take(info.publisher_gid(), info.sequence_number(), false);
                    let stamp = stamp_ns(&header.stamp);
                    self.last_stamp_ns = Some(self.last_stamp_ns.map_or(stamp, |l| l.max(stamp)));
                }
                Ok(None) => break,
                Err(_) => continue,
            }
        }
        self.last_frame_at = Instant::now();
    }

    fn wait(&mut self, at_most: Duration) {
        let mut events = Events::with_capacity(4);
        // A failed poll (EINTR) only ends this wait early.
        let _ = self
            .poll
            .poll(&mut events, Some(at_most.min(Duration::from_millis(50))));
    }

    /// Writers on the camera topic this subscription does not take (another type; best effort
    /// while frames are taken reliable only), with what to change to take them: every one
    /// now with `all`, else those not reported before, at most once a second.
    fn mismatched_writers(&mut self, all: bool) -> Vec<String> {
        let due = self
            .writers_checked_at
            .is_none_or(|t| t.elapsed() >= Duration::from_secs(1));
        if !(all || due) {
            return Vec::new();
        }
        self.writers_checked_at = Some(Instant::now());
        let (dds_topic, dds_type) = &self.camera_dds;
        let mut found = Vec::new();
        for w in wire::writers_on(&self.context, dds_topic) {
            let why = if &w.type_name != dds_type {
                format!(
                    "a publisher on {} sends {} where {} is taken (--camera-type)",
                    self.options.camera_topic,
                    w.type_name,
                    self.options.camera_type.ros_name()
                )
            } else if !w.reliable && self.options.camera_qos == CameraQos::Reliable {
                format!(
                    "a publisher on {} offers best effort and --qos reliable takes reliable \
                     publishers only (--qos best_effort takes it)",
                    self.options.camera_topic
                )
            } else {
                continue;
            };
            if self.reported_writers.insert(w.guid) || all {
                found.push(why);
            }
        }
        found
    }

    fn take_side_topics(&mut self) {
        let mismatched = self.mismatched_writers(false);
        self.damage.extend(mismatched);
        while let Ok(Some((truth, _))) = self.truth.take() {
            self.truths.insert(stamp_ns(&truth.header.stamp), truth);
        }
        // Only the newest truths are kept: a frame meets its truth within a few frames.
        while self.truths.len() > 64 {
            self.truths.pop_first();
        }
        while let Ok(Some((event, _))) = self.events.take() {
            match event.kind {
                EventKind::Crash => self.status = SourceStatus::Crashed(event.detail),
                EventKind::EndOfCorridor => self.status = SourceStatus::EndOfCorridor,
                _ => {}
            }
        }
        let last_frame = self.seq.saturating_sub(1);
        if let Commands::Watched { cmd, land, flown } = &mut self.commands {
            let arrived = received_ns;
            while let Ok(Some((twist, info))) = cmd.take() {
                flown.push(FlownCommand {
                    header: Header::new(arrived(&info), "base_link"),
                    frame_seq: last_frame,
                    land: false,
                    twist,
                });
            }
            while let Some(Ok(Some((_, info)))) = land.as_ref().map(|l| l.take()) {
                flown.push(FlownCommand {
                    header: Header::new(arrived(&info), "base_link"),
                    frame_seq: last_frame,
                    land: true,
                    twist: Twist::default(),
                });
                if self.status == SourceStatus::Flying {
                    self.status = SourceStatus::Landed(format!(
                        "the vehicle was landed (a land on {}; shadow flight)",
                        self.options.vehicle.land.topic().unwrap_or_default()
                    ));
                }
            }
            // Twists and lands come from two readers: in arrival order.
            flown.sort_by_key(|m| m.header.stamp.as_ns());
        }
    }

    /// The next frame that has arrived, checked and numbered, or `None`.
    fn take_frame(&mut self) -> Result<Option<SourceFrame>> {
        loop {
            self.take_side_topics();
            let taken = match &self.camera {
                Camera::Compressed(s) => s
                    .take()
                    .map(|m| m.map(|(m, info)| (Received::Compressed(m), info))),
                Camera::Raw(s) => s
                    .take()
                    .map(|m| m.map(|(m, info)| (Received::Raw(m), info))),
            };
            let (received, info) = match taken {
                Ok(Some(received)) => received,
                Ok(None) => return Ok(None),
                Err(e) => {
                    self.damage.push(format!(
                        "{}: a message that does not decode: {e}",
                        self.options.camera_topic
                    ));
                    continue;
                }
            };
            // A camera that (re)starts once the flight is under way numbers its frames from 1:
            // those sent before this reader matched it never arrived. One publishing before the
            // flight: what came earlier is not lost.
            let gap =
                self.sample_gaps
                    .take(info.publisher_gid(), info.sequence_number(), self.seq > 0);
            if let Some(Gap {
                lost: n,
                new_writer,
            }) = gap
            {
                self.loss.lost(n);
                let why = if new_writer {
                    "a publisher that started mid-flight, before this reader matched it"
                } else {
                    "a burst faster than the pilot, past the reader's keep-last-5 history, or \
                     lost on the wire"
                };
                self.damage.push(format!(
                    "{}: {n} {FRAMES_LOST} ({why})",
                    self.options.camera_topic,
                ));
            }
            self.loss.received();
            // Arrival is when DDS received it (the frame may have waited while the pilot was
            // busy), on the same clock as a shadow's flown commands.
            let arrival_ns = received_ns(&info).min(wall_ns());
            let (header, converted) = match received {
                Received::Compressed(m) => (m.header.clone(), compressed_frame(m)),
                Received::Raw(m) => (m.header.clone(), raw_frame(&m)),
            };
            let (format, data) = match converted {
                Ok(frame) => frame,
                Err(why) => {
                    self.damage.push(format!(
                        "{}: frame at {} not taken: {why}",
                        self.options.camera_topic,
                        stamp_ns(&header.stamp)
                    ));
                    continue;
                }
            };
            let mut capture_ns = stamp_ns(&header.stamp);
            if let Some(last) = self.last_stamp_ns
                && capture_ns <= last
            {
                self.damage.push(format!(
                    "{}: frame stamped {capture_ns} not after the previous one ({last}): \
                     {} , not taken",
                    self.options.camera_topic,
                    if capture_ns == last {
                        "a duplicate"
                    } else {
                        "out of order"
                    }
                ));
                continue;
            }
            if self.camera_clock.is_none() {
                let behind = arrival_ns.saturating_sub(capture_ns);
                let clock = if behind > CLOCKS_APART_NS {
                    CameraClock::Behind
                } else {
                    CameraClock::Same
                };
                if clock == CameraClock::Behind {
                    self.damage.push(format!(
                        "{}: the first frame stamped {:.1} s behind this machine's clock (clocks \
                         apart?): every frame taken as captured on arrival",
                        self.options.camera_topic,
                        behind as f64 * 1e-9
                    ));
                }
                self.camera_clock = Some(clock);
            }
            if self.camera_clock == Some(CameraClock::Behind) {
                capture_ns = arrival_ns;
            } else if capture_ns > arrival_ns {
                self.damage.push(format!(
                    "{}: frame stamped {:.3} s in the future (clocks apart?); taken as captured \
                     on arrival",
                    self.options.camera_topic,
                    (capture_ns - arrival_ns) as f64 * 1e-9
                ));
                capture_ns = arrival_ns;
            }
            self.last_stamp_ns = Some(stamp_ns(&header.stamp));
            self.last_frame_at = Instant::now();
            let seq = self.seq;
            self.seq += 1;
            let truth = self.truths.remove(&stamp_ns(&header.stamp)).map(|mut t| {
                t.frame_seq = seq;
                t
            });
            return Ok(Some(SourceFrame {
                seq,
                capture_ns,
                arrival_ns,
                data,
                format,
                truth,
                prepared: None,
            }));
        }
    }

    fn event(&mut self, kind: EventKind, detail: String) {
        self.link_events.push(FlightEvent {
            header: flightlog::messages::Header::new(wall_ns(), ""),
            kind,
            has_frame_seq: false,
            frame_seq: 0,
            detail,
        });
    }

    fn publish_hover(&mut self) {
        // Best effort: the land that follows is the fallback.
        if let Commands::Sent(driver) = &mut self.commands {
            let _ = driver.hover();
            self.record_own(Action::Hover);
        }
    }

    /// Tells the vehicle to land, once, the profile's way; `event` records why as a LAND
    /// event (the loop records a land the pilot decided itself). A land the driver did not
    /// take is a WARNING event, and [`Source::left_flying`] says so.
    fn land_vehicle(&mut self, event: Option<String>, own: bool) {
        if self.landing.is_some() {
            return;
        }
        if !matches!(self.commands, Commands::Sent(_)) {
            return;
        }
        if own {
            self.record_own(Action::Land);
        }
        let outcome = match &mut self.commands {
            Commands::Sent(driver) => driver.land(),
            Commands::Watched { .. } => return,
        };
        if let Some(why) = event {
            self.event(EventKind::Land, format!("{why}: {}", outcome.detail));
        }
        if !outcome.confirmed {
            let warning = format!(
                "land not confirmed ({}): {}: the vehicle may still be flying",
                self.options.vehicle.land.describe(),
                outcome.detail
            );
            // One WARNING event; `cbl fly` names it on stderr (Source::left_flying).
            self.event(EventKind::Warning, warning);
        }
        self.landing = Some(outcome);
    }

    /// For drivers that need setpoints streamed, the last one again when it is due.
    fn keepalive(&mut self) {
        if let Commands::Sent(driver) = &mut self.commands {
            driver.keepalive();
        }
    }

    /// Records a command this link sent on its own (not decided on a frame).
    fn record_own(&mut self, action: Action) {
        self.own_commands.push(ControlCommand {
            header: Header::new(wall_ns(), GROUND_STATION_FRAME),
            frame_seq: self.seq.saturating_sub(1),
            action,
            pitch: 0.0,
            roll: 0.0,
            yaw: 0.0,
            out_of_bounds_s: 0.0,
        });
    }
}

enum Received {
    Compressed(CompressedImage),
    Raw(Image),
}

fn compressed_frame(m: CompressedImage) -> std::result::Result<(String, Vec<u8>), String> {
    if m.data.len() > MAX_FRAME_BYTES {
        return Err(format!("{} bytes, over the 8 MiB limit", m.data.len()));
    }
    // image_transport writes e.g. "rgb8; jpeg compressed bgr8": the codec is what counts.
    let declared = m.format.to_ascii_lowercase();
    let format = if declared.contains("jpeg") || declared.contains("jpg") {
        "jpeg"
    } else if declared.contains("png") {
        "png"
    } else if m.data.starts_with(&[0xff, 0xd8]) {
        "jpeg"
    } else if m.data.starts_with(b"\x89PNG") {
        "png"
    } else {
        return Err(format!("format {:?} is neither JPEG nor PNG", m.format));
    };
    Ok((format.to_string(), m.data))
}

fn raw_frame(m: &Image) -> std::result::Result<(String, Vec<u8>), String> {
    if m.data.len() > MAX_FRAME_BYTES {
        return Err(format!("{} bytes, over the 8 MiB limit", m.data.len()));
    }
    let (w, h, step) = (m.width as usize, m.height as usize, m.step as usize);
    let channels = match m.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        other => return Err(format!("encoding {other:?} is not rgb8, bgr8 or mono8")),
    };
    let row = w
        .checked_mul(channels)
        .filter(|row| *row <= step && h.checked_mul(step).is_some_and(|n| n <= m.data.len()))
        .ok_or_else(|| format!("{w}x{h} {} does not fit {} bytes", m.encoding, m.data.len()))?;
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        let line = m.data.get(y * step..y * step + row).unwrap_or_default();
        match m.encoding.as_str() {
            "rgb8" => rgb.extend_from_slice(line),
            "bgr8" => {
                for p in line.chunks_exact(3) {
                    if let [b, g, r] = p {
                        rgb.extend_from_slice(&[*r, *g, *b]);
                    }
                }
            }
            _ => line.iter().for_each(|&v| rgb.extend_from_slice(&[v, v, v])),
        }
    }
    let image = image::RgbImage::from_raw(m.width, m.height, rgb)
        .ok_or_else(|| "image size mismatch".to_string())?;
    let mut png = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| format!("PNG encoding: {e}"))?;
    Ok(("png".to_string(), png.into_inner()))
}

impl Source for Ros2Source {
    fn describe(&self) -> FlightInfo {
        let o = &self.options;
        let mut extra = BTreeMap::new();
        extra.insert("ros2_topic".into(), o.camera_topic.clone());
        extra.insert("ros2_type".into(), o.camera_type.ros_name().into());
        extra.insert("ros2_domain".into(), o.wire.domain.to_string());
        extra.insert(
            "ros2_qos".into(),
            match o.camera_qos {
                CameraQos::BestEffort => "best_effort, keep_last 5, volatile",
                CameraQos::Reliable => "reliable, keep_last 5, volatile",
            }
            .into(),
        );
        extra.insert("ros2_vehicle".into(), o.vehicle.vehicle.name().into());
        extra.insert("ros2_rmw".into(), o.vehicle.rmw.name().into());
        extra.insert(
            "ros2_security".into(),
            match &o.wire.security {
                Some(security) => security.describe(),
                None => "off".into(),
            },
        );
        let cmd_topic = match (&o.shadow_cmd_topic, o.shadow) {
            (Some(t), true) => t.clone(),
            _ => o.vehicle.command.topic().to_string(),
        };
        extra.insert("ros2_cmd_topic".into(), cmd_topic);
        extra.insert("ros2_land".into(), o.vehicle.land.describe());
        if let Some(topic) = o.vehicle.land.topic() {
            extra.insert("ros2_land_topic".into(), topic.into());
        }
        if let Some(detail) = &self.takeoff {
            extra.insert("ros2_takeoff".into(), detail.clone());
        }
        if o.shadow {
            // The commands topics were watched, not written.
            extra.insert("ros2_shadow".into(), "true".into());
        }
        FlightInfo {
            source: "ros2".into(),
            vehicle: "ros2".into(),
            corridor: String::new(),
            seed: String::new(),
            start_time_ns: self.start_ns,
            extra,
            ..FlightInfo::default()
        }
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, flightloop::Error> {
        if let Some(first) = self.first.take() {
            return Ok(Some(first));
        }
        let mut hovered = false;
        let silence_since = self.last_frame_at;
        loop {
            if let Some(frame) = self.take_frame().map_err(source_error)? {
                if hovered {
                    let detail = format!(
                        "{}: frames again after {:.1} s of silence",
                        self.options.camera_topic,
                        silence_since.elapsed().as_secs_f64()
                    );
                    self.event(EventKind::LinkRestored, detail);
                }
                return Ok(Some(frame));
            }
            if self.status != SourceStatus::Flying {
                return Ok(None);
            }
            let silent = self.last_frame_at.elapsed();
            let (link_timeout, land_after) = (self.options.link_timeout, self.options.land_after);
            let topic = self.options.camera_topic.clone();
            if !hovered && silent >= link_timeout {
                hovered = true;
                let detail = format!(
                    "{topic}: no frame for {:.1} s: {}",
                    silent.as_secs_f64(),
                    if self.options.shadow {
                        "nothing sent (shadow flight)"
                    } else {
                        "hover sent"
                    }
                );
                self.event(EventKind::LinkLost, detail);
                self.publish_hover();
            }
            if self.options.shadow && silent >= link_timeout + land_after {
                let detail = format!(
                    "{topic}: no frame for {:.1} s: the shadow flight ends",
                    silent.as_secs_f64()
                );
                self.event(EventKind::LinkLost, detail);
                return Ok(None);
            }
            if silent >= link_timeout + land_after {
                let detail = format!(
                    "{topic}: no frame for {:.1} s: land sent, the flight ends",
                    silent.as_secs_f64()
                );
                self.land_vehicle(Some(detail), true);
                return Ok(None);
            }
            self.keepalive();
            let next_check = if hovered {
                link_timeout + land_after
            } else {
                link_timeout
            };
            self.wait(next_check.saturating_sub(silent));
        }
    }

    fn live(&self) -> bool {
        true
    }

    fn arrived_frame(&mut self) -> Result<Option<SourceFrame>, flightloop::Error> {
        if let Some(first) = self.first.take() {
            return Ok(Some(first));
        }
        self.take_frame().map_err(source_error)
    }

    fn now_ns(&self) -> u64 {
        wall_ns()
    }

    fn closed_loop(&self) -> bool {
        !self.options.shadow
    }

    fn shadow(&self) -> bool {
        self.options.shadow
    }

    fn take_flown(&mut self) -> Vec<FlownCommand> {
        match &mut self.commands {
            Commands::Watched { flown, .. } => std::mem::take(flown),
            Commands::Sent { .. } => Vec::new(),
        }
    }

    fn send(&mut self, _sent_ns: u64, decision: &Decision) {
        // A shadow sends nothing: its decisions are only recorded.
        let Commands::Sent(driver) = &mut self.commands else {
            return;
        };
        if decision.action == Action::Land {
            // Once is enough (a silent camera's land, then the end of the flight's).
            self.land_vehicle(None, false);
        } else if !driver.send(decision) {
            self.damage.push(format!(
                "{}: a command could not be published",
                self.options.vehicle.command.topic()
            ));
        }
    }

    fn status(&self) -> SourceStatus {
        self.status.clone()
    }

    fn take_damage(&mut self) -> Vec<String> {
        std::mem::take(&mut self.damage)
    }

    fn take_events(&mut self) -> Vec<FlightEvent> {
        std::mem::take(&mut self.link_events)
    }

    fn take_commands(&mut self) -> Vec<ControlCommand> {
        std::mem::take(&mut self.own_commands)
    }

    fn end_flight(&mut self) {
        self.land_vehicle(Some("the flight ended".into()), true);
    }

    fn link_loss(&self) -> Option<std::sync::Arc<LinkLoss>> {
        Some(self.loss.clone())
    }

    fn left_flying(&self) -> Option<String> {
        match &self.landing {
            Some(o) if !o.confirmed => Some(format!(
                "{}: {}",
                self.options.vehicle.land.describe(),
                o.detail
            )),
            _ => None,
        }
    }
}

fn source_error(e: Error) -> flightloop::Error {
    flightloop::Error::Source(e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use flightlog::messages::Header;

    #[test]
    fn camera_types_and_frame_checks() {
        assert_eq!(
            CameraType::for_topic("/camera/image_raw/compressed"),
            CameraType::Compressed
        );
        assert_eq!(CameraType::for_topic("/camera/image_raw"), CameraType::Raw);
        let jpeg = CompressedImage {
            header: Header::new(1, "camera"),
            format: "rgb8; jpeg compressed bgr8".into(),
            data: vec![0xff, 0xd8, 0xff],
        };
        assert_eq!(compressed_frame(jpeg).unwrap().0, "jpeg");
        let unknown = CompressedImage {
            format: "theora".into(),
            data: vec![1, 2, 3],
            ..CompressedImage::default()
        };
        assert!(compressed_frame(unknown).is_err());
        let bgr = Image {
            header: Header::new(1, "camera"),
            height: 1,
            width: 2,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 6,
            data: vec![1, 2, 3, 4, 5, 6],
        };
        let (format, png) = raw_frame(&bgr).unwrap();
        assert_eq!(format, "png");
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back.as_raw(), &vec![3, 2, 1, 6, 5, 4]);
        let short = Image {
            data: vec![0; 5],
            ..bgr.clone()
        };
        assert!(raw_frame(&short).is_err());
        let yuv = Image {
            encoding: "yuv422".into(),
            ..bgr
        };
        assert!(raw_frame(&yuv).unwrap_err().contains("yuv422"));
    }
}
