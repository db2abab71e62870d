//! The fast CPU backend (`--backend cpu`, [`CpuBackend`]): the reference step
//! ([`crate::backend::reference`]) reorganised for SIMD, in f64 or f32.
//!
//! * Layout: per case, modes in lane groups of `L` (one vector register),
//!   structure of arrays inside a group (`[T; L]` per coefficient, per shape row,
//!   for `q` and `q'`); the last group is padded with all-zero modes, which stay
//!   at rest and add exact zeros to the outputs.
//! * Time blocking: a case advances in tiles of steps; within a tile each lane
//!   group runs every step while its data stay in registers and L1 (see
//!   `kernel.rs`). The modal force is computed once per sample.
//! * Threads: rayon over cases; with fewer than two cases per thread, over
//!   (case, slice of 256 modes) with the slices' sums added afterwards in slice
//!   order. Either way a case's outputs are the same sums in the same order, fixed
//!   by the layout alone: results are bit-identical for every thread count and
//!   whatever other cases share the batch (they may differ in the last bits
//!   between instruction sets, whose lane counts and FMA use differ).
//! * f32 keeps the increment form `x += E x + G0 f0 + G1 f1` with coefficients
//!   computed in f64 and rounded once: slow, lightly damped modes keep their
//!   damping.
//!
//! Against the reference the differences are only those of summation order and
//! FMA rounding (f64), or of f32 arithmetic.

mod isa;
mod kernel;
mod lanes;
pub mod probe;
mod real;

pub use self::isa::Isa;

use rayon::prelude::*;

use self::isa::{Kernels, TileFn};
use self::kernel::{Dims, N_COEF};
use self::real::Real;
use crate::backend::host::{cpu_model, thread_pool};
use crate::backend::{
    check_advance_lengths, coef, Backend, BackendInfo, Batch, BatchSpec, Precision, Quantity,
};
use crate::error::{Error, Result};

/// Bytes of lane-wise output accumulator one tile may use: small enough to stay
/// in L1 next to the lane group being stepped.
const TILE_ACC_BYTES: usize = 16 * 1024;
/// Modes per slice: the unit of work when there are too few cases to go round
/// the threads. Fixed (not derived from the thread count) so that a case's
/// summation order, and so its result, never depends on the threads.
const SLICE_MODES: usize = 256;
/// Bounds on the steps per tile (the upper one keeps the converted inputs small too).
const TILE_STEPS: (usize, usize) = (8, 1024);

/// The fast CPU backend: what `--backend cpu` selects (its [`BackendInfo::backend`] is `cpu-simd`).
#[derive(Debug, Clone)]
pub struct CpuBackend {
    precision: Precision,
    threads: Option<usize>,
    isa: Isa,
    /// Whether batches of the EOS shape run the shape-specialised kernel (always, outside
    /// tests; the tests compare it with the generic one).
    specialise: bool,
}

impl CpuBackend {
    /// A backend in `precision` on `threads` workers (`None`: rayon's global pool,
    /// all cores), with the best instruction set this CPU has.
    pub fn new(precision: Precision, threads: Option<usize>) -> Self {
        Self {
            precision,
            threads: threads.map(|t| t.max(1)),
            isa: Isa::detect(),
            specialise: true,
        }
    }

    /// The same with a chosen instruction set (for tests and comparisons); an
    /// error if this CPU lacks it.
    pub fn with_isa(precision: Precision, threads: Option<usize>, isa: Isa) -> Result<Self> {
        if !isa.is_supported() {
            return Err(Error::input(
                "backend: isa",
                format!("this CPU does not support {isa}"),
            ));
        }
        Ok(Self {
            isa,
            ..Self::new(precision, threads)
        })
    }

    /// The same backend, always on the generic kernel (to compare the specialised one with).
    #[cfg(test)]
    fn generic_only(self) -> Self {
        Self {
            specialise: false,
            ..self
        }
    }

    /// The instruction set the kernels run with.
    pub fn isa(&self) -> Isa {
        self.isa
    }
}

