//! The integrator test suite: the same tests on every backend and precision, through the
//! [`Backend`]/[`Batch`] interface.
//!
//! [`backend_suite!`] instantiates every test function below in one module per backend and
//! precision (CubeCL's `testgen_all!` pattern): `reference`, `cpu_f64`, `cpu_f32`, `gpu_f64`,
//! `gpu_f32` (`cargo test --test backend_suite gpu_f32::` runs one). A few tests apply to some
//! backends only (thread counts to the CPU backends, the planner's knobs and the loop-cap
//! guard to the GPU): their modules list them as extras, so no instance passes vacuously.
//! The tolerances are [`F64`] and [`F32`], stated once each, with their reasons.
//!
//! Truths are independent of the backends: closed-form responses (step, ramp, free
//! vibration, rigid body), linearity, exact transition-matrix powers, and a plain per-mode
//! loop written here from [`discretize`] (itself tested against matrix exponentials in
//! `src/discretize.rs`). Random models and inputs come from [`mmcsim::fixtures`].
//!
//! GPU instances run on whatever adapter wgpu finds (lavapipe in CI, which runs shaders on
//! the CPU: GPU batches are sized for it). Without an adapter they print why and pass,
//! unless `MMCSIM_REQUIRE_GPU=1` (CI sets it), which makes them fail.

use crate::common;

use std::f64::consts::PI;

use mmcsim::backend::gpu::{gpu_info_text, plan, GpuBackend};
use mmcsim::backend::simd::Isa;
use mmcsim::backend::{
    Backend, Batch, BatchSpec, CpuBackend, Precision, Quantity, ReferenceBackend, Shapes,
};
use mmcsim::discretize::{discretize, Hold};
use mmcsim::fixtures::{self, RandomBatch};
use mmcsim::Error;

// ---------------------------------------------------------------- tolerances

/// Tolerances of one precision. Each is relative to the scale its test states.
#[derive(Debug)]
struct Tolerances {
    /// Closed-form step, ramp and free responses over up to 2000 steps, of the static gain
    /// or amplitude.
    closed_form: f64,
    /// Rigid-body polynomials (reproduced exactly by the step), relative.
    polynomial: f64,
    /// Energy drift of an undamped mode over 10^6 steps.
    energy: f64,
    /// Phase error of that mode after 10^6 steps (6283 rad), rad.
    phase: f64,
    /// Superposition `y(a u1 + b u2)` against `a y1 + b y2`, of the largest output.
    linearity: f64,
    /// The same record in other chunk lengths; shared against per-case shapes.
    layout: f64,
    /// ZOH against FOH under constant samples (their `G` differ only by rounding).
    hold_agreement: f64,
    /// Velocity and acceleration against central differences of the outputs, of the peak.
    derivative: f64,
    /// Against the plain per-mode loop, of each signal's range.
    plain_loop: f64,
    /// A state set and read back, relative.
    round_trip: f64,
    /// Powers of the exact transition matrix, states O(1).
    transition: f64,
}

/// f64 backends: the reference, cpu f64, gpu f64. Differences from the truths are rounding
/// (1.1e-16 per operation) accumulated over the steps, or the O(h^2) of a finite difference.
const F64: Tolerances = Tolerances {
    // Rounding accumulated over 2000 steps is ~1e-13 (measured: at most 4.4e-14).
    closed_form: 1e-12,
    // Measured 1.3e-14 (ZOH constant force over 1000 steps).
    polynomial: 1e-13,
    // Per-step energy bias ~ u (omega h)^2 ~ 4e-21, i.e. ~4e-15 after 1e6 steps; what remains
    // is the unbiased rounding of `q + dq`, a random walk of ~ sqrt(1e6) u ~ 1e-13.
    energy: 1e-12,
    // The phase error grows like N u omega h ~ 1e-12 rad, and `w t` itself carries ~1e-12
    // (measured 6.4e-13).
    phase: 1e-10,
    linearity: 1e-12,
    // Every backend measures bit-identical here (the GPU's variant depends on the mode and
    // row counts only); 1e-15 allows a compiler that fuses differently per dispatch.
    layout: 1e-15,
    hold_agreement: 1e-13,
    // O(h^2) at 10 Hz, h = 0.1 ms (measured 5.3e-6).
    derivative: 1e-5,
    // Another summation order and fused multiply-adds: a few roundings of the largest term
    // (measured: at most 9.5e-15, the portable kernel).
    plain_loop: 1e-12,
    round_trip: 0.0,
    transition: 1e-12,
};

/// f32 backends: cpu f32, gpu f32. Coefficients (computed in f64), inputs and states round
/// to 6e-8 relative; the state advances in increment form, so slow modes keep their damping.
const F32: Tolerances = Tolerances {
    // Each step rounds q, q' to 6e-8; over 2000 steps measured at most 1.2e-5 (the free
    // response), 6e-6 (the step response).
    closed_form: 1e-4,
    // Measured 9.1e-6 over 1000 steps.
    polynomial: 1e-4,
    // Unbiased rounding of `q + dq`: a random walk of ~ sqrt(1e6) 6e-8 = 6e-5 at worst;
    // measured 2.4e-7.
    energy: 1e-5,
    // Measured 3e-7 rad after the 6283 rad of 10^6 steps (q and q' against cos, sin).
    phase: 1e-5,
    // Measured 2.2e-7.
    linearity: 1e-5,
    // As in f64 the backends measure bit-identical; one f32 rounding of the output allowed.
    layout: 1e-6,
    // The two holds' G round differently to f32: measured 2.8e-7 (GPU).
    hold_agreement: 1e-5,
    // f32 rounding of the outputs divided by 2 h, plus the O(h^2): measured 1.6e-5.
    derivative: 1e-4,
    // ~1e-5 expected over 320 steps and up to 600 modes (measured 4.3e-5, the 600-mode
    // case); 1e-4 is the specification.
    plain_loop: 1e-4,
    // One rounding to f32: 2^-24 relative.
    round_trip: 6e-8,
    // 300 steps of f32 rounding on O(1) states: measured 3e-6.
    transition: 1e-5,
};

// ---------------------------------------------------------------- backends under test

/// The concrete backend of an instance (the backend-specific tests need its knobs).
enum Kind {
    Reference,
    Cpu(Precision),
    Gpu(GpuBackend),
}

/// One backend and precision under test.
struct Under {
    /// The module name.
    name: &'static str,
    kind: Kind,
    tol: &'static Tolerances,
    backend: Box<dyn Backend>,
}

impl Under {
    fn reference() -> Option<Self> {
        Some(Under {
            name: "reference",
            kind: Kind::Reference,
            tol: &F64,
            backend: Box::new(ReferenceBackend::new()),
        })
    }

    fn cpu(precision: Precision) -> Option<Self> {
        Some(Under {
            name: if precision == Precision::F64 {
                "cpu f64"
            } else {
                "cpu f32"
            },
            kind: Kind::Cpu(precision),
            tol: Self::tolerances(precision),
            backend: Box::new(CpuBackend::new(precision, None)),
        })
    }

    fn gpu(precision: Precision) -> Option<Self> {
        let g = common::gpu(precision)?;
        Some(Under {
            name: if precision == Precision::F64 {
                "gpu f64"
            } else {
                "gpu f32"
            },
            kind: Kind::Gpu(g.clone()),
            tol: Self::tolerances(precision),
            backend: Box::new(g),
        })
    }

    fn tolerances(precision: Precision) -> &'static Tolerances {
        match precision {
            Precision::F64 => &F64,
            Precision::F32 => &F32,
        }
    }

    fn backend(&self) -> &dyn Backend {
        self.backend.as_ref()
    }

    /// Every configuration of this backend whose results must match the truths: the fast
    /// CPU backend on each instruction set this CPU has, the GPU with and without subgroup
    /// reductions.
    fn variants(&self) -> Vec<(String, Box<dyn Backend>)> {
        match &self.kind {
            Kind::Reference => vec![("reference".into(), Box::new(ReferenceBackend::new()))],
            Kind::Cpu(p) => [Isa::Avx512, Isa::Avx2, Isa::Portable]
                .into_iter()
                .filter(|i| i.is_supported())
                .map(|i| {
                    let b: Box<dyn Backend> =
                        Box::new(CpuBackend::with_isa(*p, None, i).expect("supported"));
                    (format!("{} {i}", self.name), b)
                })
                .collect(),
            Kind::Gpu(g) => vec![
                (
                    format!("{} (subgroups {})", self.name, g.uses_subgroups()),
                    Box::new(g.clone()) as Box<dyn Backend>,
                ),
                (
                    format!("{} (workgroup reduction)", self.name),
                    Box::new(g.clone().with_subgroups(false)),
                ),
            ],
        }
    }

    /// The same backend on `threads` workers (CPU backends).
    fn on_threads(&self, threads: Option<usize>) -> Box<dyn Backend> {
        match &self.kind {
            Kind::Reference => Box::new(match threads {
                Some(t) => ReferenceBackend::with_threads(t),
                None => ReferenceBackend::new(),
            }),
            Kind::Cpu(p) => Box::new(CpuBackend::new(*p, threads)),
            Kind::Gpu(_) => panic!("{}: thread counts are a CPU backend's", self.name),
        }
    }

    /// The GPU backend (GPU-only tests).
    fn gpu_backend(&self) -> &GpuBackend {
        match &self.kind {
            Kind::Gpu(g) => g,
            _ => panic!("{}: a GPU-only test", self.name),
        }
    }

    fn precision(&self) -> Precision {
        self.backend.info().precision
    }
}

