//! The CPU reference backend (`--backend reference`): f64, rayon over cases, results
//! independent of the thread count (each case is advanced by one thread, modes summed in
//! order). Its step, [`modal_step::modal_step`], is the CPU twin of the shader and the reference every
//! other backend is validated against.

pub mod modal_step;

use rayon::prelude::*;

use self::modal_step::modal_step;
use crate::backend::coef;
use crate::backend::host::{cpu_model, thread_pool};
use crate::backend::{check_advance_lengths, Backend, BackendInfo, Batch, BatchSpec, Precision};
use crate::error::{Error, Result};

/// The CPU reference backend.
#[derive(Debug, Clone, Default)]
pub struct ReferenceBackend {
    /// Worker threads; `None` uses rayon's global pool (all cores).
    pub threads: Option<usize>,
}

impl ReferenceBackend {
    /// A backend on rayon's global pool.
    pub fn new() -> Self {
        Self::default()
    }

    /// A backend on its own pool of `threads` workers.
    pub fn with_threads(threads: usize) -> Self {
        Self {
            threads: Some(threads.max(1)),
        }
    }
}

impl Backend for ReferenceBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu".into(),
            precision: Precision::F64,
            device: cpu_model(),
            threads: self.threads.unwrap_or_else(rayon::current_num_threads),
        }
    }

    fn create_batch(&self, spec: &BatchSpec) -> Result<Box<dyn Batch>> {
        spec.validate()?;
        let pool = thread_pool(self.threads)?;
        Ok(Box::new(ReferenceBatch {
            spec: spec.clone(),
            coefs: spec.packed_coefficients(),
            state: vec![[0.0; 2]; spec.n_cases * spec.n_modes],
            pool,
        }))
    }
}

struct ReferenceBatch {
    spec: BatchSpec,
    /// `[case][mode]`, packed by [`coef::pack`].
    coefs: Vec<[f64; coef::COUNT]>,
    state: Vec<[f64; 2]>,
    pool: Option<rayon::ThreadPool>,
}

impl Batch for ReferenceBatch {
    fn spec(&self) -> &BatchSpec {
        &self.spec
    }

    fn advance(&mut self, steps: usize, inputs: &[f64], outputs: &mut [f64]) -> Result<()> {
        check_advance_lengths(&self.spec, steps, inputs, outputs)?;
        if steps == 0 {
            return Ok(());
        }
        let spec = &self.spec;
        let (n, m, p) = (spec.n_modes, spec.n_inputs, spec.n_outputs());
        let coefs = &self.coefs;
        let state = &mut self.state;
        let mut run = || {
            // One output slice per case (empty when the batch has no outputs).
            let outs: Vec<&mut [f64]> = if p > 0 {
                outputs.chunks_mut(steps * p).collect()
            } else {
                (0..spec.n_cases).map(|_| &mut [][..]).collect()
            };
            state
                .par_chunks_mut(n)
                .zip(outs)
                .enumerate()
                .for_each(|(b, (st, out))| {
                    let inp = &inputs[b * (steps + 1) * m..(b + 1) * (steps + 1) * m];
                    modal_step(
                        &coefs[b * n..(b + 1) * n],
                        st,
                        spec.phi_in.of_case(b, m, n),
                        spec.phi_out.of_case(b, p, n),
                        &spec.quantities,
                        inp,
                        out,
                        steps,
                    );
                });
        };
        match &self.pool {
            Some(pool) => pool.install(run),
            None => run(),
        }
        Ok(())
    }

    fn state(&mut self) -> Result<Vec<f64>> {
        Ok(self.state.iter().flatten().copied().collect())
    }

    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        if state.len() != self.state.len() * 2 {
            return Err(Error::input(
                "set_state",
                format!(
                    "has {} values, expected {}",
                    state.len(),
                    self.state.len() * 2
                ),
            ));
        }
        for (s, v) in self.state.iter_mut().zip(state.chunks_exact(2)) {
            *s = [v[0], v[1]];
        }
        Ok(())
    }
}