impl Backend for CpuBackend {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu-simd".into(),
            precision: self.precision,
            device: format!("{} ({})", cpu_model(), self.isa),
            threads: self.threads.unwrap_or_else(rayon::current_num_threads),
        }
    }

    fn create_batch(&self, spec: &BatchSpec) -> Result<Box<dyn Batch>> {
        spec.validate()?;
        let pool = thread_pool(self.threads)?;
        let sp = self.specialise;
        let batch: Box<dyn Batch> = match (self.precision, self.isa) {
            #[cfg(target_arch = "x86_64")]
            (Precision::F64, Isa::Avx512) => Box::new(LaneBatch::<f64, { isa::AVX512_F64 }>::new(
                spec,
                isa::KERNELS_AVX512_F64.specialised(sp),
                pool,
            )),
            #[cfg(target_arch = "x86_64")]
            (Precision::F32, Isa::Avx512) => Box::new(LaneBatch::<f32, { isa::AVX512_F32 }>::new(
                spec,
                isa::KERNELS_AVX512_F32.specialised(sp),
                pool,
            )),
            #[cfg(target_arch = "x86_64")]
            (Precision::F64, Isa::Avx2) => Box::new(LaneBatch::<f64, { isa::AVX2_F64 }>::new(
                spec,
                isa::KERNELS_AVX2_F64.specialised(sp),
                pool,
            )),
            #[cfg(target_arch = "x86_64")]
            (Precision::F32, Isa::Avx2) => Box::new(LaneBatch::<f32, { isa::AVX2_F32 }>::new(
                spec,
                isa::KERNELS_AVX2_F32.specialised(sp),
                pool,
            )),
            (Precision::F64, _) => Box::new(LaneBatch::<f64, { isa::PORTABLE_F64 }>::new(
                spec,
                isa::KERNELS_PORTABLE_F64.specialised(sp),
                pool,
            )),
            (Precision::F32, _) => Box::new(LaneBatch::<f32, { isa::PORTABLE_F32 }>::new(
                spec,
                isa::KERNELS_PORTABLE_F32.specialised(sp),
                pool,
            )),
        };
        Ok(batch)
    }
}

/// A batch whose kernel runs in `T` with `L` lanes per group.
struct LaneBatch<T: Real, const L: usize> {
    spec: BatchSpec,
    dims: Dims,
    /// `[set][group][N_COEF]`: one set for the cases of each distinct modal model
    /// ([`BatchSpec::coefficient_sets`]).
    coef: Vec<[T; L]>,
    /// The coefficient set of each case.
    coef_set: Vec<usize>,
    /// `[set][group][m + p]`: one set when both shapes are shared, else one per case.
    shapes: Vec<[T; L]>,
    /// `[case][group][q, q']`.
    state: Vec<[T; L]>,
    /// Stored output row `r` is the caller's output channel `out_row[r]`.
    out_row: Vec<usize>,
    /// Steps per tile.
    tile_steps: usize,
    kernel: TileFn<T, L>,
    pool: Option<rayon::ThreadPool>,
}

