//! Scenarios and studies given as a path or as a dictionary: a dictionary becomes the TOML
//! text of the file it stands for, value by value (floats keep their bits), and the library
//! parses it exactly as it parses a file.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::errors::arg_error;

/// The TOML value of a Python value: dicts (string keys) become tables, lists and tuples
/// arrays, and bools, ints, floats, strings and `os.PathLike` themselves; `at` is the key
/// path for the error naming `arg`.
fn to_toml(arg: &str, at: &str, obj: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    let bad = |what: String| arg_error(arg, format!("{at}: {what}"));
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return match obj.extract::<i64>() {
            Ok(v) => Ok(toml::Value::Integer(v)),
            Err(_) => Err(bad(format!(
                "integer {} does not fit in 64 bits",
                obj.repr()?
            ))),
        };
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, v) in d.iter() {
            let Ok(key) = k.extract::<String>() else {
                return Err(bad(format!("keys must be strings, got {}", k.repr()?)));
            };
            let here = if at.is_empty() {
                key.clone()
            } else {
                format!("{at}.{key}")
            };
            t.insert(key, to_toml(arg, &here, &v)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items = obj
            .try_iter()?
            .enumerate()
            .map(|(i, v)| to_toml(arg, &format!("{at}[{i}]"), &v?))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(items));
    }
    // numpy scalars and os.PathLike: through their Python value.
    if let Ok(item) = obj.call_method0("item") {
        if !item.is(obj) {
            return to_toml(arg, at, &item);
        }
    }
    if let Ok(p) = obj.extract::<PathBuf>() {
        return Ok(toml::Value::String(p.display().to_string()));
    }
    Err(bad(format!(
        "cannot be written in TOML: {}",
        obj.get_type().name()?
    )))
}

/// A scenario or study given as a path or as a dictionary (named `<dict>` in errors, its
/// relative paths resolved against `base_dir`). Returns the TOML text (None for a path: the
/// library reads the file) and the path it is known by.
pub fn source(
    arg: &str,
    obj: &Bound<'_, PyAny>,
    base_dir: Option<PathBuf>,
) -> PyResult<(Option<String>, PathBuf)> {
    if obj.is_instance_of::<PyDict>() {
        let value = to_toml(arg, "", obj)?;
        let text = toml::to_string(&value)
            .map_err(|e| arg_error(arg, format!("cannot be written as TOML: {e}")))?;
        let path = base_dir.unwrap_or_default().join("<dict>");
        return Ok((Some(text), path));
    }
    let path: PathBuf = obj
        .extract()
        .map_err(|_| arg_error(arg, "expected a path (str or os.PathLike) or a dict"))?;
    Ok((None, path))
}
