//! Throughput of `JitterMeter::push` (ns per sample per window) and its memory
//! (held and worst-case bound), for the figures in docs/jitter.md. Run with
//! `cargo run --release --example jitter_throughput`.
//!
//! The signal is a realistic LOS-like record: a few lightly damped modes plus a
//! slow drift and a little noise, 1.1e6 samples at dt = 1 ms, through the
//! report's windows (1, 9, 60, 1000 s) together and one at a time.

use std::time::Instant;

use mmcsim::jitter::{JitterMeter, DEFAULT_WINDOWS_S};

fn signal(n: usize, dt: f64) -> Vec<f64> {
    let mut seed = 12345u64;
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            1e-6 * ((2.0 * std::f64::consts::PI * 0.7 * t).sin()
                + 0.3 * (2.0 * std::f64::consts::PI * 11.3 * t).sin()
                + 1e-3 * t
                + 0.01 * noise)
        })
        .collect()
}

/// Best of `reps` runs, ns per sample per window.
fn time(x: &[f64], dt: f64, windows: &[f64], reps: usize) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let mut m = JitterMeter::new(dt, windows).expect("valid windows");
        let t0 = Instant::now();
        m.push_slice(x);
        let r = m.finish();
        let s = t0.elapsed().as_secs_f64();
        assert!(r.iter().all(|w| w.peak_to_peak.is_finite()));
        best = best.min(s);
    }
    best * 1e9 / (x.len() * windows.len()) as f64
}

fn main() {
    let dt = 1e-3;
    let x = signal(1_100_000, dt);
    println!(
        "all windows {:?}: {:.2} ns/sample/window",
        DEFAULT_WINDOWS_S,
        time(&x, dt, &DEFAULT_WINDOWS_S, 3)
    );
    let mut m = JitterMeter::new(dt, &DEFAULT_WINDOWS_S).expect("valid windows");
    m.push_slice(&x);
    println!(
        "memory: {} bytes held after the record, bound {} bytes",
        m.heap_bytes(),
        JitterMeter::memory_bound_bytes(dt, &DEFAULT_WINDOWS_S).expect("valid windows")
    );
    for w in DEFAULT_WINDOWS_S {
        println!(
            "window {w:>6} s alone: {:.2} ns/sample",
            time(&x, dt, &[w], 3)
        );
    }
}