impl<T: Real, const L: usize> LaneBatch<T, L> {
    /// Lays out a validated spec. `kernel` must be runnable on this CPU.
    fn new(spec: &BatchSpec, kernels: Kernels<T, L>, pool: Option<rayon::ThreadPool>) -> Self {
        let (b, n, m, p) = (spec.n_cases, spec.n_modes, spec.n_inputs, spec.n_outputs());
        // Output rows grouped by quantity so the kernel's row loops are branch-free.
        let out_row: Vec<usize> = [
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ]
        .iter()
        .flat_map(|want| (0..p).filter(move |&r| spec.quantities[r] == *want))
        .collect();
        let count = |q: Quantity| spec.quantities.iter().filter(|&&x| x == q).count();
        let dims = Dims {
            groups: n.div_ceil(L),
            m,
            nd: count(Quantity::Displacement),
            nv: count(Quantity::Velocity),
            na: count(Quantity::Acceleration),
        };
        let groups = dims.groups;
        // The shape-specialised copy where there is one: the same bits, fewer loads.
        let kernel = kernels.for_shape(dims.shape());

        let (first, coef_set) = spec.coefficient_sets();
        let mut coef = vec![[T::ZERO; L]; first.len() * groups * N_COEF];
        let packed = first.iter().flat_map(|&c| spec.packed_case_coefficients(c));
        for (i, mut values) in packed.enumerate() {
            let (set, mode) = (i / n, i % n);
            let base = (set * groups + mode / L) * N_COEF;
            // The kernel adds the acceleration terms with FMAs: it wants them negated
            // (negation is exact, so the same numbers as the reference's subtraction).
            for at in [coef::TWO_ZETA_OMEGA, coef::OMEGA_SQ] {
                values[at] = -values[at];
            }
            for (row, x) in values.into_iter().enumerate() {
                coef[base + row][mode % L] = T::from_f64(x);
            }
        }

        let rows = dims.shape_rows();
        let sets = if spec.phi_in.is_per_case() || spec.phi_out.is_per_case() {
            b
        } else {
            1
        };
        let mut shapes = vec![[T::ZERO; L]; sets * groups * rows];
        for set in 0..sets {
            let phi_in = spec.phi_in.of_case(set, m, n);
            let phi_out = spec.phi_out.of_case(set, p, n);
            for mode in 0..n {
                let base = (set * groups + mode / L) * rows;
                for j in 0..m {
                    shapes[base + j][mode % L] = T::from_f64(phi_in[j * n + mode]);
                }
                for (r, &orig) in out_row.iter().enumerate() {
                    shapes[base + m + r][mode % L] = T::from_f64(phi_out[orig * n + mode]);
                }
            }
        }

        let acc_row_bytes = p.max(1) * L * std::mem::size_of::<T>();
        let tile_steps = (TILE_ACC_BYTES / acc_row_bytes).clamp(TILE_STEPS.0, TILE_STEPS.1);
        Self {
            spec: spec.clone(),
            dims,
            coef,
            coef_set,
            shapes,
            state: vec![[T::ZERO; L]; b * groups * 2],
            out_row,
            tile_steps,
            kernel,
            pool,
        }
    }

    /// Index of `(case, mode)` in the state: (array index, lane).
    fn state_index(&self, case: usize, mode: usize) -> (usize, usize) {
        ((case * self.dims.groups + mode / L) * 2, mode % L)
    }
}

impl<T: Real, const L: usize> Batch for LaneBatch<T, L> {
    fn spec(&self) -> &BatchSpec {
        &self.spec
    }

    fn advance(&mut self, steps: usize, inputs: &[f64], outputs: &mut [f64]) -> Result<()> {
        check_advance_lengths(&self.spec, steps, inputs, outputs)?;
        if steps == 0 {
            return Ok(());
        }
        let (b, p, groups) = (self.spec.n_cases, self.dims.p(), self.dims.groups);
        let slice_groups = (SLICE_MODES / L).max(1);
        let slices = groups.div_ceil(slice_groups);
        let job = Job {
            dims: self.dims,
            coef: &self.coef,
            coef_set: &self.coef_set,
            shapes: &self.shapes,
            per_case_shapes: self.shapes.len() > groups * self.dims.shape_rows(),
            kernel: self.kernel,
            tile_steps: self.tile_steps,
            slice_groups,
            inputs,
            steps,
        };
        let out_row = &self.out_row;
        let state = &mut self.state;
        let mut run = || {
            if slices > 1 && b < 2 * rayon::current_num_threads() {
                // Too few cases to keep every thread busy: one task per (case, slice),
                // partial sums added afterwards in slice order: the same sums, in the
                // same order, as the one-task-per-case path below.
                let mut partial = vec![0.0; b * slices * steps * p];
                let mut tasks = Vec::with_capacity(b * slices);
                for (case, (st, part)) in state
                    .chunks_mut(groups * 2)
                    .zip(split_mut(&mut partial, b, slices * steps * p))
                    .enumerate()
                {
                    let parts = split_mut(part, slices, steps * p);
                    for (s, (st, part)) in st.chunks_mut(slice_groups * 2).zip(parts).enumerate() {
                        tasks.push((case, s, st, part));
                    }
                }
                tasks
                    .into_par_iter()
                    .for_each(|(case, s, st, part)| job.run(case, s..s + 1, st, part));
                for (out, part) in split_mut(outputs, b, steps * p)
                    .into_iter()
                    .zip(partial.chunks(slices * steps * p.max(1)))
                {
                    for (i, &r) in (0..steps * p).zip(out_row.iter().cycle()) {
                        let k = i / p.max(1);
                        out[k * p + r] =
                            (1..slices).fold(part[i], |acc, s| acc + part[s * steps * p + i]);
                    }
                }
            } else {
                state
                    .par_chunks_mut(groups * 2)
                    .zip(split_mut(outputs, b, steps * p))
                    .enumerate()
                    .for_each(|(case, (st, out))| {
                        let mut sums = vec![0.0; steps * p];
                        job.run(case, 0..slices, st, &mut sums);
                        for (i, &r) in (0..steps * p).zip(out_row.iter().cycle()) {
                            out[i / p * p + r] = sums[i];
                        }
                    });
            }
        };
        match &self.pool {
            Some(pool) => pool.install(run),
            None => run(),
        }
        Ok(())
    }

