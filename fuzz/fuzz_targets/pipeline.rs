//! Pipeline text → plan: arbitrary bytes are parsed as a pipeline file and planned; sdt must
//! answer with a plan or an error, never a panic. The property is in `src/pipeline.rs`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sdt_fuzz::pipeline::check(data);
});
