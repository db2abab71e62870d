//! The batch integrator interface that every backend implements.
//!
//! A [`Batch`] holds `n_cases x n_modes` modal states resident (on the CPU or
//! the GPU) and advances them in chunks of `K` steps, so that a feedback law
//! (the attitude control system, a NAV BASE feedback loop) can run on the CPU
//! between chunks while the states stay where they are.
//!
//! ## Conventions
//! * Each case has its own `omega` and `zeta` per mode (that is what sweeps and
//!   Monte Carlo studies vary); mode shapes are shared or per case ([`Shapes`]).
//! * A chunk of `K` steps takes `K + 1` input samples per case and channel,
//!   `u_0 .. u_K` at the chunk's step times. Step `k` uses `u_k` at its start and
//!   `u_{k+1}` at its end (first-order hold), or `u_k` alone (zero-order hold).
//!   `u_0` of a chunk need not equal `u_K` of the previous one: a control torque
//!   that jumps at a control instant is exact.
//! * Layouts are case-major and row-major: inputs `[case][sample 0..=K][channel]`,
//!   outputs `[case][step 1..=K][channel]` (the value at the end of each step),
//!   states `[case][mode][q, q']`, shapes `[row][mode]`.
//!
//! ## The backends
//! * [`reference`](mod@reference): [`ReferenceBackend`] (`--backend reference`), plain f64, the CPU twin of
//!   the shader and the reference the others are validated against.
//! * [`simd`]: [`CpuBackend`] (`--backend cpu`), the fast CPU backend, SIMD, f64 or f32.
//! * [`gpu`]: [`gpu::GpuBackend`] (`--backend gpu`), wgpu/WGSL, f64 or f32.
//! * [`select`]: which of them `--backend` and `--precision` give, and `--backend auto`.
//! * [`host`]: the CPU model and the thread pools the CPU backends share.
//! * [`coef`]: the per-mode coefficients all of them upload, in one order.

pub mod coef;
pub mod gpu;
pub mod host;
pub mod mixed;
pub mod reference;
pub mod select;
pub mod simd;

pub use self::reference::ReferenceBackend;
pub use self::simd::CpuBackend;

use crate::discretize::{discretize, Hold};
use crate::error::{Error, Result};

/// Floating-point precision of a backend's state and arithmetic.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats (every GPU; state kept in increment form).
    F32,
    /// 64-bit floats (the CPU; GPUs with `SHADER_F64`).
    F64,
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        })
    }
}

/// Which physical quantity an output row reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Quantity {
    /// `y = phi q`.
    Displacement,
    /// `y = phi q'`.
    Velocity,
    /// `y = phi q''`, with `q'' = f - 2 zeta omega q' - omega^2 q` at the end of the step.
    Acceleration,
}

impl Quantity {
    /// Index used by the GPU shader (0, 1, 2).
    pub fn code(self) -> u32 {
        match self {
            Quantity::Displacement => 0,
            Quantity::Velocity => 1,
            Quantity::Acceleration => 2,
        }
    }
}

/// Mode-shape rows `[rows][n_modes]`, row-major: one matrix for all cases, or one per case.
#[derive(Debug, Clone, PartialEq)]
pub enum Shapes {
    /// One matrix shared by every case.
    Shared(Vec<f64>),
    /// One matrix per case, `[case][row][mode]` flattened.
    PerCase(Vec<f64>),
}

impl Shapes {
    /// The matrix of case `case`, `rows * n_modes` long.
    pub fn of_case(&self, case: usize, rows: usize, n_modes: usize) -> &[f64] {
        match self {
            Shapes::Shared(m) => m,
            Shapes::PerCase(m) => &m[case * rows * n_modes..(case + 1) * rows * n_modes],
        }
    }

    /// Whether each case has its own matrix.
    pub fn is_per_case(&self) -> bool {
        matches!(self, Shapes::PerCase(_))
    }
}

