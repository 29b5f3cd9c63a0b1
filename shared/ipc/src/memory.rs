//! [`trim_heap`]: hand the memory a process freed after its start-up back to the system.

/// Returns the heap's free memory to the system (glibc `malloc_trim`). A vehicle parses the
/// whole scenario (every vehicle's spec, the TOML document) to use its own part; the allocator
/// keeps what was freed resident, and at N = 1024 that was most of each vehicle's 1.9 MiB
/// heap, times a thousand processes. Call once, after start-up, before the run.
pub fn trim_heap() {
    // SAFETY: `malloc_trim` only releases free heap pages; no pointer is invalidated.
    unsafe {
        libc::malloc_trim(0);
    }
}
