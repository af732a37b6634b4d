//! How a process runs libtorch: its thread count and the allocator behaviour the update needs.

/// Sets libtorch's intra-op thread count and keeps freed memory in the process.
///
/// Every minibatch step allocates and frees tensors of a few hundred kilobytes to a few
/// megabytes. glibc's malloc serves those with `mmap` (or returns the top of the heap with
/// `brk`) and gives them back on `free`, so each step paid for fresh zeroed pages from the
/// kernel: a fifth of a step's time at the paper's sizes went to page faults. Raising the
/// mmap and trim thresholds lets the freed blocks be reused; the cost is that the learner's
/// resident memory stays at its peak (tens of megabytes).
pub fn configure(threads: i32) {
    tch::set_num_threads(threads);
    keep_freed_memory();
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // glibc's largest mmap threshold (32 MiB on 64-bit); the trim threshold has no such cap.
    const MMAP_THRESHOLD: libc::c_int = 32 << 20;
    const TRIM_THRESHOLD: libc::c_int = 1 << 30;
    // SAFETY: mallopt only changes allocator tunables; it is safe at any time.
    let ok = unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    };
    if !ok {
        tracing::warn!("mallopt refused the allocator thresholds; updates will be slower");
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
