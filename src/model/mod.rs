//! The modal model: circular frequencies, modal damping and mass-normalised mode
//! shapes at named degrees of freedom (DOFs).
//!
//! Mode `i` obeys `q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = sum_j phi_in[j,i] u_j(t)`
//! and output `k` is `y_k = sum_i phi_out[k,i] q_i` (or its velocity or acceleration).
//! Units are SI throughout: forces in N, torques in N*m, displacements in m,
//! rotations in rad, time in s, frequencies in rad/s.
//!
//! The on-disk format (a TOML manifest plus `.npz`/`.npy` arrays) lives in
//! [`crate::io::model_files`] and is documented in `docs/model-format.md`.

pub mod eos_a1;
pub mod example;
pub mod selection;
pub mod significance;
pub mod truncation;

pub use selection::ModeSelection;

use nalgebra::DMatrix;

use crate::error::{Error, Result};

/// Whether a DOF is driven (a force or torque input) or observed (a displacement or rotation output).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DofKind {
    /// A force (N) or torque (N*m) applied at the DOF.
    Input,
    /// A displacement (m) or rotation (rad) read at the DOF.
    Output,
}

/// One named degree of freedom: a row of mode-shape coefficients.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dof {
    /// Unique name, e.g. `modis_t_roll_torque` or `ceres_roll`.
    pub name: String,
    /// SI unit of the physical quantity: `N`, `N*m`, `m` or `rad`.
    #[serde(default = "default_unit")]
    pub unit: String,
    /// Free text: where the DOF is, which grid it came from.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
}

fn default_unit() -> String {
    "rad".to_string()
}

/// A modal model: `N` modes and its input and output DOFs.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalModel {
    /// Model name, shown in reports.
    pub name: String,
    /// Circular frequency of each mode, rad/s, `>= 0` (0 for rigid-body and gimbal modes).
    pub omega: Vec<f64>,
    /// Modal damping ratio of each mode, `>= 0`.
    pub zeta: Vec<f64>,
    /// Input DOFs, in row order of `phi_in`.
    pub inputs: Vec<Dof>,
    /// Output DOFs, in row order of `phi_out`.
    pub outputs: Vec<Dof>,
    /// Mode shapes at the input DOFs, `[n_in, N]`.
    pub phi_in: DMatrix<f64>,
    /// Mode shapes at the output DOFs, `[n_out, N]`.
    pub phi_out: DMatrix<f64>,
}

impl ModalModel {
    /// Number of modes `N`.
    pub fn n_modes(&self) -> usize {
        self.omega.len()
    }

    /// Checks shapes and values: lengths agree, every number finite, `omega, zeta >= 0`,
    /// DOF names unique. `place` names the source (a file) in the error.
    pub fn validate(&self, place: &str) -> Result<()> {
        let n = self.omega.len();
        let bad = |field: &str, what: String| Error::input(format!("{place}: {field}"), what);
        if n == 0 {
            return Err(bad("omega", "the model has no modes".into()));
        }
        if self.zeta.len() != n {
            return Err(bad(
                "zeta",
                format!("has {} entries, the model has {n} modes", self.zeta.len()),
            ));
        }
        for (i, &w) in self.omega.iter().enumerate() {
            if !w.is_finite() {
                return Err(bad("frequency", format!("mode {} is {w}", i + 1)));
            }
            if w < 0.0 {
                return Err(bad(
                    "frequency",
                    format!("mode {} is negative ({w})", i + 1),
                ));
            }
        }
        for (i, &z) in self.zeta.iter().enumerate() {
            if !z.is_finite() {
                return Err(bad("zeta", format!("mode {} is {z}", i + 1)));
            }
            if z < 0.0 {
                return Err(bad("zeta", format!("mode {} is negative ({z})", i + 1)));
            }
        }
        for (field, phi, dofs) in [
            ("phi_in", &self.phi_in, &self.inputs),
            ("phi_out", &self.phi_out, &self.outputs),
        ] {
            if phi.ncols() != n || phi.nrows() != dofs.len() {
                return Err(bad(
                    field,
                    format!(
                        "has shape [{}, {}], expected [{}, {n}] ({} DOFs x {n} modes)",
                        phi.nrows(),
                        phi.ncols(),
                        dofs.len(),
                        dofs.len()
                    ),
                ));
            }
            if let Some(pos) = phi.iter().position(|v| !v.is_finite()) {
                let (r, c) = (pos % phi.nrows(), pos / phi.nrows());
                return Err(bad(
                    field,
                    format!(
                        "entry [{r}, {c}] (DOF `{}`, mode {}) is {}",
                        dofs[r].name,
                        c + 1,
                        phi[(r, c)]
                    ),
                ));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for d in self.inputs.iter().chain(&self.outputs) {
            if d.name.trim().is_empty() {
                return Err(bad("inputs/outputs", "a DOF has an empty name".into()));
            }
        }
        for d in &self.inputs {
            if !seen.insert(&d.name) {
                return Err(bad(
                    "inputs",
                    format!("DOF name `{}` appears twice", d.name),
                ));
            }
        }
        seen.clear();
        for d in &self.outputs {
            if !seen.insert(&d.name) {
                return Err(bad(
                    "outputs",
                    format!("DOF name `{}` appears twice", d.name),
                ));
            }
        }
        Ok(())
    }

    /// Row index of input DOF `name`.
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inputs.iter().position(|d| d.name == name)
    }

    /// Row index of output DOF `name`.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.outputs.iter().position(|d| d.name == name)
    }

    /// Indices (0-based) of the modes with `omega == 0`.
    pub fn rigid_modes(&self) -> Vec<usize> {
        (0..self.n_modes())
            .filter(|&i| self.omega[i] == 0.0)
            .collect()
    }

    /// The model restricted to the given modes (0-based, in the order given).
    pub fn subset(&self, modes: &[usize]) -> ModalModel {
        let pick =
            |m: &DMatrix<f64>| DMatrix::from_fn(m.nrows(), modes.len(), |r, c| m[(r, modes[c])]);
        ModalModel {
            name: self.name.clone(),
            omega: modes.iter().map(|&i| self.omega[i]).collect(),
            zeta: modes.iter().map(|&i| self.zeta[i]).collect(),
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            phi_in: pick(&self.phi_in),
            phi_out: pick(&self.phi_out),
        }
    }

    /// Frequencies in Hz.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.omega
            .iter()
            .map(|w| w / (2.0 * std::f64::consts::PI))
            .collect()
    }
}

/// Row-major copy of a matrix: the `[row][mode]` layout backends and `.npz` files take
/// (nalgebra stores column-major).
pub fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.len());
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            v.push(m[(r, c)]);
        }
    }
    v
}
