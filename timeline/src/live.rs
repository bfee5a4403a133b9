//! The timeline while the flight flies: `cbl fly --rerun-connect URL` / `--rerun-serve ADDR`.
//!
//! A [`LiveTap`] sits on the flight loop's sink ([`recorder::TappedSink`]) and copies each
//! message into a bounded queue; a thread of its own logs them to a Rerun stream with the
//! entities and blueprint of [`crate::export`] (the run label is the flight file's stem, as
//! `cbl rerun FLIGHT.mcap` names it) and analyses the flight so far every second, logging each
//! failure window as soon as analysis finds it. The loop never waits: when the queue is full
//! the message is dropped for the viewer only and counted ([`LiveSummary`]); the flight file
//! is written by the sink the tap watches and is the same whether a viewer is there or not.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use analysis::{Flight, FlightBuilder, Thresholds};
use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use recorder::FlightTap;

use crate::{
    BAND, Error, Result, TRUTH, blueprint, cbl_segment, colour, entity, event_level, event_text,
    failure_log, rerun, rr, set_time, style,
};

/// Where the live stream goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LiveTarget {
    /// A running viewer or Rerun server: `rerun+http://HOST:PORT/proxy`.
    Connect(String),
    /// Host the gRPC server a viewer connects to (`rerun --connect rerun+http://ADDR/proxy`).
    Serve {
        /// Address to listen on (127.0.0.1 unless asked otherwise).
        bind: String,
        /// Port; 0 picks a free one.
        port: u16,
    },
}

/// How the live view runs.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Where it goes.
    pub target: LiveTarget,
    /// The run's label (entity names): the flight file's stem, as `cbl rerun` has it.
    pub label: String,
    /// The recording's name in the viewer.
    pub recording_name: String,
    /// The flight's metadata (the controller's thresholds for the guides and the analysis).
    pub metadata: FlightMetadata,
    /// Messages that may wait for the view's thread; more are dropped for the viewer.
    pub queue: usize,
    /// How much the server keeps for viewers that connect late (`Serve` only), bytes.
    pub server_memory_bytes: u64,
    /// How often the flight so far is analysed for failure windows (wall clock).
    pub analyse_every: Duration,
    /// `None` (live flights): the tap never waits, a full queue drops. `Some(w)` (replays,
    /// which have no clock to keep): the tap waits up to `w` for room, so a viewer that keeps
    /// up sees every message; the first time that is not enough, it drops from then on.
    pub wait_for_viewer: Option<Duration>,
}

impl LiveOptions {
    /// Defaults for `target` and `label`: a 1024-message queue, 512 MiB kept by a server, the
    /// flight analysed every second.
    pub fn new(target: LiveTarget, label: &str, metadata: FlightMetadata) -> Self {
        Self {
            target,
            label: label.to_string(),
            recording_name: label.to_string(),
            metadata,
            queue: 1024,
            server_memory_bytes: 512 << 20,
            analyse_every: Duration::from_secs(1),
            wait_for_viewer: None,
        }
    }
}

/// What the live view did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LiveSummary {
    /// Where it went (the URL a viewer connects to when serving).
    pub url: String,
    /// Messages logged to the stream.
    pub sent: u64,
    /// Messages dropped for the viewer (its queue was full); the flight file has them.
    pub dropped: u64,
    /// Of those, camera frames.
    pub images_dropped: u64,
    /// Failure windows marked while the flight flew.
    pub failures: u64,
    /// The viewer at the end: `delivered` or why not (never connected, went away).
    pub viewer: String,
}

enum Item {
    Image(u64, u64, CompressedImage),
    Estimate(u64, CblEstimate),
    Command(u64, ControlCommand),
    Timing(u64, StageTiming),
    Event(u64, FlightEvent),
    Truth(u64, TruthState),
}

