//! The navigator on the ROS 2 graph during a live flight: what foxglove_bridge, rviz,
//! PlotJuggler and `ros2 bag record` pick up.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/cbl/estimate` | `cbl_msgs/msg/CblEstimate` | θ and d of each processed frame, stamped with the frame's header |
//! | `/cbl/command` | `cbl_msgs/msg/ControlCommand` | the decision on that frame (and the ground station's hover and land) |
//! | `/cbl/image_annotations` | `foxglove_msgs/msg/ImageAnnotations` | the estimated CBL and the δθ guides over the camera image, stamped with the frame's capture (Foxglove's Image panel draws them) |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | once a second: frame and decision rates, end-to-end latency, link state, frames lost |
//!
//! Every topic is reliable, keep last 10, volatile (rmw's default: any subscriber matches).
//! A [`StatePublisher`] is a [`recorder::FlightTap`]: the loop copies what it needs into a
//! bounded queue and a thread of its own, on a node of its own (`/cbl_state`), publishes it;
//! when the queue is full the state is dropped, counted, never waited for.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use flightlog::foxglove::{ImageAnnotations, cbl_annotations};
use flightlog::messages::*;
use ros2_client::Publisher;
use serde::{Deserialize, Serialize};

use crate::wire::{self, WireOptions};
use crate::{Error, Result};

