//! `mmcsim bench`: integrator throughput on the EOS truth-model configuration, in
//! case-mode-steps per second, against the arithmetic limit of the machine.
//!
//! The workload is the EOS A-1 truth model's shape, synthesised
//! ([`crate::fixtures::eos_like_spec`]: deterministic pseudo-random numbers, so every
//! backend and every run sees the same numbers):
//! `modes` modes (default 655: six rigid, the rest 0.5-150 Hz at `zeta = 0.0015`),
//! first-order-hold inputs on 8 channels (3 disturbance torques, 2 gimbal torques,
//! 3 wheel torques), 5 displacement outputs (LOS roll, LOS yaw, 3 gyro axes),
//! `h = 1 ms`, and the ACS ([`crate::acs::AcsBank`], default design) closed at
//! 10 Hz: chunks of 100 steps through [`crate::sim::run_closed_loop`], the gyro
//! rows driving the wheel channels. The LOS rows stream into a
//! [`crate::jitter::JitterBank`] (0.1 s and 1 s windows), so the memory a run
//! holds is the states, one chunk of inputs and outputs, and the jitter windows:
//! independent of the run length, which the printed peak RSS shows.
//!
//! One step of one mode costs about 21 fused multiply-adds (8 for the modal force,
//! 8 for the exact update, 5 for the outputs); the limit is the FMA peak of the
//! cores used ([`fma_peak`]) divided by 21.

use std::time::Instant;

use crate::acs::{AcsBank, AcsDesign, AcsParams};
use rayon::prelude::*;

use crate::backend::host::thread_pool;
use crate::backend::simd::probe::{self, FmaProbe};
use crate::backend::simd::Isa;
use crate::backend::{Backend, Precision};
use crate::cli::run::BackendArgs;
use crate::error::{Error, Result};
use crate::fixtures::{
    eos_like_spec, EOS_CONTROL_STEPS, EOS_DT, EOS_GYRO0, EOS_INERTIA, EOS_INPUTS, EOS_OUTPUTS,
    EOS_WHEEL0,
};
use crate::jitter::JitterBank;
use crate::sim::run_closed_loop;

/// Fused multiply-adds per mode and step: 8 (modal force from 8 inputs) + 8 (exact update) + 5 (outputs).
pub const FMA_PER_MODE_STEP: f64 = 21.0;
/// Time step, s.
const DT: f64 = EOS_DT;
/// Steps per ACS sample (10 Hz at 1 ms).
const CONTROL_STEPS: usize = EOS_CONTROL_STEPS;
/// Input channels: 3 disturbances, 2 gimbal torques, 3 wheel torques.
const N_INPUTS: usize = EOS_INPUTS;
/// Output rows: LOS roll, LOS yaw, gyro roll, pitch, yaw.
const N_OUTPUTS: usize = EOS_OUTPUTS;
/// First wheel-torque input channel (roll, pitch, yaw follow).
const WHEEL0: usize = EOS_WHEEL0;
/// First gyro output row.
const GYRO0: usize = EOS_GYRO0;
/// Jitter windows the LOS rows stream into, s.
const WINDOWS_S: [f64; 2] = [0.1, 1.0];

/// Arguments of `mmcsim bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Backend options.
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Number of cases `B`.
    #[arg(long, default_value_t = 64)]
    pub cases: usize,
    /// Number of modes `N`.
    #[arg(long, default_value_t = 655)]
    pub modes: usize,
    /// Number of time steps `T` (1 ms each).
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The arithmetic peak a limit was computed from.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FmaPeak {
    /// FMAs per cycle per core at the benchmark's precision.
    pub fma_per_cycle_per_core: f64,
    /// Clock, MHz (the nominal `cpu MHz` of /proc/cpuinfo, not a turbo clock).
    pub clock_mhz: f64,
    /// Cores counted (the threads the backend uses).
    pub cores: usize,
    /// FMAs per second: `cores x clock x fma_per_cycle_per_core`.
    pub fma_per_s: f64,
    /// How the numbers were obtained, and what was assumed.
    pub how: String,
}

