//! Helpers shared by the integration tests of this crate.

/// Runs `f` in a fresh rayon pool of `threads` threads (for determinism across thread counts).
pub fn run_in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
