//! A recorder that writes in the caller's thread: nothing is ever dropped, and the file is a
//! function of the messages alone (replay, sweeps, tests).

use std::path::Path;

use flightlog::messages::FlightMessage;
use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use flightlog::{FlightWriter, FrameNumbered};

use crate::{ClockFlush, FlightSink, RecorderOptions, RecordingSummary, Result};

/// Writes each message as it is handed over, with the same flush rule as [`crate::Recorder`]
/// (on the flight clock), so the same messages give the same bytes.
pub struct DirectRecorder {
    writer: FlightWriter,
    flush: ClockFlush,
    flush_every_ns: u64,
    write_images: bool,
    error: Option<flightlog::Error>,
}

impl DirectRecorder {
    /// Opens `path` (as `path.part` until finished) with `metadata`. `options.queue_frames` and
    /// `options.wall_clock_flush` do not apply.
    pub fn create(
        path: &Path,
        metadata: &FlightMetadata,
        options: &RecorderOptions,
    ) -> Result<Self> {
        Ok(Self {
            writer: FlightWriter::create_with(path, metadata, &options.writer)?,
            flush: ClockFlush::default(),
            flush_every_ns: options.flush_every_ns,
            write_images: true,
            error: None,
        })
    }

    /// Leaves camera images out of the file (the rest is written as usual).
    pub fn without_images(mut self) -> Self {
        self.write_images = false;
        self
    }

    fn before(&mut self, t_ns: u64) -> bool {
        if self.error.is_some() {
            return false;
        }
        if self.flush.due(t_ns, self.flush_every_ns)
            && let Err(e) = self.writer.flush()
        {
            self.error = Some(e);
            return false;
        }
        true
    }

    fn write<M: FlightMessage + FrameNumbered>(&mut self, t_ns: u64, m: &M) {
        if self.before(t_ns)
            && let Err(e) = self.writer.write(t_ns, m)
        {
            self.error = Some(e);
        }
    }

    /// Writes the summary and renames the file into place; the first write error, if any.
    pub fn finish(self) -> Result<RecordingSummary> {
        if let Some(e) = self.error {
            return Err(e.into());
        }
        let file = self.writer.finish()?;
        Ok(RecordingSummary {
            messages: file.message_count,
            frames_dropped: 0,
            file,
        })
    }
}

impl FlightSink for DirectRecorder {
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool {
        if self.write_images
            && self.before(t_ns)
            && let Err(e) = self.writer.write_image(t_ns, frame_seq, &image)
        {
            self.error = Some(e);
        }
        true
    }
    fn estimate(&mut self, t_ns: u64, m: CblEstimate) {
        self.write(t_ns, &m)
    }
    fn command(&mut self, t_ns: u64, m: ControlCommand) {
        self.write(t_ns, &m)
    }
    fn timing(&mut self, t_ns: u64, m: StageTiming) {
        self.write(t_ns, &m)
    }
    fn event(&mut self, t_ns: u64, m: FlightEvent) {
        self.write(t_ns, &m)
    }
    fn truth(&mut self, t_ns: u64, m: TruthState) {
        self.write(t_ns, &m)
    }
    fn flown(&mut self, t_ns: u64, m: FlownCommand) {
        self.write(t_ns, &m)
    }
    fn frames_dropped(&self) -> u64 {
        0
    }
    fn failed(&self) -> bool {
        self.error.is_some()
    }
    fn close(self: Box<Self>) -> Result<RecordingSummary> {
        DirectRecorder::finish(*self)
    }
}
