//! The host CPU as the CPU backends see it: its model name and their rayon pools.
//!
//! Shared by [`super::reference`] and [`super::simd`] so that `--threads` means the same
//! thing for both.

use crate::error::{Error, Result};

/// A rayon pool of `threads` workers, or `None` for rayon's global pool (all cores).
pub fn thread_pool(threads: Option<usize>) -> Result<Option<rayon::ThreadPool>> {
    threads
        .map(|t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| Error::Numerical(format!("cannot start {t} CPU threads: {e}")))
        })
        .transpose()
}

/// Name of this machine's CPU, from /proc/cpuinfo where there is one.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|v| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}
