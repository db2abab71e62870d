//! How a batch is laid out on the device: splitting into sub-batches that fit
//! the adapter's buffer limits, chunk pieces, and memory estimates.
//!
//! Every buffer the shader binds must fit `max_storage_buffer_binding_size`
//! and `max_buffer_size`. The resident buffers (coefficients, states, per-case
//! shapes) grow with the number of cases, so the cases are split into
//! sub-batches, each with its own resident buffers. The per-chunk buffers
//! (inputs, outputs) grow with cases times steps, so a chunk longer than the
//! limit allows is advanced in pieces of fewer steps. Both are invisible to
//! the caller: each case's arithmetic is the same whatever the split.

use std::ops::Range;

use crate::backend::gpu::shader::real_bytes;
use crate::backend::{coef, BatchSpec, Precision};
use crate::error::{Error, Result};

/// Fewest steps a sub-batch's chunk buffers must hold, so that splitting by
/// cases does not leave pieces so short that dispatch overhead dominates.
pub const MIN_PIECE_STEPS: usize = 64;

/// Element indices in the shader are `u32`; keeping every binding below 2 GiB keeps them exact.
pub const INDEX_SAFE_BYTES: u64 = 1 << 31;

/// The sub-batches of one batch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitPlan {
    /// Case ranges of the sub-batches, in order, covering `0..n_cases`.
    pub subs: Vec<Range<usize>>,
    /// Largest sub-batch, cases.
    pub max_cases: usize,
}

/// Bytes of each per-case resident buffer, and of the shared shapes.
struct Sizes {
    coef: u64,
    state: u64,
    phi_in_case: u64,
    phi_out_case: u64,
    phi_in_shared: u64,
    phi_out_shared: u64,
}

fn sizes(spec: &BatchSpec, s: u64) -> Sizes {
    let (n, m, p) = (
        spec.n_modes as u64,
        spec.n_inputs as u64,
        spec.n_outputs() as u64,
    );
    let (pin, pout) = (m * n * s, p * n * s);
    Sizes {
        coef: n * coef::COUNT as u64 * s,
        state: 2 * n * s,
        phi_in_case: if spec.phi_in.is_per_case() { pin } else { 0 },
        phi_out_case: if spec.phi_out.is_per_case() { pout } else { 0 },
        phi_in_shared: if spec.phi_in.is_per_case() { 0 } else { pin },
        phi_out_shared: if spec.phi_out.is_per_case() { 0 } else { pout },
    }
}

/// Splits the cases of `spec` into sub-batches whose buffers all fit `max_binding` bytes.
pub fn plan_split(spec: &BatchSpec, precision: Precision, max_binding: u64) -> Result<SplitPlan> {
    let s = real_bytes(precision);
    let z = sizes(spec, s);
    let (m, p) = (spec.n_inputs as u64, spec.n_outputs() as u64);
    let shared = z.phi_in_shared.max(z.phi_out_shared);
    if shared > max_binding {
        return Err(Error::input(
            "batch: phi_in/phi_out",
            format!("the shared mode shapes need {shared} bytes, more than the adapter's largest buffer ({max_binding} bytes); use fewer modes or DOFs"),
        ));
    }
    let per_case = [
        z.coef,
        z.state,
        z.phi_in_case,
        z.phi_out_case,
        (MIN_PIECE_STEPS as u64 + 1) * m * s,
        MIN_PIECE_STEPS as u64 * p * s,
    ]
    .into_iter()
    .max()
    .unwrap_or(1)
    .max(1);
    if per_case > max_binding {
        return Err(Error::input(
            "batch: n_modes",
            format!("one case needs a {per_case}-byte buffer, more than the adapter's largest buffer ({max_binding} bytes); use fewer modes"),
        ));
    }
    let cap = ((max_binding / per_case) as usize).clamp(1, spec.n_cases);
    // Balance the sub-batches: as few as the limit allows, of nearly equal size.
    let n_subs = spec.n_cases.div_ceil(cap);
    let size = spec.n_cases.div_ceil(n_subs);
    let subs: Vec<Range<usize>> = (0..n_subs)
        .map(|i| i * size..((i + 1) * size).min(spec.n_cases))
        .filter(|r| !r.is_empty())
        .collect();
    Ok(SplitPlan {
        subs,
        max_cases: size,
    })
}

/// Most steps one dispatch of `cases` cases may advance, given `max_binding` (at least 1).
pub fn piece_steps(
    spec: &BatchSpec,
    precision: Precision,
    max_binding: u64,
    cases: usize,
) -> usize {
    let s = real_bytes(precision);
    let per_sample = cases as u64 * s;
    let by_inputs = match spec.n_inputs as u64 {
        0 => u64::MAX,
        m => (max_binding / (per_sample * m)).saturating_sub(1),
    };
    let by_outputs = match spec.n_outputs() as u64 {
        0 => u64::MAX,
        p => max_binding / (per_sample * p),
    };
    by_inputs.min(by_outputs).clamp(1, u32::MAX as u64) as usize
}

