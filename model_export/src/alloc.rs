//! Keeping freed memory for reuse: training allocates and frees tensors of
//! megabytes thousands of times per update. glibc serves blocks above its
//! mmap threshold with fresh `mmap`s and returns them with `munmap`, and
//! trims the heap top as it empties, so every such tensor costs page faults
//! and zero-filling in the kernel: measured on the lean training bench,
//! 22 s of system time against 21 s of user time, and matrix products at a
//! third of their speed. Raising the thresholds keeps those blocks in the
//! heap, reused without faults (system time 0.7 s).
//!
//! It only sets the allocator's parameters and must not be called from library
//! code: only `model-export`'s `main` calls it, at start-up, so tests and
//! `hil-sim` keep glibc's defaults.

/// Tunes the process's allocator for training (see the module
/// documentation); a no-op where the C library is not glibc. Call it at
/// the start of a program, before threads start.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before other
    // threads allocate (and glibc serialises it anyway).
    unsafe {
        // The largest mmap threshold glibc accepts on 64-bit (32 MiB):
        // tensors below it come from the heap.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        // Never give the heap top back to the kernel.
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        // Grow the heap by 256 MiB at a time rather than page by page.
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