/// Everything `mmcsim bench` measures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchReport {
    /// Backend name (`cpu-simd`, `cpu`, `gpu`).
    pub backend: String,
    /// Arithmetic precision.
    pub precision: Precision,
    /// GPU adapter or CPU model (with instruction set).
    pub adapter: String,
    /// CPU worker threads (0 for a GPU).
    pub threads: usize,
    /// Cases `B`.
    pub cases: usize,
    /// Modes `N`.
    pub modes: usize,
    /// Time steps `T`.
    pub steps: usize,
    /// Seconds of the closed-loop run (integration, ACS, input generation, jitter), excluding setup.
    pub wall_s: f64,
    /// Seconds to create the batch (coefficients, upload, shader compilation).
    pub setup_s: f64,
    /// `B x N x T / wall_s`.
    pub case_mode_steps_per_s: f64,
    /// Arithmetic limit `fma_per_s / 21`, where the peak is known (CPU backends).
    pub limit_case_mode_steps_per_s: Option<f64>,
    /// `case_mode_steps_per_s / limit_case_mode_steps_per_s`.
    pub share_of_limit: Option<f64>,
    /// The peak the limit assumed.
    pub peak: Option<FmaPeak>,
    /// Measured limit `probe.fma_per_s / 21` (CPU backends): the FMA-throughput probe on the
    /// same instruction set and thread count, run just before and just after the loop.
    pub measured_limit_case_mode_steps_per_s: Option<f64>,
    /// `case_mode_steps_per_s / measured_limit_case_mode_steps_per_s`.
    pub share_of_measured_limit: Option<f64>,
    /// What the probe measured.
    pub probe: Option<FmaProbe>,
    /// The probe's FMAs per CPU-second of its threads (all repetitions), Linux only.
    pub probe_fma_per_cpu_s: Option<f64>,
    /// `case_mode_steps_per_cpu_s / (probe_fma_per_cpu_s / 21)`: the share with the other
    /// load of a shared machine taken out of both.
    pub share_of_measured_limit_per_cpu_s: Option<f64>,
    /// CPU seconds all threads of the process spent in the closed-loop run (Linux; `None`
    /// elsewhere): on a shared machine, where the wall time depends on the other load.
    pub cpu_s: Option<f64>,
    /// `B x N x T / cpu_s`: the rate per CPU-second.
    pub case_mode_steps_per_cpu_s: Option<f64>,
    /// Peak resident set size of the process (VmHWM), bytes; `None` off Linux.
    pub peak_rss_bytes: Option<u64>,
    /// Largest 1 s peak-to-peak LOS jitter over cases and both LOS rows (a finiteness check), rad.
    pub los_jitter_1s_max: f64,
}

/// Frequencies of the open-loop channels, Hz: disturbances (reaction wheel, cryocooler,
/// scan-mirror-like), then the two gimbal torques (slow).
const INPUT_HZ: [f64; WHEEL0] = [3.2, 17.0, 45.5, 0.3, 0.7];
/// Amplitudes of the open-loop channels, N m.
const INPUT_AMP: [f64; WHEEL0] = [0.05, 0.02, 0.01, 0.5, 0.3];

/// The phase of open-loop channel `ch` of case `c` at step `k`, rad.
fn input_phase(c: usize, k: usize, ch: usize) -> f64 {
    2.0 * std::f64::consts::PI * INPUT_HZ[ch] * (k as f64 * DT) + 0.1 * c as f64
}

/// The open-loop inputs at step `k` of case `c`, N m, by direct evaluation of the sine
/// (the truth [`OpenLoopInputs`] is tested against).
#[cfg(test)]
fn open_loop_input(c: usize, k: usize, ch: usize) -> f64 {
    INPUT_AMP[ch] * input_phase(c, k, ch).sin()
}

