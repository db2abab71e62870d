//! Helpers shared by the test suites: the command line as a subprocess, the GPU backends (or
//! a skip).

use mmcsim::backend::gpu::GpuBackend;
use mmcsim::backend::Precision;
use mmcsim::Error;
use std::process::{Command, Output};

/// Runs the `mmcsim` binary of this build with `args` and waits for it.
pub fn mmcsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args(args)
        .output()
        .expect("run mmcsim")
}

/// A finished command's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts that a finished `mmcsim` succeeded, showing its stderr if not.
pub fn ok(o: &Output) {
    assert!(o.status.success(), "mmcsim failed: {}", stderr(o));
}

/// A GPU backend in `precision`, or `None` (with a message) where there is no usable adapter
/// and the environment does not require one (`MMCSIM_REQUIRE_GPU=1` makes it a failure).
pub fn gpu(precision: Precision) -> Option<GpuBackend> {
    match GpuBackend::new(precision, None) {
        Ok(b) => {
            eprintln!(
                "GPU test on {} ({precision}, subgroups: {})",
                b.adapter_description(),
                b.uses_subgroups()
            );
            Some(b)
        }
        Err(e @ Error::GpuUnavailable(_)) => {
            if std::env::var("MMCSIM_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("MMCSIM_REQUIRE_GPU=1 but no usable GPU adapter: {e}");
            }
            eprintln!("SKIPPED: no usable GPU adapter for {precision} ({e}); set MMCSIM_REQUIRE_GPU=1 to fail instead");
            None
        }
        Err(e) => panic!("GPU backend failed: {e}"),
    }
}
