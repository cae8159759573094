//! Large buffers of events backed by transparent huge pages where the kernel offers them
//! (Linux's `madvise` mode, as numpy asks for its large arrays): filling a buffer of a
//! whole recording then takes a page fault per 2 MiB rather than per 4 KiB (a 3.5 M-event
//! EVT 3.0 file decoded in 55 ms with 4 KiB pages, 29 ms with huge pages). Elsewhere, and for small buffers, a plain
//! allocation.

/// Buffers at least this large ask for huge pages.
pub const HUGE_BYTES: usize = 4 << 20;

/// A vector with room for `n` items, its memory advised for huge pages when large.
pub fn with_capacity<T>(n: usize) -> Vec<T> {
    let v: Vec<T> = Vec::with_capacity(n);
    let bytes = v.capacity() * std::mem::size_of::<T>();
    #[cfg(target_os = "linux")]
    if bytes >= HUGE_BYTES {
        // The whole 2 MiB pages inside the allocation.
        let start = v.as_ptr() as usize;
        let aligned = start.next_multiple_of(2 << 20);
        let end = (start + bytes) & !((2 << 20) - 1);
        if end > aligned {
            // SAFETY: the range lies inside this vector's allocation; MADV_HUGEPAGE only
            // advises the kernel and changes no contents. A refusal is harmless.
            unsafe {
                libc::madvise(
                    aligned as *mut libc::c_void,
                    end - aligned,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
    let _ = bytes;
    v
}
