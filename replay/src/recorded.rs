//! A recorded flight as a frame source: its frames on their recorded timeline, with their
//! truth, and what the original pilot did with them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use flightlog::messages::*;
use flightlog::metadata::{FlightMetadata, VirtualCompute};
use flightlog::{Decoded, FlightLog, Messages, Stamped};
use flightloop::{Source, SourceFrame, SourceStatus};

use crate::{Error, Result};

/// Everything of a recorded flight but its images, read once.
pub struct RecordedFlight {
    /// The file.
    pub path: PathBuf,
    /// Its sha256.
    pub sha256: String,
    /// Its metadata.
    pub metadata: FlightMetadata,
    /// Estimates, in file order.
    pub estimates: Vec<Stamped<CblEstimate>>,
    /// Decisions, in file order (without the ground station's own commands).
    pub commands: Vec<Stamped<ControlCommand>>,
    /// Timings, in file order.
    pub timings: Vec<Stamped<StageTiming>>,
    /// Events, in file order.
    pub events: Vec<Stamped<FlightEvent>>,
    /// Truth by frame, with its log time (the frame's arrival).
    pub truth: BTreeMap<u64, Stamped<TruthState>>,
    /// A shadow flight's flown commands (`/cbl/flown_command`), in file order.
    pub flown: Vec<Stamped<FlownCommand>>,
    /// Frames with an image in the file.
    pub image_count: u64,
    /// What was found damaged (the flight is read as far as it goes).
    pub problems: Vec<String>,
    log: FlightLog,
}

impl RecordedFlight {
    /// Reads `path` (all but the images). A damaged file is read as far as it goes and its
    /// problems listed; a file that is not a flight log is an error.
    pub fn open(path: &Path) -> Result<Self> {
        // The file's hash on another thread while it is read.
        std::thread::scope(|scope| {
            let hash = scope.spawn(|| flightlog::sha256_file(path));
            let flight = Self::read(path);
            let sha256 = hash
                .join()
                .map_err(|_| Error::Input(format!("{}: hashing failed", path.display())))??;
            flight.map(|mut f| {
                f.sha256 = sha256;
                f
            })
        })
    }

