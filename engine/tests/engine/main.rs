//! The engine's integration tests, on its test kinds only (no domain crate is compiled):
//! determinism across thread counts, incremental reruns from the execution log, and a
//! model-based test against clean runs.

mod fixture;

mod determinism;
mod incremental;
mod model;
mod versions;
