//! Mixed-precision batches: the few modes whose f32 state accumulates rounding run in f64,
//! the rest in f32.
//!
//! A free mode (`omega = 0`: the rigid-body and gimbal modes) integrates every rounding of its
//! force and velocity, once into `q'` and twice into `q`, and has no damping to forget them:
//! its f32 error grows without bound over a record (docs/gpu.md, "f32 over whole records",
//! has the measurements). A flexible mode forgets its rounding within `1 / (zeta omega)`.
//! [`MixedBackend`] therefore splits the modes of a [`BatchSpec`] by [`Split`]: the selected
//! modes (a handful of the EOS model's 655) go to an f64 batch, the others to the f32 batch.
//!
//! Splitting is exact in exact arithmetic: every output row is a sum over modes,
//! `y_r = sum_i phi_out[r, i] x_i` with `x_i` = `q_i`, `q'_i` or `q''_i` of mode `i` alone
//! (an acceleration row's `q''_i = f_i - 2 zeta_i omega_i q'_i - omega_i^2 q_i` uses mode
//! `i`'s own force and state), so the outputs of the two batches are added, in f64. States are
//! gathered back into `[case][mode][q, q']` in the caller's mode order.

use crate::backend::{check_advance_lengths, Backend, BackendInfo, Batch, BatchSpec, Shapes};
use crate::error::{Error, Result};

/// Which modes a [`MixedBackend`] runs in f64.
#[derive(Debug, Clone, PartialEq)]
pub enum Split {
    /// Every mode with `omega <= at_most` (rad/s) in some case of the batch. `0.0` selects
    /// the free modes, the default ([`Split::free_modes`]).
    OmegaAtMost(f64),
    /// Every mode whose rounding memory `1 / (zeta omega)` is at least this many seconds in
    /// some case of the batch: the free modes (`omega = 0` or `zeta = 0`, an infinite memory)
    /// and the lightly damped slow ones. [`Split::f32_default`] is the default of
    /// `--precision f32`.
    MemoryAtLeast(f64),
    /// These modes (0-based), whatever their frequency: for measuring which modes' f32
    /// rounding matters. A mode number past the batch's mode count is an input error.
    Modes(Vec<usize>),
}

/// The rounding memory of [`Split::f32_default`], s: a flexible mode forgets its f32
/// rounding within `1 / (zeta omega)`; past about five minutes that memory matters in closed
/// loop (docs/gpu.md, "f32 over whole records": the NAVBASE feedback loop of the
/// reproduction integrates the 0.2 Hz array modes' rounding through the gimbal).
pub const F32_MEMORY_S: f64 = 300.0;

impl Split {
    /// The free modes (`omega = 0`): what `--precision f32` runs in f64.
    pub fn free_modes() -> Self {
        Split::OmegaAtMost(0.0)
    }

    /// What `--precision f32` runs in f64: the free modes and every mode whose rounding
    /// memory is at least [`F32_MEMORY_S`].
    pub fn f32_default() -> Self {
        Split::MemoryAtLeast(F32_MEMORY_S)
    }

    /// Whether each mode of `spec` runs in f64.
    fn select(&self, spec: &BatchSpec) -> Result<Vec<bool>> {
        let n = spec.n_modes;
        match self {
            Split::MemoryAtLeast(memory_s) => {
                let mut high = vec![false; n];
                for (i, (&w, &z)) in spec.omega.iter().zip(&spec.zeta).enumerate() {
                    // `z w <= 1 / memory` without dividing: true for w = 0 or z = 0.
                    if z * w * memory_s <= 1.0 {
                        high[i % n] = true;
                    }
                }
                Ok(high)
            }
            Split::OmegaAtMost(w_max) => {
                let mut high = vec![false; n];
                for (i, &w) in spec.omega.iter().enumerate() {
                    if w <= *w_max {
                        high[i % n] = true;
                    }
                }
                Ok(high)
            }
            Split::Modes(modes) => {
                let mut high = vec![false; n];
                for &m in modes {
                    if m >= n {
                        return Err(Error::input(
                            "mixed precision: modes",
                            format!("mode {} is past the batch's {n} modes", m + 1),
                        ));
                    }
                    high[m] = true;
                }
                Ok(high)
            }
        }
    }
}

