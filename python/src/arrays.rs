//! numpy in and out: any real array-like to `f64` values in row-major order with its shape,
//! and `f64` values back to an array of a given shape.

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::arg_error;

/// A real array: row-major values and shape.
pub struct Real {
    /// Values in row-major (C) order, whatever the input's strides.
    pub values: Vec<f64>,
    /// Shape.
    pub shape: Vec<usize>,
}

/// `obj` as a real array. Booleans, integers and floats of any width are converted to `f64`
/// exactly as numpy converts them; complex, object and string arrays are refused naming `arg`.
/// Non-contiguous and reversed views are read in their logical order (copied once).
pub fn real(py: Python<'_>, arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<Real> {
    let np = py.import("numpy")?;
    let a = np.call_method1("asarray", (obj,))?;
    let dtype = a.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        return Err(arg_error(
            arg,
            format!(
                "expected an array of real numbers, got dtype {}",
                dtype.str()?
            ),
        ));
    }
    let a = if kind == "f" && dtype.getattr("itemsize")?.extract::<usize>()? == 8 {
        a
    } else {
        a.call_method1("astype", ("float64",))?
    };
    let arr: PyReadonlyArrayDyn<'_, f64> = a.extract()?;
    let shape = arr.shape().to_vec();
    // `as_slice` also accepts Fortran-ordered arrays (memory order, not row-major): only a
    // C-contiguous array is copied as it lies.
    let values = match arr.as_slice() {
        Ok(s) if arr.is_c_contiguous() => s.to_vec(),
        _ => arr.as_array().iter().copied().collect(),
    };
    Ok(Real { values, shape })
}

/// `obj` as a real array of `ndim` dimensions (the message names `arg` and `what` it holds).
pub fn real_nd(
    py: Python<'_>,
    arg: &str,
    obj: &Bound<'_, PyAny>,
    ndims: &[usize],
    what: &str,
) -> PyResult<Real> {
    let r = real(py, arg, obj)?;
    if !ndims.contains(&r.shape.len()) {
        return Err(arg_error(
            arg,
            format!("expected {what}, got an array of shape {:?}", r.shape),
        ));
    }
    Ok(r)
}

/// `values` as a numpy array of `shape` (row-major).
pub fn to_numpy<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), values)
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}