#[derive(Default)]
struct Counters {
    /// Taken into the queue.
    queued: AtomicU64,
    /// Dropped at the queue.
    dropped: AtomicU64,
    images_dropped: AtomicU64,
    /// Logged to the stream by the view's thread.
    sent: AtomicU64,
    failures: AtomicU64,
}

/// The live view: a thread logging the flight to a Rerun stream. [`LiveView::tap`] is what
/// the flight loop's sink is given; [`LiveView::finish`] waits for the stream to be sent.
pub struct LiveView {
    tx: Option<SyncSender<Item>>,
    counters: Arc<Counters>,
    worker: Option<JoinHandle<Worked>>,
    url: String,
    /// The connection to the viewer (`Connect`), for its state.
    client: Option<Arc<rerun::sink::GrpcSink>>,
    wait: Option<Duration>,
}

/// The stream's sink: the SDK's gRPC client, shared so the view can ask how the connection
/// is (the SDK keeps the sink it is given to itself).
struct WatchedSink(Arc<rerun::sink::GrpcSink>);

impl rerun::sink::LogSink for WatchedSink {
    fn send(&self, msg: rerun::log::LogMsg) {
        self.0.send(msg)
    }
    fn flush_blocking(&self, timeout: Duration) -> Result<(), rerun::sink::SinkFlushError> {
        self.0.flush_blocking(timeout)
    }
    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        self.0.default_batcher_config()
    }
}

/// The flight loop's side of a [`LiveView`]: copies each message into the view's queue, or
/// drops it there when the queue is full. Never blocks.
pub struct LiveTap {
    tx: Option<SyncSender<Item>>,
    counters: Arc<Counters>,
    wait: Option<Duration>,
}

struct Worked {
    viewer: String,
}

