//! Live flights to MCAP: the recorder library, the flight loop and its sources.
//!
//! * [`Recorder`]: embed it in any flight stack; the loop only enqueues, a background thread
//!   writes, images are dropped (and the drop logged) rather than slowing the loop;
//! * [`fly`]: source → pilot → vehicle with every stage timestamped on the flight clock, in
//!   virtual (deterministic) or measured time;
//! * [`SimSource`], [`BagSource`], [`FolderSource`]: the simulator closed loop, a ROS 2 bag or
//!   a folder of images open loop.
#![deny(missing_docs)]

mod flight;
mod sources;
mod writer;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

pub use flight::{Ending, FlightReport, FlyOptions, Progress, TimeMode, VirtualCompute, fly};
pub use sources::{
    BagSource, FolderSource, SimSource, Source, SourceFrame, SourceStatus, encode_jpeg,
};
pub use writer::{Recorder, RecorderOptions, RecordingSummary};

/// Everything that can go wrong recording a flight.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing or reading a flight log.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// The pilot.
    #[error(transparent)]
    Pilot(#[from] pilot::Error),
    /// A source that cannot give frames.
    #[error("{0}")]
    Source(String),
    /// The recorder itself.
    #[error("recorder: {0}")]
    Recorder(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A flag set by SIGINT or SIGTERM, so a loop can stop and finish its file cleanly.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))
            .map_err(|e| Error::Recorder(format!("cannot install the signal handler: {e}")))?;
    }
    Ok(flag)
}
