//! Where frames come from: the simulator (closed loop), a ROS 2 bag or a folder of images
//! (open loop: commands are recorded, not applied).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use flightlog::FlightLog;
use flightlog::messages::{self, CompressedImage, Header, TruthState};
use flightlog::metadata::FlightInfo;
use image::RgbImage;
use pilot::Decision;
use sim::{Contact, JpegEncoder, Setpoint, SimConfig, Simulation};

use crate::sim_record::SimSetup;
use crate::speculate::{Making, Speculator};
use crate::{Error, Result};

/// A frame as the ground station receives it.
#[derive(Debug, Clone)]
pub struct SourceFrame {
    /// Frame number, from 0.
    pub seq: u64,
    /// When the camera took it, flight clock ns.
    pub capture_ns: u64,
    /// When it reached the ground station, flight clock ns.
    pub arrival_ns: u64,
    /// The compressed bytes, as they will be logged and decoded by the pilot.
    pub data: Vec<u8>,
    /// `jpeg` or `png`.
    pub format: String,
    /// Ground truth, when the source knows it.
    pub truth: Option<TruthState>,
    /// The models' inputs made from `data` ahead of time by the pilot's own preprocessing
    /// ([`SimSource::speculate`]); `None`: the pilot decodes `data` itself.
    pub prepared: Option<pilot::PreparedFrame>,
}

/// What the vehicle is doing, for closed-loop sources.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceStatus {
    /// Flying (or open loop).
    Flying,
    /// Touched a wall.
    Crashed(String),
    /// Reached the end region of the corridor.
    EndOfCorridor,
    /// Landed by someone else (a shadow flight saw the land on the vehicle's land topic).
    Landed(String),
}

