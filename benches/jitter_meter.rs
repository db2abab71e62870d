//! Jitter update throughput: the per-sample cost of [`JitterMeter::push`] and of the bank's
//! chunk update, on the bench's windows (0.1 s and 1 s at 1 ms) and signal class (a few
//! sines, lightly noisy), in samples per second (`Throughput::Elements`).
//!
//! This is the work `mmcsim bench` does beside the integrator for each LOS row, case and
//! step: on an f32 bench it weighed about half the kernel (docs/benchmarks.md). Both its
//! windows run on blocks (shorter than `DEQUE_CAP`); a study's 9 s window (on the ring of
//! `RING_FACTOR`) and the report's longer ones (on capped deques) are timed by `cargo run
//! --release --example jitter_throughput`. The bank runs on rayon's default pool: its rate scales with the cores.
//!
//! `cargo bench --bench jitter_meter`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mmcsim::fixtures;
use mmcsim::jitter::{window_samples, JitterBank, JitterMeter, PeakToPeak};

const DT: f64 = 1e-3;
const WINDOWS_S: [f64; 2] = [0.1, 1.0];
/// Samples per meter per iteration: 10 s of record (ten 1 s windows).
const SAMPLES: usize = 10_000;
/// The bench's batch: 64 cases x 2 LOS rows, in chunks of 100 steps of 5 output rows.
const CASES: usize = 64;
const CHANNELS: usize = 2;
const STRIDE: usize = 5;
const CHUNK: usize = 100;

/// A LOS-like record: three sines (0.2, 7 and 43 Hz) and a small deterministic dither.
fn signal(n: usize, phase: f64) -> Vec<f64> {
    let dither = fixtures::sym_vec(&mut fixtures::stream(phase.to_bits()), n);
    (0..n)
        .map(|k| {
            let t = k as f64 * DT;
            let dither = 5e-10 * dither[k];
            let tau = std::f64::consts::TAU;
            1e-7 * (tau * 0.2 * t + phase).sin()
                + 3e-8 * (tau * 7.0 * t).sin()
                + 1e-8 * (tau * 43.0 * t + 2.0 * phase).sin()
                + dither
        })
        .collect()
}

fn bench_meter(c: &mut Criterion) {
    let xs = signal(SAMPLES, 0.3);
    let mut g = c.benchmark_group("jitter_meter");
    g.throughput(Throughput::Elements(SAMPLES as u64));
    g.bench_function("push 0.1 s + 1 s windows", |b| {
        b.iter(|| {
            let mut m = JitterMeter::new(DT, &WINDOWS_S).expect("meter");
            m.push_slice(black_box(&xs));
            black_box(m.finish())
        })
    });
    g.bench_function("peak-to-peak only, 0.1 s + 1 s", |b| {
        b.iter(|| {
            let mut short = PeakToPeak::new(window_samples(WINDOWS_S[0], DT));
            let mut long = PeakToPeak::new(window_samples(WINDOWS_S[1], DT));
            for &x in black_box(&xs) {
                short.push(x);
                long.push(x);
            }
            black_box((short.max_full(), long.max_full()))
        })
    });
    g.finish();
}

fn bench_bank(c: &mut Criterion) {
    // Output rows [case][step][row]; the first two rows of each are the LOS.
    let chunks = SAMPLES / CHUNK;
    let per_case: Vec<Vec<f64>> = (0..CASES * CHANNELS)
        .map(|k| signal(SAMPLES, k as f64 * 0.01))
        .collect();
    let data: Vec<Vec<f64>> = (0..chunks)
        .map(|ck| {
            let mut out = vec![0.0; CASES * CHUNK * STRIDE];
            for c in 0..CASES {
                for s in 0..CHUNK {
                    for ch in 0..CHANNELS {
                        out[(c * CHUNK + s) * STRIDE + ch] =
                            per_case[c * CHANNELS + ch][ck * CHUNK + s];
                    }
                }
            }
            out
        })
        .collect();
    let mut g = c.benchmark_group("jitter_bank");
    g.throughput(Throughput::Elements((CASES * CHANNELS * SAMPLES) as u64));
    g.sample_size(10);
    g.bench_function("push_rows_parallel 64 cases x 2 rows", |b| {
        b.iter(|| {
            let mut bank = JitterBank::new(CASES, CHANNELS, DT, &WINDOWS_S).expect("bank");
            for out in &data {
                bank.push_rows_parallel(black_box(out), CHUNK, STRIDE)
                    .expect("chunk");
            }
            black_box(bank.results(0, 0).expect("results"))
        })
    });
    g.finish();
}

criterion_group!(benches, bench_meter, bench_bank);
criterion_main!(benches);