/// The open-loop inputs (disturbances as a few sines, gimbal torques as slow sines),
/// sampled per case and step without a `sin` per sample.
///
/// Angle addition from the chunk's first step: with `theta_0` the phase of case `c`,
/// channel `ch` at step `k0` (one `sin_cos` per case, channel and chunk) and the table
/// `(cos, sin)(2 pi f s h)` for `s = 0..=max_steps` (per channel, built once),
/// `sin(theta_0 + 2 pi f s h) = sin(theta_0) cos(.) + cos(theta_0) sin(.)`: two
/// multiplies and an add per sample. Each chunk restarts from a directly evaluated
/// phase, so nothing accumulates over the run: every sample is within a few ulps of the
/// amplitude of the direct `sin` (the phase's own rounding aside, tested).
struct OpenLoopInputs {
    /// `[channel][s]`: `(cos, sin)` of the phase advance over `s` steps.
    rot: Vec<Vec<(f64, f64)>>,
}

impl OpenLoopInputs {
    /// The tables for chunks of up to `max_steps` steps.
    fn new(max_steps: usize) -> Self {
        let rot = (0..WHEEL0)
            .map(|ch| {
                (0..=max_steps)
                    .map(|s| {
                        let (sin, cos) =
                            (2.0 * std::f64::consts::PI * INPUT_HZ[ch] * (s as f64 * DT)).sin_cos();
                        (cos, sin)
                    })
                    .collect()
            })
            .collect();
        Self { rot }
    }

    /// Writes channels `0..WHEEL0` of the `steps + 1` rows of `rows` (`[s][N_INPUTS]`,
    /// steps `step0 ..= step0 + steps`) of case `c`; the wheel channels are left alone.
    fn fill_case(&self, c: usize, step0: usize, steps: usize, rows: &mut [f64]) {
        for (ch, rot) in self.rot.iter().enumerate() {
            let (s0, c0) = input_phase(c, step0, ch).sin_cos();
            let (s0, c0) = (INPUT_AMP[ch] * s0, INPUT_AMP[ch] * c0);
            for (row, &(cr, sr)) in rows.chunks_exact_mut(N_INPUTS).zip(&rot[..=steps]) {
                row[ch] = s0 * cr + c0 * sr;
            }
        }
    }
}

