//! Helpers shared by the test suites: the GPU backends (or a skip).

use mmcsim::backend::gpu::GpuBackend;
use mmcsim::backend::Precision;
use mmcsim::Error;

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
