//! The properties sdt's fuzz targets check. Each lives in a module of its own that depends on
//! `sdt` alone, so the stable test suite replays the same checks over a corpus
//! (`tests/integration/fuzz_corpus.rs` includes the module by path).

pub mod pipeline;
