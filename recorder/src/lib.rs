//! The recorder library: hand it messages as they happen; a background thread writes them.
//! It depends on `flightlog` only, so any flight stack can embed it (no ONNX Runtime, no
//! simulator; `scripts/check-layers.sh` keeps it so).
//!
//! The flight loop only enqueues. Small messages (estimates, commands, timings, events, truth)
//! are never dropped; camera images are, when more than `queue_frames` of them wait to be
//! written: the drop is counted and logged as a `FRAME_DROPPED` event in the file. The writer
//! flushes (closes a chunk and hands it to the OS) whenever the flight clock has moved on by
//! `flush_every_ns` since the last flush, so a crash loses at most that much of the flight; with
//! `wall_clock_flush` it also flushes after a second of wall time without one (for live flights
//! that may stall). Flushing on the flight clock keeps virtual-time files byte-identical.
//!
//! ```no_run
//! use flightlog::messages::*;
//! use flightlog::metadata::FlightMetadata;
//! use recorder::{Recorder, RecorderOptions};
//!
//! let recorder = Recorder::start("flight.mcap".as_ref(), &FlightMetadata::default(), RecorderOptions::default())?;
//! // In the flight loop, for each frame:
//! let t_ns = 1_000_000_000;
//! recorder.image(t_ns, 0, CompressedImage { header: Header::new(t_ns, "camera"), format: "jpeg".into(), data: vec![] });
//! recorder.command(t_ns, ControlCommand { frame_seq: 0, action: Action::Forward, ..Default::default() });
//! // At the end (also done on drop):
//! let summary = recorder.finish()?;
//! println!("{} messages, {} frames dropped", summary.messages, summary.frames_dropped);
//! # Ok::<(), recorder::Error>(())
//! ```
#![deny(missing_docs)]
// Embedded in live flights: no hidden panics in library code (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

use flightlog::clock::Clock;
use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use flightlog::{FlightWriter, WriteSummary, WriterOptions};

mod direct;
mod sink;
mod tap;

pub use direct::DirectRecorder;
pub use sink::FlightSink;
pub use tap::{FlightTap, TappedSink};

/// Everything that can go wrong recording a flight.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing the flight log.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// The recorder itself.
    #[error("recorder: {0}")]
    Recorder(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// How the recorder behaves.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Images allowed to wait for the writer; more are dropped.
    pub queue_frames: usize,
    /// Flush when the flight clock has advanced this much since the last flush.
    pub flush_every_ns: u64,
    /// Also flush after one second of wall time without a flush.
    pub wall_clock_flush: bool,
    /// File layout.
    pub writer: WriterOptions,
    /// The clock of the wall-clock flush (the wall clock; tests pass a manual one).
    pub clock: Arc<dyn Clock>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            queue_frames: 64,
            flush_every_ns: 1_000_000_000,
            wall_clock_flush: true,
            writer: WriterOptions::default(),
            clock: flightlog::clock::wall(),
        }
    }
}

enum Item {
    Image(u64, u64, CompressedImage),
    Estimate(u64, CblEstimate),
    Command(u64, ControlCommand),
    Timing(u64, StageTiming),
    Event(u64, FlightEvent),
    Truth(u64, TruthState),
    Flown(u64, FlownCommand),
    Flush,
    Finish,
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    /// The file, with its size and counts.
    pub file: WriteSummary,
    /// Messages written.
    pub messages: u64,
    /// Images dropped because the queue was full.
    pub frames_dropped: u64,
}

struct Shared {
    queued_frames: AtomicUsize,
    dropped: AtomicU64,
}

/// A recording in progress.
pub struct Recorder {
    tx: Sender<Item>,
    shared: Arc<Shared>,
    queue_frames: usize,
    thread: Option<JoinHandle<Result<WriteSummary>>>,
}

impl Recorder {
    /// Opens `path` (written as `path.part` until finished) with `metadata` and starts the
    /// writer thread.
    pub fn start(path: &Path, metadata: &FlightMetadata, options: RecorderOptions) -> Result<Self> {
        let writer = FlightWriter::create_with(path, metadata, &options.writer)?;
        let (tx, rx) = mpsc::channel();
        let shared = Arc::new(Shared {
            queued_frames: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
        });
        let thread_shared = Arc::clone(&shared);
        let queue_frames = options.queue_frames;
        let thread = std::thread::Builder::new()
            .name("cbl-recorder".into())
            .spawn(move || write_loop(writer, rx, thread_shared, options))
            .map_err(|e| Error::Recorder(format!("cannot start the writer thread: {e}")))?;
        Ok(Self {
            tx,
            shared,
            queue_frames,
            thread: Some(thread),
        })
    }