/// A source of frames.
pub trait Source {
    /// The `cbl.flight` fields this source knows (source, vehicle, corridor, seed).
    fn describe(&self) -> FlightInfo;
    /// The next frame in arrival order, or `None` at the end.
    fn next_frame(&mut self) -> Result<Option<SourceFrame>>;
    /// Whether commands act on the vehicle.
    fn closed_loop(&self) -> bool {
        false
    }
    /// A decision sent at `sent_ns` (closed-loop sources act on it).
    fn send(&mut self, _sent_ns: u64, _decision: &Decision) {}
    /// The vehicle's state after the last frame.
    fn status(&self) -> SourceStatus {
        SourceStatus::Flying
    }
    /// Distance flown along the corridor so far, m (when known).
    fn distance_flown_m(&self) -> Option<f64> {
        None
    }
    /// For a recorded flight: whether it went on until the time limit (its frames stop short
    /// of it, so the loop ends with TIMEOUT at the limit rather than SOURCE_ENDED).
    fn ran_to_time_limit(&self) -> bool {
        false
    }
    /// Asks the source to deliver frames without their bytes and make them only for the frames
    /// the pilot processes ([`Source::materialize`]); returns whether it will. Used when frame
    /// images are not recorded.
    fn images_on_demand(&mut self) -> bool {
        false
    }
    /// Fills in the bytes of a frame delivered without them (a no-op for a frame that has
    /// them).
    fn materialize(&mut self, _frame: &mut SourceFrame) -> Result<()> {
        Ok(())
    }
    /// The pilot starts on frame `seq` at `start_ns` and will be done at one of `done_ns`
    /// (the likelier first; the loop knows only after the angle network whether the distance
    /// network runs). A source that makes images on demand may make the frame the pilot will
    /// take next meanwhile, on another thread. Nothing the loop sees may change by it.
    fn busy_until(&mut self, _seq: u64, _start_ns: u64, _done_ns: &[u64]) {}
    /// Damage the source met and read past since the last call (a corrupt chunk of a bag, a
    /// frame that does not decode), one line each naming the place; the loop logs each as a
    /// WARNING event and the flight goes on.
    fn take_damage(&mut self) -> Vec<String> {
        Vec::new()
    }
    /// Events the source saw since the last call, stamped on the flight clock: a live link
    /// lost (`LINK_LOST`) and restored (`LINK_RESTORED`), a land the source sent itself. The
    /// loop logs each as it is.
    fn take_events(&mut self) -> Vec<messages::FlightEvent> {
        Vec::new()
    }
    /// Whether frames arrive on their own time (a camera on a wire) rather than being read
    /// ahead: the loop then never waits for the next frame while the pilot has a decision to
    /// send. A live source stamps frames on its flight clock ([`Source::now_ns`]).
    fn live(&self) -> bool {
        false
    }
    /// A live source's next frame if one has already arrived (`Ok(None)`: none yet), without
    /// waiting; `next_frame` waits.
    fn arrived_frame(&mut self) -> Result<Option<SourceFrame>> {
        self.next_frame()
    }
    /// A live source's flight clock now, ns (the time a frame taken now starts being
    /// processed).
    fn now_ns(&self) -> u64 {
        0
    }
    /// Whether this flight is a shadow: another navigator flies the vehicle, decisions are
    /// recorded and never sent, and a LAND decided here does not end the flight (the
    /// vehicle's own ending does).
    fn shadow(&self) -> bool {
        false
    }
    /// A shadow's view of what the vehicle really flew since the last call, stamped on the
    /// flight clock; the loop records each on `/cbl/flown_command`.
    fn take_flown(&mut self) -> Vec<messages::FlownCommand> {
        Vec::new()
    }
    /// Commands the source sent the vehicle on its own since the last call, not decided on a
    /// frame (a live link's hover when the camera goes silent, its land when the camera stays
    /// silent), stamped on the flight clock with `header.frame_id`
    /// [`messages::GROUND_STATION_FRAME`]; the loop records each on `/cbl/command`.
    fn take_commands(&mut self) -> Vec<messages::ControlCommand> {
        Vec::new()
    }
    /// The flight ends without the vehicle having landed, crashed or arrived (a time limit, a
    /// signal, an error, a silent camera): a live source tells it to land, once, and keeps that
    /// command for [`Source::take_commands`]. Nothing for other sources.
    fn end_flight(&mut self) {}
    /// A live vehicle told to land that did not confirm it (a land service that refused, timed
    /// out or is absent): what was asked and what came back. `None` for every other source.
    fn left_flying(&self) -> Option<String> {
        None
    }
    /// A live link's frame counts, for a loss rate while it flies (`None`: not a link).
    fn link_loss(&self) -> Option<std::sync::Arc<LinkLoss>> {
        None
    }
}

/// A live link's frame counts, shared with whoever reports them while it flies (`cbl fly`
/// prints the loss rate once per interval): frames taken, and frames lost before they were
/// taken (gaps in the publisher's sequence numbers).
#[derive(Debug, Default)]
pub struct LinkLoss {
    received: AtomicU64,
    lost: AtomicU64,
    gaps: AtomicU64,
}

/// A [`LinkLoss`] read at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// Frames taken.
    pub received: u64,
    /// Frames lost before they were taken.
    pub lost: u64,
    /// Gaps the lost frames came in.
    pub gaps: u64,
}

impl LinkLoss {
    /// A frame was taken.
    pub fn received(&self) {
        self.received.fetch_add(1, Ordering::Relaxed);
    }

    /// `n` frames were lost in one gap.
    pub fn lost(&self, n: u64) {
        self.lost.fetch_add(n, Ordering::Relaxed);
        self.gaps.fetch_add(1, Ordering::Relaxed);
    }

    /// The counts now.
    pub fn counts(&self) -> LinkCounts {
        LinkCounts {
            received: self.received.load(Ordering::Relaxed),
            lost: self.lost.load(Ordering::Relaxed),
            gaps: self.gaps.load(Ordering::Relaxed),
        }
    }
}

impl LinkCounts {
    /// What happened since `earlier`.
    pub fn since(self, earlier: LinkCounts) -> LinkCounts {
        LinkCounts {
            received: self.received.saturating_sub(earlier.received),
            lost: self.lost.saturating_sub(earlier.lost),
            gaps: self.gaps.saturating_sub(earlier.gaps),
        }
    }

