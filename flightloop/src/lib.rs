//! The flight loop that live flights, replays and re-flies share, and the live sources.
//!
//! * [`fly`]: source → pilot → vehicle with every stage timestamped on the flight clock, in
//!   virtual (deterministic) or measured time. Generic over where frames come from
//!   ([`Source`]), what processes them ([`FrameProcessor`], the pilot), where messages go
//!   ([`recorder::FlightSink`]) and which frames are processed ([`Selection`]), so a replay
//!   cannot drift from what a live flight does;
//! * [`SimSource`], [`BagSource`], [`FolderSource`]: the simulator closed loop, a ROS 2 bag or
//!   a folder of images open loop;
//! * [`sim_record`]: the `cbl.sim` record of a simulated flight, and the simulation rebuilt
//!   from it;
//! * [`TruthPilot`]: the controller on the simulator's exact θ and d, no networks.
#![deny(missing_docs)]
// Library code reads untrusted files and frames: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

mod flight;
pub mod sim_record;
mod sources;
mod speculate;
mod truth;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

pub use flight::{
    Ending, FlightReport, FlyOptions, FrameProcessor, Progress, Selection, TimeMode,
    VirtualCompute, fly,
};
pub use sources::{
    BagSource, FolderSource, LinkCounts, LinkLoss, SimSource, Source, SourceFrame, SourceStatus,
    encode_jpeg,
};
pub use truth::{TRUTH_ENGINE, TruthPilot};

/// Everything that can go wrong in a flight.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing or reading a flight log.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// The recorder.
    #[error(transparent)]
    Recorder(#[from] recorder::Error),
    /// The pilot.
    #[error(transparent)]
    Pilot(#[from] pilot::Error),
    /// A source that cannot give frames.
    #[error("{0}")]
    Source(String),
    /// Signal handling.
    #[error("{0}")]
    Signals(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A flag set by SIGINT or SIGTERM, so a loop can stop and finish its file cleanly.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))
            .map_err(|e| Error::Signals(format!("cannot install the signal handler: {e}")))?;
    }
    Ok(flag)
}
