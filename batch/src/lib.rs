//! Many flights through many variants (models, controller configurations, `--set` overrides)
//! as a run that engines which already exist can schedule: a directory with a frozen manifest
//! ([`plan`]), shards that any process can run in any order and rerun without redoing finished
//! work ([`run_shard`]), a status that says what to resubmit ([`status`]), one table of every
//! row ([`merge`]) and the paired answer ([`ab`]).
//!
//! Layout of a run directory (docs/FORMAT.md, "Batch runs"):
//!
//! ```text
//! RUN/manifest.json                               the plan, frozen
//! RUN/out/variant=NAME/FLIGHT.mcap                each flight × variant's replay
//! RUN/rows/variant=NAME/FLIGHT.parquet            its metric row (hive-partitioned dataset)
//! ```
//!
//! Outputs are keyed by flight × variant, never by shard: a retried, reordered or re-sharded
//! run keeps what is done. Every output is written as `.part` and renamed.
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod ab;
mod manifest;
mod rows;
mod run;
mod variants;

pub use ab::{AbOptions, AbReport, MetricAb, ab, ab_table};
pub use manifest::{FileRef, Manifest, PlanOptions, PlannedFlight, PlannedVariant, plan};
pub use rows::{Row, fleet_rows, merge, read_rows, row_columns, rows_frame, write_row};
pub use run::{
    ItemOutcome, ShardReport, Status, StatusReport, output_path, row_path, rows_of_flights,
    run_shard, status,
};
pub use variants::{Mode, VariantSpec, parse_variants};

/// Everything that can go wrong in a batch run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input: a variants file, a manifest, a flight list that cannot be used as given.
    #[error("{0}")]
    Input(String),
    /// The machine: a file that cannot be read or written, a model that changed since the
    /// plan, the runtime.
    #[error("{0}")]
    Infrastructure(String),
    /// polars.
    #[error("polars: {0}")]
    Polars(#[from] polars::error::PolarsError),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn io_error(path: &std::path::Path, what: &str, e: impl std::fmt::Display) -> Error {
    Error::Infrastructure(format!("{}: {what}: {e}", path.display()))
}

/// Writes `bytes` to `path` through `path.part` and a rename.
fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    let part = part_path(path);
    std::fs::write(&part, bytes).map_err(|e| io_error(&part, "cannot write", e))?;
    std::fs::rename(&part, path).map_err(|e| io_error(path, "cannot rename into place", e))
}

/// `PATH.part`.
fn part_path(path: &std::path::Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    path.with_file_name(name)
}
