//! `mmcsim validate SCENARIO.toml --backend gpu [--precision f32|f64] [--cases N]`: runs the
//! CPU reference and another backend on the same batch of MMC study cases and reports how far
//! apart they are. What is compared, and the cases of the batch, are documented with the
//! comparison in [`crate::validate`]; this module holds the command's options and its report.
//!
//! ## Pass or fail
//! Without tolerance options the command only reports (exit status 0). With `--check`, or
//! with `--tolerance-history` / `--tolerance-jitter`, it exits with status 1 when a
//! difference exceeds its tolerance. `--check` uses the tolerances the test suite enforces
//! ([`Tolerances::for_precision`]): 1e-9 for both in f64; 1e-4 of each signal's range and
//! 1e-3 (0.1 %) of each jitter value in f32.

use std::path::{Path, PathBuf};

use crate::backend::reference::ReferenceBackend;
use crate::backend::select::{select_backend, BackendKind};
use crate::backend::{Backend, BackendInfo, Precision};
use crate::error::{Error, Result};
use crate::mmc::pipeline::{from_scenario, CaseSpec, Study};
use crate::scenario::Scenario;
use crate::validate::{shorten, validate_study, validation_cases, Tolerances, Validation};

/// Arguments of `mmcsim validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Backend to check against the CPU reference: gpu, auto, or cpu (a self-check).
    #[arg(long, value_enum, default_value = "gpu")]
    pub backend: BackendKind,
    /// Arithmetic precision of the backend under test.
    #[arg(long, value_enum, default_value = "f64")]
    pub precision: Precision,
    /// Number of cases in the batch (case 0: the scenario's; case i scales its per-case parameters by 1 + 0.01 i).
    #[arg(long, default_value_t = 1)]
    pub cases: usize,
    /// Simulated time, s, instead of the scenario's (windows longer than it are clamped to it).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Integration step, s, instead of the scenario's (must divide the ACS period).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Exit with status 1 if a difference exceeds the precision's tolerance (f64: 1e-9; f32: 1e-4 history, 1e-3 jitter).
    #[arg(long)]
    pub check: bool,
    /// Tolerance on the LOS history differences (relative to each signal's range); implies --check.
    #[arg(long)]
    pub tolerance_history: Option<f64>,
    /// Tolerance on the relative jitter differences; implies --check.
    #[arg(long)]
    pub tolerance_jitter: Option<f64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads of the CPU reference (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The per-case parameters shown in the report.
fn case_params(study: &Study, case: &CaseSpec) -> serde_json::Value {
    let flexible: Vec<f64> = case
        .predictor_modes
        .iter()
        .filter(|&&m| study.truth.omega[m] > 0.0 && !study.locked.contains(&m))
        .map(|m| {
            case.predictor_frequency_factor
                .get(m)
                .copied()
                .unwrap_or(1.0)
        })
        .collect();
    serde_json::json!({
        "compensation": case.compensation,
        "predictor_modes": case.predictor_modes.len(),
        "predictor_frequency_factor_mean": if flexible.is_empty() { 1.0 } else { flexible.iter().sum::<f64>() / flexible.len() as f64 },
        "truth_damping": case.truth_damping,
        "lag_rate": case.lag_rate,
        "inertia_factor": case.inertia_factor,
        "assumed_inertia_factor": case.assumed_inertia_factor,
    })
}

/// One JSON object with the report (the fields `--json` prints).
#[allow(clippy::too_many_arguments)]
pub fn report_json(
    scenario: &Path,
    study: &Study,
    cases: &[CaseSpec],
    reference: &BackendInfo,
    info: &BackendInfo,
    v: &Validation,
    tolerances: Option<Tolerances>,
) -> serde_json::Value {
    let c = &v.comparison;
    let pass = tolerances
        .map(|t| c.max_rel_diff_history <= t.history && c.max_rel_diff_jitter <= t.jitter);
    serde_json::json!({
        "scenario": scenario.display().to_string(),
        "name": study.name,
        "backend": info.backend,
        "precision": info.precision,
        "adapter": info.device,
        "reference": reference,
        "cases": cases.len(),
        "dt_s": study.dt,
        "steps": study.steps,
        "duration_s": study.steps as f64 * study.dt,
        "max_rel_diff_history": c.max_rel_diff_history,
        "max_rel_diff_history_all_channels": c.max_rel_diff_history_all,
        "max_rel_diff_jitter": c.max_rel_diff_jitter,
        "tolerances": tolerances,
        "pass": pass,
        "reference_s": v.cpu_s,
        "backend_s": v.other_s,
        "per_case": c.cases.iter().zip(cases).map(|(d, case)| {
            let mut o = serde_json::to_value(d).expect("serialisable");
            o["params"] = case_params(study, case);
            o
        }).collect::<Vec<_>>(),
    })
}

/// The report as a table.
pub fn report_table(
    study: &Study,
    cases: &[CaseSpec],
    reference: &BackendInfo,
    info: &BackendInfo,
    v: &Validation,
    tolerances: Option<Tolerances>,
) -> String {
    let c = &v.comparison;
    let mut s = format!(
        "{}\nvalidate: {} ({}, {}) against the CPU reference ({}), {} case(s), {} steps of {} s\n",
        study.name,
        info.backend,
        info.precision,
        info.device,
        reference.device,
        cases.len(),
        study.steps,
        study.dt
    );
    s += &format!(
        "{:>4} {:>9} {:>9} {:>8} {:>8}  {:>12} {:>12} {:>12}\n",
        "case", "freq", "damping", "lag", "inertia", "LOS hist", "all hist", "jitter"
    );
    for (d, case) in c.cases.iter().zip(cases) {
        let p = case_params(study, case);
        let num = |k: &str| p[k].as_f64().map_or("-".to_string(), |x| format!("{x:.4}"));
        s += &format!(
            "{:>4} {:>9} {:>9} {:>8} {:>8}  {:>12.3e} {:>12.3e} {:>12.3e}\n",
            d.case,
            num("predictor_frequency_factor_mean"),
            p["truth_damping"]
                .as_f64()
                .map_or("model".into(), |x| format!("{x:.5}")),
            num("lag_rate"),
            num("inertia_factor"),
            d.max_rel_diff_history,
            d.max_rel_diff_history_all,
            d.max_rel_diff_jitter
        );
    }
    s += &format!(
        "largest difference: LOS history {:.3e} of the signal's range, every channel {:.3e}, jitter {:.3e} (relative)\n",
        c.max_rel_diff_history, c.max_rel_diff_history_all, c.max_rel_diff_jitter
    );
    if let Some(t) = tolerances {
        let ok = c.max_rel_diff_history <= t.history && c.max_rel_diff_jitter <= t.jitter;
        s += &format!(
            "tolerances: history {:e}, jitter {:e}: {}\n",
            t.history,
            t.jitter,
            if ok { "PASS" } else { "FAIL" }
        );
    }
    s += &format!(
        "time: CPU reference {:.2} s, {} {:.2} s\n",
        v.cpu_s, info.backend, v.other_s
    );
    s
}

/// The tolerances asked for on the command line, if any.
fn tolerances(a: &ValidateArgs) -> Result<Option<Tolerances>> {
    for (name, v) in [
        ("--tolerance-history", a.tolerance_history),
        ("--tolerance-jitter", a.tolerance_jitter),
    ] {
        if let Some(x) = v {
            if !(x.is_finite() && x >= 0.0) {
                return Err(Error::input(
                    name,
                    format!("must be a number >= 0, got {x}"),
                ));
            }
        }
    }
    if !(a.check || a.tolerance_history.is_some() || a.tolerance_jitter.is_some()) {
        return Ok(None);
    }
    let d = Tolerances::for_precision(a.precision);
    Ok(Some(Tolerances {
        history: a.tolerance_history.unwrap_or(d.history),
        jitter: a.tolerance_jitter.unwrap_or(d.jitter),
    }))
}

/// `mmcsim validate`.
pub fn run(a: &ValidateArgs) -> Result<()> {
    if a.cases == 0 {
        return Err(Error::input("--cases", "must be at least 1"));
    }
    let tol = tolerances(a)?;
    let mut sc = Scenario::read(&a.scenario)?;
    shorten(&mut sc, &a.scenario, a.duration, a.dt)?;
    // The backend before the study: a missing adapter is reported before the model is loaded.
    let (backend, why) = select_backend(a.backend, a.precision, None)?;
    eprintln!("backend: {why}");
    let (study, base) = from_scenario(&sc, &a.scenario)?;
    let cases = validation_cases(&study, &base, a.cases);
    let reference = match a.threads {
        Some(t) => ReferenceBackend::with_threads(t),
        None => ReferenceBackend::new(),
    };
    let v = validate_study(&study, &cases, &reference, backend.as_ref())?;
    let (ref_info, info) = (reference.info(), backend.info());
    if a.json {
        let j = report_json(&a.scenario, &study, &cases, &ref_info, &info, &v, tol);
        println!("{}", serde_json::to_string(&j).expect("json"));
    } else {
        print!(
            "{}",
            report_table(&study, &cases, &ref_info, &info, &v, tol)
        );
    }
    if let Some(t) = tol {
        let c = &v.comparison;
        if c.max_rel_diff_history > t.history || c.max_rel_diff_jitter > t.jitter {
            return Err(Error::Numerical(format!(
                "validation failed: {} ({}) differs from the CPU reference by {:e} of a LOS signal's range \
                 (tolerance {:e}) and {:e} of a jitter value (tolerance {:e})",
                info.backend, info.precision, c.max_rel_diff_history, t.history, c.max_rel_diff_jitter, t.jitter
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parsed(args: &[&str]) -> ValidateArgs {
        use clap::Parser;
        let all = [&["mmcsim", "validate", "s.toml"][..], args].concat();
        match crate::cli::Cli::try_parse_from(all).unwrap().command {
            crate::cli::Command::Validate(a) => a,
            other => panic!("parsed as {other:?}"),
        }
    }

    #[test]
    fn tolerances_follow_the_precision_and_the_options() {
        // Report only, unless asked.
        assert_eq!(tolerances(&parsed(&[])).unwrap(), None);
        // --check: the precision's tolerances (the numbers).
        let f32 = Tolerances {
            history: 1e-4,
            jitter: 1e-3,
        };
        let f64 = Tolerances {
            history: 1e-9,
            jitter: 1e-9,
        };
        let t = tolerances(&parsed(&["--check", "--precision", "f32"])).unwrap();
        assert_eq!(t, Some(f32));
        assert_eq!(tolerances(&parsed(&["--check"])).unwrap(), Some(f64));
        // One tolerance given: it implies --check and the other keeps the precision's.
        let t = tolerances(&parsed(&["--tolerance-jitter", "0.5"])).unwrap();
        assert_eq!(
            t,
            Some(Tolerances {
                history: 1e-9,
                jitter: 0.5
            })
        );
        let e = tolerances(&parsed(&["--tolerance-history=-1"])).unwrap_err();
        assert!(e.to_string().starts_with("--tolerance-history"), "{e}");
    }
}