/// Device memory of a batch's resident buffers (coefficients, states, shapes, output kinds).
pub fn resident_bytes(spec: &BatchSpec, precision: Precision) -> u64 {
    let z = sizes(spec, real_bytes(precision));
    let b = spec.n_cases as u64;
    b * (z.coef + z.state + z.phi_in_case + z.phi_out_case)
        + z.phi_in_shared
        + z.phi_out_shared
        + 4 * spec.n_outputs() as u64
        + 64
}

/// Device memory of the per-chunk buffers for `cases` cases and `steps` steps: inputs (and the
/// staging copy the queue makes of them), outputs and their read-back copy.
pub fn chunk_bytes(spec: &BatchSpec, precision: Precision, cases: usize, steps: usize) -> u64 {
    let s = real_bytes(precision);
    let (b, k) = (cases as u64, steps as u64);
    2 * b * (k + 1) * spec.n_inputs as u64 * s + 2 * b * k * spec.n_outputs() as u64 * s
}

/// Estimated device memory, bytes, to run `spec` unsplit in chunks of `steps_per_chunk` steps in
/// `precision`: resident buffers plus one chunk's buffers. When the batch is split to fit the
/// adapter, only one sub-batch's chunk buffers exist at a time, so this is an upper bound.
pub fn estimate_bytes(spec: &BatchSpec, steps_per_chunk: usize, precision: Precision) -> u64 {
    resident_bytes(spec, precision) + chunk_bytes(spec, precision, spec.n_cases, steps_per_chunk)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::{Quantity, Shapes};
    use crate::discretize::Hold;

    fn spec(b: usize, n: usize, m: usize, p: usize, per_case: bool) -> BatchSpec {
        let shapes = |rows: usize| {
            if per_case {
                Shapes::PerCase(vec![1.0; b * rows * n])
            } else {
                Shapes::Shared(vec![1.0; rows * n])
            }
        };
        BatchSpec {
            dt: 1e-3,
            hold: Hold::FirstOrder,
            n_cases: b,
            n_modes: n,
            n_inputs: m,
            omega: vec![1.0; b * n],
            zeta: vec![0.01; b * n],
            phi_in: shapes(m),
            phi_out: shapes(p),
            quantities: vec![Quantity::Displacement; p],
        }
    }

    #[test]
    fn unsplit_when_everything_fits() {
        let s = spec(100, 20, 3, 2, false);
        let plan = plan_split(&s, Precision::F64, 1 << 27).unwrap();
        assert_eq!(plan.subs, vec![0..100]);
        assert_eq!(plan.max_cases, 100);
    }

    #[test]
    fn split_respects_the_limit_and_covers_every_case_once() {
        for (b, limit, per_case) in [
            (10, 2000, false),
            (37, 4000, true),
            (1000, 65536, true),
            (7, 8000, false),
        ] {
            let s = spec(b, 5, 3, 2, per_case);
            for precision in [Precision::F32, Precision::F64] {
                let plan = plan_split(&s, precision, limit).unwrap();
                let mut next = 0;
                for r in &plan.subs {
                    assert_eq!(r.start, next);
                    next = r.end;
                    let cases = r.len() as u64;
                    let sz = real_bytes(precision);
                    // Every resident buffer of the sub-batch fits (brute-force recount).
                    assert!(cases * 5 * 10 * sz <= limit);
                    assert!(cases * 5 * 2 * sz <= limit);
                    if per_case {
                        assert!(cases * 3 * 5 * sz <= limit);
                    }
                    // And a piece's chunk buffers fit too.
                    let k = piece_steps(&s, precision, limit, r.len()) as u64;
                    assert!(cases * (k + 1) * 3 * sz <= limit, "{b} {limit} {k}");
                    assert!(cases * k * 2 * sz <= limit);
                    assert!(r.len() <= plan.max_cases);
                }
                assert_eq!(next, b);
                // As few sub-batches as the limit allows: one fewer would not fit.
                let per = (5 * 10 * real_bytes(precision))
                    .max((MIN_PIECE_STEPS as u64 + 1) * 3 * real_bytes(precision));
                let cap = (limit / per) as usize;
                assert_eq!(plan.subs.len(), b.div_ceil(cap.max(1)), "{b} {limit}");
            }
        }
    }

    #[test]
    fn too_large_a_case_is_an_input_error() {
        let s = spec(2, 1000, 3, 2, false);
        let e = plan_split(&s, Precision::F64, 1000).unwrap_err();
        assert!(matches!(e, Error::Input { .. }), "{e}");
    }

    #[test]
    fn estimate_counts_every_buffer() {
        // 4 cases, 3 modes, 2 inputs, 1 output, per-case shapes, K = 10, f32 (4 bytes):
        let s = spec(4, 3, 2, 1, true);
        let resident = 4 * (3 * 10 + 3 * 2 + 2 * 3 + 3) * 4 + 4 + 64;
        let chunk = 2 * 4 * 11 * 2 * 4 + 2 * 4 * 10 * 4;
        assert_eq!(estimate_bytes(&s, 10, Precision::F32), resident + chunk);
        assert_eq!(
            estimate_bytes(&s, 10, Precision::F64),
            2 * (resident - 68) + 68 + 2 * chunk
        );
    }
}
