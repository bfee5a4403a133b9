//! Corridor simulator: procedural corridors, a pinhole renderer, exact CBL ground truth,
//! AR.Drone-like dynamics and NITRCorrV1-style dataset export.
//!
//! Not built yet: issue 3. This crate exports nothing until then.
