//! Tensor memory kept for reuse. libtorch's CPU allocator asks `malloc` for every
//! tensor; glibc serves blocks over 32 MB (a batch of 224² feature maps is 50–200 MB)
//! with a fresh `mmap` and returns them with `munmap` on free, so every training step
//! page-faults its widest tensors in again — measured here, a fifth to a quarter of a
//! bf16 training step (2 threads: GT 1401 → 1096 ms, GR-ConvNet 1347 → 1016 ms).
//! At start the binary tells glibc to serve every block from the heap and not to trim
//! it, so freed tensor memory is reused (what a caching allocator does). The price is
//! some fragmentation: peak resident memory of `bench`'s forward + b16 training step,
//! GT 1843 → 2146 MiB, GR-ConvNet 1676 → 1644, GG-CNN 655 → 640. `GTPCL_KEEP_MEMORY=0`
//! leaves glibc's defaults (memory goes back to the system after each step). Other C
//! libraries: nothing is changed. Tried and dropped: the policy for the training
//! commands only — GT's bf16 forward at batch 1 was then slower (38–40 ms against
//! 25–28 ms with it, 2 threads), and GR-ConvNet's moved inside this machine's noise.

/// Applies the policy above unless `GTPCL_KEEP_MEMORY=0`; returns whether it did.
pub fn keep_freed_memory() -> bool {
    if std::env::var("GTPCL_KEEP_MEMORY").is_ok_and(|v| v == "0") {
        return false;
    }
    glibc::keep()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)] // one FFI call into glibc's documented allocator settings
mod glibc {
    use std::ffi::c_int;

    // <malloc.h>
    const M_TRIM_THRESHOLD: c_int = -1;
    const M_MMAP_MAX: c_int = -4;

    extern "C" {
        fn mallopt(param: c_int, value: c_int) -> c_int;
    }

    pub fn keep() -> bool {
        // SAFETY: mallopt only changes allocator parameters; both are documented
        // settings and may be changed at any time (returns 1 on success).
        unsafe { mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, c_int::MAX) == 1 }
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
mod glibc {
    pub fn keep() -> bool {
        false
    }
}
