//! f32 over whole records (issue 18): `--precision f32` (cpu and gpu) against the f64 CPU
//! reference on the EOS A-1 MMC studies, to the f32 tolerances of `mmcsim validate --check`
//! (1e-4 of each LOS signal's range, 1e-3 of each jitter value).
//!
//! The f32 backends run the free (`omega = 0`: rigid and gimbal) modes in f64
//! (`backend::mixed`): their f32 state accumulates rounding without bound. To show that
//! accumulation within the CI budget, the long checks use a **reduced model over the full
//! record**: the free modes and the lowest flexible ones ([`REDUCED_SELECTION`]), whose f32
//! error grows with the record as the full model's does (docs/gpu.md, "f32 over whole records"). Each long
//! check also runs plain f32 and asserts that *it* fails the tolerance, so the check could
//! fail if the free modes went back to f32. The **full 655-mode model** runs on a shorter
//! record. GPU checks run on any adapter (lavapipe in CI; skipped without one unless
//! `MMCSIM_REQUIRE_GPU=1`).

use crate::common;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mmcsim::backend::select::{select_backend, BackendKind};
use mmcsim::backend::CpuBackend;
use mmcsim::backend::ReferenceBackend;
use mmcsim::backend::{Backend, Precision};
use mmcsim::mmc::pipeline::{from_scenario, CaseSpec, Study};
use mmcsim::model::selection::ModeSelection;
use mmcsim::scenario::Scenario;
use mmcsim::validate::{shorten, validate_study, Comparison, Tolerances};

/// The reduced truth model: the free modes and the lowest flexible ones (modes 18-32: the
/// 0.2 Hz array modes, the predictor's mode 22, up to about 1 Hz), whose f32 state
/// accumulates as in the full model (plain f32 on the full MODIS-T record fails either way).
const REDUCED_SELECTION: &str = "rigid+1-32";

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/eos-a1")
        .join(format!("{name}.toml"))
}

/// Scenario `name` over `duration` s (`None`: its full record, settling included).
fn study(name: &str, duration: Option<f64>) -> (Study, CaseSpec) {
    study_at(name, duration, None)
}

/// [`study`] with the step `dt` s (`None`: the scenario's).
fn study_at(name: &str, duration: Option<f64>, dt: Option<f64>) -> (Study, CaseSpec) {
    let path = scenario_path(name);
    let mut sc = Scenario::read(&path).unwrap();
    shorten(&mut sc, &path, duration, dt).unwrap();
    from_scenario(&sc, &path).unwrap()
}

/// `study` and `case` with the truth model restricted to the modes `selection` picks; the
/// gimbal and locked modes must be among them, predictor modes outside it are dropped.
fn reduce(study: &mut Study, case: &mut CaseSpec, selection: &str) {
    let keep = ModeSelection::parse(selection, "test")
        .unwrap()
        .resolve(&study.truth, "test")
        .unwrap();
    let new = |old: usize| keep.iter().position(|&k| k == old);
    let remap = |v: &[usize]| -> Vec<usize> { v.iter().filter_map(|&m| new(m)).collect() };
    let remap_map = |m: &BTreeMap<usize, f64>| -> BTreeMap<usize, f64> {
        m.iter()
            .filter_map(|(&k, &v)| new(k).map(|k| (k, v)))
            .collect()
    };
    for g in study.gimbal_mode.iter().chain(&study.locked) {
        assert!(
            keep.contains(g),
            "the reduced model must keep mode {}",
            g + 1
        );
    }
    study.truth = study.truth.subset(&keep);
    study.gimbal_mode = remap(&study.gimbal_mode);
    study.locked = remap(&study.locked);
    case.predictor_modes = remap(&case.predictor_modes);
    case.predictor_frequency_factor = remap_map(&case.predictor_frequency_factor);
    case.truth_frequency_factor = remap_map(&case.truth_frequency_factor).into();
    case.truth_mode_damping = remap_map(&case.truth_mode_damping);
    case.predictor_mode_damping = remap_map(&case.predictor_mode_damping);
    assert!(!case.predictor_modes.is_empty());
}

/// The comparison of `backend` with the CPU reference on `study`'s own case.
fn compare(label: &str, study: &Study, case: &CaseSpec, backend: &dyn Backend) -> Comparison {
    let v = validate_study(
        study,
        std::slice::from_ref(case),
        &ReferenceBackend::new(),
        backend,
    )
    .unwrap();
    let c = v.comparison;
    eprintln!(
        "{label}: {} modes, {} steps, {} ({}): LOS history {:.2e}, jitter {:.2e} ({:.1} s)",
        study.truth.n_modes(),
        study.steps,
        backend.info().backend,
        backend.info().device,
        c.max_rel_diff_history,
        c.max_rel_diff_jitter,
        v.other_s
    );
    c
}

/// The headline differences of `c`.
fn summary(c: &Comparison) -> String {
    format!(
        "LOS history {:e}, jitter {:e}",
        c.max_rel_diff_history, c.max_rel_diff_jitter
    )
}

