//! glibc malloc settings for a process that runs the CPU engine: its steps allocate the same
//! large buffers every frame (tens of MB of activations at 512x256, more in training).
//!
//! With glibc's default (dynamic) thresholds the freed buffers go back to the kernel between
//! steps, and the next step takes page faults on all of them again. Keeping freed memory costs
//! nothing per step: the same buffers are needed again right away. The node, `train`,
//! `evaluate` and `bench_step` call [`keep_freed_memory`] first thing in `main`; what it
//! measured is in model/NETWORK.md (training step) and README-perception_node.md (the node).

/// Environment variable that keeps glibc's defaults (`SCENEFILTER_MALLOC=default`), e.g.
/// to measure what this changes.
pub const MALLOC_ENV: &str = "SCENEFILTER_MALLOC";

/// Largest buffer served from the heap rather than by its own mmap (glibc's maximum on
/// 64-bit: half of a thread arena's 64 MiB heap).
const MMAP_THRESHOLD: i32 = 32 << 20;
/// Free memory at the top of a heap kept rather than given back to the kernel.
const TRIM_THRESHOLD: i32 = 512 << 20;
/// Extra memory asked for each time a heap grows.
const TOP_PAD: i32 = 64 << 20;

/// Applies the settings above, unless the user chose glibc's own (`MALLOC_*_`,
/// `GLIBC_TUNABLES` or `SCENEFILTER_MALLOC=default` in the environment). Returns whether it
/// did. Call it first thing in `main`, before other threads allocate.
pub fn keep_freed_memory() -> bool {
    let user_chose = std::env::vars_os().any(|(k, v)| {
        let k = k.to_string_lossy();
        (k.starts_with("MALLOC_") && k.ends_with('_'))
            || k == "GLIBC_TUNABLES"
            || (k == MALLOC_ENV && v == "default")
    });
    if user_chose {
        return false;
    }
    apply()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn apply() -> bool {
    // SAFETY: mallopt only changes allocator parameters; glibc serialises it internally.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
            && libc::mallopt(libc::M_TOP_PAD, TOP_PAD) == 1
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn apply() -> bool {
    false
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_takes_every_setting() {
        // mallopt refuses an out-of-range value (returns 0): the constants must be in range.
        assert!(super::apply());
    }
}