/// A backend whose batches run the modes [`Split`] selects on `high` (f64) and the others on
/// `low` (f32); it reports itself as `low` (backend name, precision and threads), with the
/// split and the f64 backend added to the device line.
pub struct MixedBackend {
    low: Box<dyn Backend>,
    high: Box<dyn Backend>,
    split: Split,
    /// Whether a batch advances its two halves at the same time (see [`MixedBackend::side_by_side`]).
    side_by_side: bool,
}

impl MixedBackend {
    /// Runs the modes `split` selects on `high` and the others on `low`, one half after the
    /// other (on the CPU both halves use the same cores, and `--threads` stays a bound).
    pub fn new(low: Box<dyn Backend>, high: Box<dyn Backend>, split: Split) -> Self {
        Self {
            low,
            high,
            split,
            side_by_side: false,
        }
    }

    /// The same, advancing the two halves at the same time (two threads): for a GPU `low`,
    /// whose `advance` waits for its device while the CPU (or a second device queue) runs
    /// `high`. The results do not depend on it.
    pub fn side_by_side(self, on: bool) -> Self {
        Self {
            side_by_side: on,
            ..self
        }
    }

    /// The modes (0-based) a batch of `spec` runs on the f64 backend.
    pub fn high_modes(&self, spec: &BatchSpec) -> Result<Vec<usize>> {
        Ok(self
            .split
            .select(spec)?
            .iter()
            .enumerate()
            .filter_map(|(i, &h)| h.then_some(i))
            .collect())
    }
}

impl Backend for MixedBackend {
    fn info(&self) -> BackendInfo {
        let (low, high) = (self.low.info(), self.high.info());
        let which = match &self.split {
            Split::OmegaAtMost(w) if *w == 0.0 => "free (omega = 0) modes".to_string(),
            Split::OmegaAtMost(w) => format!("modes with omega <= {w} rad/s"),
            Split::MemoryAtLeast(t) => {
                format!("free modes and modes with 1 / (zeta omega) >= {t} s")
            }
            Split::Modes(m) => format!("{} chosen modes", m.len()),
        };
        BackendInfo {
            device: format!(
                "{}; {which} in {} on {} ({})",
                low.device, high.precision, high.backend, high.device
            ),
            ..low
        }
    }

    fn create_batch(&self, spec: &BatchSpec) -> Result<Box<dyn Batch>> {
        spec.validate()?;
        let high = self.split.select(spec)?;
        let high_modes: Vec<usize> = (0..spec.n_modes).filter(|&i| high[i]).collect();
        let low_modes: Vec<usize> = (0..spec.n_modes).filter(|&i| !high[i]).collect();
        if high_modes.is_empty() {
            return self.low.create_batch(spec);
        }
        if low_modes.is_empty() {
            return self.high.create_batch(spec);
        }
        Ok(Box::new(MixedBatch {
            spec: spec.clone(),
            low: self.low.create_batch(&sub_spec(spec, &low_modes))?,
            high: self.high.create_batch(&sub_spec(spec, &high_modes))?,
            low_modes,
            high_modes,
            high_out: Vec::new(),
            side_by_side: self.side_by_side,
        }))
    }
}

/// `spec` restricted to `modes` (ascending, 0-based), in that order.
fn sub_spec(spec: &BatchSpec, modes: &[usize]) -> BatchSpec {
    let n = spec.n_modes;
    let per_mode = |v: &[f64], rows: usize| -> Vec<f64> {
        // `v` is `[rows][n]`; keep the columns `modes`.
        (0..rows)
            .flat_map(|r| modes.iter().map(move |&i| v[r * n + i]))
            .collect()
    };
    let shapes = |s: &Shapes, rows: usize| match s {
        Shapes::Shared(v) => Shapes::Shared(per_mode(v, rows)),
        Shapes::PerCase(v) => Shapes::PerCase(per_mode(v, spec.n_cases * rows)),
    };
    BatchSpec {
        n_modes: modes.len(),
        omega: per_mode(&spec.omega, spec.n_cases),
        zeta: per_mode(&spec.zeta, spec.n_cases),
        phi_in: shapes(&spec.phi_in, spec.n_inputs),
        phi_out: shapes(&spec.phi_out, spec.n_outputs()),
        ..spec.clone()
    }
}