impl LiveView {
    /// Opens the stream (binds the server, or starts connecting to the viewer: a viewer that
    /// is not there yet is no error) and starts the view's thread.
    pub fn start(options: LiveOptions) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new("cbl")
            .recording_name(options.recording_name.clone())
            .with_blueprint(blueprint());
        let (rec, url, client) = match &options.target {
            LiveTarget::Connect(url) => {
                let uri: rerun::external::re_uri::ProxyUri = url
                    .parse()
                    .map_err(|e| Error::Rerun(format!("{url}: not a Rerun proxy URL: {e}")))?;
                let client = Arc::new(rerun::sink::GrpcSink::new(uri));
                let sinks: Vec<Box<dyn rerun::sink::LogSink>> =
                    vec![Box::new(WatchedSink(client.clone()))];
                let rec = builder
                    .set_sinks(sinks)
                    .map_err(|e| Error::Rerun(format!("{url}: {e}")))?;
                (rec, url.clone(), Some(client))
            }
            LiveTarget::Serve { bind, port } => {
                // The SDK's server reports a port it cannot take only to its log: take it
                // here first, so a busy port is one clear error before the flight.
                let probe = std::net::TcpListener::bind((bind.as_str(), *port)).map_err(|e| {
                    Error::Rerun(format!("cannot serve the live view on {bind}:{port}: {e}"))
                })?;
                let port = probe.local_addr().map_err(rr)?.port();
                drop(probe);
                let server = rerun::ServerOptions {
                    memory_limit: rerun::MemoryLimit::from_bytes(options.server_memory_bytes),
                    ..Default::default()
                };
                let host = if bind.contains(':') {
                    format!("[{bind}]")
                } else {
                    bind.clone()
                };
                (
                    builder
                        .serve_grpc_opts(bind, port, server)
                        .map_err(|e| Error::Rerun(format!("serving on {bind}:{port}: {e}")))?,
                    format!("rerun+http://{host}:{port}/proxy"),
                    None,
                )
            }
        };
        let counters = Arc::new(Counters::default());
        let (tx, rx) = mpsc::sync_channel(options.queue.max(1));
        let view_counters = counters.clone();
        let wait = options.wait_for_viewer;
        let worker = std::thread::Builder::new()
            .name("cbl-live-view".into())
            .spawn(move || View::new(rec, options, view_counters).run(rx))
            .map_err(rr)?;
        Ok(Self {
            tx: Some(tx),
            counters,
            worker: Some(worker),
            url,
            client,
            wait,
        })
    }

    /// Where viewers find the stream.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// A tap for the flight loop's sink.
    pub fn tap(&self) -> LiveTap {
        LiveTap {
            tx: self.tx.clone(),
            counters: self.counters.clone(),
            wait: self.wait,
        }
    }

    /// Waits (at most `timeout` for the viewer) until what was queued is sent, and says what
    /// was. Call it after the flight's sink is closed (its tap is then gone).
    pub fn finish(mut self, timeout: Duration) -> LiveSummary {
        self.tx = None;
        let (tx, rx) = mpsc::channel();
        let worker = self.worker.take();
        // The view's thread ends when every tap is gone; it flushes with `timeout`.
        std::thread::spawn(move || {
            let _ = tx.send(worker.map(|w| w.join()));
        });
        // A viewer that never came, or went away, is not waited for.
        let patience = match self.client.as_ref().map(|c| c.status()) {
            None | Some(rerun::sink::GrpcSinkConnectionState::Connected) => {
                timeout + Duration::from_secs(1)
            }
            Some(_) => Duration::from_millis(500),
        };
        let viewer = match rx.recv_timeout(patience) {
            Ok(Some(Ok(w))) => w.viewer,
            Ok(Some(Err(_))) => "not delivered: the live view's thread failed".into(),
            // Still waiting on the stream: the SDK holds what the viewer has not taken.
            _ => match self.client.as_ref().map(|c| c.status()) {
                Some(rerun::sink::GrpcSinkConnectionState::Connecting { .. }) => {
                    format!("not delivered: no viewer at {} (never connected)", self.url)
                }
                Some(rerun::sink::GrpcSinkConnectionState::Disconnected(Err(e))) => {
                    format!("not delivered: the viewer went away ({e})")
                }
                Some(rerun::sink::GrpcSinkConnectionState::Disconnected(Ok(()))) => {
                    "not delivered: the viewer closed the connection".into()
                }
                _ => format!(
                    "not delivered within {} s: the viewer is too slow",
                    timeout.as_secs()
                ),
            },
        };
        let c = &self.counters;
        let sent = c.sent.load(Ordering::Relaxed);
        // Queued but never logged (the stream was stuck on its viewer): dropped too.
        let stranded = c.queued.load(Ordering::Relaxed).saturating_sub(sent);
        LiveSummary {
            url: self.url.clone(),
            sent,
            dropped: c.dropped.load(Ordering::Relaxed) + stranded,
            images_dropped: c.images_dropped.load(Ordering::Relaxed),
            failures: c.failures.load(Ordering::Relaxed),
            viewer,
        }
    }
}