    /// Lost frames as a share of those published (taken + lost), in [0, 1].
    pub fn loss_rate(self) -> f64 {
        let published = self.received + self.lost;
        if published == 0 {
            0.0
        } else {
            self.lost as f64 / published as f64
        }
    }
}

/// JPEG bytes of an RGB frame, with the default encoder.
pub fn encode_jpeg(image: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    encode_jpeg_with(JpegEncoder::default(), image, quality)
}

/// JPEG bytes of an RGB frame, with `encoder`.
fn encode_jpeg_with(encoder: JpegEncoder, image: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    encoder
        .encode(image, quality)
        .map_err(|e| Error::Source(format!("JPEG encoding ({encoder}) failed: {e}")))
}

/// The simulator, closed loop.
pub struct SimSource {
    sim: Simulation,
    corridor_name: String,
    jpeg_quality: u8,
    jpeg_encoder: JpegEncoder,
    start_x_m: f64,
    last_x_m: f64,
    on_demand: bool,
    /// Wall contact at the last frame delivered (the simulation may have captured further).
    contact: Contact,
    /// Frames captured ahead of the loop, with their wall contact, not delivered yet.
    ahead: VecDeque<(SourceFrame, Contact)>,
    /// Frames captured and not yet processed or passed over: (seq, arrival, pose).
    recent: VecDeque<(u64, u64, sim::Pose)>,
    /// The second thread that makes the likely next frame ([`SimSource::speculate`]).
    speculator: Option<Speculator>,
    /// Frames made on demand: (taken from the second thread, made here).
    made: (u64, u64),
}

impl SimSource {
    /// A simulated flight (frames made with the default JPEG encoder); `corridor_name`
    /// describes the corridor in the metadata.
    pub fn new(config: SimConfig, corridor_name: String, jpeg_quality: u8) -> Self {
        let start_x_m = config.start.x_m;
        Self {
            sim: Simulation::new(config),
            corridor_name,
            jpeg_quality,
            jpeg_encoder: JpegEncoder::default(),
            start_x_m,
            last_x_m: start_x_m,
            on_demand: false,
            contact: Contact::Clear,
            ahead: VecDeque::new(),
            recent: VecDeque::new(),
            speculator: None,
            made: (0, 0),
        }
    }

    /// The simulation of a [`SimSetup`] (what `cbl.sim` records).
    pub fn from_setup(setup: &SimSetup) -> Self {
        Self {
            jpeg_encoder: setup.jpeg_encoder,
            ..Self::new(
                setup.config.clone(),
                setup.corridor_name(),
                setup.jpeg_quality,
            )
        }
    }

    /// The simulation.
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// Makes the frame the pilot will likely take next on a second thread while the pilot
    /// works (rendered, encoded and, with `preparer`, made into the models' inputs), when
    /// images are made on demand and the loop says how long the pilot is busy (virtual time).
    /// The flight does not change by a byte; it pays where a core is free.
    pub fn speculate(&mut self, preparer: Option<pilot::Preparer>) {
        self.speculator = Some(Speculator::start(Making {
            renderer: self.sim.renderer(),
            camera: self.sim.config().camera,
            encoder: self.jpeg_encoder,
            quality: self.jpeg_quality,
            preparer,
        }));
    }

    /// Of the frames made on demand, how many came from the second thread and how many were
    /// made on the loop's thread (a guess that was wrong, or no second thread).
    pub fn made_ahead(&self) -> (u64, u64) {
        self.made
    }