/// A batch split over two backends by mode.
struct MixedBatch {
    spec: BatchSpec,
    low: Box<dyn Batch>,
    high: Box<dyn Batch>,
    /// The caller's mode index of each mode of `low`, and of `high`.
    low_modes: Vec<usize>,
    high_modes: Vec<usize>,
    /// The f64 batch's outputs of the current chunk.
    high_out: Vec<f64>,
    /// Advance the halves at the same time.
    side_by_side: bool,
}

impl Batch for MixedBatch {
    fn spec(&self) -> &BatchSpec {
        &self.spec
    }

    fn advance(&mut self, steps: usize, inputs: &[f64], outputs: &mut [f64]) -> Result<()> {
        check_advance_lengths(&self.spec, steps, inputs, outputs)?;
        self.high_out.resize(outputs.len(), 0.0);
        let (low, high) = (&mut self.low, &mut self.high);
        let high_out = &mut self.high_out;
        if self.side_by_side {
            // Independent until their outputs are added.
            let (a, b) = std::thread::scope(|s| {
                let h = s.spawn(|| high.advance(steps, inputs, high_out));
                let a = low.advance(steps, inputs, outputs);
                (a, h.join())
            });
            a?;
            b.map_err(|_| Error::Numerical("the f64 half of a mixed batch panicked".into()))??;
        } else {
            low.advance(steps, inputs, outputs)?;
            high.advance(steps, inputs, high_out)?;
        }
        for (y, h) in outputs.iter_mut().zip(&self.high_out) {
            *y += h;
        }
        Ok(())
    }

    fn state(&mut self) -> Result<Vec<f64>> {
        let n = self.spec.n_modes;
        let mut state = vec![0.0; self.spec.n_cases * n * 2];
        for (part, modes) in [
            (self.low.state()?, &self.low_modes),
            (self.high.state()?, &self.high_modes),
        ] {
            let k = modes.len();
            for c in 0..self.spec.n_cases {
                for (j, &i) in modes.iter().enumerate() {
                    let (to, from) = (2 * (c * n + i), 2 * (c * k + j));
                    state[to..to + 2].copy_from_slice(&part[from..from + 2]);
                }
            }
        }
        Ok(state)
    }

    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        let n = self.spec.n_modes;
        let want = self.spec.n_cases * n * 2;
        if state.len() != want {
            return Err(Error::input(
                "set_state: state",
                format!("has {} values, expected {want}", state.len()),
            ));
        }
        let gather = |modes: &[usize]| -> Vec<f64> {
            (0..self.spec.n_cases)
                .flat_map(|c| {
                    modes
                        .iter()
                        .flat_map(move |&i| [state[2 * (c * n + i)], state[2 * (c * n + i) + 1]])
                })
                .collect()
        };
        let (low, high) = (gather(&self.low_modes), gather(&self.high_modes));
        self.low.set_state(&low)?;
        self.high.set_state(&high)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::reference::ReferenceBackend;
    use crate::backend::CpuBackend;
    use crate::backend::{Precision, Quantity};
    use crate::discretize::Hold;

    /// Three cases of seven modes, two of them free, per-case shapes, every quantity.
    fn spec() -> BatchSpec {
        let (b, n, m) = (3, 7, 2);
        let quantities = vec![
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ];
        let p = quantities.len();
        let w = [0.0, 1.3, 0.0, 7.0, 20.0, 0.4, 55.0];
        let omega = (0..b)
            .flat_map(|c| w.iter().map(move |&x| x * (1.0 + 0.1 * c as f64)))
            .collect();
        let zeta = (0..b * n).map(|i| 0.01 + 0.001 * i as f64).collect();
        let shape = |k: usize| ((k as f64) * 0.37).sin() + 0.1;
        BatchSpec {
            dt: 0.01,
            hold: Hold::FirstOrder,
            n_cases: b,
            n_modes: n,
            n_inputs: m,
            omega,
            zeta,
            phi_in: Shapes::PerCase((0..b * m * n).map(shape).collect()),
            phi_out: Shapes::PerCase((0..b * p * n).map(|k| shape(k + 1000)).collect()),
            quantities,
        }
    }

