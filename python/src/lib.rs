//! `mmcsim._native`: the Python bindings of the `mmcsim` library (PyO3 + numpy).
//!
//! A thin layer: arguments are converted to the library's types, the library runs with the GIL
//! released, and its results come back as numpy arrays and dictionaries. Every error becomes
//! an `mmcsim.MmcError` carrying the command line's one-line message and a `field` attribute
//! (the file and field, or the argument, that is wrong). Long calls report through the
//! library's progress interface to an optional callback and stop on Ctrl-C.

use pyo3::prelude::*;

mod arrays;
mod errors;
mod model;
mod runs;
mod simulate;
mod source;
mod watch;

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MmcError", m.py().get_type::<errors::MmcError>())?;
    m.add_class::<model::Model>()?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(runs::jitter, m)?)?;
    m.add_function(wrap_pyfunction!(runs::run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(runs::study_table, m)?)?;
    m.add_function(wrap_pyfunction!(runs::gpu_info, m)?)?;
    m.add("ARCSEC_PER_RAD", mmcsim::ARCSEC_PER_RAD)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
