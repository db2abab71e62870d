//! `mmcsim validate`: the GPU backend against the CPU reference on the EOS A-1 MMC studies
//! (MODIS-T, AMSU, MLS; ACS closed, MMC compensating), a batch of differing cases checked case
//! by case, and the `validate` and `gpu info` commands.
//!
//! Without a GPU adapter the GPU tests print why and pass, unless `MMCSIM_REQUIRE_GPU=1` (CI
//! sets it, with lavapipe installed), in which case they fail.
//!
//! Records are short, because lavapipe runs the shader on the CPU: 12 s at dt = 0.002 s
//! (6000 steps, 120 ACS periods) with windows of 1 and 9 s, all 655 modes of the truth model;
//! the four-case batches over 6 s.
//! Each study takes 1-5 s on lavapipe on two cores.

use crate::common::gpu;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mmcsim::backend::gpu::GpuBackend;
use mmcsim::backend::reference::ReferenceBackend;
use mmcsim::backend::{Backend, Precision};
use mmcsim::mmc::pipeline::{from_scenario, CaseSpec, Study};
use mmcsim::scenario::{Compensation, Scenario};
use mmcsim::validate::{
    shorten, validate_study, validation_cases, Comparison, Tolerances, CASE_SCALE_STEP,
};

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/eos-a1")
        .join(format!("{name}.toml"))
}

/// Record length of the tests, s.
const DURATION_S: f64 = 12.0;
/// Step of the tests, s: divides the 0.1 s ACS period.
const DT_S: f64 = 0.002;

/// Record length of the multi-case batches, s (four cases cost four times as much).
const BATCH_DURATION_S: f64 = 6.0;

/// The EOS scenario `name` over `duration` s at `DT_S`, windows 1 and 9 s (or the duration).
fn short_study(name: &str, duration: f64) -> (Study, CaseSpec) {
    let path = scenario_path(name);
    let mut sc = Scenario::read(&path).unwrap();
    shorten(&mut sc, &path, Some(duration), Some(DT_S)).unwrap();
    sc.windows = vec![1.0, duration.min(9.0)];
    let (study, case) = from_scenario(&sc, &path).unwrap();
    // The studies the issue names: ACS closed (always, in the pipeline) and MMC compensating.
    assert_eq!(case.compensation, Compensation::Mmc, "{name}");
    assert_eq!(study.truth.n_modes(), 655, "{name}: the full truth model");
    (study, case)
}

/// Runs `n` cases of scenario `name` on the CPU reference and on `backend`.
fn compare_on(
    name: &str,
    backend: &GpuBackend,
    n: usize,
    duration: f64,
) -> (Study, Vec<CaseSpec>, Comparison) {
    let (study, base) = short_study(name, duration);
    let cases = validation_cases(&study, &base, n);
    let v = validate_study(&study, &cases, &ReferenceBackend::new(), backend).unwrap();
    eprintln!(
        "{name} {} x{n}: LOS history {:.3e}, all channels {:.3e}, jitter {:.3e} (CPU {:.2} s, GPU {:.2} s)",
        backend.info().precision,
        v.comparison.max_rel_diff_history,
        v.comparison.max_rel_diff_history_all,
        v.comparison.max_rel_diff_jitter,
        v.cpu_s,
        v.other_s
    );
    (study, cases, v.comparison)
}

/// Asserts the issue's tolerances for `precision` on every case of `c`, naming the worst channel.
fn assert_within(name: &str, precision: Precision, c: &Comparison) {
    let t = Tolerances::for_precision(precision);
    for case in &c.cases {
        for ch in case
            .channels
            .iter()
            .filter(|d| d.channel.starts_with("los_"))
        {
            assert!(
                ch.max_rel_diff <= t.history,
                "{name} {precision} case {}: {} differs by {:e} of its range {:e} (tolerance {:e})",
                case.case,
                ch.channel,
                ch.max_rel_diff,
                ch.range,
                t.history
            );
        }
        for j in &case.jitter {
            assert!(
                j.rel_diff <= t.jitter,
                "{name} {precision} case {}: {} {} {} s: GPU {} vs CPU {} ({:e}, tolerance {:e})",
                case.case,
                j.axis,
                j.metric,
                j.window_s,
                j.other,
                j.cpu,
                j.rel_diff,
                t.jitter
            );
        }
    }
}

// f64: the same exact per-mode step as the CPU, differing only in summation order and fused
// multiply-adds; measured on lavapipe: 2e-15 .. 6e-15 of a signal's range, 2e-15 of a jitter
// value. Tolerance 1e-9 (the issue's), six orders above.

#[test]
fn modis_t_f64_matches_the_cpu_reference() {
    let Some(b) = gpu(Precision::F64) else { return };
    let (_, _, c) = compare_on("modis_t", &b, 1, DURATION_S);
    assert_within("modis_t", Precision::F64, &c);
    // Every channel, not just the LOS: the predictor, lag and command agree as well.
    assert!(c.max_rel_diff_history_all <= 1e-9, "{c:?}");
}

