//! Where the f32 error of an MMC study comes from: runs a scenario's study with chosen groups
//! of modes in f32 and the others in f64, and compares each with the all-f64 run.
//!
//! ```text
//! cargo run --release --example f32_error_split -- scenarios/eos-a1/modis_t.toml [DURATION_S]
//! ```
//! Groups: the free modes (`omega = 0`: rigid body and gimbal), the slow flexible modes
//! (`0 < f <= 0.3 Hz`: the solar array modes), the rest. Rows:
//! * `plain f32`: every mode in f32 (what `--precision f32` was before the mixed batch);
//! * `only free in f32`, `only slow in f32`, `only rest in f32`: one group's share of the error;
//! * `free in f64`, `free+slow in f64`: the mixed batches (`backend::mixed`).
//!
//! The truth is the fast CPU backend in f64 (it differs from the reference by 1e-15).
//! docs/gpu.md ("f32 over whole records") records the numbers.

use std::path::PathBuf;
use std::time::Instant;

use mmcsim::backend::mixed::{MixedBackend, Split};
use mmcsim::backend::CpuBackend;
use mmcsim::backend::{Backend, Precision};
use mmcsim::mmc::pipeline::from_scenario;
use mmcsim::scenario::Scenario;
use mmcsim::validate::{compare, shorten};

/// Upper frequency of the "slow" flexible group, Hz: takes in the 0.2 Hz array modes.
const SLOW_HZ: f64 = 0.3;

fn main() -> mmcsim::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = PathBuf::from(
        args.next()
            .expect("usage: f32_error_split SCENARIO [DURATION_S]"),
    );
    let duration: Option<f64> = args.next().map(|d| d.parse().expect("DURATION_S"));
    let mut sc = Scenario::read(&path)?;
    shorten(&mut sc, &path, duration, None)?;
    let (study, case) = from_scenario(&sc, &path)?;
    let cases = vec![case];
    let w = &study.truth.omega;
    let slow_w = 2.0 * std::f64::consts::PI * SLOW_HZ;
    let group =
        |f: &dyn Fn(f64) -> bool| -> Vec<usize> { (0..w.len()).filter(|&i| f(w[i])).collect() };
    let free = group(&|x| x == 0.0);
    let slow = group(&|x| x > 0.0 && x <= slow_w);
    let rest = group(&|x| x > slow_w);
    println!(
        "{}: {} s + {} s settling at dt = {} s; {} modes: {} free, {} slow (<= {SLOW_HZ} Hz), {} rest",
        path.display(),
        sc.duration,
        sc.settle,
        sc.dt,
        w.len(),
        free.len(),
        slow.len(),
        rest.len()
    );
    let f32b = || -> Box<dyn Backend> { Box::new(CpuBackend::new(Precision::F32, None)) };
    let f64b = || -> Box<dyn Backend> { Box::new(CpuBackend::new(Precision::F64, None)) };
    // "only G in f32": every mode but G runs in f64.
    let all_but = |g: &[usize]| -> Vec<usize> { (0..w.len()).filter(|i| !g.contains(i)).collect() };
    let variants: Vec<(&str, Box<dyn Backend>)> = vec![
        ("plain f32", f32b()),
        (
            "only free in f32",
            Box::new(MixedBackend::new(
                f32b(),
                f64b(),
                Split::Modes(all_but(&free)),
            )),
        ),
        (
            "only slow in f32",
            Box::new(MixedBackend::new(
                f32b(),
                f64b(),
                Split::Modes(all_but(&slow)),
            )),
        ),
        (
            "only rest in f32",
            Box::new(MixedBackend::new(
                f32b(),
                f64b(),
                Split::Modes(all_but(&rest)),
            )),
        ),
        (
            "free in f64",
            Box::new(MixedBackend::new(f32b(), f64b(), Split::free_modes())),
        ),
        (
            "free+slow in f64",
            Box::new(MixedBackend::new(
                f32b(),
                f64b(),
                Split::OmegaAtMost(slow_w),
            )),
        ),
    ];
    let t0 = Instant::now();
    let truth = study.run(&CpuBackend::new(Precision::F64, None), &cases, Some(1))?;
    println!("f64 truth: {:.1} s", t0.elapsed().as_secs_f64());
    println!("| variant | LOS history | every channel | jitter | wall s |");
    println!("|---|---|---|---|---|");
    for (name, backend) in variants {
        let t = Instant::now();
        let out = study.run(backend.as_ref(), &cases, Some(1))?;
        let c = compare(&study.rows.axis_names, &truth, &out)?;
        println!(
            "| {name} | {:.2e} | {:.2e} | {:.2e} | {:.1} |",
            c.max_rel_diff_history,
            c.max_rel_diff_history_all,
            c.max_rel_diff_jitter,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