/// Instantiates the suite: one module per backend, each with every common test and its
/// extras. A test body receives the [`Under`]; where the backend is unavailable (no GPU
/// adapter, and not required) the instance returns after `common::gpu`'s message.
macro_rules! backend_suite {
    ($($module:ident => $under:expr, extra [$($extra:ident),* $(,)?];)*) => {$(
        mod $module {
            use super::*;
            fn under() -> Option<Under> {
                $under
            }
            backend_suite!(@tests
                step_response_matches_closed_form,
                rigid_body_ramp_gives_parabola_and_cubic,
                undamped_energy_conserved_over_a_million_steps,
                superposition_and_chunking_invariance,
                foh_exact_for_piecewise_linear_input_and_zoh_for_staircase,
                zoh_equals_foh_for_constant_samples,
                velocity_and_acceleration_are_derivatives,
                per_case_parameters_match_single_case_runs,
                shared_and_per_case_shapes_agree,
                set_state_round_trip_and_free_response,
                state_round_trip_and_resume_bit_for_bit,
                random_batches_match_the_plain_loop,
                a_batch_without_inputs_or_outputs_advances_its_states,
                a_case_gives_the_same_bits_alone_or_in_a_large_batch,
                slow_lightly_damped_mode_keeps_its_damping,
                bad_input_is_an_input_error,
                $($extra,)*
            );
        }
    )*};
    (@tests $($test:ident,)*) => {$(
        #[test]
        fn $test() {
            if let Some(u) = under() {
                super::$test(&u);
            }
        }
    )*};
}

backend_suite! {
    reference => Under::reference(), extra [results_independent_of_thread_count, info_names_the_backend];
    cpu_f64 => Under::cpu(Precision::F64), extra [results_independent_of_thread_count, info_names_the_backend];
    cpu_f32 => Under::cpu(Precision::F32), extra [results_independent_of_thread_count, info_names_the_backend];
    gpu_f64 => Under::gpu(Precision::F64), extra [
        a_split_batch_equals_the_unsplit_batch,
        a_driver_that_cuts_the_time_loop_short_is_an_error_not_stale_output,
        f64_on_an_adapter_without_it_is_gpu_unavailable,
    ];
    gpu_f32 => Under::gpu(Precision::F32), extra [
        a_split_batch_equals_the_unsplit_batch,
        a_driver_that_cuts_the_time_loop_short_is_an_error_not_stale_output,
        gpu_info_lists_adapters_and_features,
        backend_selection_on_the_adapters_there_are,
    ];
}

// ---------------------------------------------------------------- helpers

const ALL_QUANTITIES: [Quantity; 3] = [
    Quantity::Displacement,
    Quantity::Velocity,
    Quantity::Acceleration,
];

/// Asserts `err <= tol`, naming the backend and the check; prints the measured error.
fn check(u: &Under, what: &str, err: f64, tol: f64) {
    eprintln!("{}: {what}: {err:.2e} (tolerance {tol:.0e})", u.name);
    assert!(
        err <= tol,
        "{}: {what}: error {err:e} above {tol:e}",
        u.name
    );
}

/// `n_cases` cases of one mode each (omega, zeta per case), one input with shape 1,
/// and one output row of shape 1 per quantity.
fn single_mode_cases(
    dt: f64,
    hold: Hold,
    omega: &[f64],
    zeta: &[f64],
    quantities: &[Quantity],
) -> BatchSpec {
    BatchSpec {
        dt,
        hold,
        n_cases: omega.len(),
        n_modes: 1,
        n_inputs: 1,
        omega: omega.to_vec(),
        zeta: zeta.to_vec(),
        phi_in: Shapes::Shared(vec![1.0]),
        phi_out: Shapes::Shared(vec![1.0; quantities.len()]),
        quantities: quantities.to_vec(),
    }
}

/// Advances `batch` by `steps` steps in chunks of `chunk` steps. `inputs` is
/// `[case][steps + 1][m]`; returns `[case][steps][p]`.
fn run_chunked(batch: &mut dyn Batch, inputs: &[f64], steps: usize, chunk: usize) -> Vec<f64> {
    let (b, m, p) = {
        let s = batch.spec();
        (s.n_cases, s.n_inputs, s.n_outputs())
    };
    assert_eq!(inputs.len(), b * (steps + 1) * m);
    let mut out = vec![0.0; b * steps * p];
    let mut s0 = 0;
    while s0 < steps {
        let k = chunk.min(steps - s0);
        let mut u = Vec::with_capacity(b * (k + 1) * m);
        for c in 0..b {
            let base = c * (steps + 1) * m;
            u.extend_from_slice(&inputs[base + s0 * m..base + (s0 + k + 1) * m]);
        }
        let mut y = vec![f64::NAN; b * k * p];
        batch.advance(k, &u, &mut y).expect("advance");
        for c in 0..b {
            out[c * steps * p + s0 * p..c * steps * p + (s0 + k) * p]
                .copy_from_slice(&y[c * k * p..(c + 1) * k * p]);
        }
        s0 += k;
    }
    out
}

/// Creates a batch on `backend` and runs it from rest.
fn run(
    backend: &dyn Backend,
    spec: &BatchSpec,
    inputs: &[f64],
    steps: usize,
    chunk: usize,
) -> Vec<f64> {
    let mut batch = backend.create_batch(spec).expect("create_batch");
    run_chunked(batch.as_mut(), inputs, steps, chunk)
}

/// Runs chunks of `lens` steps from `state0`, each with its own inputs (`[chunk]` of
/// `[case][k + 1][m]`, so u_0 of a chunk jumps away from u_K of the previous one). Returns
/// the outputs `[case][step][p]` over all chunks, and the final state.
fn run_from(
    backend: &dyn Backend,
    spec: &BatchSpec,
    state0: &[f64],
    lens: &[usize],
    inputs: &[Vec<f64>],
) -> (Vec<f64>, Vec<f64>) {
    let mut batch = backend.create_batch(spec).expect("create_batch");
    batch.set_state(state0).expect("set_state");
    let p = spec.n_outputs();
    let total: usize = lens.iter().sum();
    let mut all = vec![0.0; spec.n_cases * total * p];
    let mut t0 = 0;
    for (&k, u) in lens.iter().zip(inputs) {
        let mut out = vec![f64::NAN; spec.n_cases * k * p];
        batch.advance(k, u, &mut out).expect("advance");
        for c in 0..spec.n_cases {
            let dst = (c * total + t0) * p;
            all[dst..dst + k * p].copy_from_slice(&out[c * k * p..(c + 1) * k * p]);
        }
        t0 += k;
    }
    (all, batch.state().expect("state"))
}

/// Random inputs in (-1, 1) for chunks of `lens` steps.
fn chunk_inputs(
    rng: &mut mmcsim::study::sampling::Stream,
    spec: &BatchSpec,
    lens: &[usize],
) -> Vec<Vec<f64>> {
    lens.iter()
        .map(|&k| fixtures::sym_vec(rng, spec.n_cases * (k + 1) * spec.n_inputs))
        .collect()
}

/// The same input signal `u(t_k)` for every case (one channel), `[case][steps + 1]`.
fn sampled(n_cases: usize, steps: usize, dt: f64, u: impl Fn(f64) -> f64) -> Vec<f64> {
    let one: Vec<f64> = (0..=steps).map(|k| u(k as f64 * dt)).collect();
    one.repeat(n_cases)
}