#[test]
fn amsu_f64_matches_the_cpu_reference() {
    let Some(b) = gpu(Precision::F64) else { return };
    let (_, _, c) = compare_on("amsu", &b, 1, DURATION_S);
    assert_within("amsu", Precision::F64, &c);
    assert!(c.max_rel_diff_history_all <= 1e-9, "{c:?}");
}

#[test]
fn mls_f64_matches_the_cpu_reference() {
    let Some(b) = gpu(Precision::F64) else { return };
    let (_, _, c) = compare_on("mls", &b, 1, DURATION_S);
    assert_within("mls", Precision::F64, &c);
    assert!(c.max_rel_diff_history_all <= 1e-9, "{c:?}");
}

// f32: measured on lavapipe over the 12 s record (2026-12-12), MODIS-T 4.8e-6 of the LOS range
// and 6.9e-6 of a jitter value; MLS 5.2e-6 and 2.1e-6. Tolerances 1e-4 and 1e-3 (the issue's).

#[test]
fn modis_t_f32_matches_the_cpu_reference() {
    let Some(b) = gpu(Precision::F32) else { return };
    let (_, _, c) = compare_on("modis_t", &b, 1, DURATION_S);
    assert_within("modis_t", Precision::F32, &c);
}

#[test]
fn mls_f32_matches_the_cpu_reference() {
    let Some(b) = gpu(Precision::F32) else { return };
    let (_, _, c) = compare_on("mls", &b, 1, DURATION_S);
    assert_within("mls", Precision::F32, &c);
}

/// AMSU in f32 meets the issue's tolerances: 1e-4 of each LOS history's range and 0.1 % of
/// each jitter value. This needs the pipeline's rule that an f32 truth keeps its predictor
/// in f64: with an f32 predictor, the free gimbal mode (omega = 0, J r'' = tau) integrates
/// the f32 rounding of a_pred twice and the LOS error grows like t^2 (measured on the
/// earlier 600 kg wing model: 1.05e-3 of the LOS range after 12 s; 1.3e-5 with the f64
/// predictor).
///
/// The other angle channels (base, gimbal; arcsec) are held to 1e-4 of the larger LOS
/// range: their error is the same f32 state rounding of the omega = 0 gimbal and rigid
/// modes, and the yaw gimbal's own range is a tenth of the LOS roll's (measured with the
/// 1,300 kg wing model: LOS roll 8.7e-5 of its range; gimbal yaw 3.1e-4 of its own range,
/// 3.2e-5 of the LOS scale). Torques and a_pred (other units) keep 1e-4 of their own range.
#[test]
fn amsu_f32_meets_the_issue_tolerances() {
    let Some(b) = gpu(Precision::F32) else { return };
    let (_, _, c) = compare_on("amsu", &b, 1, DURATION_S);
    let t = Tolerances::for_precision(Precision::F32);
    let case = &c.cases[0];
    let los_scale = case
        .channels
        .iter()
        .filter(|ch| ch.channel.starts_with("los_"))
        .map(|ch| ch.range)
        .fold(0.0f64, f64::max);
    for ch in &case.channels {
        // Angles (LOS, base, gimbal; arcsec) on the LOS scale, the other channels (torques,
        // a_pred) on their own range.
        let (err, scale) = if ch.channel.starts_with("los_") || ch.unit != "arcsec" {
            (ch.max_rel_diff, "its range")
        } else {
            (ch.max_abs_diff / los_scale, "the LOS range")
        };
        assert!(
            err <= t.history,
            "amsu f32: {} differs by {:e} of {scale} (bound {:e})",
            ch.channel,
            err,
            t.history
        );
    }
    assert!(
        case.max_rel_diff_jitter <= t.jitter,
        "amsu f32 jitter differs by {:e}",
        case.max_rel_diff_jitter
    );
}

/// Largest difference between the LOS histories of two cases of one run, over each signal's range.
fn case_separation(study: &Study, base: &CaseSpec, n: usize) -> f64 {
    let cases = validation_cases(study, base, n);
    let cpu = study
        .run(&ReferenceBackend::new(), &cases, Some(1))
        .unwrap();
    let mut closest = f64::INFINITY;
    for (i, oi) in cpu.iter().enumerate() {
        for (j, oj) in cpu.iter().enumerate() {
            if i == j {
                continue;
            }
            let (hi, hj) = (oi.history.as_ref().unwrap(), oj.history.as_ref().unwrap());
            let mut worst = 0.0f64;
            for ((name, _, a), (_, _, b)) in hi.channels.iter().zip(&hj.channels) {
                if !name.starts_with("los_") {
                    continue;
                }
                let lo = a.iter().copied().fold(f64::INFINITY, f64::min);
                let up = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let d = a
                    .iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                worst = worst.max(d / (up - lo));
            }
            closest = closest.min(worst);
        }
    }
    closest
}

