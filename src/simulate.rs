//! One model driven open loop by sampled input histories: what `mmcsim simulate` runs (inputs
//! from a CSV) and the Python module's `simulate` (inputs from arrays, a batch of cases,
//! optionally each with its own frequencies and damping).
//!
//! Inputs are piecewise linear between their samples ([`InputTable`]) and are sampled at
//! `t0 + k dt`; the integrator advances each mode by its exact step ([`crate::discretize`])
//! under the chosen hold. Outputs are displacements, starting from rest (the sample at `t0`
//! is zero).

use crate::backend::{Batch, BatchSpec, Quantity, Shapes};
use crate::discretize::Hold;
use crate::error::{Error, Result};
use crate::io::inputs_csv::InputTable;
use crate::model::{row_major, ModalModel};
use crate::progress::Progress;

/// Steps per chunk handed to the backend: long enough to amortise a chunk's overhead, short
/// enough that progress and Ctrl-C are seen often.
pub const CHUNK: usize = 4096;

/// Checks an integration step `dt` (s); `place` names it in the error (`--dt`, `dt`).
pub fn check_dt(dt: f64, place: &str) -> Result<()> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(Error::input(
            place,
            format!("must be a positive number of seconds, got {dt}"),
        ))
    }
}

/// Checks that `model` has outputs to simulate; `place` names it in the error.
pub fn check_outputs(model: &ModalModel, place: &str) -> Result<()> {
    if model.outputs.is_empty() {
        return Err(Error::input(
            place,
            "the model has no output DOFs to simulate",
        ));
    }
    Ok(())
}

/// An open-loop run: the batch to create and the inputs of each case.
#[derive(Debug, Clone)]
pub struct OpenLoop {
    /// The batch: one case per input table, every output a displacement.
    pub spec: BatchSpec,
    /// Number of steps (whole steps of `dt` over the first table's span).
    pub steps: usize,
    /// The first sample time, s: output sample `k` is at `t0 + k dt`.
    pub t0: f64,
    tables: Vec<InputTable>,
}

/// Per-case frequencies and damping, `[case][mode]` each (rad/s, ratio).
pub type PerCaseModes = (Vec<f64>, Vec<f64>);

impl OpenLoop {
    /// A run of `model` with one case per table (the tables share their sample times), step
    /// `dt` and hold `hold`; `modes` replaces the model's `omega`/`zeta` per case. `places`
    /// names the model and the step in errors (`(model file, "--dt")` for the CLI).
    pub fn new(
        model: &ModalModel,
        tables: Vec<InputTable>,
        dt: f64,
        hold: Hold,
        modes: Option<PerCaseModes>,
        places: (&str, &str),
    ) -> Result<Self> {
        let (model_place, dt_place) = places;
        check_dt(dt, dt_place)?;
        check_outputs(model, model_place)?;
        let first = tables
            .first()
            .ok_or_else(|| Error::input(dt_place, "no cases to simulate"))?;
        let steps = first.steps(dt);
        if steps == 0 {
            return Err(Error::input(
                dt_place,
                format!(
                    "{} s is longer than the input record ({} s)",
                    dt,
                    first.t[first.t.len() - 1] - first.t[0]
                ),
            ));
        }
        let n_cases = tables.len();
        let (omega, zeta) = match modes {
            Some(m) => m,
            None => (
                model.omega.repeat(n_cases),
                model.zeta.repeat(n_cases),
            ),
        };
        let spec = BatchSpec {
            dt,
            hold,
            n_cases,
            n_modes: model.n_modes(),
            n_inputs: model.inputs.len(),
            omega,
            zeta,
            phi_in: Shapes::Shared(row_major(&model.phi_in)),
            phi_out: Shapes::Shared(row_major(&model.phi_out)),
            quantities: vec![Quantity::Displacement; model.outputs.len()],
        };
        spec.validate()?;
        let t0 = first.t[0];
        Ok(Self {
            spec,
            steps,
            t0,
            tables,
        })
    }

    /// The time of output sample `k` (0: the start), s.
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + k as f64 * self.spec.dt
    }

    /// Runs the record on `batch` (created from [`spec`](Self::spec)) in chunks of [`CHUNK`]
    /// steps. After each chunk, `sink(step0, k, inputs, outputs)` gets the input samples of
    /// steps `step0 ..= step0 + k` (`[case][k + 1][input]`) and the outputs of steps
    /// `step0 + 1 ..= step0 + k` (`[case][k][output]`); then `progress` is set to the steps done
    /// and checked: its error stops the run.
    pub fn run(
        &self,
        batch: &mut dyn Batch,
        progress: &dyn Progress,
        sink: &mut dyn FnMut(usize, usize, &[f64], &[f64]) -> Result<()>,
    ) -> Result<()> {
        let (b, m, p) = (self.spec.n_cases, self.spec.n_inputs, self.spec.n_outputs());
        let dt = self.spec.dt;
        let mut inbuf = vec![0.0; b * (CHUNK + 1) * m];
        let mut outbuf = vec![0.0; b * CHUNK * p];
        let mut step0 = 0;
        while step0 < self.steps {
            let k = CHUNK.min(self.steps - step0);
            let ib = &mut inbuf[..b * (k + 1) * m];
            for (table, case) in self.tables.iter().zip(ib.chunks_mut((k + 1) * m)) {
                table.fill_chunk(dt, step0, k, m, case);
            }
            let ob = &mut outbuf[..b * k * p];
            batch.advance(k, ib, ob)?;
            sink(step0, k, ib, ob)?;
            step0 += k;
            progress.set(step0 as u64);
            progress.check()?;
        }
        progress.finish();
        Ok(())
    }
}