/// Everything a backend needs to set up a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchSpec {
    /// Time step `h`, s.
    pub dt: f64,
    /// Input interpolation between samples.
    pub hold: Hold,
    /// Number of cases `B`.
    pub n_cases: usize,
    /// Number of modes `N` (the same for every case).
    pub n_modes: usize,
    /// Number of input channels `m`.
    pub n_inputs: usize,
    /// Circular frequency per case and mode, rad/s, `[case][mode]`.
    pub omega: Vec<f64>,
    /// Damping ratio per case and mode, `[case][mode]`.
    pub zeta: Vec<f64>,
    /// Input mode shapes, `[m][N]` (shared) or `[B][m][N]`.
    pub phi_in: Shapes,
    /// Output mode shapes, `[p][N]` (shared) or `[B][p][N]`: any linear combination of DOFs.
    pub phi_out: Shapes,
    /// What each of the `p` output rows reads.
    pub quantities: Vec<Quantity>,
}

impl BatchSpec {
    /// Number of output channels `p`.
    pub fn n_outputs(&self) -> usize {
        self.quantities.len()
    }

    /// Checks every length and value; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, what: String| Error::input(format!("batch: {field}"), what);
        let (b, n, m, p) = (self.n_cases, self.n_modes, self.n_inputs, self.n_outputs());
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(bad(
                "dt",
                format!("must be a positive number of seconds, got {}", self.dt),
            ));
        }
        if b == 0 || n == 0 {
            return Err(bad(
                "n_cases/n_modes",
                format!("need at least one case and one mode, got {b} x {n}"),
            ));
        }
        for (field, v) in [("omega", &self.omega), ("zeta", &self.zeta)] {
            if v.len() != b * n {
                return Err(bad(
                    field,
                    format!("has {} values, expected {b} cases x {n} modes", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite() || *x < 0.0) {
                return Err(bad(
                    field,
                    format!(
                        "case {} mode {} is {} (must be finite and >= 0)",
                        i / n,
                        i % n + 1,
                        v[i]
                    ),
                ));
            }
        }
        for (field, s, rows) in [("phi_in", &self.phi_in, m), ("phi_out", &self.phi_out, p)] {
            let (len, want) = match s {
                Shapes::Shared(v) => (v.len(), rows * n),
                Shapes::PerCase(v) => (v.len(), b * rows * n),
            };
            if len != want {
                return Err(bad(field, format!("has {len} values, expected {want}")));
            }
            let v = match s {
                Shapes::Shared(v) | Shapes::PerCase(v) => v,
            };
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(field, "contains a NaN or infinite value".into()));
            }
        }
        Ok(())
    }

    /// The coefficients of every case and mode, `[case][mode]`, packed by [`coef::pack`]
    /// (what every backend uploads, in its precision).
    pub fn packed_coefficients(&self) -> Vec<[f64; coef::COUNT]> {
        (0..self.n_cases)
            .flat_map(|case| self.packed_case_coefficients(case))
            .collect()
    }

    /// The packed coefficients ([`packed_coefficients`](Self::packed_coefficients)) of
    /// case `case` alone, `[mode]`.
    pub fn packed_case_coefficients(&self, case: usize) -> Vec<[f64; coef::COUNT]> {
        let n = self.n_modes;
        let (omega, zeta) = (
            &self.omega[case * n..(case + 1) * n],
            &self.zeta[case * n..(case + 1) * n],
        );
        omega
            .iter()
            .zip(zeta)
            .map(|(&w, &z)| coef::pack(&discretize(w, z, self.dt, self.hold), w, z))
            .collect()
    }

    /// The distinct modal models among the cases: `(first, set_of)`, `first[s]` the first
    /// case of coefficient set `s`, `set_of[c]` the set of case `c` (sets in order of first
    /// appearance). Cases whose frequencies and damping ratios are the same bits share a
    /// set: the coefficients are a function of those, `dt` and `hold` alone. In a study that
    /// is a case and its uncompensated twin, or every truth of a predictor sweep, so a
    /// backend that keeps one copy a set holds half or less.
    pub fn coefficient_sets(&self) -> (Vec<usize>, Vec<usize>) {
        use std::collections::HashMap;
        use std::hash::{Hash, Hasher};
        let n = self.n_modes;
        let row = |c: usize| {
            (
                &self.omega[c * n..(c + 1) * n],
                &self.zeta[c * n..(c + 1) * n],
            )
        };
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let mut by_hash: HashMap<u64, Vec<usize>> = HashMap::new();
        let (mut first, mut set_of) = (Vec::new(), Vec::with_capacity(self.n_cases));
        for c in 0..self.n_cases {
            let (w, z) = row(c);
            let mut h = std::collections::hash_map::DefaultHasher::new();
            w.iter().chain(z).for_each(|x| x.to_bits().hash(&mut h));
            let sets = by_hash.entry(h.finish()).or_default();
            let found = sets.iter().copied().find(|&s| {
                let (w0, z0) = row(first[s]);
                same(w, w0) && same(z, z0)
            });
            let s = found.unwrap_or_else(|| {
                first.push(c);
                sets.push(first.len() - 1);
                first.len() - 1
            });
            set_of.push(s);
        }
        (first, set_of)
    }
}

