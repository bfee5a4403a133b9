//! Flight analysis with polars: the frame table, time near the CBL, corrections and
//! oscillation, latency breakdowns, model accuracy against truth, failure windows, A/B
//! comparison of two runs and fleets of many flights.
//!
//! * [`read_flight`]: one pass over a flight log, messages joined per frame on `frame_seq`
//!   (images counted and timed without decoding them), duplicates and orphans reported;
//! * [`frame_table`]: one row per frame as a polars `DataFrame` (`cbl table`);
//! * [`analyze`]: the [`FlightMetrics`] of a flight, with every definition in [`DEFINITIONS`];
//!   [`analyze_file`] reads and analyses one file with its own thresholds;
//! * [`tables`]: the metrics as rows of text, as `cbl analyze` and `cbl report` show them;
//! * [`compare()`]: two runs frame for frame; [`Condition`] for CI gates;
//! * [`fleet`]: a table of many flights and their aggregates by models and configuration;
//! * [`select`]: frames chosen by an expression over the frame table (`cbl mine`);
//! * [`shadow`]: what really flew in a shadow flight, as a run to compare the shadow with.
//!
//! ```no_run
//! let flight = analysis::read_flight("flight.mcap".as_ref())?;
//! let metrics = analysis::analyze(&flight, &analysis::Thresholds::for_flight(&flight))?;
//! println!("{:.0} % of the time near the CBL", 100.0 * metrics.near_cbl.both_share);
//! # Ok::<(), analysis::Error>(())
//! ```
#![deny(missing_docs)]
// Library code reads untrusted flight logs: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod compare;
pub mod fleet;
mod metrics;
pub mod plot;
mod read;
pub mod select;
pub mod shadow;
pub mod smoothness;
mod table;
pub mod tables;
mod windows;

pub use compare::{Comparison, Condition, compare};
pub use metrics::{
    Accuracy, Corrections, Counts, DEFINITIONS, Episode, Episodes, FlightMetrics, Near, Outcome,
    Quantiles, Thresholds, analyze, analyze_file, analyze_table, episodes, reversals, scalar_names,
};
/// The table type of every table here (polars).
pub use polars::prelude::DataFrame;
pub use read::{
    Command, Estimate, Event, Flight, FlightBuilder, Flown, Frame, Timing, Truth, read_flight,
    read_flight_with_images,
};
pub use smoothness::{Smoothness, Swing};
pub use table::{COLUMNS, STAGES, export_table, frame_table, stage_durations_ms, write_table};
pub use windows::{FailureWindow, Severity, failure_windows};

/// Everything that can go wrong in analysis.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading a flight log.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// polars.
    #[error("polars: {0}")]
    Polars(#[from] polars::error::PolarsError),
    /// Writing an output.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// An input that cannot be analysed this way.
    #[error("{0}")]
    Input(String),
    /// The analysis of a flight failed.
    #[error("{}: analysis failed", path.display())]
    Analysis {
        /// The flight log.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: Box<Error>,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
