//! An FMA-throughput probe: the arithmetic limit of this machine, measured rather than
//! assumed, for `mmcsim bench` to report its share against.
//!
//! Each thread runs [`CHAINS`] independent chains `x <- x * a + b`, each one vector
//! register of the instruction set the kernel uses ([`Isa`]: 512-bit for AVX-512, 256-bit
//! for AVX2, 128-bit portable lanes), held in registers for the whole run. Twelve chains
//! cover the FMA latency of every x86 core in use (4 cycles on two pipes: 8 in flight),
//! and with `a` and `b` they fit the 16 registers AVX2 has. The chains' final values are
//! returned, so the optimiser cannot delete them, and `a`, `b` and the iteration count go
//! through [`std::hint::black_box`], so it cannot fold or shorten the recurrence. The unit
//! tests check every lane against the scalar recurrence with [`f64::mul_add`] (one
//! rounding): a multiply and a separate add would round twice and give other bits.
//!
//! The probe runs the same number of iterations on each thread of a pool of the bench's
//! thread count, at the same time, and counts `threads x CHAINS x lanes x iterations` FMAs
//! over the wall time of the slowest: on a shared machine it sees the same contention as
//! the kernel measured next to it.

use std::hint::black_box;
use std::time::Instant;

use super::isa::Isa;
use super::lanes::{Arr, Lanes};
use super::real::Real;
use crate::backend::Precision;
use crate::error::{Error, Result};

/// Independent FMA chains per thread.
pub const CHAINS: usize = 12;

/// The multiplier of the probe's recurrence: below one, so the chains converge to
/// `b / (1 - a)` and stay normal numbers however long the probe runs.
const A: f64 = 1.0 - 1.0 / 1024.0;
/// The addend of the probe's recurrence.
const B: f64 = 0.375;

/// `iters` steps of `x <- x * a + b` on [`CHAINS`] registers of `L` lanes, chain `c` lane `l`
/// starting from `c * L + l`; the final values, `[chain][lane]`.
#[inline(always)]
fn chains<T: Real, const L: usize, V: Lanes<T, L>>(a: T, b: T, iters: usize) -> Vec<[T; L]> {
    let (va, vb) = (V::splat(a), V::splat(b));
    let mut x: [V; CHAINS] =
        std::array::from_fn(|c| V::load(&std::array::from_fn(|l| T::from_f64((c * L + l) as f64))));
    for _ in 0..iters {
        for xc in x.iter_mut() {
            *xc = V::fma(*xc, va, vb);
        }
    }
    x.iter()
        .map(|xc| {
            let mut out = [T::ZERO; L];
            xc.store(&mut out);
            out
        })
        .collect()
}

/// One compiled copy of the probe, returning the chains' lanes widened to f64 and the lanes
/// per register. Unsafe to call: the CPU must support its instruction set.
type ProbeFn = unsafe fn(f64, f64, usize) -> (Vec<f64>, usize);

macro_rules! probe_copy {
    ($(#[$attr:meta])* $name:ident, $t:ty, $l:expr, $v:ty) => {
        $(#[$attr])*
        #[doc = concat!("The probe for `", stringify!($t), "` compiled as `", stringify!($name), "`.")]
        fn $name(a: f64, b: f64, iters: usize) -> (Vec<f64>, usize) {
            let x = chains::<$t, { $l }, $v>(<$t>::from_f64(a), <$t>::from_f64(b), iters);
            (x.iter().flatten().map(|v| v.to_f64()).collect(), $l)
        }
    };
}

probe_copy!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    probe_avx512_f64,
    f64,
    8,
    std::arch::x86_64::__m512d
);
probe_copy!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,fma")]
    probe_avx512_f32,
    f32,
    16,
    std::arch::x86_64::__m512
);
probe_copy!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    probe_avx2_f64,
    f64,
    4,
    std::arch::x86_64::__m256d
);
probe_copy!(
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    probe_avx2_f32,
    f32,
    8,
    std::arch::x86_64::__m256
);
probe_copy!(
    probe_portable_f64,
    f64,
    super::isa::PORTABLE_F64,
    Arr<f64, { super::isa::PORTABLE_F64 }, { super::isa::PORTABLE_FUSED }>
);
probe_copy!(
    probe_portable_f32,
    f32,
    super::isa::PORTABLE_F32,
    Arr<f32, { super::isa::PORTABLE_F32 }, { super::isa::PORTABLE_FUSED }>
);

/// The compiled probe for `isa` and `precision`.
fn probe_fn(isa: Isa, precision: Precision) -> ProbeFn {
    match (isa, precision) {
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, Precision::F64) => probe_avx512_f64,
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, Precision::F32) => probe_avx512_f32,
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Precision::F64) => probe_avx2_f64,
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Precision::F32) => probe_avx2_f32,
        (_, Precision::F64) => probe_portable_f64,
        (_, Precision::F32) => probe_portable_f32,
    }
}

