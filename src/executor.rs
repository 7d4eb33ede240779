//! Executors: where nodes run.

pub mod local;

pub use local::LocalExecutor;