    /// Captures the next frame (without its bytes when they are made on demand).
    fn capture(&mut self) -> Result<(SourceFrame, Contact)> {
        let (seq, capture_ns, arrival_ns, sim_truth) = self.sim.capture_unrendered();
        let data = if self.on_demand {
            Vec::new()
        } else {
            let image = self.sim.render(&sim_truth.state.pose, seq);
            encode_jpeg_with(self.jpeg_encoder, &image, self.jpeg_quality)?
        };
        let config = self.sim.config();
        let state = sim_truth.state;
        let (vx, vy) = state.velocity_mps();
        let labels = sim_truth.labels;
        let truth = TruthState {
            header: Header::new(capture_ns, "corridor"),
            frame_seq: seq,
            x_m: state.pose.x_m,
            y_m: state.pose.y_m,
            z_m: config.camera.height_m,
            yaw_rad: state.pose.yaw_rad,
            vx_mps: vx,
            vy_mps: vy,
            yaw_rate_radps: state.yaw_rate_radps,
            corridor_width_m: config.corridor.width_m,
            corridor_length_m: config.corridor.length_m,
            angle_rad: labels.map(|l| l.angle_rad).unwrap_or(f64::NAN),
            distance: labels.map(|l| l.distance).unwrap_or(f64::NAN),
        };
        if self.speculator.is_some() {
            self.recent.push_back((seq, arrival_ns, state.pose));
        }
        Ok((
            SourceFrame {
                seq,
                capture_ns,
                arrival_ns,
                data,
                format: "jpeg".into(),
                truth: Some(truth),
                prepared: None,
            },
            sim_truth.contact,
        ))
    }
}