    fn read(path: &Path) -> Result<Self> {
        let log = FlightLog::open(path)?;
        let mut problems: Vec<String> = log
            .problems()
            .iter()
            .map(|p| format!("byte {}: {}", p.offset, p.what))
            .collect();
        if !log.integrity().is_complete() && problems.is_empty() {
            problems.push(log.integrity().to_string());
        }
        let metadata = log.metadata();
        let (mut estimates, mut commands, mut timings, mut events, mut flown) =
            (vec![], vec![], vec![], vec![], vec![]);
        let mut truth = BTreeMap::new();
        // One pass over the small topics (their chunks hold the images too).
        let topics = [
            TOPIC_ESTIMATE,
            TOPIC_COMMAND,
            TOPIC_TIMING,
            TOPIC_EVENT,
            TOPIC_TRUTH,
            TOPIC_FLOWN_COMMAND,
        ];
        for item in log.decoded(Some(&topics))? {
            let Decoded { raw, message } = match item {
                Ok(decoded) => decoded,
                Err(e) if e.problem().is_some() => {
                    problems.push(e.to_string());
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            match message {
                Message::Estimate(m) => estimates.push(raw.stamped(m)),
                // The decisions; a command the ground station sent on its own is no pilot's.
                Message::Command(m) if m.header.frame_id != GROUND_STATION_FRAME => {
                    commands.push(raw.stamped(m))
                }
                Message::Command(_) => {}
                Message::Timing(m) => timings.push(raw.stamped(m)),
                Message::Event(m) => events.push(raw.stamped(m)),
                Message::Truth(m) => {
                    truth.entry(m.frame_seq).or_insert(raw.stamped(m));
                }
                Message::Flown(m) => flown.push(raw.stamped(m)),
                Message::Image(_) => {}
            }
        }
        let image_count = log
            .our_channel(TOPIC_IMAGE)
            .and_then(|c| log.message_counts().get(&c.id).copied())
            .unwrap_or(0);
        problems.sort();
        problems.dedup();
        Ok(Self {
            path: path.to_path_buf(),
            sha256: String::new(), // filled in by `open`
            metadata,
            estimates,
            commands,
            timings,
            events,
            truth,
            flown,
            image_count,
            problems,
            log,
        })
    }

    /// The flight's log, for a second reader of its messages.
    pub(crate) fn log(&self) -> &FlightLog {
        &self.log
    }

    /// Whether the file has camera images to run models on.
    pub fn has_images(&self) -> bool {
        self.image_count > 0
    }

    /// The frames the original pilot started on, with the flight time it started each:
    /// the decode stamp minus the decode duration (`compute` in virtual time; the measured
    /// decode time when it was recorded), and for frames it could not process the warning's
    /// time minus the stages that ran.
    pub fn processed_starts(&self, compute: &VirtualCompute) -> BTreeMap<u64, u64> {
        let mut starts = BTreeMap::new();
        for t in &self.timings {
            let m = &t.message;
            let decode_ns =
                if m.measured_decode_ns >= 0 && self.metadata.flight.time_mode == "measured" {
                    m.measured_decode_ns as u64
                } else {
                    compute.decode_ns
                };
            let start = (m.decode_done_ns.max(0) as u64).saturating_sub(decode_ns);
            starts.insert(m.frame_seq, start.max(m.receive_ns.max(0) as u64));
        }
        let failed_stages =
            compute.decode_ns + compute.preprocess_ns + compute.angle_ns + compute.control_ns;
        for e in &self.events {
            let m = &e.message;
            if m.kind == EventKind::Warning
                && m.has_frame_seq
                && m.detail.starts_with("frame not processed")
            {
                starts
                    .entry(m.frame_seq)
                    .or_insert_with(|| e.log_time_ns.saturating_sub(failed_stages));
            }
        }
        starts
    }

    /// The frames as a source, with their images when `with_images`. Without, the frames are
    /// the truth messages' (simulated flights); a flight without truth streams its images
    /// anyway, to know every frame, and one without either has the processed frames alone.
    pub fn source(&self, with_images: bool) -> Result<RecordedSource<'_>> {
        let with_images = with_images || (self.truth.is_empty() && self.has_images());
        let images = if with_images {
            Some(self.log.messages(Some(&[TOPIC_IMAGE]))?)
        } else {
            None
        };
        let skeleton: Vec<SourceFrame> = if with_images {
            Vec::new()
        } else if self.truth.is_empty() {
            self.timings
                .iter()
                .map(|t| SourceFrame {
                    seq: t.message.frame_seq,
                    capture_ns: t.message.capture_ns.max(0) as u64,
                    arrival_ns: t.message.receive_ns.max(0) as u64,
                    data: Vec::new(),
                    format: "jpeg".into(),
                    truth: None,
                    prepared: None,
                })
                .collect()
        } else {
            self.truth
                .values()
                .map(|t| SourceFrame {
                    seq: t.message.frame_seq,
                    capture_ns: t.message.header.stamp.as_ns(),
                    arrival_ns: t.log_time_ns,
                    data: Vec::new(),
                    format: "jpeg".into(),
                    truth: Some(t.message.clone()),
                    prepared: None,
                })
                .collect()
        };
        let endings = self
            .events
            .iter()
            .filter(|e| e.message.has_frame_seq)
            .filter_map(|e| {
                let m = &e.message;
                let status = match m.kind {
                    EventKind::Crash => SourceStatus::Crashed(m.detail.clone()),
                    EventKind::EndOfCorridor => SourceStatus::EndOfCorridor,
                    _ => return None,
                };
                Some((m.frame_seq, status))
            })
            .collect();
        Ok(RecordedSource {
            flight: self,
            images,
            skeleton: skeleton.into_iter(),
            last_x_m: None,
            seen: BTreeSet::new(),
            endings,
            status: SourceStatus::Flying,
            problems: Vec::new(),
            flown_next: 0,
            last_arrival_ns: 0,
            ended: false,
        })
    }
}

/// The frames of a [`RecordedFlight`] on their recorded timeline (arrival = the image's log
/// time, capture = its header stamp), with their truth; open loop.
pub struct RecordedSource<'a> {
    flight: &'a RecordedFlight,
    images: Option<Messages>,
    skeleton: std::vec::IntoIter<SourceFrame>,
    last_x_m: Option<f64>,
    seen: BTreeSet<u64>,
    endings: BTreeMap<u64, SourceStatus>,
    status: SourceStatus,
    /// Damage met while streaming images.
    pub problems: Vec<String>,
    /// The first flown command not handed out yet.
    flown_next: usize,
    /// The newest frame's arrival.
    last_arrival_ns: u64,
    /// Every frame was handed out.
    ended: bool,
}

