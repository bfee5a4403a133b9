//! A simulated frame made ahead, on a second thread: while the pilot runs its models on one
//! frame, the frame it will most likely take next is rendered, JPEG-encoded, decoded and made
//! into the models' inputs.
//!
//! The output does not change: rendering is a pure function of the pose and the frame number,
//! encoding and preprocessing are the same code on the same inputs, and a frame is only taken
//! from here when the loop asks for that frame number (its pose is the one captured). A guess
//! that was wrong costs the second thread's time, never a different byte.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use pilot::{FrameData, PreparedFrame, Preparer};
use sim::{Camera, JpegEncoder, Pose, Renderer};

/// A frame made ahead.
pub(crate) struct Made {
    /// The JPEG bytes, or why encoding failed.
    pub data: Result<Vec<u8>, String>,
    /// The models' inputs, when a preparer was given and the bytes decode.
    pub prepared: Option<PreparedFrame>,
}

/// The worker thread and what it was asked for.
pub(crate) struct Speculator {
    jobs: Option<Sender<(u64, Pose)>>,
    done: Receiver<(u64, Made)>,
    submitted: BTreeSet<u64>,
    made: BTreeMap<u64, Made>,
    worker: Option<JoinHandle<()>>,
}

/// What the worker needs to make a frame as the simulator's source does.
pub(crate) struct Making {
    pub renderer: Arc<Renderer>,
    pub camera: Camera,
    pub encoder: JpegEncoder,
    pub quality: u8,
    pub preparer: Option<Preparer>,
}

impl Speculator {
    /// Starts the worker.
    pub fn start(making: Making) -> Self {
        let (jobs, inbox) = channel::<(u64, Pose)>();
        let (outbox, done) = channel();
        let worker = std::thread::Builder::new()
            .name("cbl-sim-ahead".into())
            .spawn(move || {
                for (seq, pose) in inbox {
                    let image = making.renderer.render(&making.camera, &pose, seq);
                    let data = making
                        .encoder
                        .encode(&image, making.quality)
                        .map_err(|e| format!("JPEG encoding ({}) failed: {e}", making.encoder));
                    let prepared = match (&data, &making.preparer) {
                        (Ok(bytes), Some(preparer)) => {
                            let name = format!("frame {seq}");
                            preparer.prepare(FrameData::Encoded(bytes, &name)).ok()
                        }
                        _ => None,
                    };
                    if outbox.send((seq, Made { data, prepared })).is_err() {
                        return;
                    }
                }
            })
            .ok();
        Self {
            jobs: worker.as_ref().map(|_| jobs),
            done,
            submitted: BTreeSet::new(),
            made: BTreeMap::new(),
            worker,
        }
    }

    /// Asks for frame `seq` at `pose` (once).
    pub fn submit(&mut self, seq: u64, pose: Pose) {
        let Some(jobs) = &self.jobs else { return };
        if self.submitted.insert(seq) && jobs.send((seq, pose)).is_err() {
            self.submitted.remove(&seq);
        }
    }

    /// Frame `seq` if it was asked for (waiting for the worker if need be); what was asked for
    /// earlier frames is dropped, the loop has gone past them.
    pub fn take(&mut self, seq: u64) -> Option<Made> {
        let found = if let Some(made) = self.made.remove(&seq) {
            Some(made)
        } else if self.submitted.contains(&seq) {
            loop {
                match self.done.recv() {
                    Ok((s, made)) if s == seq => break Some(made),
                    Ok((s, made)) => {
                        self.made.insert(s, made);
                    }
                    Err(_) => break None,
                }
            }
        } else {
            None
        };
        self.submitted.retain(|s| *s > seq);
        self.made.retain(|s, _| *s > seq);
        found
    }
}

impl Drop for Speculator {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}