    fn state(&mut self) -> Result<Vec<f64>> {
        let (b, n) = (self.spec.n_cases, self.spec.n_modes);
        let mut out = Vec::with_capacity(b * n * 2);
        for case in 0..b {
            for mode in 0..n {
                let (i, l) = self.state_index(case, mode);
                out.push(self.state[i][l].to_f64());
                out.push(self.state[i + 1][l].to_f64());
            }
        }
        Ok(out)
    }

    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        let (b, n) = (self.spec.n_cases, self.spec.n_modes);
        if state.len() != b * n * 2 {
            return Err(Error::input(
                "set_state",
                format!("has {} values, expected {}", state.len(), b * n * 2),
            ));
        }
        for (k, qv) in state.chunks_exact(2).enumerate() {
            let (i, l) = self.state_index(k / n, k % n);
            self.state[i][l] = T::from_f64(qv[0]);
            self.state[i + 1][l] = T::from_f64(qv[1]);
        }
        Ok(())
    }
}

/// The sum of the lanes in f64, as a fixed tree (upper half added to lower half
/// until one is left, `L` being a power of two): vectorisable, unlike a running
/// sum, and the same order every time.
#[inline]
fn lane_sum<T: Real, const L: usize>(lanes: &[T; L]) -> f64 {
    const { assert!(L.is_power_of_two()) };
    let mut a: [f64; L] = std::array::from_fn(|l| lanes[l].to_f64());
    let mut n = L;
    while n > 1 {
        n /= 2;
        let (lo, hi) = a[..2 * n].split_at_mut(n);
        for (x, y) in lo.iter_mut().zip(&*hi) {
            *x += *y;
        }
    }
    a[0]
}

/// `v` cut into `n` consecutive pieces of `len` (also when `len` is 0).
fn split_mut(v: &mut [f64], n: usize, len: usize) -> Vec<&mut [f64]> {
    if len == 0 {
        (0..n).map(|_| <&mut [f64]>::default()).collect()
    } else {
        v.chunks_mut(len).collect()
    }
}

/// What every task of one `advance` call reads.
struct Job<'a, T: Real, const L: usize> {
    dims: Dims,
    coef: &'a [[T; L]],
    coef_set: &'a [usize],
    shapes: &'a [[T; L]],
    per_case_shapes: bool,
    kernel: TileFn<T, L>,
    tile_steps: usize,
    slice_groups: usize,
    inputs: &'a [f64],
    steps: usize,
}