/// A batch whose cases differ in predictor frequencies, damping, lag and inertia, checked case by
/// case against the CPU reference. The cases are first shown to differ from each other by far
/// more than the tolerance, so that a backend that mixed up cases (read case j's coefficients,
/// shapes or inputs for case i, or wrote its outputs to the wrong place) would fail.
#[test]
fn a_batch_of_differing_cases_matches_the_cpu_case_by_case_f64() {
    let Some(b) = gpu(Precision::F64) else { return };
    let n = 4;
    let (study, base) = short_study("amsu", BATCH_DURATION_S);
    let sep = case_separation(&study, &base, n);
    eprintln!("closest two cases differ by {sep:e} of a LOS range");
    assert!(
        sep > 1e-4,
        "the cases are too alike to catch a mix-up: {sep:e}"
    );
    let (_, cases, c) = compare_on("amsu", &b, n, BATCH_DURATION_S);
    assert_eq!(c.cases.len(), n);
    for (i, case) in cases.iter().enumerate().skip(1) {
        assert_ne!(case, &cases[i - 1]);
    }
    assert_within("amsu", Precision::F64, &c);
}

/// The same in f32 (MLS: every case within the issue's f32 tolerances; measured 2.4e-5 of a LOS
/// range, 1.5e-5 of a jitter value).
#[test]
fn a_batch_of_differing_cases_matches_the_cpu_case_by_case_f32() {
    let Some(b) = gpu(Precision::F32) else { return };
    let n = 4;
    let (study, base) = short_study("mls", BATCH_DURATION_S);
    let sep = case_separation(&study, &base, n);
    eprintln!("closest two cases differ by {sep:e} of a LOS range");
    // Ten times the f32 history tolerance: a mix-up cannot hide in the tolerance.
    assert!(
        sep > 1e-3,
        "the cases are too alike to catch a mix-up: {sep:e}"
    );
    let (_, _, c) = compare_on("mls", &b, n, BATCH_DURATION_S);
    assert_within("mls", Precision::F32, &c);
}

#[test]
fn validation_cases_scale_every_per_case_parameter() {
    let (study, base) = short_study("amsu", BATCH_DURATION_S);
    let cases = validation_cases(&study, &base, 4);
    assert_eq!(cases[0], base);
    let flexible: Vec<usize> = base
        .predictor_modes
        .iter()
        .copied()
        .filter(|&m| study.truth.omega[m] > 0.0 && !study.locked.contains(&m))
        .collect();
    // rigid+22,42,150,153,155: five flexible predictor modes.
    assert_eq!(flexible.len(), 5, "{:?}", base.predictor_modes);
    let model_damping = study.truth.zeta[flexible[0]];
    for (i, c) in cases.iter().enumerate().skip(1) {
        let s = 1.0 + CASE_SCALE_STEP * i as f64;
        for &m in &flexible {
            let f0 = base
                .predictor_frequency_factor
                .get(&m)
                .copied()
                .unwrap_or(1.0);
            assert_eq!(c.predictor_frequency_factor[&m], f0 * s);
        }
        // Rigid and gimbal modes keep their (zero) frequencies: no factor is added for them.
        assert_eq!(c.predictor_frequency_factor.len(), flexible.len());
        // The EOS model has one damping ratio for every flexible mode: the mean is that ratio.
        assert!((c.truth_damping.unwrap() - model_damping * s).abs() < 1e-15);
        assert_eq!(c.lag_rate, Some(base.lag_rate.unwrap() * s));
        assert_eq!(c.inertia_factor, base.inertia_factor * s);
        assert_eq!(c.assumed_inertia_factor, base.assumed_inertia_factor * s);
        assert_eq!(c.compensation, base.compensation);
        assert_eq!(c.predictor_modes, base.predictor_modes);
    }
}

/// The CPU reference against itself on another thread count: exactly zero (the CPU backend's
/// results do not depend on its threads). Runs without a GPU.
#[test]
fn the_cpu_reference_against_itself_is_exact() {
    let (study, base) = short_study("mls", BATCH_DURATION_S);
    let cases = validation_cases(&study, &base, 2);
    let v = validate_study(
        &study,
        &cases,
        &ReferenceBackend::with_threads(1),
        &ReferenceBackend::with_threads(2),
    )
    .unwrap();
    assert_eq!(v.comparison.max_rel_diff_history_all, 0.0);
    assert_eq!(v.comparison.max_rel_diff_jitter, 0.0);
    // Every LOS channel and jitter value was compared.
    for c in &v.comparison.cases {
        assert_eq!(
            c.channels
                .iter()
                .filter(|d| d.channel.starts_with("los_"))
                .count(),
            2
        );
        assert_eq!(c.jitter.len(), 2 * 2 * 2, "2 axes x 2 windows x (p2p, rms)");
    }
}

