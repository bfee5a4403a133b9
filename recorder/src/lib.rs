//! The live loop (source → pilot → vehicle) and the recorder library that logs every stage of
//! it to a flight log without slowing it down.
//!
//! Not built yet: issue 6. This crate exports nothing until then.