/// Topic of the estimates.
pub const ESTIMATE_TOPIC: &str = "/cbl/estimate";
/// Topic of the decisions.
pub const COMMAND_TOPIC: &str = "/cbl/command";
/// Topic of the CBL drawn over the camera image (the one `cbl annotate` adds to a file).
pub const ANNOTATIONS_TOPIC: &str = flightlog::foxglove::ANNOTATIONS_TOPIC;
/// ROS 2's diagnostics topic.
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus` (level 0 OK, 1 WARN, 2 ERROR, 3 STALE).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// How the state is published.
#[derive(Debug, Clone)]
pub struct StateOptions {
    /// The wire (the flight's).
    pub wire: WireOptions,
    /// δθ of the flight's controller, for the guides.
    pub delta_theta_deg: f64,
    /// Messages that may wait for the publishing thread; more are dropped.
    pub queue: usize,
    /// How often `/diagnostics` is published.
    pub diagnostics_every: Duration,
    /// The camera topic (named in the diagnostics).
    pub camera_topic: String,
}

impl StateOptions {
    /// Defaults on `wire`: a 256-message queue, diagnostics every second.
    pub fn new(wire: WireOptions, camera_topic: &str, delta_theta_deg: f64) -> Self {
        Self {
            wire,
            delta_theta_deg,
            queue: 256,
            diagnostics_every: Duration::from_secs(1),
            camera_topic: camera_topic.to_string(),
        }
    }
}

/// What was published.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StateSummary {
    /// Estimates, decisions, annotations and diagnostics published.
    pub published: u64,
    /// Messages the loop dropped because the queue was full.
    pub dropped: u64,
    /// `/diagnostics` messages.
    pub diagnostics: u64,
    /// Why nothing could be published, if so.
    pub error: Option<String>,
}

enum Item {
    Image(u64, (u32, u32)),
    Estimate(CblEstimate),
    Command(ControlCommand),
    Timing(StageTiming),
    Event(FlightEvent),
}

#[derive(Default)]
struct Counters {
    published: AtomicU64,
    dropped: AtomicU64,
    diagnostics: AtomicU64,
}

/// The navigator's state on the graph: a tap for the flight loop's sink
/// ([`StatePublisher::tap`]) and the thread that publishes.
pub struct StatePublisher {
    tx: Option<SyncSender<Item>>,
    counters: Arc<Counters>,
    worker: Option<JoinHandle<Option<String>>>,
}

/// The loop's side of a [`StatePublisher`].
pub struct StateTap {
    tx: Option<SyncSender<Item>>,
    counters: Arc<Counters>,
    size_known: bool,
}

impl StatePublisher {
    /// Joins the wire on a node of its own and starts publishing.
    pub fn start(options: StateOptions) -> Result<Self> {
        let (tx, rx) = mpsc::sync_channel(options.queue.max(1));
        let counters = Arc::new(Counters::default());
        let (ready_tx, ready_rx) = mpsc::channel();
        let worker_counters = counters.clone();
        let worker = std::thread::Builder::new()
            .name("cbl-state".into())
            .spawn(move || match Graph::join(&options) {
                Ok(graph) => {
                    let _ = ready_tx.send(Ok(()));
                    graph.run(rx, &options, &worker_counters);
                    None
                }
                Err(e) => {
                    let text = e.to_string();
                    let _ = ready_tx.send(Err(e));
                    Some(text)
                }
            })
            .map_err(|e| Error::Wire(format!("state publisher thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(Error::Wire("the state publisher did not start".into())),
        }
        Ok(Self {
            tx: Some(tx),
            counters,
            worker: Some(worker),
        })
    }

    /// A tap for the flight loop's sink.
    pub fn tap(&self) -> StateTap {
        StateTap {
            tx: self.tx.clone(),
            counters: self.counters.clone(),
            size_known: false,
        }
    }

    /// After the flight (its sink closed): waits up to `timeout` for the last messages.
    pub fn finish(mut self, timeout: Duration) -> StateSummary {
        self.tx = None;
        let (done_tx, done_rx) = mpsc::channel();
        if let Some(worker) = self.worker.take() {
            std::thread::spawn(move || {
                let _ = done_tx.send(worker.join());
            });
        }
        let error = match done_rx.recv_timeout(timeout) {
            Ok(Ok(error)) => error,
            Ok(Err(_)) => Some("the state publisher's thread failed".into()),
            Err(_) => Some("the state publisher did not finish in time".into()),
        };
        let c = &self.counters;
        StateSummary {
            published: c.published.load(Ordering::Relaxed),
            dropped: c.dropped.load(Ordering::Relaxed),
            diagnostics: c.diagnostics.load(Ordering::Relaxed),
            error,
        }
    }
}

impl StateTap {
    fn offer(&mut self, item: Item) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => self.tx = None,
        }
    }
}

impl recorder::FlightTap for StateTap {
    fn image(&mut self, t_ns: u64, _frame_seq: u64, image: &CompressedImage) {
        // The frame's size, for the annotations, once; then only its arrival (for the rate).
        let size = if self.size_known {
            (0, 0)
        } else {
            match image::ImageReader::new(std::io::Cursor::new(&image.data))
                .with_guessed_format()
                .ok()
                .and_then(|r| r.into_dimensions().ok())
            {
                Some(size) => {
                    self.size_known = true;
                    size
                }
                None => (0, 0),
            }
        };
        self.offer(Item::Image(t_ns, size));
    }
    fn estimate(&mut self, _t_ns: u64, m: &CblEstimate) {
        self.offer(Item::Estimate(m.clone()));
    }
    fn command(&mut self, _t_ns: u64, m: &ControlCommand) {
        self.offer(Item::Command(m.clone()));
    }
    fn timing(&mut self, _t_ns: u64, m: &StageTiming) {
        self.offer(Item::Timing(m.clone()));
    }
    fn event(&mut self, _t_ns: u64, m: &FlightEvent) {
        self.offer(Item::Event(m.clone()));
    }
    fn end(&mut self) {
        self.tx = None;
    }
}

/// The publishing side: a node and its four publishers.
struct Graph {
    // Declared first: dropped before the node.
    estimates: Publisher<CblEstimate>,
    commands: Publisher<ControlCommand>,
    annotations: Publisher<ImageAnnotations>,
    diagnostics: Publisher<DiagnosticArray>,
    _node: ros2_client::Node,
}

/// What the diagnostics count over the last interval and in all.
#[derive(Default)]
struct Window {
    frames: u64,
    decisions: u64,
    latencies_ms: Vec<f64>,
}

impl Graph {
    fn join(options: &StateOptions) -> Result<Self> {
        let mut node = wire::node(&options.wire, "cbl_state")?;
        let qos = wire::command_qos();
        let estimate_topic = wire::topic(&node, ESTIMATE_TOPIC, ("cbl_msgs", "CblEstimate"), &qos)?;
        let command_topic =
            wire::topic(&node, COMMAND_TOPIC, ("cbl_msgs", "ControlCommand"), &qos)?;
        let annotations_topic = wire::topic(
            &node,
            ANNOTATIONS_TOPIC,
            ("foxglove_msgs", "ImageAnnotations"),
            &qos,
        )?;
        let diagnostics_topic = wire::topic(
            &node,
            DIAGNOSTICS_TOPIC,
            ("diagnostic_msgs", "DiagnosticArray"),
            &qos,
        )?;
        let err = |what: &str, e: &dyn std::fmt::Display| {
            Error::Wire(format!("cannot publish {what}: {e}"))
        };
        Ok(Self {
            estimates: node
                .create_publisher(&estimate_topic, Some(qos.clone()))
                .map_err(|e| err(ESTIMATE_TOPIC, &e))?,
            commands: node
                .create_publisher(&command_topic, Some(qos.clone()))
                .map_err(|e| err(COMMAND_TOPIC, &e))?,
            annotations: node
                .create_publisher(&annotations_topic, Some(qos.clone()))
                .map_err(|e| err(ANNOTATIONS_TOPIC, &e))?,
            diagnostics: node
                .create_publisher(&diagnostics_topic, Some(qos.clone()))
                .map_err(|e| err(DIAGNOSTICS_TOPIC, &e))?,
            _node: node,
        })
    }

    fn run(self, rx: Receiver<Item>, options: &StateOptions, counters: &Counters) {
        let mut size = (320.0, 180.0);
        let mut pending: Option<CblEstimate> = None;
        let mut window = Window::default();
        let mut lost_total = 0u64;
        let mut link = "ok";
        let mut last_action = Action::Hover;
        let mut last_frame_ns = 0u64;
        let mut next_diagnostics = Instant::now() + options.diagnostics_every;
        let mut interval_started = Instant::now();
        let published = |ok: bool| {
            if ok {
                counters.published.fetch_add(1, Ordering::Relaxed);
            }
        };
        loop {
            let item = rx.recv_timeout(Duration::from_millis(50));
            match item {
                Ok(Item::Image(t_ns, (w, h))) => {
                    window.frames += 1;
                    last_frame_ns = t_ns;
                    if w > 0 && h > 0 {
                        size = (f64::from(w), f64::from(h));
                    }
                }
                Ok(Item::Estimate(m)) => {
                    published(self.estimates.publish(m.clone()).is_ok());
                    pending = Some(m);
                }
                Ok(Item::Command(m)) => {
                    last_action = m.action;
                    if m.header.frame_id != GROUND_STATION_FRAME {
                        window.decisions += 1;
                    }
                    // The annotation carries the decision taken on its frame.
                    if let Some(estimate) = pending.take_if(|e| e.frame_seq == m.frame_seq) {
                        let drawn = cbl_annotations(
                            &estimate,
                            Some(m.action),
                            options.delta_theta_deg,
                            size,
                        );
                        published(self.annotations.publish(drawn).is_ok());
                    }
                    published(self.commands.publish(m).is_ok());
                }
                Ok(Item::Timing(m)) => {
                    if m.sent_ns >= 0 && m.capture_ns >= 0 {
                        window
                            .latencies_ms
                            .push((m.sent_ns - m.capture_ns) as f64 * 1e-6);
                    }
                }
                Ok(Item::Event(m)) => match m.kind {
                    EventKind::LinkLost => link = "lost",
                    EventKind::LinkRestored => link = "ok",
                    EventKind::FrameDropped => lost_total += 1,
                    EventKind::Warning if m.detail.contains("lost") => lost_total += 1,
                    _ => {}
                },
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if Instant::now() >= next_diagnostics {
                let seconds = interval_started.elapsed().as_secs_f64().max(1e-3);
                let status = diagnostics_status(
                    &window,
                    seconds,
                    lost_total,
                    link,
                    last_action,
                    &options.camera_topic,
                );
                let array = DiagnosticArray {
                    // On the flight clock: the newest frame's arrival.
                    header: Header::new(last_frame_ns, ""),
                    status: vec![status],
                };
                if self.diagnostics.publish(array).is_ok() {
                    counters.diagnostics.fetch_add(1, Ordering::Relaxed);
                    published(true);
                }
                window = Window::default();
                interval_started = Instant::now();
                next_diagnostics = Instant::now() + options.diagnostics_every;
            }
        }
    }
}

/// The navigator's status over an interval of `seconds`.
fn diagnostics_status(
    window: &Window,
    seconds: f64,
    lost_total: u64,
    link: &str,
    last_action: Action,
    camera_topic: &str,
) -> DiagnosticStatus {
    let mut latencies = window.latencies_ms.clone();
    latencies.sort_by(f64::total_cmp);
    let p50 = latencies.get(latencies.len() / 2).copied();
    let frame_rate = window.frames as f64 / seconds;
    let (level, message) = if link == "lost" {
        (2, "camera link lost".to_string())
    } else if window.frames == 0 {
        (1, "no camera frames".to_string())
    } else {
        (0, format!("flying: {}", last_action.name()))
    };
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    DiagnosticStatus {
        level,
        name: "cbl: navigator".into(),
        message,
        hardware_id: camera_topic.into(),
        values: vec![
            kv("frame_rate_hz", format!("{frame_rate:.2}")),
            kv(
                "decision_rate_hz",
                format!("{:.2}", window.decisions as f64 / seconds),
            ),
            kv(
                "latency_p50_ms",
                p50.map(|v| format!("{v:.1}")).unwrap_or_default(),
            ),
            kv("link", link.into()),
            kv("frames_lost", lost_total.to_string()),
            kv("last_action", last_action.name().into()),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagnostics_say_what_a_roboticist_looks_for() {
        let w = Window {
            frames: 30,
            decisions: 28,
            latencies_ms: vec![10.0, 12.0, 11.0],
        };
        let s = diagnostics_status(&w, 1.0, 2, "ok", Action::Forward, "/camera");
        assert_eq!(s.level, 0);
        let get = |k: &str| s.values.iter().find(|v| v.key == k).unwrap().value.clone();
        assert_eq!(get("frame_rate_hz"), "30.00");
        assert_eq!(get("decision_rate_hz"), "28.00");
        assert_eq!(get("latency_p50_ms"), "11.0");
        assert_eq!(get("frames_lost"), "2");
        let lost = diagnostics_status(&Window::default(), 1.0, 0, "lost", Action::Hover, "/c");
        assert_eq!(lost.level, 2);
    }
}
