//! `mmcsim.MmcError`: the library's errors as one Python exception type.

use pyo3::exceptions::PyException;
use pyo3::prelude::*;

use mmcsim::Error;

pyo3::create_exception!(
    mmcsim,
    MmcError,
    PyException,
    "An mmcsim error: the command line's one-line message. `field` names the file and field \
     (or the argument) that is wrong, None for failures that are not the input's; `exit_code` \
     is the command line's exit status for it (2: the input, 1: the machine)."
);

/// The Python exception for a library error.
pub fn to_py(e: Error) -> PyErr {
    let field = match &e {
        Error::Input { place, .. } => Some(place.clone()),
        Error::Io { path, .. } => Some(path.display().to_string()),
        _ => None,
    };
    let code = e.exit_code();
    let err = MmcError::new_err(e.to_string());
    Python::attach(|py| {
        let v = err.value(py);
        // Setting attributes on a fresh exception instance cannot fail short of memory.
        let _ = v.setattr("field", field);
        let _ = v.setattr("exit_code", code);
    });
    err
}

/// An `MmcError` about argument `arg` (a Python-side input error, exit status 2 on the CLI).
pub fn arg_error(arg: &str, what: impl Into<String>) -> PyErr {
    to_py(Error::input(arg, what))
}
