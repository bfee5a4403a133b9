//! Flight analysis with polars (time near the CBL, corrections, latency, model accuracy,
//! comparisons, fleets) and the Rerun timeline export.
//!
//! Not built yet: no issue filed. This crate exports nothing until then.
