//! sdt's integration tests: one binary, a small fixture helper, one module per concern. The
//! engine's own integration tests (test kinds only) are in `engine/tests/`.

mod fixture;

mod bad_pipelines;
mod bad_stages;
mod cli;
mod concurrency;
mod crash;
mod data_stages;
mod field_stages;
mod fuzz_corpus;
mod golden;
mod infer;
mod kinds;
mod protocol;
mod release;
mod report;
mod slurm;
mod structure;