    fn inputs(spec: &BatchSpec, steps: usize) -> Vec<f64> {
        (0..spec.n_cases * (steps + 1) * spec.n_inputs)
            .map(|k| ((k as f64) * 0.11).cos())
            .collect()
    }

    /// Both halves in f64 on the reference backend: the split alone must reproduce the unsplit
    /// batch to rounding (the sums over modes are regrouped, 1e-12 of the output scale, which
    /// is O(1) here), in outputs and in the states read back.
    #[test]
    fn a_split_batch_matches_the_unsplit_one_with_states_in_mode_order() {
        let spec = spec();
        let steps = 40;
        let u = inputs(&spec, steps);
        let mut whole = ReferenceBackend::new().create_batch(&spec).unwrap();
        let mut y_whole = vec![0.0; spec.n_cases * steps * spec.n_outputs()];
        whole.advance(steps, &u, &mut y_whole).unwrap();
        for split in [
            Split::free_modes(),
            Split::OmegaAtMost(1.5),
            Split::MemoryAtLeast(60.0),
            Split::Modes(vec![6, 1]),
        ] {
            let mixed = MixedBackend::new(
                Box::new(ReferenceBackend::new()),
                Box::new(ReferenceBackend::new()),
                split.clone(),
            );
            let mut batch = mixed.create_batch(&spec).unwrap();
            let mut y = vec![0.0; y_whole.len()];
            batch.advance(steps, &u, &mut y).unwrap();
            for (a, b) in y.iter().zip(&y_whole) {
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                    "{split:?}: {a} vs {b}"
                );
            }
            let (s, s_whole) = (batch.state().unwrap(), whole.state().unwrap());
            for (a, b) in s.iter().zip(&s_whole) {
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                    "{split:?}: {a} vs {b}"
                );
            }
        }
    }

    /// `set_state` scatters to the right halves: states set on a split batch read back
    /// unchanged, and advancing from them gives what the unsplit batch gives from them.
    #[test]
    fn set_state_round_trips_and_continues_like_the_unsplit_batch() {
        let spec = spec();
        let x0: Vec<f64> = (0..spec.n_cases * spec.n_modes * 2)
            .map(|k| 0.5 - 0.03 * k as f64)
            .collect();
        let mixed = MixedBackend::new(
            Box::new(ReferenceBackend::new()),
            Box::new(ReferenceBackend::new()),
            Split::free_modes(),
        );
        let mut batch = mixed.create_batch(&spec).unwrap();
        batch.set_state(&x0).unwrap();
        assert_eq!(batch.state().unwrap(), x0);
        let mut whole = ReferenceBackend::new().create_batch(&spec).unwrap();
        whole.set_state(&x0).unwrap();
        let steps = 10;
        let u = inputs(&spec, steps);
        let (mut y, mut y_whole) = (vec![0.0; 90], vec![0.0; 90]);
        batch.advance(steps, &u, &mut y).unwrap();
        whole.advance(steps, &u, &mut y_whole).unwrap();
        for (a, b) in y.iter().zip(&y_whole) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
        }
        assert!(batch.set_state(&x0[1..]).is_err());
    }

    /// A free mode driven by a constant force: `q = f t^2 / 2` grows without bound. In f32 its
    /// state carries 6e-8 of `q`'s size in rounding each step and the error grows; with the
    /// free mode in f64 the outputs keep the f64 result to f64 rounding (the flexible mode's
    /// f32 contribution is 1e-7 of `q` here). The closed form is the truth.
    #[test]
    fn a_free_mode_in_f64_holds_where_plain_f32_drifts() {
        let (steps, dt) = (20_000, 0.01);
        let spec = BatchSpec {
            dt,
            hold: Hold::FirstOrder,
            n_cases: 1,
            n_modes: 2,
            n_inputs: 1,
            omega: vec![0.0, 30.0],
            zeta: vec![0.0, 0.02],
            phi_in: Shapes::Shared(vec![1.0, 1e-4]),
            phi_out: Shapes::Shared(vec![1.0, 1.0]),
            quantities: vec![Quantity::Displacement],
        };
        let u = vec![1.0; steps + 1];
        let run = |backend: &dyn Backend| {
            let mut batch = backend.create_batch(&spec).unwrap();
            let mut y = vec![0.0; steps];
            batch.advance(steps, &u, &mut y).unwrap();
            y[steps - 1]
        };
        let t = steps as f64 * dt;
        // The flexible mode settles at f / omega^2 (its transient has decayed: zeta omega t = 120).
        let truth = 0.5 * t * t + 1e-4 / 900.0;
        let plain = run(&CpuBackend::new(Precision::F32, Some(1)));
        let mixed = run(&MixedBackend::new(
            Box::new(CpuBackend::new(Precision::F32, Some(1))),
            Box::new(CpuBackend::new(Precision::F64, Some(1))),
            Split::free_modes(),
        ));
        let (e_plain, e_mixed) = ((plain - truth).abs() / truth, (mixed - truth).abs() / truth);
        assert!(e_mixed < 1e-10, "mixed: {e_mixed:e}");
        assert!(
            e_plain > 1e3 * e_mixed.max(1e-14),
            "plain f32 {e_plain:e}, mixed {e_mixed:e}"
        );
    }

    /// Advancing the halves at the same time changes nothing: the same bits.
    #[test]
    fn side_by_side_gives_the_same_outputs() {
        let spec = spec();
        let steps = 25;
        let u = inputs(&spec, steps);
        let run = |on: bool| {
            let mixed = MixedBackend::new(
                Box::new(CpuBackend::new(Precision::F32, Some(1))),
                Box::new(CpuBackend::new(Precision::F64, Some(1))),
                Split::free_modes(),
            )
            .side_by_side(on);
            let mut batch = mixed.create_batch(&spec).unwrap();
            let mut y = vec![0.0; spec.n_cases * steps * spec.n_outputs()];
            batch.advance(steps, &u, &mut y).unwrap();
            batch.advance(steps, &u, &mut y).unwrap();
            (y, batch.state().unwrap())
        };
        assert_eq!(run(true), run(false));
    }

    /// `MemoryAtLeast(t)` picks, by its definition written out with a division, the modes
    /// whose `1 / (zeta omega)` is at least `t` s in some case (free modes: infinite memory).
    #[test]
    fn memory_split_picks_the_free_and_slow_lightly_damped_modes() {
        let spec = spec();
        let n = spec.n_modes;
        for t in [1.0, 60.0, 100.0, 1e4] {
            let want: Vec<usize> = (0..n)
                .filter(|&i| {
                    (0..spec.n_cases).any(|c| {
                        let (w, z) = (spec.omega[c * n + i], spec.zeta[c * n + i]);
                        w == 0.0 || 1.0 / (z * w) >= t
                    })
                })
                .collect();
            let mixed = MixedBackend::new(
                Box::new(ReferenceBackend::new()),
                Box::new(ReferenceBackend::new()),
                Split::MemoryAtLeast(t),
            );
            assert_eq!(mixed.high_modes(&spec).unwrap(), want, "t = {t}");
        }
        // At 60 s: the free modes 0 and 2, mode 1 (1.3 rad/s, memory 70 s in case 0 only) and
        // mode 5 (0.4 rad/s, 72-167 s).
        let sixty = MixedBackend::new(
            Box::new(ReferenceBackend::new()),
            Box::new(ReferenceBackend::new()),
            Split::MemoryAtLeast(60.0),
        );
        assert_eq!(sixty.high_modes(&spec).unwrap(), vec![0, 1, 2, 5]);
    }

    #[test]
    fn a_mode_past_the_batch_is_an_input_error() {
        let mixed = MixedBackend::new(
            Box::new(ReferenceBackend::new()),
            Box::new(ReferenceBackend::new()),
            Split::Modes(vec![7]),
        );
        let e = mixed.create_batch(&spec()).err().expect("must fail");
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("mode 8"), "{e}");
    }
}
