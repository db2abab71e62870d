//! Reference backend (`--backend reference`) throughput: B cases x 655 modes advanced T steps per iteration, with
//! 8 inputs and 5 outputs (the EOS A-1 model's size), reported in case-mode-steps
//! per second (`Throughput::Elements(B * 655 * T)`).
//!
//! `cargo bench --bench cpu_integrator`

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mmcsim::backend::{Backend, BatchSpec, Quantity, ReferenceBackend};
use mmcsim::fixtures::{self, ModeMix, RandomBatch};

const CASES: usize = 8;
const MODES: usize = 655;
const STEPS: usize = 1000;
const INPUTS: usize = 8;
const OUTPUTS: usize = 5;

/// Modes from 0.1 Hz to 200 Hz (plus rigid modes), light damping, random shapes.
fn spec() -> BatchSpec {
    RandomBatch::new(CASES, MODES, INPUTS, OUTPUTS)
        .mix(ModeMix::Structural {
            rigid: 3,
            hz: (0.1, 200.0),
            zeta: (0.001, 0.021),
        })
        .quantities(&[
            Quantity::Displacement,
            Quantity::Displacement,
            Quantity::Displacement,
            Quantity::Velocity,
            Quantity::Acceleration,
        ])
        .spec(&mut fixtures::stream(1))
}

fn bench_reference(c: &mut Criterion) {
    let spec = spec();
    let backend = ReferenceBackend::new();
    let mut batch = backend.create_batch(&spec).expect("batch");
    let inputs = fixtures::sym_vec(&mut fixtures::stream(5), CASES * (STEPS + 1) * INPUTS);
    let mut outputs = vec![0.0; CASES * STEPS * OUTPUTS];
    let elements = (CASES * MODES * STEPS) as u64;

    // One plain measurement, printed in the unit the study reports.
    let reps = 3;
    let start = Instant::now();
    for _ in 0..reps {
        batch
            .advance(STEPS, &inputs, &mut outputs)
            .expect("advance");
    }
    let rate = (reps as f64 * elements as f64) / start.elapsed().as_secs_f64();
    println!(
        "reference ({} threads): {CASES} cases x {MODES} modes x {STEPS} steps, {INPUTS} inputs, \
         {OUTPUTS} outputs: {rate:.3e} case-mode-steps/s",
        backend.info().threads
    );

    let mut group = c.benchmark_group("cpu_integrator");
    group.throughput(Throughput::Elements(elements));
    group.sample_size(10);
    group.bench_function(format!("advance_{CASES}x{MODES}x{STEPS}"), |b| {
        b.iter(|| {
            batch
                .advance(STEPS, black_box(&inputs), &mut outputs)
                .expect("advance");
            black_box(outputs[0])
        })
    });
    group.finish();
}

criterion_group!(benches, bench_reference);
criterion_main!(benches);