    /// Whether the writer thread has stopped before `finish`: it stops only on a write error
    /// (disk full, file size limit), which `finish` reports.
    pub fn failed(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| t.is_finished())
    }

    fn send(&self, item: Item) {
        // A closed channel means the writer stopped on an error, which `finish` reports.
        let _ = self.tx.send(item);
    }

    /// A camera frame received at `t_ns`. Returns false when it was dropped (queue full); the
    /// drop is then recorded as a `FRAME_DROPPED` event instead.
    pub fn image(&self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool {
        let queued = self.shared.queued_frames.fetch_add(1, Ordering::AcqRel);
        if queued >= self.queue_frames {
            self.shared.queued_frames.fetch_sub(1, Ordering::AcqRel);
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            self.event(
                t_ns,
                FlightEvent {
                    header: Header::new(t_ns, ""),
                    kind: EventKind::FrameDropped,
                    has_frame_seq: true,
                    frame_seq,
                    detail: format!(
                        "recorder queue full ({} frames waiting); image not written",
                        self.queue_frames
                    ),
                },
            );
            return false;
        }
        self.send(Item::Image(t_ns, frame_seq, image));
        true
    }

    /// An estimate, logged at `t_ns`.
    pub fn estimate(&self, t_ns: u64, m: CblEstimate) {
        self.send(Item::Estimate(t_ns, m));
    }

    /// A command, logged at `t_ns`.
    pub fn command(&self, t_ns: u64, m: ControlCommand) {
        self.send(Item::Command(t_ns, m));
    }

    /// Stage timings, logged at `t_ns`.
    pub fn timing(&self, t_ns: u64, m: StageTiming) {
        self.send(Item::Timing(t_ns, m));
    }

    /// An event, logged at `t_ns`.
    pub fn event(&self, t_ns: u64, m: FlightEvent) {
        self.send(Item::Event(t_ns, m));
    }

    /// Ground truth, logged at `t_ns`.
    pub fn truth(&self, t_ns: u64, m: TruthState) {
        self.send(Item::Truth(t_ns, m));
    }

    /// A command the vehicle flew (shadow flights), logged at `t_ns`.
    pub fn flown(&self, t_ns: u64, m: FlownCommand) {
        self.send(Item::Flown(t_ns, m));
    }

    /// Asks the writer to flush now.
    pub fn flush(&self) {
        self.send(Item::Flush);
    }

    /// Images dropped so far.
    pub fn frames_dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Images waiting to be written.
    pub fn queued_frames(&self) -> usize {
        self.shared.queued_frames.load(Ordering::Relaxed)
    }

    /// Writes everything queued, the summary, and renames the file into place.
    pub fn finish(mut self) -> Result<RecordingSummary> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<RecordingSummary> {
        let Some(thread) = self.thread.take() else {
            return Err(Error::Recorder("the recording was already finished".into()));
        };
        self.send(Item::Finish);
        let file = thread
            .join()
            .map_err(|_| Error::Recorder("the writer thread panicked".into()))??;
        Ok(RecordingSummary {
            messages: file.message_count,
            frames_dropped: self.frames_dropped(),
            file,
        })
    }
}

impl Drop for Recorder {
    /// Finishes the file if `finish` was not called (errors cannot be reported from here).
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish_inner();
        }
    }
}

/// The flush rule both recorders share: flush when the flight clock has moved on by
/// `flush_every_ns` since the last flush, so the chunk layout follows the flight clock alone.
#[derive(Debug, Default)]
pub(crate) struct ClockFlush {
    last_flush_ns: Option<u64>,
}

impl ClockFlush {
    /// Whether a message logged at `t_ns` must be preceded by a flush.
    pub(crate) fn due(&mut self, t_ns: u64, every_ns: u64) -> bool {
        let since = *self.last_flush_ns.get_or_insert(t_ns);
        if t_ns.saturating_sub(since) >= every_ns {
            self.last_flush_ns = Some(t_ns);
            return true;
        }
        false
    }
}

fn write_loop(
    mut writer: FlightWriter,
    rx: Receiver<Item>,
    shared: Arc<Shared>,
    options: RecorderOptions,
) -> Result<WriteSummary> {
    let mut clock_flush = ClockFlush::default();
    let clock = options.clock.clone();
    let second = Duration::from_secs(1);
    let mut last_flush_wall = clock.now();
    let mut dirty = false;
    loop {
        let item = if options.wall_clock_flush {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(item) => Some(item),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => Some(Item::Finish),
            }
        } else {
            Some(rx.recv().unwrap_or(Item::Finish))
        };
        let Some(item) = item else {
            if dirty && clock.now().saturating_sub(last_flush_wall) >= second {
                writer.flush()?;
                last_flush_wall = clock.now();
                dirty = false;
            }
            continue;
        };
        let t_ns = match &item {
            Item::Image(t, ..)
            | Item::Estimate(t, _)
            | Item::Command(t, _)
            | Item::Timing(t, _)
            | Item::Event(t, _)
            | Item::Truth(t, _)
            | Item::Flown(t, _) => Some(*t),
            Item::Flush | Item::Finish => None,
        };
        if let Some(t) = t_ns {
            if clock_flush.due(t, options.flush_every_ns) {
                writer.flush()?;
                last_flush_wall = clock.now();
            }
            dirty = true;
        }
        match item {
            Item::Image(t, seq, m) => {
                let result = writer.write_image(t, seq, &m);
                shared.queued_frames.fetch_sub(1, Ordering::AcqRel);
                result?;
            }
            Item::Estimate(t, m) => writer.write(t, &m)?,
            Item::Command(t, m) => writer.write(t, &m)?,
            Item::Timing(t, m) => writer.write(t, &m)?,
            Item::Event(t, m) => writer.write(t, &m)?,
            Item::Truth(t, m) => writer.write(t, &m)?,
            Item::Flown(t, m) => writer.write(t, &m)?,
            Item::Flush => {
                writer.flush()?;
                last_flush_wall = clock.now();
                dirty = false;
            }
            Item::Finish => return Ok(writer.finish()?),
        }
        if options.wall_clock_flush
            && dirty
            && clock.now().saturating_sub(last_flush_wall) >= second
        {
            writer.flush()?;
            last_flush_wall = clock.now();
            dirty = false;
        }
    }
}
