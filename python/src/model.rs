//! `mmcsim.Model`: a modal model loaded from files, built from arrays or imported from NASTRAN.

use std::collections::BTreeMap;
use std::path::PathBuf;

use mmcsim::io::model_files::{export_model, load_model, save_model};
use mmcsim::io::nastran::{import, DampingSpec, ImportOptions};
use mmcsim::model::{row_major, Dof, ModalModel};
use nalgebra::DMatrix;
use numpy::PyArrayDyn;
use pyo3::prelude::*;

use crate::arrays::{real_nd, to_numpy};
use crate::errors::{arg_error, to_py};

/// A modal model: `omega` (rad/s), `zeta`, mass-normalised shapes at named input and output
/// DOFs (the library's `ModalModel`).
#[pyclass(module = "mmcsim", frozen)]
pub struct Model {
    /// The model.
    pub inner: ModalModel,
    /// The NASTRAN import's report, for imported models.
    report: Option<String>,
}

/// A DOF from a name or a `(name, unit)` pair; `unit` when only a name is given.
fn dof(item: &Bound<'_, PyAny>, unit: &str, arg: &str) -> PyResult<Dof> {
    let (name, unit) = if let Ok(name) = item.extract::<String>() {
        (name, unit.to_string())
    } else if let Ok((name, unit)) = item.extract::<(String, String)>() {
        (name, unit)
    } else {
        return Err(arg_error(
            arg,
            format!(
                "each entry must be a name or a (name, unit) pair, got {}",
                item.repr()?
            ),
        ));
    };
    Ok(Dof {
        name,
        unit,
        description: String::new(),
    })
}

/// A `[rows, cols]` matrix from a 2-D array argument.
fn matrix(py: Python<'_>, arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<DMatrix<f64>> {
    let r = real_nd(py, arg, obj, &[2], "a 2-D array [DOFs, modes]")?;
    Ok(DMatrix::from_row_slice(r.shape[0], r.shape[1], &r.values))
}

