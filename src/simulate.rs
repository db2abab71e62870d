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

/// What [`OpenLoop::run`] hands each chunk to: `(step0, k, inputs, outputs)`.
pub type ChunkSink<'a> = dyn FnMut(usize, usize, &[f64], &[f64]) -> Result<()> + 'a;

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
            None => (model.omega.repeat(n_cases), model.zeta.repeat(n_cases)),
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
        sink: &mut ChunkSink<'_>,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::reference::ReferenceBackend;
    use crate::backend::Backend;
    use crate::model::Dof;
    use crate::progress::NoProgress;
    use nalgebra::DMatrix;

    fn dof(name: &str) -> Dof {
        Dof {
            name: name.into(),
            unit: "rad".into(),
            description: String::new(),
        }
    }

    /// One mode, one input, one output (shapes 1): the plain damped oscillator.
    fn oscillator(omega: f64, zeta: f64) -> ModalModel {
        ModalModel {
            name: "oscillator".into(),
            omega: vec![omega],
            zeta: vec![zeta],
            inputs: vec![dof("u")],
            outputs: vec![dof("y")],
            phi_in: DMatrix::from_element(1, 1, 1.0),
            phi_out: DMatrix::from_element(1, 1, 1.0),
        }
    }

    /// The closed-form unit-step response of `q'' + 2 zeta w q' + w^2 q = 1` from rest.
    fn step_response(w: f64, z: f64, t: f64) -> f64 {
        let wd = w * (1.0 - z * z).sqrt();
        let decay = (-z * w * t).exp();
        (1.0 - decay * ((wd * t).cos() + z * w / wd * (wd * t).sin())) / (w * w)
    }

    /// Runs `run` on the reference backend and returns `[case][step + 1]` (output 0).
    fn outputs(run: &OpenLoop) -> Vec<Vec<f64>> {
        let backend = ReferenceBackend::new();
        let mut batch = backend.create_batch(&run.spec).unwrap();
        let cases = run.spec.n_cases;
        let mut y = vec![vec![0.0]; cases];
        run.run(batch.as_mut(), &NoProgress, &mut |_, k, _u, out| {
            for (c, yc) in y.iter_mut().enumerate() {
                yc.extend_from_slice(&out[c * k..(c + 1) * k]);
            }
            Ok(())
        })
        .unwrap();
        y
    }

    fn step_table(t_end: f64) -> InputTable {
        InputTable::from_columns(vec![0.0, t_end], vec![(0, vec![1.0, 1.0])], "test").unwrap()
    }

    #[test]
    fn a_step_input_gives_the_closed_form_response_across_chunks() {
        let (w, z, dt) = (3.0, 0.05, 0.001);
        let steps = 2 * CHUNK + 17; // three chunks, the last one short
        let m = oscillator(w, z);
        let tables = vec![step_table(steps as f64 * dt)];
        let run = OpenLoop::new(&m, tables, dt, Hold::FirstOrder, None, ("m", "dt")).unwrap();
        assert_eq!(run.steps, steps);
        let y = &outputs(&run)[0];
        assert_eq!(y.len(), steps + 1);
        for (k, &v) in y.iter().enumerate().step_by(97) {
            let truth = step_response(w, z, k as f64 * dt);
            assert!((v - truth).abs() < 1e-12, "step {k}: {v} vs {truth}");
        }
    }

    #[test]
    fn per_case_frequencies_and_damping_give_each_case_its_own_response() {
        let dt = 0.002;
        let m = oscillator(1.0, 0.01);
        let tables = vec![step_table(10.0), step_table(10.0)];
        let modes = (vec![2.0, 5.0], vec![0.02, 0.3]);
        let run = OpenLoop::new(&m, tables, dt, Hold::Zero, Some(modes), ("m", "dt")).unwrap();
        let y = outputs(&run);
        for (c, (w, z)) in [(2.0, 0.02), (5.0, 0.3)].into_iter().enumerate() {
            let k = run.steps;
            let truth = step_response(w, z, k as f64 * dt);
            assert!(
                (y[c][k] - truth).abs() < 1e-12,
                "case {c}: {} vs {truth}",
                y[c][k]
            );
        }
    }

    #[test]
    fn bad_runs_and_tables_are_refused_naming_the_field() {
        let m = oscillator(1.0, 0.01);
        let err = |r: Result<OpenLoop>| r.unwrap_err().to_string();
        let e = err(OpenLoop::new(
            &m,
            vec![step_table(1.0)],
            2.0,
            Hold::Zero,
            None,
            ("m", "dt"),
        ));
        assert!(
            e.starts_with("dt: ") && e.contains("longer than the input record"),
            "{e}"
        );
        let e = err(OpenLoop::new(
            &m,
            vec![step_table(1.0)],
            -1.0,
            Hold::Zero,
            None,
            ("m", "dt"),
        ));
        assert!(e.starts_with("dt: must be a positive"), "{e}");
        let e = err(OpenLoop::new(
            &m,
            vec![],
            0.1,
            Hold::Zero,
            None,
            ("m", "dt"),
        ));
        assert!(e.contains("no cases"), "{e}");
        let t = |t: Vec<f64>, v: Vec<f64>| InputTable::from_columns(t, vec![(0, v)], "arr");
        let e = t(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap_err().to_string();
        assert!(e.starts_with("arr: t: must increase strictly"), "{e}");
        let e = t(vec![0.0, 1.0], vec![1.0]).unwrap_err().to_string();
        assert!(e.starts_with("arr: u: input 0 has 1 samples"), "{e}");
        let e = t(vec![0.0, 1.0], vec![1.0, f64::NAN])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("arr: u: input 0 sample 1 is NaN"), "{e}");
        let e = t(vec![0.0], vec![1.0]).unwrap_err().to_string();
        assert!(e.contains("at least two samples"), "{e}");
    }
}
