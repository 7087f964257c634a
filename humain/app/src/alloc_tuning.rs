//! Keeps freed memory in the process instead of handing it back to the kernel.
//!
//! A training step allocates and frees the same large buffers (activations, im2col
//! matrices, gradients of tens to hundreds of MB) every step. glibc's malloc serves large
//! blocks with fresh `mmap`s and returns them with `munmap`, trims the heap top, and
//! deletes a worker thread's whole arena heap when it empties, so every step paid for page
//! faults and the kernel zeroing each page again: `perf` on `humain bench train-step` put
//! about a quarter of the student step in `exc_page_fault` / `clear_page` (2.9 million
//! minor faults in 8 steps). One arena, no mmap for large blocks and a trim threshold of
//! 1 GiB let malloc reuse its pages: 0.25 million faults and a lower peak RSS in the same
//! run (`/usr/bin/time -v`, see the commit that added this file).

/// Call once at start-up, before the first large allocation. A no-op off glibc.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // From glibc's <malloc.h>.
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_MAX: i32 = -4;
        const M_ARENA_MAX: i32 = -8;
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        // SAFETY: mallopt only sets allocator parameters; glibc takes its own lock.
        unsafe {
            // Worker threads share the main heap: a per-thread arena is deleted, pages and
            // all, whenever it empties. Our allocations are few and large, so the shared
            // lock costs nothing measurable.
            mallopt(M_ARENA_MAX, 1);
            // Large blocks come from the heap, where freed pages are reused.
            mallopt(M_MMAP_MAX, 0);
            // Give memory back only when more than 1 GiB at the heap top is free.
            mallopt(M_TRIM_THRESHOLD, 1 << 30);
        }
    }
}
