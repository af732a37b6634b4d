//! How a process runs libtorch: its thread count and the allocator behaviour the update needs.

/// Sets libtorch's intra-op thread count and keeps freed memory in the process
/// ([`keep_freed_memory`]).
pub fn configure(threads: i32) {
    tch::set_num_threads(threads);
    keep_freed_memory();
}

/// Makes freed memory stay in the process, to be reused without page faults.
///
/// Every minibatch step allocates and frees the same tensors again: a few hundred kilobytes
/// to a few megabytes at the paper's sizes, hundreds of megabytes for the entity network at
/// scale (its GU embeddings are B · M · K · d floats). glibc's malloc serves large blocks with
/// `mmap` (or returns the top of the heap with `brk`) and gives them back on `free`, so each
/// step paid for fresh zeroed pages from the kernel: a fifth of a step's time at the paper's
/// sizes, and more than half of entity.toml's update at m30 (docs/results/scale.md), went to
/// page faults. So every block comes from the heap (no `mmap`), the heap is never trimmed,
/// and every thread allocates from the main arena: another thread's arena maps any block
/// larger than its 64 MiB heaps whatever the settings, and the learner's update runs on a
/// thread of its own. The cost: the process's resident memory stays at its peak, and
/// fragmentation can raise that peak above what is live at once.
///
/// The arena setting holds only for threads that have not allocated yet: call this first
/// thing in `main`, before any thread starts (the learner does; [`configure`] calls it again).
pub fn keep_freed_memory() {
    set_allocator();
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn set_allocator() {
    // mallopt(3): M_ARENA_MAX 1 shares the main arena, M_MMAP_MAX 0 serves every request
    // from its heap, M_TRIM_THRESHOLD -1 disables trimming.
    // SAFETY: mallopt only changes allocator tunables; it is safe at any time.
    let ok = unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1) == 1
            && libc::mallopt(libc::M_MMAP_MAX, 0) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, -1) == 1
    };
    if !ok {
        tracing::warn!("mallopt refused the allocator settings; updates will be slower");
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set_allocator() {}