/// What a backend is: shown by `--backend auto`, `validate` and `bench`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BackendInfo {
    /// `cpu` ([`ReferenceBackend`]), `cpu-simd` ([`CpuBackend`]) or `gpu` (names kept from
    /// before the types were renamed: study state files and JSON reports record them).
    pub backend: String,
    /// Arithmetic precision.
    pub precision: Precision,
    /// The device: CPU model or GPU adapter name and driver.
    pub device: String,
    /// Worker threads (CPU) or 0.
    pub threads: usize,
}

/// A backend: creates batches.
pub trait Backend: Send + Sync {
    /// What this backend is.
    fn info(&self) -> BackendInfo;
    /// Sets up a batch (uploads coefficients and shapes); states start at zero.
    fn create_batch(&self, spec: &BatchSpec) -> Result<Box<dyn Batch>>;
}

/// A batch of cases whose modal states the backend keeps between chunks.
pub trait Batch: Send {
    /// The batch's definition.
    fn spec(&self) -> &BatchSpec;
    /// Advances every case by `steps` steps. `inputs` is `[case][steps + 1][n_inputs]`,
    /// `outputs` receives `[case][steps][n_outputs]`.
    fn advance(&mut self, steps: usize, inputs: &[f64], outputs: &mut [f64]) -> Result<()>;
    /// The modal states `[case][mode][q, q']`.
    fn state(&mut self) -> Result<Vec<f64>>;
    /// Replaces the modal states, `[case][mode][q, q']`.
    fn set_state(&mut self, state: &[f64]) -> Result<()>;
    /// What the user should know about this batch, one line each, for the caller to show
    /// (a large GPU batch's memory estimate); the library itself prints nothing.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}

/// Checks the lengths of one `advance` call (shared by the backends).
pub fn check_advance_lengths(
    spec: &BatchSpec,
    steps: usize,
    inputs: &[f64],
    outputs: &[f64],
) -> Result<()> {
    let want_in = spec.n_cases * (steps + 1) * spec.n_inputs;
    let want_out = spec.n_cases * steps * spec.n_outputs();
    if inputs.len() != want_in {
        return Err(Error::input(
            "advance: inputs",
            format!(
                "has {} values, expected {want_in} ({} cases x {} samples x {} channels)",
                inputs.len(),
                spec.n_cases,
                steps + 1,
                spec.n_inputs
            ),
        ));
    }
    if outputs.len() != want_out {
        return Err(Error::input(
            "advance: outputs",
            format!("has {} values, expected {want_out}", outputs.len()),
        ));
    }
    Ok(())
}
