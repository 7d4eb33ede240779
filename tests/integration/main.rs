//! sdt's integration tests: one binary, a small fixture helper, one module per concern.

mod fixture;

mod bad_pipelines;
mod cli;
mod concurrency;
mod crash;
mod data_stages;
mod field_stages;
mod fuzz_corpus;
mod release;
mod slurm;
