//! GPU backend throughput: the EOS-shaped batch of `mmcsim bench` (B cases x 655 modes,
//! 8 FOH inputs, 5 outputs, h = 1 ms) advanced 100 steps per iteration (one 10 Hz ACS
//! period), in case-mode-steps per second (`Throughput::Elements(B * 655 * 100)`).
//!
//! `cargo bench --bench gpu_integrator`. Skips (prints why, measures nothing) when wgpu
//! finds no adapter. A software adapter (lavapipe) is measured too but says so: its
//! numbers are a functional check, not GPU performance.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mmcsim::backend::gpu::GpuBackend;
use mmcsim::backend::{Backend, Precision};
use mmcsim::fixtures::{eos_like_spec, EOS_CONTROL_STEPS, EOS_INPUTS, EOS_OUTPUTS};

const MODES: usize = 655;

fn gpu(c: &mut Criterion) {
    for (precision, cases) in [(Precision::F32, 256), (Precision::F64, 64)] {
        let backend = match GpuBackend::new(precision, None) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("gpu_integrator {precision}: skipped ({e})");
                continue;
            }
        };
        let device = backend.info().device;
        let spec = eos_like_spec(cases, MODES);
        let mut batch = backend.create_batch(&spec).expect("batch");
        let k = EOS_CONTROL_STEPS;
        let inputs: Vec<f64> = (0..cases * (k + 1) * EOS_INPUTS)
            .map(|i| 1e-2 * ((i as f64) * 0.37).sin())
            .collect();
        let mut out = vec![0.0; cases * k * EOS_OUTPUTS];
        let mut g = c.benchmark_group(format!("gpu {precision} on {device}"));
        g.throughput(Throughput::Elements((cases * MODES * k) as u64));
        g.sample_size(10);
        g.bench_function(format!("{cases} cases x {MODES} modes x {k} steps"), |b| {
            b.iter(|| {
                batch
                    .advance(k, black_box(&inputs), &mut out)
                    .expect("advance");
                black_box(out[0])
            })
        });
        g.finish();
    }
}

criterion_group!(benches, gpu);
criterion_main!(benches);
