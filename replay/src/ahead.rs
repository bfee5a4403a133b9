//! The replay pipeline: the frames a replay will process are read, decoded and made into the
//! models' input tensors on a second thread while the pilot runs its models on the current one.
//!
//! The output does not change: the worker runs the same decoding and preprocessing
//! ([`pilot::Preparer`]) on the same bytes, and the pilot only takes a prepared frame whose bytes
//! equal the frame the loop hands it; any other frame (one the worker skipped, a damaged
//! message, the worker ended) is processed on the loop's thread as without the pipeline.

use std::collections::BTreeSet;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

use flightlog::messages::{Message, TOPIC_IMAGE};
use flightloop::{FrameProcessor, SourceFrame};
use pilot::{FrameData, Pilot, PreparedFrame, Preparer, Step};

use crate::recorded::RecordedFlight;

/// Frames made ready ahead of the pilot at most (each holds the models' inputs, ≈ 0.7 MB at
/// 320×180): enough to ride out a slow frame, little memory.
const AHEAD: usize = 4;

/// A frame made ready by the worker.
struct Ready {
    seq: u64,
    /// The compressed bytes it was made from (compared with the loop's frame).
    bytes: Vec<u8>,
    prepared: Result<PreparedFrame, String>,
}

/// Which frames the worker prepares.
pub(crate) enum Wanted {
    /// These (a frame-for-frame replay processes exactly the recorded ones).
    Only(BTreeSet<u64>),
    /// Every frame (the pilot's own schedule decides which it takes).
    Every,
}

impl Wanted {
    fn contains(&self, seq: u64) -> bool {
        match self {
            Wanted::Only(set) => set.contains(&seq),
            Wanted::Every => true,
        }
    }
}

/// Starts the worker on `scope` and returns the pilot with its frames made ready ahead.
pub(crate) fn pipelined<'scope, 'env: 'scope>(
    scope: &'scope std::thread::Scope<'scope, 'env>,
    flight: &'env RecordedFlight,
    pilot: &'scope mut Pilot,
    wanted: Wanted,
) -> Pipelined<'scope> {
    let (sender, ready) = sync_channel(AHEAD);
    let preparer = pilot.preparer();
    scope.spawn(move || prepare_ahead(flight, &preparer, &wanted, &sender));
    Pipelined {
        pilot,
        ready,
        head: None,
    }
}

/// The worker: every wanted image of the flight in file order (the order the replay's source
/// delivers them), decoded and preprocessed, until the flight's images end or the pilot is
/// dropped.
fn prepare_ahead(
    flight: &RecordedFlight,
    preparer: &Preparer,
    wanted: &Wanted,
    sender: &SyncSender<Ready>,
) {
    let log = flight.log();
    let Ok(images) = log.messages(Some(&[TOPIC_IMAGE])) else {
        return;
    };
    // Damage is the source's to report; the loop's thread processes what is skipped here.
    for raw in images.flatten() {
        let seq = u64::from(raw.sequence);
        if !wanted.contains(seq) {
            continue;
        }
        let Some(Ok(Message::Image(image))) = log.decode(&raw) else {
            continue;
        };
        let name = format!("frame {seq}");
        let prepared = preparer
            .prepare(FrameData::Encoded(&image.data, &name))
            .map_err(|e| e.to_string());
        let ready = Ready {
            seq,
            bytes: image.data,
            prepared,
        };
        if sender.send(ready).is_err() {
            return; // the replay is over
        }
    }
}

/// The pilot, taking its frames ready-made from the worker where it can.
pub(crate) struct Pipelined<'a> {
    pilot: &'a mut Pilot,
    ready: Receiver<Ready>,
    /// The worker's next frame, not taken yet.
    head: Option<Ready>,
}

impl Pipelined<'_> {
    /// The worker's frame `seq`, skipping the ones before it that the loop did not process;
    /// `None` when the worker did not make it (processed here instead).
    fn take(&mut self, seq: u64) -> Option<Ready> {
        loop {
            if self.head.is_none() {
                // Waits for the worker, which is ahead or finished.
                self.head = Some(self.ready.recv().ok()?);
            }
            match &self.head {
                Some(head) if head.seq == seq => return self.head.take(),
                Some(head) if head.seq < seq => self.head = None,
                _ => return None,
            }
        }
    }
}

impl FrameProcessor for Pipelined<'_> {
    fn process(&mut self, frame: &SourceFrame) -> Result<Step, String> {
        match self.take(frame.seq) {
            Some(ready) if ready.bytes == frame.data => match ready.prepared {
                Ok(prepared) => self
                    .pilot
                    .step_prepared(&prepared, frame.capture_ns)
                    .map_err(|e| e.to_string()),
                Err(e) => Err(e),
            },
            _ => self.pilot.process(frame),
        }
    }
}