impl Source for SimSource {
    fn describe(&self) -> FlightInfo {
        let config = self.sim.config();
        FlightInfo {
            source: "sim".into(),
            vehicle: "sim-ardrone".into(),
            corridor: self.corridor_name.clone(),
            seed: config.seed.to_string(),
            start_time_ns: config.start_ns,
            ..FlightInfo::default()
        }
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>> {
        let (frame, contact) = match self.ahead.pop_front() {
            Some(captured) => captured,
            None => self.capture()?,
        };
        self.contact = contact;
        if let Some(truth) = &frame.truth {
            self.last_x_m = truth.x_m;
        }
        Ok(Some(frame))
    }

    fn images_on_demand(&mut self) -> bool {
        self.on_demand = true;
        true
    }

    fn materialize(&mut self, frame: &mut SourceFrame) -> Result<()> {
        if !frame.data.is_empty() {
            return Ok(());
        }
        let Some(truth) = &frame.truth else {
            return Ok(());
        };
        let pose = sim::Pose {
            x_m: truth.x_m,
            y_m: truth.y_m,
            yaw_rad: truth.yaw_rad,
        };
        self.recent.retain(|(seq, _, _)| *seq > frame.seq);
        if let Some(made) = self.speculator.as_mut().and_then(|s| s.take(frame.seq)) {
            frame.data = made.data.map_err(Error::Source)?;
            frame.prepared = made.prepared;
            self.made.0 += 1;
            return Ok(());
        }
        self.made.1 += 1;
        let image = self.sim.render(&pose, frame.seq);
        frame.data = encode_jpeg_with(self.jpeg_encoder, &image, self.jpeg_quality)?;
        Ok(())
    }

    fn busy_until(&mut self, seq: u64, start_ns: u64, done_ns: &[u64]) {
        if !self.on_demand || self.speculator.is_none() {
            return;
        }
        let Some(&latest) = done_ns.iter().max() else {
            return;
        };
        // Frames captured before the earliest effect of a command sent from now on cannot
        // depend on it: capture them now (in order, as the loop would later) until a frame
        // arriving at or after the pilot is done is known.
        let horizon = self.sim.command_effect_ns(start_ns);
        while self
            .recent
            .back()
            .is_none_or(|(_, arrival, _)| *arrival < latest)
            && self.sim.next_capture_ns() < horizon
        {
            match self.capture() {
                Ok(captured) => self.ahead.push_back(captured),
                Err(_) => break,
            }
        }
        self.recent.retain(|(s, _, _)| *s > seq);
        // The loop takes next the newest frame that arrived before the pilot was done, else
        // the first that arrives after; made for the likelier time only (a second guess would
        // cost a core that a second flight may be using).
        let done = done_ns.first().copied().unwrap_or(latest);
        let before = self.recent.iter().rev().find(|(_, a, _)| *a < done);
        let next = before.or_else(|| self.recent.iter().find(|(_, a, _)| *a >= done));
        if let (Some(&(s, _, pose)), Some(speculator)) = (next, &mut self.speculator) {
            speculator.submit(s, pose);
        }
    }

    fn closed_loop(&self) -> bool {
        true
    }

    fn send(&mut self, sent_ns: u64, decision: &Decision) {
        if decision.action == messages::Action::Land {
            self.sim.send_land(sent_ns);
        } else {
            self.sim.send_command(
                sent_ns,
                Setpoint {
                    pitch: decision.pitch,
                    roll: decision.roll,
                    yaw: decision.yaw,
                },
            );
        }
    }

    fn status(&self) -> SourceStatus {
        match self.contact {
            Contact::Clear => SourceStatus::Flying,
            Contact::EndRegion => SourceStatus::EndOfCorridor,
            Contact::LeftWall => SourceStatus::Crashed("touched the left wall".into()),
            Contact::RightWall => SourceStatus::Crashed("touched the right wall".into()),
            Contact::FrontWall => SourceStatus::Crashed("touched the front wall".into()),
        }
    }

    fn distance_flown_m(&self) -> Option<f64> {
        Some(self.last_x_m - self.start_x_m)
    }
}

/// Camera frames from a ROS 2 bag (MCAP), replayed as if live: capture time from the message
/// header (log time if the header is empty), arrival at the message's log time.
pub struct BagSource {
    path: PathBuf,
    topic: String,
    schema: String,
    messages: flightlog::Messages,
    seq: u64,
    jpeg_quality: u8,
    damage: Vec<String>,
}

impl BagSource {
    /// Opens `path` and checks that `topic` holds `sensor_msgs/msg/CompressedImage` or
    /// `sensor_msgs/msg/Image`.
    pub fn open(path: &Path, topic: &str, jpeg_quality: u8) -> Result<Self> {
        let log = FlightLog::open(path)?;
        let Some(channel) = log.channel_by_topic(topic) else {
            let topics: Vec<&str> = log.channels().values().map(|c| c.topic.as_str()).collect();
            let has = match (topics.is_empty(), log.integrity()) {
                (true, flightlog::Integrity::Truncated { offset, reason, .. }) => {
                    format!("it is truncated at byte {offset} before any channel: {reason}")
                }
                (true, _) => "it has no channels".to_string(),
                (false, _) => format!("it has {topics:?}"),
            };
            return Err(Error::Source(format!(
                "{}: no topic {topic} ({has})",
                path.display()
            )));
        };
        let schema = channel.schema_name.clone();
        if schema != "sensor_msgs/msg/CompressedImage" && schema != "sensor_msgs/msg/Image" {
            return Err(Error::Source(format!(
                "{}: topic {topic} holds {schema:?}; sensor_msgs/msg/CompressedImage or sensor_msgs/msg/Image expected",
                path.display()
            )));
        }
        if channel.message_encoding != "cdr" {
            return Err(Error::Source(format!(
                "{}: topic {topic} is {:?}-encoded; ROS 2 CDR expected",
                path.display(),
                channel.message_encoding
            )));
        }
        let messages = log.messages(Some(&[topic]))?;
        // Damage known from opening is the flight's first warning: a cut-off bag loses the
        // frames after the cut, as a damaged chunk loses its own.
        let mut damage: Vec<String> = log
            .problems()
            .iter()
            .filter(|p| p.kind != flightlog::ProblemKind::SchemaMismatch)
            .map(|p| format!("{}: {p}", path.display()))
            .collect();
        if let flightlog::Integrity::Truncated { offset, reason, .. } = log.integrity() {
            damage.push(format!(
                "{}: truncated at byte {offset} of {} ({reason}); frames after it are lost",
                path.display(),
                log.file_len()
            ));
        }
        Ok(Self {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            schema,
            messages,
            seq: 0,
            jpeg_quality,
            damage,
        })
    }
}

/// RGB pixels of a `sensor_msgs/msg/Image` in rgb8, bgr8, rgba8, bgra8 or mono8.
fn raw_to_rgb(image: &messages::Image) -> std::result::Result<RgbImage, String> {
    let (w, h) = (image.width as usize, image.height as usize);
    let channels = match image.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono8" | "8UC1" => 1,
        other => {
            return Err(format!(
                "pixel encoding {other:?} is not supported (rgb8, bgr8, rgba8, bgra8, mono8)"
            ));
        }
    };
    let step = image.step as usize;
    let row_bytes = w.saturating_mul(channels);
    // Checked: the sizes come from the bag, and must be covered by the bytes it really holds.
    let needed = h
        .checked_sub(1)
        .and_then(|rows| step.checked_mul(rows))
        .and_then(|n| n.checked_add(row_bytes));
    if w == 0 || h == 0 || step < row_bytes || needed.is_none_or(|n| image.data.len() < n) {
        return Err(format!(
            "{}x{} {} image with {} bytes (step {step}) is inconsistent",
            w,
            h,
            image.encoding,
            image.data.len()
        ));
    }
    let mut rgb = Vec::with_capacity(w.saturating_mul(h).saturating_mul(3));
    for row in 0..h {
        let start = row.saturating_mul(step);
        let Some(line) = image.data.get(start..start.saturating_add(row_bytes)) else {
            return Err("image rows overrun its data".to_string());
        };
        for px in line.chunks_exact(channels) {
            let [r, g, b] = match (image.encoding.as_str(), px) {
                ("bgr8" | "bgra8", [b, g, r, ..]) => [*r, *g, *b],
                (_, [r, g, b, ..]) => [*r, *g, *b],
                (_, [v]) => [*v, *v, *v],
                _ => [0, 0, 0],
            };
            rgb.extend_from_slice(&[r, g, b]);
        }
    }
    RgbImage::from_raw(w as u32, h as u32, rgb)
        .ok_or_else(|| "image buffer size mismatch".to_string())
}