/// Nanoseconds this process's threads have run on a CPU (`/proc/self/task/*/schedstat`),
/// `None` off Linux.
fn process_cpu_ns() -> Option<u64> {
    let dir = std::fs::read_dir("/proc/self/task").ok()?;
    let per_thread: Vec<u64> = dir
        .filter_map(|e| std::fs::read_to_string(e.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .collect();
    // No readable schedstat at all (a kernel without sched info, a restricted container):
    // unknown, not zero.
    (!per_thread.is_empty()).then(|| per_thread.iter().sum())
}

/// Runs the workload on `backend`: `cases x modes`, `steps` steps, ACS closed every 100 steps.
pub fn run_bench(
    backend: &dyn Backend,
    cases: usize,
    modes: usize,
    steps: usize,
) -> Result<BenchReport> {
    run_bench_jitter(backend, cases, modes, steps).map(|(r, _)| r)
}

/// [`run_bench`], also returning the jitter bank the LOS rows streamed into
/// (`cases x 2` meters, 0.1 s and 1 s windows).
///
/// The per-case work around the backend (the open-loop input samples and the jitter
/// update) runs in a rayon pool of the backend's thread count, in parallel over cases:
/// each case's numbers are computed by one thread in a fixed order, so the results are
/// the same, bit for bit, for any thread count.
pub fn run_bench_jitter(
    backend: &dyn Backend,
    cases: usize,
    modes: usize,
    steps: usize,
) -> Result<(BenchReport, JitterBank)> {
    for (opt, v) in [("--cases", cases), ("--modes", modes), ("--steps", steps)] {
        if v == 0 {
            return Err(Error::input(opt, "must be at least 1"));
        }
    }
    let spec = eos_like_spec(cases, modes);
    let acs = AcsDesign::new(&AcsParams::default(), Some(EOS_INERTIA), "bench")?;
    let mut bank = AcsBank::new(&acs.discrete, cases);
    let mut jitter = JitterBank::new(cases, 2, DT, &WINDOWS_S)?;
    let t0 = Instant::now();
    let mut batch = backend.create_batch(&spec)?;
    for note in batch.notes() {
        eprintln!("mmcsim: {note}");
    }
    let setup_s = t0.elapsed().as_secs_f64();
    // The CPU backends' thread count; a GPU backend's host side gets all cores.
    let threads = match backend.info().threads {
        0 => rayon::current_num_threads(),
        t => t,
    };
    let pool = thread_pool(Some(threads))?.expect("a pool for Some(threads)");

    // The measured limit, before and after the loop (the best kept): CPU backends only.
    let is_cpu = backend.info().backend.starts_with("cpu");
    let mut probes = Vec::new();
    if is_cpu {
        probes.push(run_probe(backend.info().precision, &pool)?);
    }

    let m = N_INPUTS;
    let mut gyro = vec![0.0; 3 * cases];
    let mut torque = vec![0.0; 3 * cases];
    let cpu0 = process_cpu_ns();
    let t1 = Instant::now();
    pool.install(|| {
        let gen = OpenLoopInputs::new(CONTROL_STEPS);
        run_closed_loop(
            batch.as_mut(),
            steps,
            CONTROL_STEPS,
            |step0, n, buf| {
                buf.par_chunks_mut((n + 1) * m)
                    .enumerate()
                    .for_each(|(c, rows)| gen.fill_case(c, step0, n, rows));
            },
            |_, y, buf| {
                for c in 0..cases {
                    gyro[3 * c..3 * c + 3]
                        .copy_from_slice(&y[c * N_OUTPUTS + GYRO0..c * N_OUTPUTS + GYRO0 + 3]);
                }
                bank.step(&gyro, &mut torque);
                let n1 = buf.len() / (cases * m);
                for c in 0..cases {
                    for s in 0..n1 {
                        let at = (c * n1 + s) * m + WHEEL0;
                        buf[at..at + 3].copy_from_slice(&torque[3 * c..3 * c + 3]);
                    }
                }
                Ok(())
            },
            // The LOS rows are the first two of each output row.
            &mut |_step0: usize, n: usize, out: &[f64]| {
                jitter.push_rows_parallel(out, n, N_OUTPUTS)
            },
            |_| {},
        )
    })?;
    let wall_s = t1.elapsed().as_secs_f64();
    let cpu_s = cpu_seconds_since(cpu0);
    if is_cpu {
        probes.push(run_probe(backend.info().precision, &pool)?);
    }
    let (probe, probe_fma_per_cpu_s) = merge_probes(probes);

    let mut los_jitter_1s_max = 0.0f64;
    for c in 0..cases {
        for ch in 0..2 {
            let j = jitter.results(c, ch)?;
            let pp = j[1].peak_to_peak;
            // A NaN must show, not vanish in max().
            los_jitter_1s_max = if pp.is_finite() {
                los_jitter_1s_max.max(pp)
            } else {
                f64::NAN
            };
            if los_jitter_1s_max.is_nan() {
                break;
            }
        }
    }

    let info = backend.info();
    let work = (cases * modes * steps) as f64;
    let rate = work / wall_s;
    let peak = if info.backend.starts_with("cpu") {
        fma_peak(info.precision, info.threads.max(1))
    } else {
        None
    };
    let limit = peak.as_ref().map(|p| p.fma_per_s / FMA_PER_MODE_STEP);
    let measured = probe.as_ref().map(|p| p.fma_per_s / FMA_PER_MODE_STEP);
    let per_cpu_s = cpu_s.map(|c| work / c);
    let report = BenchReport {
        backend: info.backend,
        precision: info.precision,
        adapter: info.device,
        threads: info.threads,
        cases,
        modes,
        steps,
        wall_s,
        setup_s,
        case_mode_steps_per_s: rate,
        limit_case_mode_steps_per_s: limit,
        share_of_limit: limit.map(|l| rate / l),
        peak,
        measured_limit_case_mode_steps_per_s: measured,
        share_of_measured_limit: measured.map(|l| rate / l),
        probe,
        probe_fma_per_cpu_s,
        share_of_measured_limit_per_cpu_s: per_cpu_s
            .zip(probe_fma_per_cpu_s)
            .map(|(r, p)| r / (p / FMA_PER_MODE_STEP)),
        cpu_s,
        case_mode_steps_per_cpu_s: per_cpu_s,
        peak_rss_bytes: peak_rss_bytes(),
        los_jitter_1s_max,
    };
    Ok((report, jitter))
}

/// Iterations of each probe chain per repetition: about 15 ms on a 3.5 GHz core doing one
/// 512-bit FMA per cycle (12 chains), less where it does two.
const PROBE_ITERS: usize = 4_000_000;
/// Probe repetitions before and after the loop (the best of all is kept).
const PROBE_REPS: usize = 3;

/// CPU seconds of this process since `cpu0` (from [`process_cpu_ns`]), `None` if unknown.
fn cpu_seconds_since(cpu0: Option<u64>) -> Option<f64> {
    match (cpu0, process_cpu_ns()) {
        (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 * 1e-9),
        _ => None,
    }
    .filter(|c| *c > 0.0)
}

/// One set of probe repetitions on `pool` ([`probe::measure`], the instruction set the
/// cpu-simd backend detects), with the CPU seconds it took.
fn run_probe(precision: Precision, pool: &rayon::ThreadPool) -> Result<(FmaProbe, Option<f64>)> {
    let cpu0 = process_cpu_ns();
    let p = probe::measure(Isa::detect(), precision, pool, PROBE_ITERS, PROBE_REPS)?;
    Ok((p, cpu_seconds_since(cpu0)))
}

/// The probe sets run before and after the loop as one: every repetition, the best rate, and
/// the FMAs per CPU-second over all of them (`None` if a CPU time is unknown).
fn merge_probes(sets: Vec<(FmaProbe, Option<f64>)>) -> (Option<FmaProbe>, Option<f64>) {
    let mut it = sets.into_iter();
    let Some((mut all, mut cpu)) = it.next() else {
        return (None, None);
    };
    let mut sets = 1;
    for (p, c) in it {
        all.fma_per_s = all.fma_per_s.max(p.fma_per_s);
        all.fma_per_s_runs.extend(p.fma_per_s_runs);
        cpu = cpu.zip(c).map(|(a, b)| a + b);
        sets += 1;
    }
    let fma = (sets * PROBE_REPS * all.threads * all.chains * all.lanes * all.iters) as f64;
    (Some(all), cpu.map(|c| fma / c))
}

/// The FMA peak of `cores` cores of this CPU at `precision`, or `None` where the clock is unknown.
///
/// Assumptions (stated in [`FmaPeak::how`]): AVX-512F: two 512-bit FMA units per core, 8 f64
/// lanes, 16 f64 FMA/cycle; except on AMD family 0x19 (Zen 4), which executes a 512-bit FMA as
/// two 256-bit halves on its two 256-bit FMA pipes: 8 f64 FMA/cycle. AVX2+FMA: two 256-bit
/// units, 8 f64 FMA/cycle. Otherwise (SSE2, NEON): two 128-bit units, 4 f64 per cycle (SSE2
/// has no FMA: a multiply and an add per lane are counted as one). f32 doubles the lanes.
/// The clock is the first `cpu MHz` of /proc/cpuinfo: the current or nominal clock, not turbo.
pub fn fma_peak(precision: Precision, cores: usize) -> Option<FmaPeak> {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let field = |name: &str| {
        cpuinfo
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split(':').nth(1))
            .map(|v| v.trim().to_string())
    };
    let clock_mhz: f64 = field("cpu MHz")?.parse().ok()?;
    let amd_zen4 = field("vendor_id").as_deref() == Some("AuthenticAMD")
        && field("cpu family").as_deref() == Some("25");
    let (f64_per_cycle, unit) = isa_fma_f64(amd_zen4);
    let lanes = match precision {
        Precision::F64 => 1.0,
        Precision::F32 => 2.0,
    };
    let per_cycle = f64_per_cycle * lanes;
    Some(FmaPeak {
        fma_per_cycle_per_core: per_cycle,
        clock_mhz,
        cores,
        fma_per_s: cores as f64 * clock_mhz * 1e6 * per_cycle,
        how: format!(
            "{unit}: {per_cycle} {precision} FMA/cycle/core assumed; clock {clock_mhz} MHz from /proc/cpuinfo `cpu MHz` (nominal, not turbo); {cores} cores = threads used; limit = cores x clock x FMA/cycle / {FMA_PER_MODE_STEP} FMA per mode-step"
        ),
    })
}

/// f64 FMAs per cycle per core for this CPU's best vector unit, and the assumption in words.
fn isa_fma_f64(amd_zen4: bool) -> (f64, &'static str) {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("fma") {
            return if amd_zen4 {
                (8.0, "avx512f on AMD family 0x19 (Zen 4): 512-bit FMAs split over 2 x 256-bit FMA pipes")
            } else {
                (16.0, "avx512f: 2 x 512-bit FMA units")
            };
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            return (8.0, "avx2+fma: 2 x 256-bit FMA units");
        }
    }
    let _ = amd_zen4;
    (
        4.0,
        "no AVX: 2 x 128-bit units (SSE2 multiply+add or NEON FMA)",
    )
}