/// Largest `|a - b|`.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Largest `|a|`.
fn max_abs(a: &[f64]) -> f64 {
    a.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

/// Bit patterns, to compare results exactly (NaN-safe, sign of zero included).
fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// A reference written directly from the documented conventions: per case, per mode,
/// `x += E x + G0 f0 + G1 f1` from `state0`, outputs summed over modes, over chunks of `lens`
/// steps with their own inputs. Independent of any backend's indexing and layout code.
/// Returns the outputs `[case][step][p]` over all chunks and the final state.
fn plain_loop(
    spec: &BatchSpec,
    state0: &[f64],
    lens: &[usize],
    inputs: &[Vec<f64>],
) -> (Vec<f64>, Vec<f64>) {
    let (b, n, m, p) = (spec.n_cases, spec.n_modes, spec.n_inputs, spec.n_outputs());
    let total: usize = lens.iter().sum();
    let mut out = vec![0.0; b * total * p];
    let mut state = state0.to_vec();
    for c in 0..b {
        let phi_in = spec.phi_in.of_case(c, m, n);
        let phi_out = spec.phi_out.of_case(c, p, n);
        for i in 0..n {
            let (w, z) = (spec.omega[c * n + i], spec.zeta[c * n + i]);
            let s = discretize(w, z, spec.dt, spec.hold);
            let (mut q, mut v) = (state[2 * (c * n + i)], state[2 * (c * n + i) + 1]);
            let mut t = 0;
            for (&k, u) in lens.iter().zip(inputs) {
                let force = |j: usize| -> f64 {
                    (0..m)
                        .map(|l| phi_in[l * n + i] * u[(c * (k + 1) + j) * m + l])
                        .sum()
                };
                for j in 0..k {
                    let (f0, f1) = (force(j), force(j + 1));
                    let dq = s.e[0][0] * q + s.e[0][1] * v + s.g0[0] * f0 + s.g1[0] * f1;
                    let dv = s.e[1][0] * q + s.e[1][1] * v + s.g0[1] * f0 + s.g1[1] * f1;
                    q += dq;
                    v += dv;
                    let a = f1 - 2.0 * z * w * v - w * w * q;
                    for r in 0..p {
                        let x = match spec.quantities[r] {
                            Quantity::Displacement => q,
                            Quantity::Velocity => v,
                            Quantity::Acceleration => a,
                        };
                        out[(c * total + t + j) * p + r] += phi_out[r * n + i] * x;
                    }
                }
                t += k;
            }
            state[2 * (c * n + i)] = q;
            state[2 * (c * n + i) + 1] = v;
        }
    }
    (out, state)
}

/// Largest error of `got` against `want` (`[case][step][p]` over `total` steps) over all
/// (case, channel) signals, each relative to the signal's range over time in `want`.
fn worst_relative_error(spec: &BatchSpec, total: usize, want: &[f64], got: &[f64]) -> f64 {
    let p = spec.n_outputs();
    let mut worst = 0.0f64;
    for c in 0..spec.n_cases {
        for r in 0..p {
            let at = |v: &[f64], k: usize| v[(c * total + k) * p + r];
            let (lo, hi) = (0..total).fold((f64::MAX, f64::MIN), |(lo, hi), k| {
                (lo.min(at(want, k)), hi.max(at(want, k)))
            });
            assert!(
                hi > lo,
                "case {c} channel {r}: a flat reference signal tests nothing"
            );
            for k in 0..total {
                let e = (at(got, k) - at(want, k)).abs() / (hi - lo);
                assert!(
                    e.is_finite(),
                    "case {c} channel {r} step {k}: {} vs {}",
                    at(got, k),
                    at(want, k)
                );
                worst = worst.max(e);
            }
        }
    }
    worst
}

/// A multi-mode, multi-input, multi-output batch for the linearity and layout tests:
/// 3 cases x 4 modes x 2 inputs x 3 outputs (one of each quantity), per-case shapes, and
/// modes of every regime (rigid, slow, fast, omega h > 1, critically and over-damped).
fn mixed_spec(hold: Hold, rng: &mut mmcsim::study::sampling::Stream) -> BatchSpec {
    let (b, n, m) = (3, 4, 2);
    let omega = vec![
        0.0, 3.0, 40.0, 900.0, 1.5, 0.2, 60.0, 2000.0, 10.0, 11.0, 120.0, 500.0,
    ];
    let zeta = vec![
        0.0, 0.01, 0.05, 1.0, 0.002, 0.5, 2.0, 0.02, 0.0, 0.3, 0.0015, 1.5,
    ];
    BatchSpec {
        dt: 1e-3,
        hold,
        n_cases: b,
        n_modes: n,
        n_inputs: m,
        omega,
        zeta,
        phi_in: Shapes::PerCase(fixtures::sym_vec(rng, b * m * n)),
        phi_out: Shapes::PerCase(fixtures::sym_vec(rng, b * 3 * n)),
        quantities: ALL_QUANTITIES.to_vec(),
    }
}

// ------------------------------------------------------ closed-form responses

/// Response from rest to a unit step force: `(q, q', q'')` at time `t`.
fn step_response(w: f64, z: f64, t: f64) -> [f64; 3] {
    let [g, g_dot] = impulse(w, z, t);
    // q = (1 - x_free(t)) / w^2 where x_free is the free response from q = 1, q' = 0,
    // whose displacement is g' + 2 zeta w g; q' = g; q'' = g'.
    [(1.0 - g_dot - 2.0 * z * w * g) / (w * w), g, g_dot]
}

/// Impulse response `(g, g')`: `q(0) = 0, q'(0) = 1`, textbook forms per regime.
fn impulse(w: f64, z: f64, t: f64) -> [f64; 2] {
    let a = z * w;
    if z < 1.0 {
        let wd = w * (1.0 - z * z).sqrt();
        let env = (-a * t).exp();
        let (s, c) = (wd * t).sin_cos();
        [env * s / wd, env * (c - a / wd * s)]
    } else if z == 1.0 {
        let env = (-w * t).exp();
        [t * env, (1.0 - w * t) * env]
    } else {
        let r = w * (z * z - 1.0).sqrt();
        let (l1, l2) = (-a + r, -a - r);
        let (e1, e2) = ((l1 * t).exp(), (l2 * t).exp());
        [(e1 - e2) / (l1 - l2), (l1 * e1 - l2 * e2) / (l1 - l2)]
    }
}

/// Response from rest to the unit ramp force `f = t`, underdamped (`zeta < 1`):
/// `(q, q', q'')`, with `q = (t - 2 zeta / w) / w^2
/// + e^(-zeta w t) ((2 zeta / w) cos(wd t) + ((2 zeta^2 - 1) / wd) sin(wd t)) / w^2`.
fn ramp_response(w: f64, z: f64, t: f64) -> [f64; 3] {
    if t <= 0.0 {
        return [0.0; 3];
    }
    let wd = w * (1.0 - z * z).sqrt();
    let env = (-z * w * t).exp();
    let (s, c) = (wd * t).sin_cos();
    let w2 = w * w;
    let q = (t - 2.0 * z / w) / w2 + env * (2.0 * z / w * c + (2.0 * z * z - 1.0) / wd * s) / w2;
    // q' is the unit step response, q'' the impulse response.
    let v = (1.0 - env * (c + z * w / wd * s)) / w2;
    let acc = env * s / wd;
    [q, v, acc]
}

/// Amplitude of a damped oscillation, `sqrt(q^2 + ((q' + zeta omega q) / omega_d)^2)`:
/// exactly `A0 exp(-zeta omega t)` for the exact free response.
fn amplitude(q: f64, v: f64, omega: f64, zeta: f64) -> f64 {
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    (q * q + ((v + zeta * omega * q) / wd).powi(2)).sqrt()
}

/// Effective damping ratio of a free decay sampled every `h` s: fits ln(peak) against the
/// period number, the peaks found at the samples nearest `n T_d` and refined by a parabola.
fn effective_damping(q: &[f64], omega: f64, zeta: f64, h: f64) -> f64 {
    let td = 2.0 * PI / (omega * (1.0 - zeta * zeta).sqrt());
    let mut points = Vec::new();
    for n in 1.. {
        let centre = (n as f64 * td / h).round() as usize; // sample index + 1 (outputs start at step 1)
        if centre + 60 > q.len() {
            break;
        }
        let window = centre - 60..centre + 40;
        let i = window
            .clone()
            .max_by(|&a, &b| q[a].total_cmp(&q[b]))
            .expect("non-empty window");
        let (y0, y1, y2) = (q[i - 1], q[i], q[i + 1]);
        let curvature = y0 - 2.0 * y1 + y2;
        let peak = if curvature < 0.0 {
            y1 - (y2 - y0).powi(2) / (8.0 * curvature)
        } else {
            y1
        };
        points.push((n as f64, peak.ln()));
    }
    let len = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (sx / len, sy / len);
    let slope = points.iter().map(|(x, y)| (x - mx) * (y - my)).sum::<f64>()
        / points.iter().map(|(x, _)| (x - mx).powi(2)).sum::<f64>();
    // ln(peak_n) = -2 pi zeta / sqrt(1 - zeta^2) n.
    -slope / (4.0 * PI.powi(2) + slope * slope).sqrt()
}

// ---------------------------------------------------------------------- common tests

/// Unit step force from rest, every damping regime (zeta 0, 0.02, 0.5, 1, 2), both
/// holds (a constant force is exact under either), at a short step (omega h = 0.031,
/// the series branch) and a long one (omega h = 3.1, the closed forms), 10 periods.
/// Errors relative to the static gain `1/w^2` (for q'' of 1, for q' of `1/w`).
fn step_response_matches_closed_form(u: &Under) {
    let zetas = [0.0, 0.02, 0.5, 1.0, 2.0];
    let w = 2.0 * PI * 5.0;
    for (dt, steps) in [(1e-3, 2000), (0.1, 20)] {
        for hold in [Hold::FirstOrder, Hold::Zero] {
            let spec = single_mode_cases(dt, hold, &[w; 5], &zetas, &ALL_QUANTITIES);
            let y = run(
                u.backend(),
                &spec,
                &sampled(5, steps, dt, |_| 1.0),
                steps,
                500,
            );
            let mut worst = 0.0f64;
            for (c, &z) in zetas.iter().enumerate() {
                for k in 0..steps {
                    let exact = step_response(w, z, (k + 1) as f64 * dt);
                    let got = &y[(c * steps + k) * 3..(c * steps + k + 1) * 3];
                    let sc = [1.0 / (w * w), 1.0 / w, 1.0];
                    for r in 0..3 {
                        worst = worst.max((got[r] - exact[r]).abs() / sc[r]);
                    }
                }
            }
            check(
                u,
                &format!("step response, dt {dt}, {hold:?}"),
                worst,
                u.tol.closed_form,
            );
        }
    }
}

/// Rigid body (omega = 0): a constant force gives `q = f t^2 / 2` under either hold,
/// a linear force `f = c t` gives `q = c t^3 / 6, q' = c t^2 / 2, q'' = c t` under FOH.
/// Polynomials the step reproduces exactly, so only rounding remains.
fn rigid_body_ramp_gives_parabola_and_cubic(u: &Under) {
    let (dt, steps) = (0.01, 1000);
    let worst = |y: &[f64], exact: &dyn Fn(f64) -> [f64; 3]| {
        let mut worst = 0.0f64;
        for k in 0..steps {
            let e = exact((k + 1) as f64 * dt);
            for r in 0..3 {
                worst = worst.max((y[k * 3 + r] - e[r]).abs() / e[r].abs());
            }
        }
        worst
    };
    let f = 3.0;
    for hold in [Hold::FirstOrder, Hold::Zero] {
        let spec = single_mode_cases(dt, hold, &[0.0], &[0.0], &ALL_QUANTITIES);
        let y = run(
            u.backend(),
            &spec,
            &sampled(1, steps, dt, |_| f),
            steps,
            1000,
        );
        let err = worst(&y, &|t| [f * t * t / 2.0, f * t, f]);
        check(
            u,
            &format!("{hold:?} constant force"),
            err,
            u.tol.polynomial,
        );
    }
    let spec = single_mode_cases(dt, Hold::FirstOrder, &[0.0], &[0.0], &ALL_QUANTITIES);
    let c = 0.7;
    let y = run(
        u.backend(),
        &spec,
        &sampled(1, steps, dt, |t| c * t),
        steps,
        333,
    );
    let err = worst(&y, &|t| [c * t * t * t / 6.0, c * t * t / 2.0, c * t]);
    check(u, "FOH linear force", err, u.tol.polynomial);
}

/// Undamped free vibration keeps its energy `(q'^2 + w^2 q^2) / 2` over a million steps,
/// run as 1000 chunks of 1000 (state persists across chunks), a 1 Hz mode at h = 1 ms
/// (omega h = 6.3e-3); the phase is checked too, `q` against `cos(w t)`. After each chunk
/// the last output (shape 1) equals the state to 1e-15 of it: the same number, read back.
fn undamped_energy_conserved_over_a_million_steps(u: &Under) {
    let (w, dt) = (2.0 * PI, 1e-3);
    let (chunks, chunk) = (1000, 1000);
    let spec = single_mode_cases(
        dt,
        Hold::FirstOrder,
        &[w],
        &[0.0],
        &[Quantity::Displacement],
    );
    let mut batch = u.backend().create_batch(&spec).unwrap();
    batch.set_state(&[1.0, 0.0]).unwrap();
    let energy = |s: &[f64]| (s[1] * s[1] + w * w * s[0] * s[0]) / 2.0;
    let e0 = energy(&[1.0, 0.0]);
    let zero = vec![0.0; chunk + 1];
    let mut y = vec![0.0; chunk];
    let (mut drift, mut copy) = (0.0f64, 0.0f64);
    for _ in 0..chunks {
        batch.advance(chunk, &zero, &mut y).unwrap();
        let s = batch.state().unwrap();
        copy = copy.max((y[chunk - 1] - s[0]).abs() / s[0].abs().max(1e-3));
        drift = drift.max((energy(&s) / e0 - 1.0).abs());
    }
    check(u, "output against state", copy, 1e-15);
    check(u, "energy drift over 1e6 steps", drift, u.tol.energy);
    let s = batch.state().unwrap();
    let t = (chunks * chunk) as f64 * dt;
    // At a peak of q the displacement is second order in the phase error; the velocity
    // `-w sin(w t)` is first order.
    let phase = (s[0] - (w * t).cos())
        .abs()
        .max((s[1] / w + (w * t).sin()).abs());
    check(u, "phase after 1e6 steps", phase, u.tol.phase);
}

/// Response to `a u1 + b u2` equals `a y1 + b y2` (only rounding differs), and the same
/// record run in chunks of 1, 7 and 1000 steps gives the same outputs (the state is carried
/// between chunks unchanged).
fn superposition_and_chunking_invariance(u: &Under) {
    let steps = 1000;
    for hold in [Hold::FirstOrder, Hold::Zero] {
        let mut rng = fixtures::stream(0x9E37_79B9_7F4A_7C15);
        let spec = mixed_spec(hold, &mut rng);
        let len = spec.n_cases * (steps + 1) * spec.n_inputs;
        let (u1, u2) = (
            fixtures::sym_vec(&mut rng, len),
            fixtures::sym_vec(&mut rng, len),
        );
        let (a, b) = (2.5, -0.75);
        let u12: Vec<f64> = u1.iter().zip(&u2).map(|(x, y)| a * x + b * y).collect();
        let y1 = run(u.backend(), &spec, &u1, steps, 1000);
        let y2 = run(u.backend(), &spec, &u2, steps, 1000);
        let y12 = run(u.backend(), &spec, &u12, steps, 1000);
        let combo: Vec<f64> = y1.iter().zip(&y2).map(|(x, y)| a * x + b * y).collect();
        let err = max_diff(&y12, &combo) / max_abs(&combo);
        check(u, &format!("{hold:?} superposition"), err, u.tol.linearity);
        // And the response is not trivially zero or input-independent.
        assert!(
            max_diff(&y1, &y2) > 0.1 * max_abs(&y1),
            "{}: outputs ignore the input",
            u.name
        );
        for chunk in [1, 7] {
            let y = run(u.backend(), &spec, &u1, steps, chunk);
            let err = max_diff(&y, &y1) / max_abs(&y1);
            check(u, &format!("{hold:?} chunks of {chunk}"), err, u.tol.layout);
        }
    }
}

/// FOH is exact for a piecewise-linear force: a triangular pulse (ramps up over 0.05 s,
/// down over 0.05 s, then zero) with kinks at samples, `r(t) - 2 r(t - T) + r(t - 2T)`
/// in terms of the closed-form ramp response `r`; errors relative to the peak. ZOH is exact
/// for the staircase (a rectangular pulse `s(t) - s(t - T)`), and for the triangle it is off
/// by O(h) (about the effect of a half-step delay), far outside the FOH tolerance: the hold
/// is really used.
fn foh_exact_for_piecewise_linear_input_and_zoh_for_staircase(u: &Under) {
    let (dt, steps, kink) = (1e-3, 400, 50);
    let tk = kink as f64 * dt;
    let omega = [2.0 * PI * 3.0, 2.0 * PI * 20.0, 2.0 * PI * 0.5];
    let zeta = [0.0, 0.05, 0.0015];
    let slope = 20.0;
    let tri = |t: f64| slope * (t.max(0.0) - 2.0 * (t - tk).max(0.0) + (t - 2.0 * tk).max(0.0));
    let inputs = sampled(3, steps, dt, tri);
    let ys: Vec<Vec<f64>> = [Hold::FirstOrder, Hold::Zero]
        .into_iter()
        .map(|hold| {
            let spec = single_mode_cases(dt, hold, &omega, &zeta, &ALL_QUANTITIES);
            run(u.backend(), &spec, &inputs, steps, 64)
        })
        .collect();
    for (c, (&w, &z)) in omega.iter().zip(&zeta).enumerate() {
        let exact: Vec<[f64; 3]> = (1..=steps)
            .map(|k| {
                let t = k as f64 * dt;
                let (r0, r1, r2) = (
                    ramp_response(w, z, t),
                    ramp_response(w, z, t - tk),
                    ramp_response(w, z, t - 2.0 * tk),
                );
                [0, 1, 2].map(|i| slope * (r0[i] - 2.0 * r1[i] + r2[i]))
            })
            .collect();
        let mut worst = [[0.0f64; 3]; 2];
        for (h, y) in ys.iter().enumerate() {
            for r in 0..3 {
                let peak = exact.iter().map(|e| e[r].abs()).fold(0.0, f64::max);
                for k in 0..steps {
                    let err = (y[(c * steps + k) * 3 + r] - exact[k][r]).abs() / peak;
                    worst[h][r] = worst[h][r].max(err);
                }
            }
        }
        for (r, (foh, zoh)) in worst[0].iter().zip(&worst[1]).enumerate() {
            check(
                u,
                &format!("FOH triangle case {c} output {r}"),
                *foh,
                u.tol.closed_form,
            );
            assert!(
                *zoh >= 1e-4,
                "{}: ZOH case {c} output {r} should be O(h) off: {zoh:e}",
                u.name
            );
        }
    }
    // ZOH staircase: force 1 for steps 0..kink, then 0 (sample kink is the new value).
    let spec = single_mode_cases(
        dt,
        Hold::Zero,
        &omega,
        &zeta,
        &[Quantity::Displacement, Quantity::Velocity],
    );
    let stairs = sampled(3, steps, dt, |t| if t < tk - dt / 2.0 { 1.0 } else { 0.0 });
    let y = run(u.backend(), &spec, &stairs, steps, 64);
    let mut worst = 0.0f64;
    for (c, (&w, &z)) in omega.iter().zip(&zeta).enumerate() {
        for k in 0..steps {
            let t = (k + 1) as f64 * dt;
            let on = step_response(w, z, t);
            let off = if t > tk {
                step_response(w, z, t - tk)
            } else {
                [0.0; 3]
            };
            let sc = [1.0 / (w * w), 1.0 / w];
            for r in 0..2 {
                worst = worst.max((y[(c * steps + k) * 2 + r] - (on[r] - off[r])).abs() / sc[r]);
            }
        }
    }
    check(u, "ZOH staircase", worst, u.tol.closed_form);
}

/// ZOH and FOH agree when the samples do not change (any held-constant force), and differ
/// when they do.
fn zoh_equals_foh_for_constant_samples(u: &Under) {
    let (dt, steps) = (2e-3, 300);
    let omega = [0.0, 5.0, 80.0];
    let zeta = [0.0, 0.1, 1.2];
    let both = |input: &[f64]| {
        [Hold::FirstOrder, Hold::Zero].map(|hold| {
            let spec = single_mode_cases(dt, hold, &omega, &zeta, &ALL_QUANTITIES);
            run(u.backend(), &spec, input, steps, 100)
        })
    };
    let [foh, zoh] = both(&sampled(3, steps, dt, |_| -1.7));
    let err = max_diff(&foh, &zoh) / max_abs(&foh);
    check(
        u,
        "ZOH against FOH under a constant force",
        err,
        u.tol.hold_agreement,
    );
    let [foh, zoh] = both(&sampled(3, steps, dt, |t| (40.0 * t).sin()));
    assert!(
        max_diff(&foh, &zoh) > 1e-3 * max_abs(&foh),
        "{}: the hold makes no difference",
        u.name
    );
}

/// Velocity and acceleration outputs: for a smooth input the acceleration output matches the
/// central difference of the velocity output, and the velocity output that of the
/// displacement output, to O(h^2) (1e-5 relative at 10 Hz, h = 0.1 ms); their closed forms
/// are checked in the step, ramp and triangle tests above.
fn velocity_and_acceleration_are_derivatives(u: &Under) {
    let (dt, steps) = (1e-4, 2000);
    let (w, z) = (2.0 * PI * 10.0, 0.03);
    let spec = single_mode_cases(dt, Hold::FirstOrder, &[w], &[z], &ALL_QUANTITIES);
    let input = sampled(1, steps, dt, |t| (30.0 * t).sin() + 0.5);
    let y = run(u.backend(), &spec, &input, steps, 250);
    let col = |r: usize| -> Vec<f64> { (0..steps).map(|k| y[k * 3 + r]).collect() };
    let (q, v, a) = (col(0), col(1), col(2));
    for (x, dx, what) in [(&q, &v, "velocity"), (&v, &a, "acceleration")] {
        let peak = max_abs(dx);
        let worst = (1..steps - 1)
            .map(|k| ((x[k + 1] - x[k - 1]) / (2.0 * dt) - dx[k]).abs() / peak)
            .fold(0.0, f64::max);
        check(
            u,
            &format!("{what} against the finite difference"),
            worst,
            u.tol.derivative,
        );
    }
}

/// Per-case parameters: 3 cases with their own omega, zeta and shapes, 4 modes, 2 inputs,
/// 3 outputs. Every case must match (a) the plain loop and (b) a one-case batch of that case
/// alone: no case, mode, input or output indexing mistakes. Errors relative to each signal's
/// range.
fn per_case_parameters_match_single_case_runs(u: &Under) {
    let steps = 300;
    for hold in [Hold::FirstOrder, Hold::Zero] {
        let mut rng = fixtures::stream(12345);
        let spec = mixed_spec(hold, &mut rng);
        let (b, n, m, p) = (spec.n_cases, spec.n_modes, spec.n_inputs, spec.n_outputs());
        let input = fixtures::sym_vec(&mut rng, b * (steps + 1) * m);
        let y = run(u.backend(), &spec, &input, steps, 77);
        let (truth, _) = plain_loop(
            &spec,
            &vec![0.0; 2 * b * n],
            &[steps],
            std::slice::from_ref(&input),
        );
        let err = worst_relative_error(&spec, steps, &truth, &y);
        check(
            u,
            &format!("{hold:?} batch against the plain loop"),
            err,
            u.tol.plain_loop,
        );
        for c in 0..b {
            let one = BatchSpec {
                n_cases: 1,
                omega: spec.omega[c * n..(c + 1) * n].to_vec(),
                zeta: spec.zeta[c * n..(c + 1) * n].to_vec(),
                phi_in: Shapes::Shared(spec.phi_in.of_case(c, m, n).to_vec()),
                phi_out: Shapes::Shared(spec.phi_out.of_case(c, p, n).to_vec()),
                ..spec.clone()
            };
            let uc = &input[c * (steps + 1) * m..(c + 1) * (steps + 1) * m];
            let yc = run(u.backend(), &one, uc, steps, 300);
            let err = max_diff(&yc, &y[c * steps * p..(c + 1) * steps * p]) / max_abs(&truth);
            check(u, &format!("{hold:?} case {c} alone"), err, u.tol.layout);
        }
    }
}

/// `Shapes::Shared(M)` and `Shapes::PerCase([M; B])` give the same outputs.
fn shared_and_per_case_shapes_agree(u: &Under) {
    let steps = 200;
    let mut rng = fixtures::stream(777);
    let base = mixed_spec(Hold::FirstOrder, &mut rng);
    let (b, n, m, p) = (base.n_cases, base.n_modes, base.n_inputs, base.n_outputs());
    let (pin, pout) = (
        fixtures::sym_vec(&mut rng, m * n),
        fixtures::sym_vec(&mut rng, p * n),
    );
    let shared = BatchSpec {
        phi_in: Shapes::Shared(pin.clone()),
        phi_out: Shapes::Shared(pout.clone()),
        ..base.clone()
    };
    let per_case = BatchSpec {
        phi_in: Shapes::PerCase(pin.repeat(b)),
        phi_out: Shapes::PerCase(pout.repeat(b)),
        ..base
    };
    let input = fixtures::sym_vec(&mut rng, b * (steps + 1) * m);
    let ys = run(u.backend(), &shared, &input, steps, 50);
    let yp = run(u.backend(), &per_case, &input, steps, 50);
    check(
        u,
        "shared against per-case shapes",
        max_diff(&ys, &yp) / max_abs(&ys),
        u.tol.layout,
    );
}

/// A new batch starts at rest; `set_state` then `state` returns the same numbers (rounded
/// once in f32); a set state then evolves as the closed-form free response
/// `q(t) = q0 (g' + 2 zeta w g) + v0 g` (error relative to the amplitude).
fn set_state_round_trip_and_free_response(u: &Under) {
    let (dt, steps) = (1e-3, 500);
    let omega = [3.0, 50.0, 0.0, 30.0];
    let zeta = [0.01, 1.0, 0.0, 1.7];
    let spec = single_mode_cases(
        dt,
        Hold::FirstOrder,
        &omega,
        &zeta,
        &[Quantity::Displacement, Quantity::Velocity],
    );
    let mut batch = u.backend().create_batch(&spec).unwrap();
    assert_eq!(
        batch.state().unwrap(),
        vec![0.0; 8],
        "{}: a new batch starts at rest",
        u.name
    );
    let s0 = vec![0.3, -2.0, 1e-3, 0.5, -4.0, 0.25, 0.1, 7.0];
    batch.set_state(&s0).unwrap();
    let back = batch.state().unwrap();
    let rt = back
        .iter()
        .zip(&s0)
        .map(|(a, b)| (a - b).abs() / b.abs())
        .fold(0.0, f64::max);
    check(u, "state round trip", rt, u.tol.round_trip);
    let y = run_chunked(batch.as_mut(), &vec![0.0; 4 * (steps + 1)], steps, 128);
    let mut worst = 0.0f64;
    for (c, (&w, &z)) in omega.iter().zip(&zeta).enumerate() {
        let (q0, v0) = (s0[2 * c], s0[2 * c + 1]);
        let amp = q0.abs() + v0.abs() * (steps as f64 * dt);
        for k in 0..steps {
            let t = (k + 1) as f64 * dt;
            let (qe, ve) = if w == 0.0 {
                (q0 + v0 * t, v0)
            } else {
                let [g, gd] = impulse(w, z, t);
                // Free response: x(t) = F(t) x0 with F = [[g' + 2 a g, g], [-w^2 g, g']].
                (
                    q0 * (gd + 2.0 * z * w * g) + v0 * g,
                    -w * w * g * q0 + gd * v0,
                )
            };
            let eq = (y[(c * steps + k) * 2] - qe).abs() / amp;
            let ev = (y[(c * steps + k) * 2 + 1] - ve).abs() / (amp * w.max(1.0));
            worst = worst.max(eq.max(ev));
        }
    }
    check(
        u,
        "free response from a set state",
        worst,
        u.tol.closed_form,
    );
}

/// Stop after one chunk, move the state to a fresh batch, continue: the same outputs and
/// states bit for bit as continuing the original batch (the state read back is exactly the
/// one the batch holds, in every precision).
fn state_round_trip_and_resume_bit_for_bit(u: &Under) {
    let mut rng = fixtures::stream(11);
    let spec = RandomBatch::new(4, 23, 2, 3)
        .per_case(false, true)
        .spec(&mut rng);
    let state0 = fixtures::sym_vec(&mut rng, 4 * 23 * 2);
    let first = chunk_inputs(&mut rng, &spec, &[40]);
    let second = chunk_inputs(&mut rng, &spec, &[25]);
    let mut a = u.backend().create_batch(&spec).unwrap();
    a.set_state(&state0).unwrap();
    let back = a.state().unwrap();
    for (x, y) in state0.iter().zip(&back) {
        let want = if u.precision() == Precision::F32 {
            *x as f32 as f64
        } else {
            *x
        };
        assert_eq!(
            want.to_bits(),
            y.to_bits(),
            "{}: {x} read back as {y}",
            u.name
        );
    }
    let p = spec.n_outputs();
    let mut out = vec![0.0; 4 * 40 * p];
    a.advance(40, &first[0], &mut out).unwrap();
    let mid = a.state().unwrap();
    let mut cont = vec![0.0; 4 * 25 * p];
    a.advance(25, &second[0], &mut cont).unwrap();
    let (moved, moved_state) = run_from(u.backend(), &spec, &mid, &[25], &second);
    assert_eq!(bits(&cont), bits(&moved), "{}: resumed outputs", u.name);
    assert_eq!(
        bits(&a.state().unwrap()),
        bits(&moved_state),
        "{}: resumed state",
        u.name
    );
    assert!(out.iter().any(|x| *x != 0.0));
}

/// Random batches against the plain loop, from random initial states, in chunks of 1, 17,
/// 300 and 2 steps whose inputs jump at every boundary, on every configuration of the
/// backend ([`Under::variants`]): 0 to 9 inputs, mode counts that are multiples of no lane
/// count, both holds, shared and per-case shapes, 1 to 9 outputs; many cases of few modes
/// (many workgroups); one case of 600 modes (several modes per GPU invocation, several
/// 256-mode slices on the CPU). Errors relative to each signal's range, and of the final
/// state to its largest value.
fn random_batches_match_the_plain_loop(u: &Under) {
    let mut rng = fixtures::stream(0x5EED);
    let mut configs = Vec::new();
    for m in 0..=9 {
        let n = [1, 7, 13, 37, 70, 5, 19, 33, 3, 65][m];
        let p = 1 + (m * 7 + 3) % 9;
        let hold = if m % 2 == 0 {
            Hold::FirstOrder
        } else {
            Hold::Zero
        };
        configs.push(
            RandomBatch::new(3, n, m, p)
                .hold(hold)
                .per_case(m % 3 == 1, m % 4 >= 2),
        );
    }
    configs.push(RandomBatch::new(40, 13, 3, 4));
    configs.push(RandomBatch::new(1, 600, 3, 4).per_case(true, true));
    // The shapes the cpu-simd backend has specialised kernels for (`simd::kernel`): the
    // bench's (8 inputs, 5 displacement rows), the MMC truth's (9 displacement and 2
    // acceleration rows) and predictor's (3 displacement, 2 velocity, 2 acceleration).
    use Quantity::{Acceleration as A, Displacement as D, Velocity as V};
    configs.push(
        RandomBatch::new(3, 37, 8, 0)
            .quantities(&[D; 5])
            .per_case(false, true),
    );
    configs.push(RandomBatch::new(2, 300, 8, 0).quantities(&[D, D, A, D, D, D, D, A, D, D, D]));
    configs.push(RandomBatch::new(3, 4, 8, 0).quantities(&[A, D, D, V, A, D, V]));
    let lens = [1, 17, 300, 2];
    let total: usize = lens.iter().sum();
    for shape in configs {
        let spec = shape.spec(&mut rng);
        let state0 = fixtures::sym_vec(&mut rng, spec.n_cases * spec.n_modes * 2);
        let inputs = chunk_inputs(&mut rng, &spec, &lens);
        let (want, want_state) = plain_loop(&spec, &state0, &lens, &inputs);
        for (name, backend) in u.variants() {
            let (got, got_state) = run_from(backend.as_ref(), &spec, &state0, &lens, &inputs);
            let what = format!(
                "{name}, {} cases x {} modes x {} inputs x {} outputs, {:?}",
                spec.n_cases,
                spec.n_modes,
                spec.n_inputs,
                spec.n_outputs(),
                spec.hold
            );
            let out = worst_relative_error(&spec, total, &want, &got);
            check(u, &format!("{what}: outputs"), out, u.tol.plain_loop);
            let state = max_diff(&want_state, &got_state) / max_abs(&want_state);
            check(u, &format!("{what}: state"), state, u.tol.plain_loop);
        }
    }
}

/// Free decay of two cases of two modes with no input channel and no output row: only the
/// states change, as 300 applications of each mode's exact transition matrix (in f64); and
/// the states do not depend on the outputs (the same batch with an output row steps the same
/// bits).
fn a_batch_without_inputs_or_outputs_advances_its_states(u: &Under) {
    let spec = BatchSpec {
        dt: 1e-3,
        hold: Hold::FirstOrder,
        n_cases: 2,
        n_modes: 2,
        n_inputs: 0,
        omega: vec![3.0, 40.0, 0.0, 7.0],
        zeta: vec![0.02, 0.1, 0.0, 0.5],
        phi_in: Shapes::Shared(vec![]),
        phi_out: Shapes::Shared(vec![]),
        quantities: vec![],
    };
    let x0 = [1.0, -2.0, 0.5, 0.25, -1.0, 3.0, 2.0, 0.0];
    let mut batch = u.backend().create_batch(&spec).unwrap();
    batch.set_state(&x0).unwrap();
    batch.advance(300, &[], &mut []).unwrap();
    let got = batch.state().unwrap();
    let mut worst = 0.0f64;
    for i in 0..4 {
        let f = discretize(spec.omega[i], spec.zeta[i], spec.dt, spec.hold).transition();
        let mut x = [x0[2 * i], x0[2 * i + 1]];
        for _ in 0..300 {
            x = [
                f[0][0] * x[0] + f[0][1] * x[1],
                f[1][0] * x[0] + f[1][1] * x[1],
            ];
        }
        worst = worst.max(max_diff(&x, &got[2 * i..2 * i + 2]));
    }
    check(
        u,
        "states against the transition matrix",
        worst,
        u.tol.transition,
    );
    assert!(got[..] != x0[..], "{}: the states must have moved", u.name);
    let with_row = BatchSpec {
        phi_out: Shapes::Shared(vec![1.0, -0.5]),
        quantities: vec![Quantity::Velocity],
        ..spec
    };
    let mut other = u.backend().create_batch(&with_row).unwrap();
    other.set_state(&x0).unwrap();
    let mut y = vec![0.0; 2 * 300];
    other.advance(300, &[], &mut y).unwrap();
    assert_eq!(
        bits(&other.state().unwrap()),
        bits(&got),
        "{}: states depend on the outputs",
        u.name
    );
}

/// 8 cases of 700 modes (three 256-mode slices on the CPU backend, which splits a lone case
/// over the threads by slice but gives a case of a large batch to one thread; on the GPU
/// several modes per invocation): each case alone gives the same bits as in the batch.
fn a_case_gives_the_same_bits_alone_or_in_a_large_batch(u: &Under) {
    let mut rng = fixtures::stream(21);
    let spec = RandomBatch::new(8, 700, 2, 3)
        .per_case(true, true)
        .spec(&mut rng);
    let state0 = fixtures::sym_vec(&mut rng, 8 * 700 * 2);
    let inputs = chunk_inputs(&mut rng, &spec, &[40]);
    let (all, all_state) = run_from(u.backend(), &spec, &state0, &[40], &inputs);
    let (m, p) = (2, 3);
    for case in [0, 5] {
        let n = 700;
        let cut = |s: &Shapes, rows: usize| match s {
            Shapes::PerCase(v) => {
                Shapes::PerCase(v[case * rows * n..(case + 1) * rows * n].to_vec())
            }
            Shapes::Shared(v) => Shapes::Shared(v.clone()),
        };
        let one = BatchSpec {
            n_cases: 1,
            omega: spec.omega[case * n..(case + 1) * n].to_vec(),
            zeta: spec.zeta[case * n..(case + 1) * n].to_vec(),
            phi_in: cut(&spec.phi_in, m),
            phi_out: cut(&spec.phi_out, p),
            ..spec.clone()
        };
        let input = inputs[0][case * 41 * m..(case + 1) * 41 * m].to_vec();
        let (alone, alone_state) = run_from(
            u.backend(),
            &one,
            &state0[case * 1400..(case + 1) * 1400],
            &[40],
            &[input],
        );
        assert_eq!(
            bits(&alone),
            bits(&all[case * 40 * p..(case + 1) * 40 * p]),
            "{} case {case}",
            u.name
        );
        assert_eq!(
            bits(&alone_state),
            bits(&all_state[case * 1400..(case + 1) * 1400]),
            "{} case {case}",
            u.name
        );
    }
}

/// A slow, lightly damped mode (0.2 Hz, zeta 0.0015, h = 1 ms: 1 - |F| ~ 2e-6, a few f32 ulps
/// of 1) keeps its damping over 100 s of free decay from q = 1: the amplitude envelope
/// (from the state each second) within 0.1 % of `exp(-zeta omega t)`, and the damping ratio
/// fitted to the output's peaks within 0.1 % of zeta. The same decay in f32 with `F` itself
/// stored in f32 (the form the increment form avoids) misses both, or this test would prove
/// nothing; the f64 trajectory shows the estimator is exact enough (1e-5).
fn slow_lightly_damped_mode_keeps_its_damping(u: &Under) {
    let (omega, zeta, h) = (2.0 * PI * 0.2, 0.0015, 1e-3);
    let spec = BatchSpec {
        dt: h,
        hold: Hold::FirstOrder,
        n_cases: 1,
        n_modes: 1,
        n_inputs: 0,
        omega: vec![omega],
        zeta: vec![zeta],
        phi_in: Shapes::Shared(vec![]),
        phi_out: Shapes::Shared(vec![1.0]),
        quantities: vec![Quantity::Displacement],
    };
    let (chunk, chunks) = (1000, 100);
    let mut batch = u.backend().create_batch(&spec).unwrap();
    batch.set_state(&[1.0, 0.0]).unwrap();
    let mut q = Vec::with_capacity(chunk * chunks);
    let mut envelope = 0.0f64;
    for second in 1..=chunks {
        let mut out = vec![0.0; chunk];
        batch.advance(chunk, &[], &mut out).unwrap();
        q.extend(out);
        let s = batch.state().unwrap();
        let exact = (-zeta * omega * second as f64).exp();
        envelope = envelope.max((amplitude(s[0], s[1], omega, zeta) / exact - 1.0).abs());
    }
    check(u, "damping envelope over 100 s", envelope, 1e-3);
    let fitted = effective_damping(&q, omega, zeta, h);
    check(u, "fitted damping ratio", (fitted / zeta - 1.0).abs(), 1e-3);

    let f = discretize(omega, zeta, h, Hold::FirstOrder).transition();
    let f32m = f.map(|r| r.map(|x| x as f32));
    let mut x = [1.0f32, 0.0f32];
    let naive: Vec<f64> = (0..chunk * chunks)
        .map(|_| {
            x = [
                f32m[0][0] * x[0] + f32m[0][1] * x[1],
                f32m[1][0] * x[0] + f32m[1][1] * x[1],
            ];
            f64::from(x[0])
        })
        .collect();
    let naive_zeta = effective_damping(&naive, omega, zeta, h);
    let naive_envelope = (amplitude(f64::from(x[0]), f64::from(x[1]), omega, zeta)
        / (-zeta * omega * 100.0).exp()
        - 1.0)
        .abs();
    assert!(
        (naive_zeta / zeta - 1.0).abs() > 1e-3 && naive_envelope > 1e-3,
        "storing F in f32 should lose the damping: zeta {naive_zeta}, envelope {naive_envelope:e}"
    );
    let mut y = [1.0f64, 0.0f64];
    let exact: Vec<f64> = (0..chunk * chunks)
        .map(|_| {
            y = [
                f[0][0] * y[0] + f[0][1] * y[1],
                f[1][0] * y[0] + f[1][1] * y[1],
            ];
            y[0]
        })
        .collect();
    let exact_zeta = effective_damping(&exact, omega, zeta, h);
    assert!(
        (exact_zeta / zeta - 1.0).abs() < 1e-5,
        "estimator error {exact_zeta}"
    );
}

/// Wrong lengths and values are input errors (exit status 2), not panics.
fn bad_input_is_an_input_error(u: &Under) {
    let mut rng = fixtures::stream(3);
    let spec = RandomBatch::new(2, 5, 2, 2).hold(Hold::Zero).spec(&mut rng);
    let mut batch = u.backend().create_batch(&spec).unwrap();
    let mut out = vec![0.0; 2 * 4 * 2];
    let input = vec![0.0; 2 * 5 * 2];
    let errors = [
        batch.set_state(&[0.0; 3]).unwrap_err(),
        batch.advance(4, &input[..7], &mut out).unwrap_err(),
        batch.advance(4, &input, &mut out[1..]).unwrap_err(),
    ];
    for e in errors {
        assert!(matches!(e, Error::Input { .. }), "{}: {e}", u.name);
        assert_eq!(e.exit_code(), 2, "{}: {e}", u.name);
    }
    let mut bad = spec.clone();
    bad.omega[3] = -1.0;
    let e = u
        .backend()
        .create_batch(&bad)
        .err()
        .expect("negative omega accepted");
    assert!(
        matches!(e, Error::Input { .. }) && e.to_string().contains("omega"),
        "{}: {e}",
        u.name
    );
}

// ---------------------------------------------------------------------- CPU backends

/// The thread count does not change a single bit, of outputs or states: 1, 2, 3 threads and
/// the global pool, on more cases than threads (so the work really is split), and on a lone
/// case of 600 modes (the fast backend then splits it by 256-mode slice).
fn results_independent_of_thread_count(u: &Under) {
    let mut rng = fixtures::stream(4242);
    for shape in [
        RandomBatch::new(9, 41, 3, 4).per_case(true, false),
        RandomBatch::new(1, 600, 2, 3),
    ] {
        let spec = shape.spec(&mut rng);
        let state0 = fixtures::sym_vec(&mut rng, spec.n_cases * spec.n_modes * 2);
        let lens = [1, 17, 300, 2];
        let inputs = chunk_inputs(&mut rng, &spec, &lens);
        let results: Vec<_> = [Some(1), Some(2), Some(3), None]
            .into_iter()
            .map(|t| run_from(u.on_threads(t).as_ref(), &spec, &state0, &lens, &inputs))
            .collect();
        for (t, r) in results.iter().enumerate().skip(1) {
            assert_eq!(
                bits(&r.0),
                bits(&results[0].0),
                "{}: outputs, run {t}",
                u.name
            );
            assert_eq!(
                bits(&r.1),
                bits(&results[0].1),
                "{}: states, run {t}",
                u.name
            );
        }
    }
}

/// The backend's info names it, its precision, its threads and (fast backend) the
/// instruction set, which is the best this CPU has.
fn info_names_the_backend(u: &Under) {
    let info = u.on_threads(Some(2)).info();
    assert_eq!(info.threads, 2);
    assert_eq!(info.precision, u.precision());
    match u.kind {
        Kind::Reference => assert_eq!(info.backend, "cpu"),
        Kind::Cpu(p) => {
            assert_eq!(info.backend, "cpu-simd");
            let b = CpuBackend::new(p, Some(2));
            assert_eq!(b.isa(), Isa::detect());
            assert!(info.device.contains(b.isa().name()), "{}", info.device);
        }
        Kind::Gpu(_) => panic!("a CPU test"),
    }
}

// ---------------------------------------------------------------------- GPU backends

/// A batch split into sub-batches and chunk pieces by a small binding limit gives the
/// unsplit batch's results bit for bit (each case does the same arithmetic in the same
/// order whatever the split).
fn a_split_batch_equals_the_unsplit_batch(u: &Under) {
    let g = u.gpu_backend();
    let precision = u.precision();
    let mut rng = fixtures::stream(3);
    let spec = RandomBatch::new(10, 9, 3, 4)
        .per_case(true, true)
        .spec(&mut rng);
    let lens = [200, 3, 150];
    let inputs = chunk_inputs(&mut rng, &spec, &lens);
    let state0 = vec![0.0; 10 * 9 * 2];
    let (whole, whole_state) = run_from(g, &spec, &state0, &lens, &inputs);
    // 8 KiB bindings (4 KiB in f32): sub-batches of a few cases, pieces of fewer steps.
    let small = g
        .clone()
        .with_max_binding_bytes(if precision == Precision::F64 {
            8192
        } else {
            4096
        });
    let split = plan::plan_split(&spec, precision, small.max_binding_bytes()).unwrap();
    let piece = plan::piece_steps(&spec, precision, small.max_binding_bytes(), split.max_cases);
    eprintln!(
        "{}: split into {} sub-batches of <= {} cases, pieces of {piece} steps",
        u.name,
        split.subs.len(),
        split.max_cases
    );
    assert!(
        split.subs.len() >= 3 && piece < 150,
        "the knob must force a split: {split:?}, {piece}"
    );
    let (parts, parts_state) = run_from(&small, &spec, &state0, &lens, &inputs);
    assert_eq!(bits(&whole), bits(&parts), "{}", u.name);
    assert_eq!(bits(&whole_state), bits(&parts_state), "{}", u.name);
}

/// With the automatic per-dispatch cap lifted, llvmpipe (Mesa 22) leaves the shader's loops
/// after 65535 iterations, about 5000 steps of this batch: that must be an `Error::Gpu`, not
/// stale outputs. Other drivers run all 20 000 steps.
fn a_driver_that_cuts_the_time_loop_short_is_an_error_not_stale_output(u: &Under) {
    let g = u.gpu_backend();
    let llvmpipe = g.adapter_description().contains("llvmpipe");
    let uncapped = g.clone().with_steps_per_dispatch(Some(1 << 30));
    let spec = BatchSpec {
        dt: 1e-3,
        hold: Hold::FirstOrder,
        n_cases: 2,
        n_modes: 1,
        n_inputs: 1,
        omega: vec![1.0, 2.0],
        zeta: vec![0.01, 0.02],
        phi_in: Shapes::Shared(vec![1.0]),
        phi_out: Shapes::Shared(vec![1.0]),
        quantities: vec![Quantity::Displacement],
    };
    let mut batch = uncapped.create_batch(&spec).unwrap();
    let k = 20_000;
    let mut out = vec![0.0; 2 * k];
    match batch.advance(k, &vec![1.0; 2 * (k + 1)], &mut out) {
        Ok(()) => assert!(
            !llvmpipe,
            "llvmpipe ran 20 000 steps in one dispatch: the cap is no longer needed"
        ),
        Err(e) => {
            assert!(llvmpipe, "unexpected failure: {e}");
            assert!(
                matches!(e, Error::Gpu(_)) && e.to_string().contains("stopped the shader"),
                "{e}"
            );
            eprintln!("{}: as expected without the cap: {e}", u.name);
        }
    }
}

/// Where the chosen adapter lacks f64, asking for it is the clear `GpuUnavailable` error;
/// where it has f64, the backend opens. An adapter hint that matches nothing is the same
/// kind of error. (The error path itself is unit-tested in the library with a feature set
/// lacking SHADER_F64.)
fn f64_on_an_adapter_without_it_is_gpu_unavailable(u: &Under) {
    let name = u.gpu_backend().adapter_description();
    let first_word = name.split_whitespace().next().unwrap_or("").to_string();
    match GpuBackend::new(Precision::F64, Some(&first_word)) {
        Ok(b) => assert_eq!(b.info().precision, Precision::F64),
        Err(e) => {
            assert!(matches!(e, Error::GpuUnavailable(_)), "{e}");
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains("SHADER_F64"), "{e}");
        }
    }
    let e = GpuBackend::new(Precision::F32, Some("no such adapter 4f1c"))
        .err()
        .expect("no match");
    assert!(matches!(e, Error::GpuUnavailable(_)), "{e}");
}

