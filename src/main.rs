//! The `sdt` binary: everything lives in the library; this only tunes the allocator and maps
//! the result to an exit code.

fn main() {
    keep_freed_memory();
    std::process::exit(sdt::cli::main());
}

/// Keeps memory that glibc's `malloc` frees in the process, for reuse, instead of handing it
/// back to the kernel.
///
/// By default glibc serves every block above 32 MiB (and, in threads other than the main one,
/// above a 64 MiB heap) with a fresh `mmap`, unmaps it on `free`, and trims the heap's top. A
/// training or fitting step allocates and frees tensors of tens of megabytes hundreds of times,
/// so the kernel zeroes and maps the same pages again every time: at 128³ a training step spent
/// a third of its wall time in page faults. One arena, no `mmap` and no trimming serve the same
/// blocks from the heap again: minor faults ÷ 10, system time ÷ 4, wall × 0.66–0.87 at 128³
/// (fits and evaluations × 0.7–0.93), × 0.90 to × 1.00 for the paper experiment's training,
/// artifacts bit for bit the same. The cost is memory: a heap that is never trimmed holds its
/// high-water mark (the paper's training, 11 GB while it steps against 7 GB, and a peak of
/// 13.3 GB against glibc's 12.1 GB). BENCHMARKS.md, "One malloc arena that keeps what it
/// frees, and zstd level 1".
///
/// A user who sets any `glibc.malloc.*` tunable in `GLIBC_TUNABLES` keeps glibc's behaviour
/// and their own settings (for instance `glibc.malloc.arena_max` on a machine with many cores,
/// where one arena could become a lock everyone waits on).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    let user_tuned = std::env::var_os("GLIBC_TUNABLES")
        .is_some_and(|t| t.to_string_lossy().contains("glibc.malloc."));
    if user_tuned {
        return;
    }
    // SAFETY: `mallopt` only changes malloc's parameters; it is called before any other thread
    // exists, and each setting is a documented, valid value (glibc ignores what it rejects).
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX);
    }
}

/// Other platforms' allocators are left as they are.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