/// Peak resident set size of this process (`VmHWM` of /proc/self/status), bytes; `None` off Linux.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The text report.
pub fn report_text(r: &BenchReport) -> String {
    let mut s = format!(
        "backend {} ({}), {}, {} threads\n",
        r.backend, r.precision, r.adapter, r.threads
    );
    s += &format!(
        "workload: {} cases x {} modes x {} steps (h = 1 ms, 8 FOH inputs, 5 outputs, ACS at 10 Hz)\n",
        r.cases, r.modes, r.steps
    );
    s += &format!(
        "{:.3e} case-mode-steps/s ({:.3} s run, {:.3} s setup)\n",
        r.case_mode_steps_per_s, r.wall_s, r.setup_s
    );
    if let (Some(c), Some(rc)) = (r.cpu_s, r.case_mode_steps_per_cpu_s) {
        s += &format!("{rc:.3e} case-mode-steps per CPU-second ({c:.3} CPU-s over all threads)\n");
    }
    if let (Some(p), Some(l), Some(share)) = (
        &r.probe,
        r.measured_limit_case_mode_steps_per_s,
        r.share_of_measured_limit,
    ) {
        s += &format!(
            "measured limit {l:.3e} case-mode-steps/s: {:.1} % of it\n  FMA probe {:.3e} FMA/s: {}, {} threads x {} chains x {} lanes, best of {} runs, / {FMA_PER_MODE_STEP} FMA per mode-step\n",
            100.0 * share,
            p.fma_per_s,
            p.isa,
            p.threads,
            p.chains,
            p.lanes,
            p.fma_per_s_runs.len()
        );
        if let Some(sc) = r.share_of_measured_limit_per_cpu_s {
            s += &format!(
                "  per CPU-second (kernel and probe): {:.1} % of it\n",
                100.0 * sc
            );
        }
    }
    match (&r.peak, r.limit_case_mode_steps_per_s, r.share_of_limit) {
        (Some(p), Some(l), Some(share)) => {
            s += &format!(
                "nominal-clock limit {l:.3e} case-mode-steps/s: {:.1} % of it\n  peak {:.3e} FMA/s: {}\n",
                100.0 * share,
                p.fma_per_s,
                p.how
            );
        }
        _ => s += "arithmetic limit: not known for this device (no peak assumed)\n",
    }
    match r.peak_rss_bytes {
        Some(b) => s += &format!("peak memory (VmHWM) {:.1} MiB\n", b as f64 / 1048576.0),
        None => s += "peak memory: not available on this platform\n",
    }
    s += &format!(
        "check: largest 1 s LOS peak-to-peak jitter {:.3e} rad\n",
        r.los_jitter_1s_max
    );
    s
}