/// Whether `c` is within the f32 tolerances of `mmcsim validate --check`.
fn passes(c: &Comparison) -> bool {
    let t = Tolerances::for_precision(Precision::F32);
    c.max_rel_diff_history <= t.history && c.max_rel_diff_jitter <= t.jitter
}

/// The reduced model over scenario `name`'s full record: `--backend cpu --precision f32`
/// passes, plain f32 (every mode in f32) does not.
fn reduced_full_record_on_the_cpu(name: &str) {
    let (mut study, mut case) = study(name, None);
    reduce(&mut study, &mut case, REDUCED_SELECTION);
    let (f32_cpu, _) = select_backend(BackendKind::Cpu, Precision::F32, None).unwrap();
    let fixed = compare(name, &study, &case, f32_cpu.as_ref());
    let plain = compare(name, &study, &case, &CpuBackend::new(Precision::F32, None));
    assert!(passes(&fixed), "{name}: cpu f32 {}", summary(&fixed));
    assert!(
        !passes(&plain),
        "{name}: plain f32 passes too, so this record does not show the accumulation: {}",
        summary(&plain)
    );
}

#[test]
fn modis_t_reduced_model_full_record_cpu_f32() {
    reduced_full_record_on_the_cpu("modis_t");
}

#[test]
fn amsu_reduced_model_full_record_with_settling_cpu_f32() {
    reduced_full_record_on_the_cpu("amsu");
}

/// The reproduction's NAVBASE feedback row (`reproduce --quick`: MODIS-T, 5 ms step, lag
/// 10 Hz) on the reduced model over the full record. The feedback torque `-J a_sensor` comes
/// from the truth's acceleration rows and the gimbal integrates it twice, so the f32 rounding
/// of the lightly damped 0.2 Hz array modes (memory `1 / (zeta omega)` of 510-710 s) builds
/// up in the long windows: with only the free modes in f64 the 1000 s window is 2.5e-3 off
/// on the full model. The default split (memory of 300 s or more in f64) must pass; the
/// free-modes-only split must not, or this record no longer shows the effect.
#[test]
fn navbase_feedback_reduced_model_full_record_cpu_f32() {
    use mmcsim::backend::mixed::{MixedBackend, Split};
    use mmcsim::scenario::Compensation;
    let (mut study, mut case) = study_at("modis_t", None, Some(0.005));
    reduce(&mut study, &mut case, REDUCED_SELECTION);
    case.compensation = Compensation::NavbaseFeedback;
    case.lag_rate = Some(10.0);
    let (f32_cpu, _) = select_backend(BackendKind::Cpu, Precision::F32, None).unwrap();
    let fixed = compare("navbase feedback", &study, &case, f32_cpu.as_ref());
    let free_only = MixedBackend::new(
        Box::new(CpuBackend::new(Precision::F32, None)),
        Box::new(CpuBackend::new(Precision::F64, None)),
        Split::free_modes(),
    );
    let free = compare(
        "navbase feedback, free modes f64",
        &study,
        &case,
        &free_only,
    );
    assert!(passes(&fixed), "cpu f32 {}", summary(&fixed));
    assert!(
        !passes(&free),
        "free modes alone in f64 pass too, so this record does not show the slow modes' share: {}",
        summary(&free)
    );
}

/// The full model over a shorter record, every scenario: `--backend cpu --precision f32`.
#[test]
fn full_model_short_record_cpu_f32() {
    for name in ["modis_t", "amsu", "mls"] {
        let (study, case) = study(name, Some(60.0));
        assert_eq!(study.truth.n_modes(), 655);
        let (f32_cpu, _) = select_backend(BackendKind::Cpu, Precision::F32, None).unwrap();
        let c = compare(name, &study, &case, f32_cpu.as_ref());
        assert!(passes(&c), "{name}: {}", summary(&c));
    }
}

/// `--backend gpu --precision f32`, or `None` where there is no adapter (and none is required).
fn gpu_f32() -> Option<Box<dyn Backend>> {
    // The same skip rule as the other GPU suites: probe with the plain backend.
    common::gpu(Precision::F32)?;
    Some(
        select_backend(BackendKind::Gpu, Precision::F32, None)
            .unwrap()
            .0,
    )
}

/// The reduced model over the full MODIS-T record on the GPU (lavapipe in CI).
#[test]
fn modis_t_reduced_model_full_record_gpu_f32() {
    let Some(gpu) = gpu_f32() else { return };
    let (mut study, mut case) = study("modis_t", None);
    reduce(&mut study, &mut case, REDUCED_SELECTION);
    let c = compare("modis_t gpu", &study, &case, gpu.as_ref());
    assert!(passes(&c), "gpu f32 {}", summary(&c));
}

/// The full model on the GPU over a shorter MODIS-T record.
#[test]
fn modis_t_full_model_short_record_gpu_f32() {
    let Some(gpu) = gpu_f32() else { return };
    let (study, case) = study("modis_t", Some(30.0));
    let c = compare("modis_t gpu", &study, &case, gpu.as_ref());
    assert!(passes(&c), "gpu f32 {}", summary(&c));
}