impl LiveTap {
    fn offer(&mut self, item: Item) {
        let image = matches!(item, Item::Image(..));
        let Some(tx) = &self.tx else { return };
        let mut item = item;
        let deadline = self.wait.map(|w| Instant::now() + w);
        loop {
            match tx.try_send(item) {
                Ok(()) => {
                    self.counters.queued.fetch_add(1, Ordering::Relaxed);
                    return;
                }
                Err(TrySendError::Full(back)) => match deadline {
                    Some(d) if Instant::now() < d => {
                        item = back;
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    _ => {
                        // Waited once in vain: the viewer does not keep up; never wait again.
                        self.wait = None;
                        self.drop_one(image);
                        return;
                    }
                },
                Err(TrySendError::Disconnected(_)) => {
                    self.drop_one(image);
                    self.tx = None;
                    return;
                }
            }
        }
    }

    fn drop_one(&self, image: bool) {
        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        if image {
            self.counters.images_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl FlightTap for LiveTap {
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: &CompressedImage) {
        self.offer(Item::Image(t_ns, frame_seq, image.clone()));
    }
    fn estimate(&mut self, t_ns: u64, m: &CblEstimate) {
        self.offer(Item::Estimate(t_ns, m.clone()));
    }
    fn command(&mut self, t_ns: u64, m: &ControlCommand) {
        self.offer(Item::Command(t_ns, m.clone()));
    }
    fn timing(&mut self, t_ns: u64, m: &StageTiming) {
        self.offer(Item::Timing(t_ns, m.clone()));
    }
    fn event(&mut self, t_ns: u64, m: &FlightEvent) {
        self.offer(Item::Event(t_ns, m.clone()));
    }
    fn truth(&mut self, t_ns: u64, m: &TruthState) {
        self.offer(Item::Truth(t_ns, m.clone()));
    }
    fn end(&mut self) {
        self.tx = None;
    }
}

/// The view's thread: the stream, the flight so far, what was already logged.
struct View {
    rec: rerun::RecordingStream,
    options: LiveOptions,
    name: String,
    thresholds: Thresholds,
    builder: FlightBuilder,
    /// A flight with only the metadata: what the stage durations need of it.
    shell: Flight,
    start_ns: Option<u64>,
    last_frame: u64,
    size: Option<(f64, f64)>,
    last_action: Option<Action>,
    styled: BTreeSet<String>,
    marked: BTreeSet<(String, i64)>,
    counters: Arc<Counters>,
    last_analysis: Instant,
    new_since_analysis: bool,
}

impl View {
    fn new(rec: rerun::RecordingStream, options: LiveOptions, counters: Arc<Counters>) -> Self {
        let path = PathBuf::from(format!("{}.mcap", options.label));
        let mut shell = FlightBuilder::default().finish(&path, options.metadata.clone());
        shell.start_ns = 0;
        let thresholds = Thresholds::for_flight(&shell);
        Self {
            rec,
            name: entity(&options.label),
            thresholds,
            builder: FlightBuilder::default(),
            shell,
            start_ns: None,
            last_frame: 0,
            size: None,
            last_action: None,
            styled: BTreeSet::new(),
            marked: BTreeSet::new(),
            counters,
            last_analysis: Instant::now(),
            new_since_analysis: false,
            options,
        }
    }

    fn run(mut self, rx: Receiver<Item>) -> Worked {
        loop {
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(item) => {
                    // A message the SDK refuses is not retried; the rest go on.
                    let _ = self.log(item);
                    self.counters.sent.fetch_add(1, Ordering::Relaxed);
                    self.new_since_analysis = true;
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if self.new_since_analysis && self.last_analysis.elapsed() >= self.options.analyse_every
            {
                self.mark_failures();
            }
        }
        if self.new_since_analysis {
            self.mark_failures();
        }
        let viewer = match self.rec.flush_with_timeout(Duration::from_secs(5)) {
            Ok(()) => "delivered".to_string(),
            Err(e) => format!("not delivered: {e}"),
        };
        Worked { viewer }
    }

    fn secs(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    /// Sets the three timelines for frame `frame` captured at `capture_ns`.
    fn at(&mut self, frame: u64, capture_ns: u64) {
        if self.start_ns.is_none() {
            self.start_ns = Some(capture_ns);
        }
        self.last_frame = frame;
        let t = self.secs(capture_ns);
        set_time(&self.rec, frame, t, capture_ns);
    }

    fn style_once(&mut self, path: &str, name: &str, rgb: [u8; 3]) -> Result<()> {
        if self.styled.insert(path.to_string()) {
            style(&self.rec, path, name, rgb)?;
        }
        Ok(())
    }

    fn scalar(&mut self, path: &str, name: &str, rgb: [u8; 3], value: f64) -> Result<()> {
        self.style_once(path, name, rgb)?;
        self.rec
            .log(path, &rerun::Scalars::new([value]))
            .map_err(rr)
    }

    fn size(&self) -> (f64, f64) {
        self.size.unwrap_or((320.0, 180.0))
    }

    fn log(&mut self, item: Item) -> Result<()> {
        let rgb = colour(0);
        let label = self.options.label.clone();
        let name = self.name.clone();
        match item {
            Item::Image(t_ns, seq, image) => {
                let capture = image.header.stamp.as_ns();
                self.at(seq, capture);
                if self.size.is_none()
                    && let Ok((w, h)) = image::ImageReader::new(std::io::Cursor::new(&image.data))
                        .with_guessed_format()
                        .map_err(|e| e.to_string())
                        .and_then(|r| r.into_dimensions().map_err(|e| e.to_string()))
                {
                    self.size = Some((f64::from(w), f64::from(h)));
                }
                let media = if image.format.to_ascii_lowercase().contains("png") {
                    rerun::MediaType::PNG
                } else {
                    rerun::MediaType::JPEG
                };
                let result = self.rec.log(
                    "camera/image",
                    &rerun::EncodedImage::new(image.data.clone()).with_media_type(media),
                );
                let sequence = u32::try_from(seq).unwrap_or(u32::MAX);
                self.builder.push(t_ns, sequence, Message::Image(image));
                result.map_err(rr)
            }
            Item::Estimate(t_ns, m) => {
                let capture = m.header.stamp.as_ns();
                self.at(m.frame_seq, capture);
                let (width, height) = self.size();
                let d = if m.distance_evaluated {
                    m.distance
                } else {
                    0.5
                };
                if let Some(seg) = cbl_segment(m.angle_rad, d, width, height) {
                    self.rec
                        .log(
                            format!("camera/image/cbl/{name}"),
                            &rerun::LineStrips2D::new([seg])
                                .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
                                .with_radii([1.5f32])
                                .with_labels([format!(
                                    "{label} θ {:.1}°",
                                    m.angle_rad.to_degrees()
                                )]),
                        )
                        .map_err(rr)?;
                }
                let delta = self.thresholds.delta_theta_deg.to_radians();
                let guides: Vec<[[f32; 2]; 2]> = [
                    std::f64::consts::FRAC_PI_2 - delta,
                    std::f64::consts::FRAC_PI_2 + delta,
                ]
                .iter()
                .filter_map(|a| cbl_segment(*a, d, width, height))
                .collect();
                self.rec
                    .log(
                        "camera/image/cbl/band",
                        &rerun::LineStrips2D::new(guides)
                            .with_colors([rerun::Color::from_rgb(BAND[0], BAND[1], BAND[2])])
                            .with_radii([0.5f32]),
                    )
                    .map_err(rr)?;
                let (dt, dd) = (self.thresholds.delta_theta_deg, self.thresholds.delta_d);
                self.scalar(
                    &format!("plots/theta/{name}"),
                    &format!("θ {label}"),
                    rgb,
                    m.angle_rad.to_degrees(),
                )?;
                let grey = [160, 160, 160];
                self.scalar("plots/theta/band_high", "90° + δθ", grey, 90.0 + dt)?;
                self.scalar("plots/theta/band_low", "90° − δθ", grey, 90.0 - dt)?;
                if m.distance_evaluated {
                    self.scalar(
                        &format!("plots/d/{name}"),
                        &format!("d {label}"),
                        rgb,
                        m.distance,
                    )?;
                }
                self.scalar("plots/d/band_high", "0.5 + δd", grey, 0.5 + dd)?;
                self.scalar("plots/d/band_low", "0.5 − δd", grey, 0.5 - dd)?;
                let sequence = u32::try_from(m.frame_seq).unwrap_or(u32::MAX);
                self.builder.push(t_ns, sequence, Message::Estimate(m));
                Ok(())
            }
            Item::Truth(t_ns, m) => {
                let capture = m.header.stamp.as_ns();
                self.at(m.frame_seq, capture);
                let (width, height) = self.size();
                if let Some(seg) = cbl_segment(m.angle_rad, m.distance, width, height) {
                    self.rec
                        .log(
                            "camera/image/cbl/truth",
                            &rerun::LineStrips2D::new([seg])
                                .with_colors([rerun::Color::from_rgb(TRUTH[0], TRUTH[1], TRUTH[2])])
                                .with_radii([1.0f32]),
                        )
                        .map_err(rr)?;
                }
                let dark = [90, 90, 90];
                let wall = [230, 230, 230];
                self.scalar(
                    "plots/theta/truth",
                    "θ truth",
                    dark,
                    m.angle_rad.to_degrees(),
                )?;
                self.scalar("plots/d/truth", "d truth", dark, m.distance)?;
                self.scalar("plots/lateral/y", "y (truth), m, > 0 left", rgb, m.y_m)?;
                self.scalar(
                    "plots/lateral/yaw",
                    "yaw (truth), rad, > 0 left",
                    [255, 193, 7],
                    m.yaw_rad,
                )?;
                let half = m.corridor_width_m / 2.0;
                self.scalar("plots/lateral/left_wall", "left wall", wall, half)?;
                self.scalar("plots/lateral/right_wall", "right wall", wall, -half)?;
                let sequence = u32::try_from(m.frame_seq).unwrap_or(u32::MAX);
                self.builder.push(t_ns, sequence, Message::Truth(m));
                Ok(())
            }
            Item::Command(t_ns, m) => {
                let capture = self
                    .builder
                    .frame(m.frame_seq)
                    .and_then(|f| f.capture_ns)
                    .unwrap_or(m.header.stamp.as_ns());
                self.at(m.frame_seq, capture);
                let code = Action::ALL.iter().position(|a| *a == m.action).unwrap_or(0) as f64;
                self.scalar(
                    &format!("plots/action/{name}"),
                    &format!("action {label} (0 HOVER … 6 LAND)"),
                    rgb,
                    code,
                )?;
                if self.last_action != Some(m.action) {
                    self.last_action = Some(m.action);
                    let station = if m.header.frame_id == GROUND_STATION_FRAME {
                        " (ground station)"
                    } else {
                        ""
                    };
                    self.rec
                        .log(
                            "log/commands",
                            &rerun::TextLog::new(format!("{label}: {}{station}", m.action.name()))
                                .with_level(rerun::TextLogLevel::DEBUG),
                        )
                        .map_err(rr)?;
                }
                let sequence = u32::try_from(m.frame_seq).unwrap_or(u32::MAX);
                self.builder.push(t_ns, sequence, Message::Command(m));
                Ok(())
            }
            Item::Timing(t_ns, m) => {
                let seq = m.frame_seq;
                let sequence = u32::try_from(seq).unwrap_or(u32::MAX);
                self.builder.push(t_ns, sequence, Message::Timing(m));
                let Some(frame) = self.builder.frame(seq).cloned() else {
                    return Ok(());
                };
                let Some(capture) = frame.capture_ns else {
                    return Ok(());
                };
                self.at(seq, capture);
                let durations = analysis::stage_durations_ms(&self.shell, &frame);
                for (stage, v) in analysis::STAGES.iter().zip(durations) {
                    let stage = stage.trim_end_matches("_ms");
                    if stage == "send" {
                        continue;
                    }
                    if let Some(v) = v {
                        self.scalar(
                            &format!("plots/latency/{name}/{stage}"),
                            &format!("{stage} {label}"),
                            rgb,
                            v,
                        )?;
                    }
                }
                Ok(())
            }
            Item::Event(t_ns, m) => {
                if m.kind == EventKind::Takeoff && self.start_ns.is_none() {
                    self.start_ns = Some(t_ns);
                }
                let frame = if m.has_frame_seq {
                    m.frame_seq
                } else {
                    self.last_frame
                };
                let t = self.secs(t_ns);
                self.rec.set_time_sequence("frame", frame as i64);
                self.rec.set_duration_secs("flight_time", t);
                self.rec
                    .set_timestamp_nanos_since_epoch("capture", t_ns as i64);
                self.rec
                    .log(
                        "log/events",
                        &rerun::TextLog::new(event_text(&label, m.kind, &m.detail))
                            .with_level(event_level(m.kind)),
                    )
                    .map_err(rr)?;
                self.builder.push(t_ns, 0, Message::Event(m));
                Ok(())
            }
        }
    }

    /// Analyses the flight so far and marks the failure windows not marked yet.
    fn mark_failures(&mut self) {
        self.last_analysis = Instant::now();
        self.new_since_analysis = false;
        let flight = self.builder.snapshot(
            Path::new(&format!("{}.mcap", self.options.label)),
            self.options.metadata.clone(),
        );
        if flight.frames.iter().all(|f| f.estimate.is_none()) {
            return;
        }
        let Ok(metrics) = analysis::analyze(&flight, &self.thresholds) else {
            return;
        };
        let label = self.options.label.clone();
        for w in &metrics.failures {
            let key = (w.kind.clone(), (w.start_s * 1e3).round() as i64);
            if self.marked.contains(&key) {
                continue;
            }
            let frame = flight
                .frames
                .iter()
                .find(|f| {
                    f.capture_ns.is_some_and(|c| {
                        c.saturating_sub(flight.start_ns) as f64 * 1e-9 >= w.start_s
                    })
                })
                .map(|f| f.frame_seq)
                .unwrap_or(0);
            self.rec.set_time_sequence("frame", frame as i64);
            self.rec.set_duration_secs("flight_time", w.start_s);
            self.rec.set_timestamp_nanos_since_epoch(
                "capture",
                (flight.start_ns as f64 + w.start_s * 1e9) as i64,
            );
            if self.rec.log("log/events", &failure_log(&label, w)).is_ok() {
                self.marked.insert(key);
                self.counters.failures.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64) -> CompressedImage {
        CompressedImage {
            header: Header::new(1_000_000_000 + seq * 33_000_000, "camera"),
            format: "jpeg".into(),
            data: vec![0xff; 20_000],
        }
    }

    #[test]
    fn a_full_queue_drops_for_the_viewer_and_counts_it_without_waiting() {
        // Nothing listens on port 1: the stream never connects and soon stops taking messages.
        let mut options = LiveOptions::new(
            LiveTarget::Connect("rerun+http://127.0.0.1:1/proxy".into()),
            "t",
            FlightMetadata::default(),
        );
        options.queue = 4;
        let view = LiveView::start(options).unwrap();
        let mut tap = view.tap();
        let started = Instant::now();
        for seq in 0..2_000 {
            tap.image(seq * 33_000_000, seq, &frame(seq));
        }
        // The loop's side never waited on the viewer.
        assert!(
            started.elapsed() < Duration::from_secs(2),
            "{:?}",
            started.elapsed()
        );
        tap.end();
        drop(tap);
        let summary = view.finish(Duration::from_secs(1));
        assert!(summary.dropped > 0, "{summary:?}");
        assert_eq!(summary.dropped, summary.images_dropped);
        assert_eq!(summary.sent + summary.dropped, 2_000, "{summary:?}");
        assert!(summary.viewer.starts_with("not delivered"), "{summary:?}");
    }

    #[test]
    fn a_busy_port_is_one_error_before_the_flight() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = taken.local_addr().unwrap().port();
        let options = LiveOptions::new(
            LiveTarget::Serve {
                bind: "127.0.0.1".into(),
                port,
            },
            "t",
            FlightMetadata::default(),
        );
        let Err(e) = LiveView::start(options) else {
            panic!("a busy port was taken")
        };
        assert!(
            e.to_string()
                .contains(&format!("cannot serve the live view on 127.0.0.1:{port}")),
            "{e}"
        );
    }
}