/// `mmcsim bench`.
pub fn run(a: &BenchArgs) -> Result<()> {
    for (opt, v) in [
        ("--cases", a.cases),
        ("--modes", a.modes),
        ("--steps", a.steps),
    ] {
        if v == 0 {
            return Err(Error::input(opt, "must be at least 1"));
        }
    }
    let backend = a.backend.open()?;
    let r = run_bench(backend.as_ref(), a.cases, a.modes, a.steps)?;
    if !r.los_jitter_1s_max.is_finite() {
        return Err(Error::Numerical(format!(
            "bench: the outputs went non-finite on {} {}",
            r.backend, r.precision
        )));
    }
    if a.json {
        println!("{}", serde_json::to_string(&r).expect("json"));
    } else {
        print!("{}", report_text(&r));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::reference::ReferenceBackend;

    #[test]
    fn the_closed_loop_stays_bounded_and_the_counts_add_up() {
        // 20 s of closed loop: an unstable ACS loop (double integrator, 0.03 Hz) would grow by
        // orders of magnitude; the disturbances (<= 0.05 N m on 1.5e4 kg m^2) bound the attitude
        // jitter well under 1e-3 rad.
        let r = run_bench(&ReferenceBackend::with_threads(1), 2, 30, 20_000).unwrap();
        assert!(r.los_jitter_1s_max.is_finite() && r.los_jitter_1s_max > 0.0);
        assert!(r.los_jitter_1s_max < 1e-3, "{}", r.los_jitter_1s_max);
        let work = r.case_mode_steps_per_s * r.wall_s;
        assert!((work / (2.0 * 30.0 * 20_000.0) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn the_input_tables_match_the_direct_sine() {
        // Both evaluate sin at a phase rounded to f64: the direct phase and the chunk's
        // first phase each carry up to ~2 ulp(theta) (theta <= 2 pi 45.5 Hz x 200 s + 6.4
        // = 5.7e4 rad here: ulp 7.3e-12), the table's own advance and the products a few
        // eps. 8 eps (1 + theta) bounds the difference with room; a wrong table entry,
        // step offset or case phase would be off by up to the amplitude.
        let gen = OpenLoopInputs::new(CONTROL_STEPS);
        let mut rows = vec![f64::NAN; (CONTROL_STEPS + 1) * N_INPUTS];
        for c in [0, 1, 63] {
            for (step0, n) in [
                (0, CONTROL_STEPS),
                (100, CONTROL_STEPS),
                (9_900, 37),
                (199_800, CONTROL_STEPS),
            ] {
                rows.fill(f64::NAN);
                gen.fill_case(c, step0, n, &mut rows[..(n + 1) * N_INPUTS]);
                for s in 0..=n {
                    for ch in 0..N_INPUTS {
                        let got = rows[s * N_INPUTS + ch];
                        if ch >= WHEEL0 {
                            assert!(got.is_nan(), "wheel channel {ch} written");
                            continue;
                        }
                        let want = open_loop_input(c, step0 + s, ch);
                        let theta = input_phase(c, step0 + s, ch).abs();
                        let tol = INPUT_AMP[ch] * 8.0 * f64::EPSILON * (1.0 + theta);
                        assert!(
                            (got - want).abs() <= tol,
                            "case {c} step {} channel {ch}: {got} vs {want}",
                            step0 + s
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_bench_gives_the_same_bits_on_any_thread_count() {
        // The whole bench loop (inputs, ACS, integration, jitter) at 1, 2 and 3 threads.
        // 5 cases x 300 modes: 2 slices of 256 modes per case, so 3 threads take the
        // (case, slice) path and 1 the per-case one. Every jitter figure of every case
        // must agree bit for bit, in both precisions.
        use crate::backend::simd::CpuBackend;
        for precision in [Precision::F64, Precision::F32] {
            let figures = |threads: usize| {
                let backend = CpuBackend::new(precision, Some(threads));
                let (r, jitter) = run_bench_jitter(&backend, 5, 300, 1_000).unwrap();
                assert_eq!(r.threads, threads);
                let mut bits = Vec::new();
                for c in 0..5 {
                    for ch in 0..2 {
                        for w in jitter.results(c, ch).unwrap() {
                            assert!(w.peak_to_peak > 0.0 && w.rms > 0.0, "{w:?}");
                            bits.extend([w.peak_to_peak.to_bits(), w.rms.to_bits()]);
                        }
                    }
                }
                (bits, r.los_jitter_1s_max.to_bits())
            };
            let one = figures(1);
            assert_eq!(one, figures(2), "{precision}: 1 vs 2 threads");
            assert_eq!(one, figures(3), "{precision}: 1 vs 3 threads");
        }
    }

    #[test]
    fn the_fast_backend_matches_the_reference_in_the_loop() {
        // Closed loop on the reference (f64, mode-order sums) and cpu-simd f64 (lane-group
        // sums, FMAs): the outputs differ by summation rounding only, ~1e-15 relative, and
        // the stable loop does not amplify it; 1e-9 on the 0.1 s and 1 s jitter is wide
        // and still catches any wrong input, coefficient or ACS wiring.
        use crate::backend::simd::CpuBackend;
        let (_, want) = run_bench_jitter(&ReferenceBackend::with_threads(1), 3, 40, 2_000).unwrap();
        let (_, got) =
            run_bench_jitter(&CpuBackend::new(Precision::F64, Some(2)), 3, 40, 2_000).unwrap();
        for c in 0..3 {
            for ch in 0..2 {
                for (g, w) in got
                    .results(c, ch)
                    .unwrap()
                    .iter()
                    .zip(want.results(c, ch).unwrap())
                {
                    for (a, b) in [(g.peak_to_peak, w.peak_to_peak), (g.rms, w.rms)] {
                        assert!(
                            (a - b).abs() <= 1e-9 * b.abs(),
                            "case {c} row {ch}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn zero_sizes_are_input_errors() {
        let e = run_bench(&ReferenceBackend::with_threads(1), 0, 10, 10).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().starts_with("--cases"), "{e}");
    }

    #[test]
    fn the_limit_is_cores_times_clock_times_width_over_21() {
        let (Some(p64), Some(p32)) = (fma_peak(Precision::F64, 3), fma_peak(Precision::F32, 3))
        else {
            return; // no /proc/cpuinfo clock: nothing to check
        };
        assert_eq!(p32.fma_per_s, 2.0 * p64.fma_per_s);
        let want = 3.0 * p64.clock_mhz * 1e6 * p64.fma_per_cycle_per_core;
        assert!((p64.fma_per_s - want).abs() <= 1e-9 * want);
        assert!([4.0, 8.0, 16.0].contains(&p64.fma_per_cycle_per_core));
    }
}
