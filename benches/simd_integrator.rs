//! Throughput of the fast CPU backend (`--backend cpu`, `cpu-simd`; and the reference) in case-mode-steps
//! per second, for B = 64 cases x 655 modes x 8 inputs x 5 outputs.
//!
//! `cargo bench --bench simd_integrator [-- quick]`. Prints the wall-clock rate
//! and the rate per CPU-second of this process's threads (from
//! `/proc/self/task/*/schedstat`), which is the fairer number on a shared,
//! loaded machine; the two agree on an idle one.

use std::time::Instant;

use mmcsim::backend::simd::{CpuBackend, Isa};
use mmcsim::backend::{Backend, BatchSpec, Precision, Quantity, ReferenceBackend};
use mmcsim::fixtures::{self, ModeMix, RandomBatch};

const B: usize = 64;
const N: usize = 655;
const M: usize = 8;
const P: usize = 5;

/// Nanoseconds this process's threads have run on a CPU (0 where there is no /proc).
fn cpu_ns() -> u64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    dir.filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Frequencies 0 (six rigid modes) to ~1 kHz, light damping, random shapes.
fn spec() -> BatchSpec {
    RandomBatch::new(B, N, M, P)
        .mix(ModeMix::Structural {
            rigid: 6,
            hz: (1.0, 1000.0),
            zeta: (0.001, 0.021),
        })
        .quantities(&[
            Quantity::Displacement,
            Quantity::Displacement,
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ])
        .spec(&mut fixtures::stream(0x2545_F491_4F6C_DD1D))
}

/// Advances `reps` chunks of `k` steps; prints and returns the wall rate.
fn measure(name: &str, backend: &dyn Backend, spec: &BatchSpec, k: usize, reps: usize) -> f64 {
    let mut batch = backend.create_batch(spec).unwrap();
    let inputs: Vec<f64> = (0..B * (k + 1) * M)
        .map(|i| ((i as f64) * 0.37).sin())
        .collect();
    let mut out = vec![0.0; B * k * P];
    batch.advance(k, &inputs, &mut out).unwrap(); // warm up: pages, pool threads
    let (t0, c0) = (Instant::now(), cpu_ns());
    for _ in 0..reps {
        batch.advance(k, &inputs, &mut out).unwrap();
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), (cpu_ns() - c0) as f64 * 1e-9);
    let work = (B * N * k * reps) as f64;
    let info = backend.info();
    println!(
        "{name:<28} {:>2} thr  {:>9.3e} case-mode-steps/s wall  {:>9.3e} per CPU-s  (check {:.3e})",
        info.threads,
        work / wall,
        if cpu > 0.0 { work / cpu } else { f64::NAN },
        out[out.len() - 1],
    );
    work / wall
}

fn main() {
    let quick = std::env::args().any(|a| a == "quick");
    let spec = spec();
    let (k, reps) = if quick { (200, 5) } else { (1000, 20) };
    println!("B = {B} cases x {N} modes x {M} inputs x {P} outputs, {k} steps per advance");
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average: {}", load.trim());
    for precision in [Precision::F64, Precision::F32] {
        for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
            let Ok(backend) = CpuBackend::with_isa(precision, None, isa) else {
                continue;
            };
            measure(
                &format!("cpu-simd {precision} {isa}"),
                &backend,
                &spec,
                k,
                reps,
            );
        }
        let one = CpuBackend::new(precision, Some(1));
        measure(
            &format!("cpu-simd {precision} {}", one.isa()),
            &one,
            &spec,
            k,
            reps,
        );
    }
    measure(
        "cpu reference f64",
        &ReferenceBackend::new(),
        &spec,
        if quick { 20 } else { 100 },
        1,
    );
}
