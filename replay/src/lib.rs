//! Deterministic re-runs of recorded flights through new models or controller thresholds.
//!
//! Not built yet: no issue filed. This crate exports nothing until then.