/// Runs the probe once on the calling thread: `iters` iterations, returning the chains'
/// final lanes (`[chain][lane]`, widened to f64) and the lanes per register.
pub fn probe_once(isa: Isa, precision: Precision, iters: usize) -> Result<(Vec<f64>, usize)> {
    if !isa.is_supported() {
        return Err(Error::input(
            "fma probe: isa",
            format!("this CPU does not support {isa}"),
        ));
    }
    let f = probe_fn(isa, precision);
    // SAFETY: `isa` is supported by this CPU (checked above).
    Ok(unsafe { f(black_box(A), black_box(B), black_box(iters)) })
}

/// What the probe measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FmaProbe {
    /// Instruction set of the probe (the kernel's).
    pub isa: String,
    /// Threads that ran it at the same time.
    pub threads: usize,
    /// Lanes per register at the probe's precision.
    pub lanes: usize,
    /// Independent chains per thread.
    pub chains: usize,
    /// Iterations of each chain, per repetition.
    pub iters: usize,
    /// FMAs per second over all threads: the best of the repetitions.
    pub fma_per_s: f64,
    /// The same per repetition, in order.
    pub fma_per_s_runs: Vec<f64>,
}

/// Measures the FMA throughput of `isa` at `precision` on `pool`'s threads (all of them at
/// once): `reps` repetitions of `iters` iterations per thread, the best kept (the others
/// were slowed by whatever else ran).
pub fn measure(
    isa: Isa,
    precision: Precision,
    pool: &rayon::ThreadPool,
    iters: usize,
    reps: usize,
) -> Result<FmaProbe> {
    probe_once(isa, precision, 1)?;
    let threads = pool.current_num_threads();
    let mut runs = Vec::with_capacity(reps);
    let mut lanes = 1;
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        let outs = pool.broadcast(|_| probe_once(isa, precision, iters));
        let wall = t0.elapsed().as_secs_f64();
        for out in outs {
            let (x, l) = out?;
            // Keeps the results alive: the chains converge to b / (1 - a), never NaN.
            if !x.iter().all(|v| v.is_finite()) {
                return Err(Error::Numerical(
                    "fma probe: a chain went non-finite".into(),
                ));
            }
            lanes = l;
        }
        let fma = (threads * CHAINS * lanes * iters) as f64;
        runs.push(fma / wall);
    }
    Ok(FmaProbe {
        isa: isa.name().into(),
        threads,
        lanes,
        chains: CHAINS,
        iters,
        fma_per_s: runs.iter().copied().fold(0.0, f64::max),
        fma_per_s_runs: runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scalar recurrence with one rounding per step, in `T`.
    fn scalar<T: Real>(x0: f64, iters: usize) -> f64 {
        let (a, b) = (T::from_f64(A), T::from_f64(B));
        let mut x = T::from_f64(x0);
        for _ in 0..iters {
            x = x.mul_add(a, b);
        }
        x.to_f64()
    }

    #[test]
    fn every_lane_of_every_probe_is_the_fused_recurrence() {
        // 3 000 iterations from x0 = index: the chains are still converging (A^3000 = 0.05),
        // so each lane's bits depend on every step. f64::mul_add rounds once; a compiled
        // multiply-then-add rounds twice and differs in the last bits within a few steps.
        // Equal bits on every lane and chain show the probe computes FMAs, all of them.
        let iters = 3_000;
        for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
            if !isa.is_supported() || (isa == Isa::Portable && !super::super::isa::PORTABLE_FUSED) {
                continue;
            }
            for precision in [Precision::F64, Precision::F32] {
                let (x, lanes) = probe_once(isa, precision, iters).unwrap();
                assert_eq!(x.len(), CHAINS * lanes, "{isa} {precision}");
                for (i, &got) in x.iter().enumerate() {
                    let want = match precision {
                        Precision::F64 => scalar::<f64>(i as f64, iters),
                        Precision::F32 => scalar::<f32>(i as f64, iters),
                    };
                    assert_eq!(got.to_bits(), want.to_bits(), "{isa} {precision} lane {i}");
                }
            }
        }
    }

    #[test]
    fn a_separate_multiply_and_add_would_be_told_apart() {
        // What makes the test above able to fail: the unfused recurrence gives other bits.
        let iters = 3_000;
        let unfused = |x0: f64| (0..iters).fold(x0, |x, _| x * A + B);
        assert!((0..CHAINS * 8).any(|i| unfused(i as f64) != scalar::<f64>(i as f64, iters)));
    }

    #[test]
    fn the_measured_rate_counts_every_thread_chain_and_lane() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let p = measure(Isa::detect(), Precision::F64, &pool, 10_000, 2).unwrap();
        assert_eq!(
            (p.threads, p.chains, p.fma_per_s_runs.len()),
            (2, CHAINS, 2)
        );
        assert!(p.fma_per_s > 0.0 && p.fma_per_s.is_finite());
        assert_eq!(
            p.fma_per_s,
            p.fma_per_s_runs.iter().copied().fold(0.0, f64::max)
        );
    }
}