#[pymethods]
impl Model {
    /// Loads a model (docs/model-format.md).
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    ///     The model's ``model.toml``, or the directory holding it.
    ///
    /// Returns
    /// -------
    /// Model
    ///
    /// Raises
    /// ------
    /// MmcError
    ///     The file and field that is wrong (``field``).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let loaded = py.detach(|| load_model(&path)).map_err(to_py)?;
        Ok(Self {
            inner: loaded.model,
            report: None,
        })
    }

    /// A model from arrays, checked as a model file is.
    ///
    /// Parameters
    /// ----------
    /// omega, zeta : array_like, shape (modes,)
    ///     Circular frequencies (rad/s, 0 for rigid modes) and damping ratios.
    /// phi_in : array_like, shape (inputs, modes)
    ///     Mass-normalised mode shapes at the input DOFs.
    /// phi_out : array_like, shape (outputs, modes)
    ///     Mode shapes at the output DOFs.
    /// inputs, outputs : sequence of str or (str, str)
    ///     DOF names, or ``(name, unit)`` pairs (default units ``N*m`` and ``rad``).
    /// name : str
    ///     Model name.
    ///
    /// Returns
    /// -------
    /// Model
    ///
    /// Raises
    /// ------
    /// MmcError
    ///     A bad array (``field`` names the argument).
    #[staticmethod]
    #[pyo3(signature = (omega, zeta, phi_in, phi_out, inputs, outputs, name = "model"))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        py: Python<'_>,
        omega: &Bound<'_, PyAny>,
        zeta: &Bound<'_, PyAny>,
        phi_in: &Bound<'_, PyAny>,
        phi_out: &Bound<'_, PyAny>,
        inputs: Vec<Bound<'_, PyAny>>,
        outputs: Vec<Bound<'_, PyAny>>,
        name: &str,
    ) -> PyResult<Self> {
        let omega = real_nd(py, "omega", omega, &[1], "a 1-D array [modes]")?.values;
        let zeta = real_nd(py, "zeta", zeta, &[1], "a 1-D array [modes]")?.values;
        let model = ModalModel {
            name: name.to_string(),
            omega,
            zeta,
            inputs: inputs
                .iter()
                .map(|d| dof(d, "N*m", "inputs"))
                .collect::<PyResult<_>>()?,
            outputs: outputs
                .iter()
                .map(|d| dof(d, "rad", "outputs"))
                .collect::<PyResult<_>>()?,
            phi_in: matrix(py, "phi_in", phi_in)?,
            phi_out: matrix(py, "phi_out", phi_out)?,
        };
        model.validate("Model.from_arrays").map_err(to_py)?;
        Ok(Self {
            inner: model,
            report: None,
        })
    }

    /// Imports NASTRAN normal modes, as ``mmcsim model import-nastran`` (docs/models.md).
    ///
    /// Parameters
    /// ----------
    /// results : str or os.PathLike
    ///     The F06, or a punch file with real eigenvectors.
    /// dofs : str or os.PathLike
    ///     The DOFS.toml binding grid points and components to named DOFs.
    /// damping : float or str
    ///     One ratio for every mode, or a damping table file.
    /// rigid_tol : float
    ///     Modes below this frequency (Hz) are rigid.
    /// subcase : int, optional
    ///     The subcase to read.
    /// mass_from : str or os.PathLike, optional
    ///     An F06 to read the generalized masses from.
    /// name : str, optional
    ///     Model name.
    ///
    /// Returns
    /// -------
    /// Model
    ///     With the import's report in ``import_report``.
    #[staticmethod]
    #[pyo3(signature = (results, dofs, damping, rigid_tol = 0.01, subcase = None, mass_from = None, name = None))]
    #[allow(clippy::too_many_arguments)]
    fn import_nastran(
        py: Python<'_>,
        results: PathBuf,
        dofs: PathBuf,
        damping: &Bound<'_, PyAny>,
        rigid_tol: f64,
        subcase: Option<u32>,
        mass_from: Option<PathBuf>,
        name: Option<String>,
    ) -> PyResult<Self> {
        let damping = match damping.extract::<f64>() {
            Ok(z) => z.to_string(),
            Err(_) => damping.extract::<String>()?,
        };
        let spec = DampingSpec::parse(&damping).map_err(to_py)?;
        let options = ImportOptions {
            rigid_tolerance_hz: rigid_tol,
            subcase,
            generalized_mass_from: mass_from,
            name,
            ..ImportOptions::default()
        };
        let imported = py
            .detach(|| import(&results, &dofs, &spec, &options))
            .map_err(to_py)?;
        Ok(Self {
            inner: imported.model,
            report: Some(imported.report.to_string()),
        })
    }

    /// Writes the interchange export ``dir/model.npz`` and ``dir/model.json``, as
    /// ``mmcsim model export``.
    ///
    /// Parameters
    /// ----------
    /// dir : str or os.PathLike
    ///     Output directory (created).
    fn export(&self, py: Python<'_>, dir: PathBuf) -> PyResult<()> {
        py.detach(|| export_model(&self.inner, &dir)).map_err(to_py)
    }

    /// Writes the model in the model format (``dir/model.toml`` + arrays), loadable by
    /// :meth:`load` and the command line.
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<()> {
        py.detach(|| save_model(&self.inner, &BTreeMap::new(), &dir))
            .map_err(to_py)
    }

    /// Model name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// Number of modes.
    #[getter]
    fn n_modes(&self) -> usize {
        self.inner.n_modes()
    }

    /// Circular frequencies, rad/s, ``[modes]``.
    #[getter]
    fn omega<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.inner.omega.clone(), &[self.inner.n_modes()])
    }

    /// Damping ratios, ``[modes]``.
    #[getter]
    fn zeta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.inner.zeta.clone(), &[self.inner.n_modes()])
    }

    /// Input mode shapes, ``[inputs, modes]``.
    #[getter]
    fn phi_in<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m = &self.inner.phi_in;
        to_numpy(py, row_major(m), &[m.nrows(), m.ncols()])
    }

    /// Output mode shapes, ``[outputs, modes]``.
    #[getter]
    fn phi_out<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m = &self.inner.phi_out;
        to_numpy(py, row_major(m), &[m.nrows(), m.ncols()])
    }

    /// Input DOF names, in row order of ``phi_in``.
    #[getter]
    fn inputs(&self) -> Vec<String> {
        self.inner.inputs.iter().map(|d| d.name.clone()).collect()
    }

    /// Output DOF names, in row order of ``phi_out``.
    #[getter]
    fn outputs(&self) -> Vec<String> {
        self.inner.outputs.iter().map(|d| d.name.clone()).collect()
    }

    /// Units of the input DOFs.
    #[getter]
    fn input_units(&self) -> Vec<String> {
        self.inner.inputs.iter().map(|d| d.unit.clone()).collect()
    }

    /// Units of the output DOFs.
    #[getter]
    fn output_units(&self) -> Vec<String> {
        self.inner.outputs.iter().map(|d| d.unit.clone()).collect()
    }

    /// The NASTRAN import's report (None unless imported).
    #[getter]
    fn import_report(&self) -> Option<String> {
        self.report.clone()
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(name={:?}, modes={}, inputs={}, outputs={})",
            self.inner.name,
            self.inner.n_modes(),
            self.inner.inputs.len(),
            self.inner.outputs.len()
        )
    }
}
