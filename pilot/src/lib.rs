//! The paper's method: preprocessing, the two ONNX regression models through ONNX Runtime, and
//! Algorithm 1 as a pure state machine (DESIGN.md §4).
//!
//! Not built yet: issue 4. This crate exports nothing until then.
