//! Where a flight loop's messages go.

use flightlog::messages::*;

use crate::{Recorder, RecordingSummary};

/// Where a flight loop sends what happens, each message with its log time on the flight clock.
///
/// [`Recorder`] writes on a background thread and may drop images; [`crate::DirectRecorder`]
/// writes in the caller's thread and never drops (replay, where the output must be a function
/// of the inputs). Errors are kept and reported by the sink's `finish`.
pub trait FlightSink {
    /// A camera frame received at `t_ns`. Returns false when its image was dropped (the sink
    /// then records the drop as a `FRAME_DROPPED` event itself).
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool;
    /// An estimate.
    fn estimate(&mut self, t_ns: u64, m: CblEstimate);
    /// A command.
    fn command(&mut self, t_ns: u64, m: ControlCommand);
    /// Stage timings.
    fn timing(&mut self, t_ns: u64, m: StageTiming);
    /// An event.
    fn event(&mut self, t_ns: u64, m: FlightEvent);
    /// Ground truth.
    fn truth(&mut self, t_ns: u64, m: TruthState);
    /// A command the vehicle flew, seen by a shadow flight.
    fn flown(&mut self, t_ns: u64, m: FlownCommand);
    /// Images dropped so far.
    fn frames_dropped(&self) -> u64;
    /// Whether writing has failed (disk full, file size limit, I/O error): nothing more can be
    /// recorded, so the flight loop stops. `close` reports the error.
    fn failed(&self) -> bool {
        false
    }
    /// Finishes the file (summary, rename into place), reporting the first error met.
    fn close(self: Box<Self>) -> crate::Result<RecordingSummary>;
}

impl FlightSink for Recorder {
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool {
        Recorder::image(self, t_ns, frame_seq, image)
    }
    fn estimate(&mut self, t_ns: u64, m: CblEstimate) {
        Recorder::estimate(self, t_ns, m)
    }
    fn command(&mut self, t_ns: u64, m: ControlCommand) {
        Recorder::command(self, t_ns, m)
    }
    fn timing(&mut self, t_ns: u64, m: StageTiming) {
        Recorder::timing(self, t_ns, m)
    }
    fn event(&mut self, t_ns: u64, m: FlightEvent) {
        Recorder::event(self, t_ns, m)
    }
    fn truth(&mut self, t_ns: u64, m: TruthState) {
        Recorder::truth(self, t_ns, m)
    }
    fn flown(&mut self, t_ns: u64, m: FlownCommand) {
        Recorder::flown(self, t_ns, m)
    }
    fn frames_dropped(&self) -> u64 {
        Recorder::frames_dropped(self)
    }
    fn failed(&self) -> bool {
        Recorder::failed(self)
    }
    fn close(self: Box<Self>) -> crate::Result<RecordingSummary> {
        Recorder::finish(*self)
    }
}