impl<T: Real, const L: usize> Job<'_, T, L> {
    /// Advances slices `slices` of case `case` (whose state, those slices' groups
    /// only, is `st`) over the whole call, adding each tile's lane sums slice by
    /// slice, in slice order, to `sums` (`[steps][p]`, stored row order).
    fn run(
        &self,
        case: usize,
        slices: std::ops::Range<usize>,
        st: &mut [[T; L]],
        sums: &mut [f64],
    ) {
        let (m, p, rows, groups) = (
            self.dims.m,
            self.dims.p(),
            self.dims.shape_rows(),
            self.dims.groups,
        );
        let (steps, sg) = (self.steps, self.slice_groups);
        let u: Vec<T> = self.inputs[case * (steps + 1) * m..(case + 1) * (steps + 1) * m]
            .iter()
            .map(|&x| T::from_f64(x))
            .collect();
        let set = self.coef_set[case];
        let cf = &self.coef[set * groups * N_COEF..(set + 1) * groups * N_COEF];
        let set = if self.per_case_shapes { case } else { 0 };
        let sh = &self.shapes[set * groups * rows..(set + 1) * groups * rows];
        let first = slices.start * sg;
        let mut yacc = vec![[T::ZERO; L]; self.tile_steps.min(steps) * p];
        for k0 in (0..steps).step_by(self.tile_steps) {
            let ks = self.tile_steps.min(steps - k0);
            for s in slices.clone() {
                let (g0, g1) = (s * sg, ((s + 1) * sg).min(groups));
                let dims = Dims {
                    groups: g1 - g0,
                    ..self.dims
                };
                // SAFETY: `kernel` was chosen for an instruction set this CPU supports
                // (`CpuBackend` only holds a supported `Isa`).
                unsafe {
                    (self.kernel)(
                        &dims,
                        &cf[g0 * N_COEF..g1 * N_COEF],
                        &sh[g0 * rows..g1 * rows],
                        &mut st[(g0 - first) * 2..(g1 - first) * 2],
                        &u[k0 * m..(k0 + ks + 1) * m],
                        ks,
                        &mut yacc,
                    )
                };
                for (sum, lanes) in sums[k0 * p..(k0 + ks) * p].iter_mut().zip(&yacc) {
                    *sum += lane_sum(lanes);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures;

    /// A batch of `shape` (its rows interleaved: displacement, velocity and acceleration
    /// rows alternate, so the kernel's row grouping is exercised) with modes of every
    /// regime, per-case output shapes, and an initial state.
    fn shaped(shape: kernel::Shape, cases: usize, modes: usize) -> (BatchSpec, Vec<f64>) {
        let mut rng = fixtures::stream(0x9E37_79B9_7F4A_7C15);
        let mut left = [shape.nd, shape.nv, shape.na];
        let kinds = [
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ];
        let mut quantities = Vec::new();
        while left.iter().any(|&n| n > 0) {
            for (n, q) in left.iter_mut().zip(kinds) {
                if *n > 0 {
                    quantities.push(q);
                    *n -= 1;
                }
            }
        }
        let spec = fixtures::RandomBatch::new(cases, modes, shape.m, 0)
            .quantities(&quantities)
            .per_case(false, true)
            .spec(&mut rng);
        let state0 = fixtures::sym_vec(&mut rng, cases * modes * 2);
        (spec, state0)
    }

    /// Runs chunks of 30 and 70 steps (several time tiles) with random inputs from `state0`.
    fn run(backend: &CpuBackend, spec: &BatchSpec, state0: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut batch = backend.create_batch(spec).unwrap();
        batch.set_state(state0).unwrap();
        let (b, m, p) = (spec.n_cases, spec.n_inputs, spec.n_outputs());
        let mut rng = fixtures::stream(7);
        let mut outputs = Vec::new();
        for steps in [30, 70] {
            let u = fixtures::sym_vec(&mut rng, b * (steps + 1) * m);
            let mut y = vec![0.0; b * steps * p];
            batch.advance(steps, &u, &mut y).unwrap();
            outputs.extend(y);
        }
        (outputs, batch.state().unwrap())
    }

    #[test]
    fn cases_of_one_model_share_its_coefficients() {
        // Cases 0 and 2 have one model; case 3 is case 1 with one damping ratio one ulp up.
        let (b, n, m) = (4, 37, 3);
        let mut rng = fixtures::stream(11);
        let mut spec = fixtures::RandomBatch::new(b, n, m, 4).spec(&mut rng);
        for v in [&mut spec.omega, &mut spec.zeta] {
            v.copy_within(0..n, 2 * n);
            v.copy_within(n..2 * n, 3 * n);
        }
        spec.zeta[3 * n + 5] = spec.zeta[3 * n + 5].next_up();
        assert_eq!(spec.coefficient_sets(), (vec![0, 1, 3], vec![0, 1, 0, 2]));
        let p = spec.n_outputs();
        let steps = 50;
        let u = fixtures::sym_vec(&mut rng, b * (steps + 1) * m);
        let state0 = fixtures::sym_vec(&mut rng, b * n * 2);
        for precision in [Precision::F64, Precision::F32] {
            let backend = CpuBackend::new(precision, Some(2));
            let mut batch = backend.create_batch(&spec).unwrap();
            batch.set_state(&state0).unwrap();
            let mut y = vec![0.0; b * steps * p];
            batch.advance(steps, &u, &mut y).unwrap();
            // Each case alone: a batch's outputs do not depend on the other cases in it.
            for c in 0..b {
                let alone = BatchSpec {
                    n_cases: 1,
                    omega: spec.omega[c * n..(c + 1) * n].to_vec(),
                    zeta: spec.zeta[c * n..(c + 1) * n].to_vec(),
                    ..spec.clone()
                };
                let mut one = backend.create_batch(&alone).unwrap();
                one.set_state(&state0[c * n * 2..(c + 1) * n * 2]).unwrap();
                let mut y1 = vec![0.0; steps * p];
                one.advance(
                    steps,
                    &u[c * (steps + 1) * m..(c + 1) * (steps + 1) * m],
                    &mut y1,
                )
                .unwrap();
                let yc = &y[c * steps * p..(c + 1) * steps * p];
                assert!(
                    yc.iter().zip(&y1).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "case {c}, {precision:?}"
                );
            }
        }
    }

    #[test]
    fn every_specialised_kernel_gives_the_generic_kernels_bits() {
        // The same FMAs in the same order on the same lanes: equal bits, not just close.
        // 37 modes: a padded last lane group on every instruction set; 2 slices of 256
        // modes at 300 modes, so both thread paths (per case, per case and slice) run.
        // Every shape with its own kernel: the bench's, the pipeline's truth and predictor.
        use kernel::{BENCH, PREDICTOR, TRUTH};
        for shape in [BENCH, TRUTH, PREDICTOR] {
            for (cases, modes) in [(3, 37), (1, 300)] {
                let (spec, state0) = shaped(shape, cases, modes);
                for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
                    if !isa.is_supported() {
                        continue;
                    }
                    for precision in [Precision::F64, Precision::F32] {
                        let fast = CpuBackend::with_isa(precision, Some(2), isa).unwrap();
                        let (y, st) = run(&fast, &spec, &state0);
                        let (y_ref, st_ref) = run(&fast.clone().generic_only(), &spec, &state0);
                        assert!(y.iter().any(|v| *v != 0.0) && y.iter().all(|v| v.is_finite()));
                        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        let at = format!("{shape:?} {isa} {precision} {cases}x{modes}");
                        assert_eq!(bits(&y), bits(&y_ref), "{at}");
                        assert_eq!(bits(&st), bits(&st_ref), "{at}");
                    }
                }
            }
        }
    }

    #[test]
    fn each_shape_with_its_own_kernel_gets_it_and_others_the_generic_one() {
        // A shape lookup that never matched would leave the test above comparing the
        // generic kernel with itself.
        use kernel::{Shape, BENCH, PREDICTOR, TRUTH};
        let k = isa::KERNELS_PORTABLE_F64;
        for shape in [BENCH, TRUTH, PREDICTOR] {
            assert!(k.specialised_for(shape).is_some(), "{shape:?}");
            assert!(k.specialised(false).specialised_for(shape).is_none());
        }
        assert!(k.specialised_for(Shape { nd: 4, ..BENCH }).is_none());
        assert!(
            k.specialised_for(Shape { na: 0, ..TRUTH }).is_some(),
            "the bench's shape"
        );
        assert!(k.specialised_for(Shape { nd: 9, ..TRUTH }).is_none());
    }
}
