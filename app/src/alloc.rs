//! The process's allocator policy: keep freed memory between forward passes (glibc's mallopt, set once at
//! start by `main`). Process-global, so it lives in the binary, never in a library.
//!
//! A forward pass allocates and frees tens of megabytes of tensors (the decoder's patch matrices are 13 MB
//! each). glibc's malloc serves blocks above its mmap threshold with fresh `mmap`s and hands freed heap
//! tops back with `brk`, so every pass faulted in and zeroed those pages again: a profile of the tiny
//! forward pass spent about a quarter of its time in the kernel's page-fault path. Raising both
//! thresholds once per process keeps the memory mapped and reused.

/// glibc's largest mmap threshold on 64-bit targets (`HEAP_MAX_SIZE / 2`, 32 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD_BYTES: libc::c_int = 32 << 20;
/// Freed memory above this much at the heap top stays with the process.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD_BYTES: libc::c_int = 1 << 30;

/// Tunes glibc's malloc for repeated forward passes (see the module docs); returns whether both settings
/// were taken. A no-op returning false on other platforms and C libraries. Call it once, early in `main`:
/// it changes the allocator of the whole process.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only sets one of glibc's malloc parameters; it takes no pointers and is safe
        // to call at any time (glibc takes its arena lock). Both are set even if the first is refused.
        let mmap = unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) };
        let trim = unsafe { libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) };
        mmap == 1 && trim == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn glibc_takes_the_settings() {
        let taken = super::keep_freed_memory();
        assert_eq!(taken, cfg!(all(target_os = "linux", target_env = "gnu")));
    }
}
