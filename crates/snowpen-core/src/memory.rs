//! Process memory: returning freed heap pages to the operating system.
//!
//! A long run passes through phases of very different size (a CSV import, the scene assembly,
//! the steps, the outputs). Memory a phase frees stays resident in the C allocator's heap and
//! counts in the resident set of every later phase unless it is handed back.

/// Hands the heap's free pages back to the operating system (glibc's `malloc_trim`), so that
/// memory freed by an earlier phase stops counting in the resident set. Costs one pass over
/// the allocator's free lists (milliseconds). A no-op where the C library has no such call.
pub fn return_free_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks and releases the allocator's own free lists; it is
    // thread-safe in glibc and takes no pointers.
    unsafe {
        libc::malloc_trim(0);
    }
}