/// `mmcsim gpu info` lists the adapters with the features and limits mmcsim uses.
fn gpu_info_lists_adapters_and_features(u: &Under) {
    let _ = u.gpu_backend();
    let text = gpu_info_text().expect("an adapter exists");
    eprintln!("{text}");
    for needle in [
        "adapter 0:",
        "SHADER_F64",
        "SUBGROUP",
        "timestamp queries",
        "max_storage_buffer_binding_size",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
}

/// `--backend gpu` opens the GPU; `--backend auto` says what it chose: a hardware adapter
/// with the precision, never a software one (lavapipe), whose work the fast CPU backend
/// does faster on the same cores.
fn backend_selection_on_the_adapters_there_are(u: &Under) {
    use mmcsim::backend::select::{select_backend, BackendKind};
    let _ = u.gpu_backend();
    let (b, why) = select_backend(BackendKind::Gpu, Precision::F32, None).unwrap();
    assert_eq!(
        (b.info().backend.as_str(), b.info().precision),
        ("gpu", Precision::F32),
        "{why}"
    );
    let (b, why) = select_backend(BackendKind::Auto, Precision::F64, Some(1)).unwrap();
    eprintln!("{why}");
    assert!(why.starts_with("auto: "), "{why}");
    assert_eq!(b.info().precision, Precision::F64);
    let (b, why) = select_backend(BackendKind::Auto, Precision::F32, None).unwrap();
    eprintln!("{why}");
    let software_only = why.contains("no hardware GPU adapter");
    let want = if software_only { "cpu-simd" } else { "gpu" };
    assert_eq!(b.info().backend, want, "{why}");
    assert_eq!(b.info().precision, Precision::F32);
}