impl RecordedSource<'_> {
    /// The newest frame handed out so far.
    pub fn last_seq(&self) -> Option<u64> {
        self.seen.last().copied()
    }

    /// Whether frame `seq` was handed out.
    pub fn saw(&self, seq: u64) -> bool {
        self.seen.contains(&seq)
    }

    fn next_image(&mut self) -> Result<Option<SourceFrame>> {
        let Some(images) = &mut self.images else {
            return Ok(self.skeleton.next());
        };
        for item in images.by_ref() {
            let raw = match item {
                Ok(raw) => raw,
                Err(e @ flightlog::Error::At { .. }) => {
                    self.problems.push(e.to_string());
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            let image = match self.flight.log.decode(&raw) {
                Some(Ok(Message::Image(m))) => m,
                Some(Ok(_)) | None => continue,
                Some(Err(e)) => {
                    self.problems.push(e.to_string());
                    continue;
                }
            };
            let seq = u64::from(raw.sequence);
            let stamp = image.header.stamp.as_ns();
            let format = if image.format.to_ascii_lowercase().contains("png") {
                "png"
            } else {
                "jpeg"
            };
            return Ok(Some(SourceFrame {
                seq,
                capture_ns: if stamp == 0 { raw.log_time_ns } else { stamp },
                arrival_ns: raw.log_time_ns,
                data: image.data,
                format: format.into(),
                truth: self.flight.truth.get(&seq).map(|t| t.message.clone()),
                prepared: None,
            }));
        }
        Ok(None)
    }
}

impl Source for RecordedSource<'_> {
    fn describe(&self) -> flightlog::metadata::FlightInfo {
        self.flight.metadata.flight.clone()
    }

    fn next_frame(&mut self) -> flightloop::Result<Option<SourceFrame>> {
        let frame = self
            .next_image()
            .map_err(|e| flightloop::Error::Source(e.to_string()))?;
        if frame.is_none() {
            self.ended = true;
        }
        if let Some(f) = &frame {
            self.seen.insert(f.seq);
            self.last_arrival_ns = self.last_arrival_ns.max(f.arrival_ns);
            if let Some(t) = &f.truth {
                self.last_x_m = Some(t.x_m);
            }
            self.status = self
                .endings
                .get(&f.seq)
                .cloned()
                .unwrap_or(SourceStatus::Flying);
        }
        Ok(frame)
    }

    fn status(&self) -> SourceStatus {
        self.status.clone()
    }

    fn ran_to_time_limit(&self) -> bool {
        self.flight
            .events
            .iter()
            .any(|e| e.message.kind == EventKind::Timeout)
    }

    /// A shadow flight's flown commands, each once the frames that arrived before it were
    /// handed out (the rest when the frames end): the replay keeps them beside its own.
    fn take_flown(&mut self) -> Vec<FlownCommand> {
        let up_to = if self.ended {
            u64::MAX
        } else {
            self.last_arrival_ns
        };
        let rest = self.flight.flown.get(self.flown_next..).unwrap_or_default();
        let n = rest.iter().take_while(|f| f.log_time_ns <= up_to).count();
        self.flown_next += n;
        rest.iter().take(n).map(|f| f.message.clone()).collect()
    }

    fn distance_flown_m(&self) -> Option<f64> {
        let first = self.flight.truth.values().next()?;
        Some(self.last_x_m? - first.message.x_m)
    }
}

impl From<flightloop::Error> for Error {
    fn from(e: flightloop::Error) -> Self {
        Error::Flight(e.to_string())
    }
}
