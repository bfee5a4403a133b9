//! Watching a flight while it is recorded: a live viewer, a state publisher.

use flightlog::messages::*;

use crate::{FlightSink, RecordingSummary};

/// Something that watches a flight as it is recorded (a live Rerun view, the navigator's
/// state on a ROS 2 graph). It sees every message by reference, before the recorder takes
/// it, on the flight loop's thread: it must return at once (copy what it needs into a
/// bounded queue of its own and drop when that is full) and it cannot fail the flight or
/// change the file. Every method does nothing by default.
pub trait FlightTap: Send {
    /// A camera frame received at `t_ns` (whether or not the recorder keeps its image).
    fn image(&mut self, _t_ns: u64, _frame_seq: u64, _image: &CompressedImage) {}
    /// An estimate.
    fn estimate(&mut self, _t_ns: u64, _m: &CblEstimate) {}
    /// A command.
    fn command(&mut self, _t_ns: u64, _m: &ControlCommand) {}
    /// Stage timings.
    fn timing(&mut self, _t_ns: u64, _m: &StageTiming) {}
    /// An event.
    fn event(&mut self, _t_ns: u64, _m: &FlightEvent) {}
    /// Ground truth.
    fn truth(&mut self, _t_ns: u64, _m: &TruthState) {}
    /// A command the vehicle flew, seen by a shadow flight.
    fn flown(&mut self, _t_ns: u64, _m: &FlownCommand) {}
    /// The flight is over (the file is being finished): nothing more comes.
    fn end(&mut self) {}
}

/// A [`FlightSink`] that shows every message to its taps, then hands it to the sink it wraps.
/// Drops, failures and the summary are the wrapped sink's alone.
pub struct TappedSink<S: FlightSink = Box<dyn FlightSink>> {
    sink: S,
    taps: Vec<Box<dyn FlightTap>>,
}

impl<S: FlightSink> TappedSink<S> {
    /// `sink` watched by `taps` (in that order; none is a plain `sink`).
    pub fn new(sink: S, taps: Vec<Box<dyn FlightTap>>) -> Self {
        Self { sink, taps }
    }

    /// Tells the taps the flight is over and gives the wrapped sink back (to be finished).
    pub fn into_inner(mut self) -> S {
        for tap in &mut self.taps {
            tap.end();
        }
        self.sink
    }
}

impl FlightSink for Box<dyn FlightSink> {
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool {
        (**self).image(t_ns, frame_seq, image)
    }
    fn estimate(&mut self, t_ns: u64, m: CblEstimate) {
        (**self).estimate(t_ns, m)
    }
    fn command(&mut self, t_ns: u64, m: ControlCommand) {
        (**self).command(t_ns, m)
    }
    fn timing(&mut self, t_ns: u64, m: StageTiming) {
        (**self).timing(t_ns, m)
    }
    fn event(&mut self, t_ns: u64, m: FlightEvent) {
        (**self).event(t_ns, m)
    }
    fn truth(&mut self, t_ns: u64, m: TruthState) {
        (**self).truth(t_ns, m)
    }
    fn flown(&mut self, t_ns: u64, m: FlownCommand) {
        (**self).flown(t_ns, m)
    }
    fn frames_dropped(&self) -> u64 {
        (**self).frames_dropped()
    }
    fn failed(&self) -> bool {
        (**self).failed()
    }
    fn close(self: Box<Self>) -> crate::Result<RecordingSummary> {
        (*self).close()
    }
}

impl<S: FlightSink> FlightSink for TappedSink<S> {
    fn image(&mut self, t_ns: u64, frame_seq: u64, image: CompressedImage) -> bool {
        for tap in &mut self.taps {
            tap.image(t_ns, frame_seq, &image);
        }
        self.sink.image(t_ns, frame_seq, image)
    }
    fn estimate(&mut self, t_ns: u64, m: CblEstimate) {
        for tap in &mut self.taps {
            tap.estimate(t_ns, &m);
        }
        self.sink.estimate(t_ns, m)
    }
    fn command(&mut self, t_ns: u64, m: ControlCommand) {
        for tap in &mut self.taps {
            tap.command(t_ns, &m);
        }
        self.sink.command(t_ns, m)
    }
    fn timing(&mut self, t_ns: u64, m: StageTiming) {
        for tap in &mut self.taps {
            tap.timing(t_ns, &m);
        }
        self.sink.timing(t_ns, m)
    }
    fn event(&mut self, t_ns: u64, m: FlightEvent) {
        for tap in &mut self.taps {
            tap.event(t_ns, &m);
        }
        self.sink.event(t_ns, m)
    }
    fn truth(&mut self, t_ns: u64, m: TruthState) {
        for tap in &mut self.taps {
            tap.truth(t_ns, &m);
        }
        self.sink.truth(t_ns, m)
    }
    fn flown(&mut self, t_ns: u64, m: FlownCommand) {
        for tap in &mut self.taps {
            tap.flown(t_ns, &m);
        }
        self.sink.flown(t_ns, m)
    }
    fn frames_dropped(&self) -> u64 {
        self.sink.frames_dropped()
    }
    fn failed(&self) -> bool {
        self.sink.failed()
    }
    fn close(self: Box<Self>) -> crate::Result<RecordingSummary> {
        Box::new(self.into_inner()).close()
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::DirectRecorder;

    #[derive(Clone, Default)]
    struct Seen(Arc<Mutex<Vec<String>>>);

    impl FlightTap for Seen {
        fn image(&mut self, t_ns: u64, frame_seq: u64, _image: &CompressedImage) {
            self.0
                .lock()
                .unwrap()
                .push(format!("image {t_ns} {frame_seq}"));
        }
        fn command(&mut self, _t_ns: u64, m: &ControlCommand) {
            self.0
                .lock()
                .unwrap()
                .push(format!("command {}", m.action.name()));
        }
        fn end(&mut self) {
            self.0.lock().unwrap().push("end".into());
        }
    }

    #[test]
    fn taps_see_every_message_and_the_file_is_the_sinks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.mcap");
        let meta = flightlog::metadata::FlightMetadata::default();
        let sink =
            DirectRecorder::create(&path, &meta, &crate::RecorderOptions::default()).unwrap();
        let seen = Seen::default();
        let mut tapped: Box<dyn FlightSink> =
            Box::new(TappedSink::new(sink, vec![Box::new(seen.clone())]));
        let t = 1_000_000_000;
        assert!(tapped.image(
            t,
            7,
            CompressedImage {
                header: Header::new(t, "camera"),
                format: "jpeg".into(),
                data: vec![1, 2, 3],
            }
        ));
        tapped.command(
            t,
            ControlCommand {
                frame_seq: 7,
                action: Action::Forward,
                ..Default::default()
            },
        );
        let summary = tapped.close().unwrap();
        assert_eq!(summary.messages, 2);
        assert_eq!(
            *seen.0.lock().unwrap(),
            ["image 1000000000 7", "command FORWARD", "end"]
        );
    }
}