impl Source for BagSource {
    fn describe(&self) -> FlightInfo {
        FlightInfo {
            source: format!("ros2-bag:{}#{}", self.path.display(), self.topic),
            vehicle: "unknown (open loop)".into(),
            ..FlightInfo::default()
        }
    }

    fn take_damage(&mut self) -> Vec<String> {
        std::mem::take(&mut self.damage)
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>> {
        while let Some(item) = self.messages.next() {
            let raw = match item {
                Ok(raw) => raw,
                // A damaged chunk: its frames are lost, the bag goes on after it.
                Err(flightlog::Error::At { offset, what, .. }) => {
                    self.damage
                        .push(format!("{}: byte {offset}: {what}", self.path.display()));
                    continue;
                }
                Err(other) => return Err(other.into()),
            };
            let place = || {
                format!(
                    "{}: {} message {} (log time {} ns)",
                    self.path.display(),
                    self.topic,
                    raw.sequence,
                    raw.log_time_ns
                )
            };
            let decoded = if self.schema == "sensor_msgs/msg/CompressedImage" {
                messages::decode::<CompressedImage>(&raw.data)
                    .map_err(|e| e.to_string())
                    .map(|m| {
                        let format = if m.format.to_ascii_lowercase().contains("png") {
                            "png"
                        } else {
                            "jpeg"
                        };
                        (m.header, m.data, format.to_string())
                    })
            } else {
                messages::decode::<messages::Image>(&raw.data)
                    .map_err(|e| e.to_string())
                    .and_then(|m| {
                        let rgb = raw_to_rgb(&m)?;
                        let jpeg =
                            encode_jpeg(&rgb, self.jpeg_quality).map_err(|e| e.to_string())?;
                        Ok((m.header, jpeg, "jpeg".to_string()))
                    })
            };
            // A message that is not a usable frame is data about the bag, not the end of it.
            let (header, data, format) = match decoded {
                Ok(frame) => frame,
                Err(why) => {
                    self.damage.push(format!("{}: {why}; skipped", place()));
                    continue;
                }
            };
            let stamp = header.stamp.as_ns();
            let capture_ns = if stamp == 0 {
                raw.log_time_ns
            } else {
                stamp.min(raw.log_time_ns)
            };
            let seq = self.seq;
            self.seq += 1;
            return Ok(Some(SourceFrame {
                seq,
                capture_ns,
                arrival_ns: raw.log_time_ns,
                data,
                format,
                truth: None,
                prepared: None,
            }));
        }
        Ok(None)
    }
}

/// Frames from a folder of JPEG/PNG files, in name order. Times come from a `timestamps.csv`
/// (`file,timestamp_ns`) in the folder, or from file names that are nanosecond timestamps, or
/// else from the frame rate.
pub struct FolderSource {
    dir: PathBuf,
    files: Vec<(PathBuf, u64)>,
    next: usize,
}

impl FolderSource {
    /// Lists `dir`; `fps` and `start_ns` time the frames when no timestamps are given.
    pub fn open(dir: &Path, fps: f64, start_ns: u64) -> Result<Self> {
        let entries =
            std::fs::read_dir(dir).map_err(|e| Error::Source(format!("{}: {e}", dir.display())))?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png")
                })
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(Error::Source(format!(
                "{}: no .jpg or .png images",
                dir.display()
            )));
        }
        let csv = dir.join("timestamps.csv");
        let stamps: Vec<u64> = if csv.is_file() {
            let text = std::fs::read_to_string(&csv)
                .map_err(|e| Error::Source(format!("{}: {e}", csv.display())))?;
            let mut map = std::collections::BTreeMap::new();
            for (i, line) in text.lines().enumerate() {
                let fields: Vec<&str> = line.split(',').map(str::trim).collect();
                match fields.as_slice() {
                    [name, stamp] => match stamp.parse::<u64>() {
                        Ok(ns) => {
                            map.insert(name.to_string(), ns);
                        }
                        Err(_) if i == 0 => {} // header line
                        Err(_) => {
                            return Err(Error::Source(format!(
                                "{}: line {}: {stamp:?} is not nanoseconds",
                                csv.display(),
                                i + 1
                            )));
                        }
                    },
                    _ => {
                        return Err(Error::Source(format!(
                            "{}: line {}: expected `file,timestamp_ns`",
                            csv.display(),
                            i + 1
                        )));
                    }
                }
            }
            files
                .iter()
                .map(|f| {
                    let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                    map.get(name).copied().ok_or_else(|| {
                        Error::Source(format!("{}: no timestamp for {name}", csv.display()))
                    })
                })
                .collect::<Result<_>>()?
        } else {
            let from_names: Option<Vec<u64>> = files
                .iter()
                .map(|f| {
                    f.file_stem()
                        .and_then(|s| s.to_str())
                        .and_then(|s| s.parse::<u64>().ok())
                        .filter(|&ns| ns > 1_000_000_000)
                })
                .collect();
            from_names.unwrap_or_else(|| {
                (0..files.len())
                    .map(|i| start_ns + (i as f64 * 1e9 / fps).round() as u64)
                    .collect()
            })
        };
        let mut files: Vec<(PathBuf, u64)> = files.into_iter().zip(stamps).collect();
        files.sort_by_key(|(f, t)| (*t, f.clone()));
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
            next: 0,
        })
    }
}

impl Source for FolderSource {
    fn describe(&self) -> FlightInfo {
        FlightInfo {
            source: format!("images:{}", self.dir.display()),
            vehicle: "unknown (open loop)".into(),
            start_time_ns: self.files.first().map(|f| f.1).unwrap_or(0),
            ..FlightInfo::default()
        }
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>> {
        let Some((path, stamp)) = self.files.get(self.next).cloned() else {
            return Ok(None);
        };
        let seq = self.next as u64;
        self.next += 1;
        let data =
            std::fs::read(&path).map_err(|e| Error::Source(format!("{}: {e}", path.display())))?;
        let is_png = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        Ok(Some(SourceFrame {
            seq,
            capture_ns: stamp,
            arrival_ns: stamp,
            data,
            format: if is_png { "png" } else { "jpeg" }.into(),
            truth: None,
            prepared: None,
        }))
    }
}
