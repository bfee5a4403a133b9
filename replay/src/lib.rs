//! Deterministic re-runs of recorded flights: through new ONNX models or controller
//! thresholds ([`replay`]), Algorithm 1 alone on the recorded estimates (controller-only),
//! and closed-loop re-flies of simulated flights ([`refly`]).
//!
//! Every mode is the live flight loop ([`flightloop::fly`]) with another source, processor or
//! frame selection, so a replay cannot drift from what a live flight does; the output is a
//! complete flight log with a `cbl.replay` record (source sha256, every override, the sha256
//! of each model that ran). The output is a function of its inputs: no wall clock, models on
//! fixed threads (the exact engine: the same bits on every CPU), ordered iteration, the same
//! flush rule as the recorder. A run of the flight's own pilot says how it reproduces the
//! flight ([`Reproduction`]): bit for bit where the inference platforms promise it, otherwise
//! estimates within a stated tolerance and decisions exactly, with the first divergence named.
//!
//! ```
//! use replay::decide_all;
//! use pilot::ControllerConfig;
//!
//! // Controller-only: Algorithm 1 on recorded (capture time, θ, d) triples.
//! let estimates = [(0, 90f64.to_radians(), Some(0.5)), (33_000_000, 80f64.to_radians(), None)];
//! let (decisions, missing) = decide_all(&ControllerConfig::default(), &estimates);
//! assert_eq!(decisions[0].action, flightlog::messages::Action::Forward);
//! assert_eq!(decisions[1].action, flightlog::messages::Action::RollRight);
//! assert_eq!(missing, 0);
//! ```
#![deny(missing_docs)]
// Library code reads untrusted flight logs: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

mod ahead;
mod recorded;
mod reproduce;
mod run;
pub mod settings;
pub mod sweep;

pub use recorded::{RecordedFlight, RecordedSource};
pub use reproduce::{DISTANCE_TOLERANCE, Divergence, Reproduction, THETA_TOLERANCE_RAD, Verdict};
pub use run::{
    FrameSelection, ReflyOptions, ReplayOptions, ReplayOutcome, Watch, decide_all, pipeline_pays,
    refly, replay, replay_flight, sim_setup,
};
pub use settings::{Overrides, Resolved};

/// Everything that can go wrong in a replay.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading the source flight or writing the output.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// Writing the output.
    #[error(transparent)]
    Recorder(#[from] recorder::Error),
    /// Loading models.
    #[error(transparent)]
    Pilot(#[from] pilot::Error),
    /// The flight loop.
    #[error("{0}")]
    Flight(String),
    /// An override or setting that cannot be used.
    #[error("{0}")]
    Settings(String),
    /// A source flight that cannot be replayed this way.
    #[error("{0}")]
    Input(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