// ---- the command line ----

fn mmcsim(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mmcsim"));
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run mmcsim")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `validate` on a 6 s MLS record, with extra arguments.
fn validate_cli(extra: &[&str]) -> Output {
    let path = scenario_path("mls");
    let mut args = vec![
        "validate",
        path.to_str().unwrap(),
        "--duration",
        "6",
        "--dt",
        "0.002",
    ];
    args.extend_from_slice(extra);
    mmcsim(&args, &[])
}

fn json_of(o: &Output) -> serde_json::Value {
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(out.trim_end().lines().count(), 1, "one JSON line: {out}");
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out}"))
}

#[test]
fn cli_validate_json_reports_backend_adapter_and_differences() {
    let Some(b) = gpu(Precision::F64) else { return };
    let o = validate_cli(&[
        "--backend",
        "gpu",
        "--precision",
        "f64",
        "--cases",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j = json_of(&o);
    assert_eq!(j["backend"], "gpu");
    assert_eq!(j["precision"], "f64");
    assert_eq!(j["adapter"].as_str().unwrap(), b.info().device);
    assert_eq!(j["cases"], 2);
    assert_eq!(j["steps"], 3000);
    assert_eq!(j["per_case"].as_array().unwrap().len(), 2);
    let inertia = j["per_case"][1]["params"]["inertia_factor"]
        .as_f64()
        .unwrap();
    assert!((inertia - 1.01).abs() < 1e-15, "{inertia}");
    let h = j["max_rel_diff_history"].as_f64().unwrap();
    let jit = j["max_rel_diff_jitter"].as_f64().unwrap();
    // f64: the tolerance of the library tests; not exactly zero (a different summation order).
    assert!(h > 0.0 && h < 1e-9, "{h}");
    assert!((0.0..1e-9).contains(&jit), "{jit}");
    // No tolerance asked for: report only.
    assert!(j["pass"].is_null());
}

#[test]
fn cli_validate_exits_1_when_a_tolerance_is_exceeded() {
    let Some(_) = gpu(Precision::F64) else { return };
    // The GPU differs from the CPU by rounding (~1e-15), so a zero tolerance must fail.
    let o = validate_cli(&["--tolerance-history", "0", "--json"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("validation failed"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let j = json_of(&o);
    assert_eq!(j["pass"], false);
    assert_eq!(j["tolerances"]["history"], 0.0);
    assert_eq!(j["tolerances"]["jitter"], 1e-9);
}

#[test]
fn cli_validate_cpu_self_check_passes_and_prints_a_table() {
    // Runs without a GPU: --backend cpu compares the CPU reference with itself.
    let o = validate_cli(&["--backend", "cpu", "--check", "--cases", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for needle in ["MLS scan 3", "LOS hist", "PASS", "2 case(s)", "3000 steps"] {
        assert!(out.contains(needle), "{needle:?} missing from:\n{out}");
    }
}

#[test]
fn cli_validate_rejects_bad_options_with_status_2() {
    for (extra, needle) in [
        (&["--cases", "0"][..], "--cases"),
        (&["--duration", "0.001"][..], "--duration"),
        (&["--tolerance-jitter=-1"][..], "--tolerance-jitter"),
        (
            &["--backend", "reference", "--precision", "f32"][..],
            "--precision",
        ),
    ] {
        let o = validate_cli(extra);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn cli_gpu_info_lists_adapters_and_features() {
    let Some(_) = gpu(Precision::F32) else { return };
    let o = mmcsim(&["gpu", "info"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "adapter 0:",
        "SHADER_F64",
        "SUBGROUP",
        "timestamp queries",
        "max_storage_buffer_binding_size",
    ] {
        assert!(out.contains(needle), "{needle:?} missing from:\n{out}");
    }
}

/// No adapter at all (WGPU_BACKEND=gl names a wgpu backend mmcsim is not built with, so wgpu
/// finds none on any machine): `gpu info` and `validate --backend gpu` exit with status 2 and
/// one line saying what is missing and how to get it.
#[test]
fn cli_without_an_adapter_is_a_clear_status_2_error() {
    let path = scenario_path("mls");
    for args in [
        vec!["gpu", "info"],
        vec!["validate", path.to_str().unwrap(), "--backend", "gpu"],
    ] {
        let o = mmcsim(&args, &[("WGPU_BACKEND", "gl")]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        for needle in [
            "no GPU adapter found",
            "mesa-vulkan-drivers",
            "--backend cpu",
        ] {
            assert!(err.contains(needle), "{needle:?} missing from: {err}");
        }
    }
}
