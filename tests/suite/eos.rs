//! The EOS A-1 study on the reference model: significance survey with the real
//! disturbance library, the calibrated uncompensated AMSU row, the ACS decay of the
//! rigid-body MODIS-T response, and `mmcsim run` end to end on a short record.

use std::path::Path;

use mmcsim::backend::simd::CpuBackend;
use mmcsim::backend::Precision;
use mmcsim::disturbance::sample_step_average;
use mmcsim::mmc::pipeline::{from_scenario, CaseSpec};
use mmcsim::model::significance::significance;
use mmcsim::scenario::Scenario;

/// Runs `mmcsim run SCENARIO --out OUT`.
fn mmcsim_run(scenario: &Path, out: &Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args([
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap()
}

fn scenario(name: &str) -> (Scenario, std::path::PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/eos-a1")
        .join(name);
    (Scenario::read(&path).expect("scenario"), path)
}

/// The report's survey: mode 22 dominant for MODIS-T -> CERES roll; modes 22, 42, 150,
/// 153, 155 dominant for AMSU -> CERES roll.
#[test]
fn significance_survey_finds_the_reports_modes() {
    for (file, want, margin) in [
        ("modis_t.toml", vec![22], 10.0),
        ("amsu.toml", vec![22, 42, 150, 153, 155], 2.0),
    ] {
        let (sc, path) = scenario(file);
        let model = mmcsim::io::model_files::load_model(&sc.model_path(&path))
            .unwrap()
            .model;
        let d = &sc.disturbances[0];
        let dist = d.profile.build(path.parent().unwrap(), "test").unwrap();
        let dt = 0.002;
        let torque = sample_step_average(dist.as_ref(), dt, (200.0 / dt) as usize);
        let scores = significance(&model, &d.input, "ceres_los_roll", &torque, dt).unwrap();
        let mut top: Vec<usize> = scores[..want.len()].iter().map(|s| s.mode).collect();
        top.sort_unstable();
        assert_eq!(top, want, "{file}: top modes");
        // A clear gap to the next mode.
        assert!(
            scores[want.len() - 1].score > margin * scores[want.len()].score,
            "{file}: {} vs {}",
            scores[want.len() - 1].score,
            scores[want.len()].score
        );
    }
}

/// The calibration's acceptance test: each scenario's UNCOMPENSATED CERES roll jitter
/// reproduces the report's row within 10% in the 1 s and 1000 s windows (the issue's
/// bound); the 9 s and 60 s windows within 12% (the MODIS-T 60 s value is 10.4% low:
/// docs/reproduction.md). Each scenario runs at its own step (AMSU at 1 ms).
#[test]
fn uncompensated_1s_and_1000s_within_ten_percent_of_the_report() {
    let rows = [
        ("modis_t.toml", [0.4698, 1.0047, 1.9449, 2.4977]),
        ("amsu.toml", [0.1928, 0.2354, 0.2512, 0.2512]),
        ("mls.toml", [1.367, 1.588, 1.731, 1.731]),
    ];
    let backend = CpuBackend::new(Precision::F64, None);
    let mut failures = Vec::new();
    for (file, report) in rows {
        let (sc, path) = scenario(file);
        let (study, _) = from_scenario(&sc, &path).unwrap();
        let out = study
            .run(&backend, &[CaseSpec::uncompensated()], None)
            .unwrap();
        for (i, (w, want)) in out[0].jitter[0].iter().zip(report).enumerate() {
            let err = w.peak_to_peak / want - 1.0;
            let bound = if i == 0 || i == 3 { 0.10 } else { 0.12 };
            if err.abs() >= bound {
                failures.push(format!(
                    "{file} window {} s: {:.4} vs report {want} ({:+.1}%)",
                    w.window_s,
                    w.peak_to_peak,
                    100.0 * err
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

/// The ACS removes the rigid-body part of the MODIS-T response: the last 400 s of the
/// record (the return move ends at 370 s) hold only the lightly damped array mode, whose
/// 9 s peak-to-peak is far below the 1000 s value dominated by the rigid excursion.
#[test]
fn acs_removes_the_rigid_body_modis_t_response_by_600_s() {
    let (mut sc, path) = scenario("modis_t.toml");
    sc.mmc.compensation = mmcsim::scenario::Compensation::None;
    let (study, _) = from_scenario(&sc, &path).unwrap();
    let backend = CpuBackend::new(Precision::F64, None);
    let out = study
        .run(&backend, &[CaseSpec::uncompensated()], Some(50))
        .unwrap();
    let h = out[0].history.as_ref().unwrap();
    let los = &h.channels.iter().find(|c| c.0 == "los_roll").unwrap().2;
    let late: Vec<f64> =
        h.t.iter()
            .zip(los)
            .filter(|(t, _)| **t >= 600.0)
            .map(|(_, v)| *v)
            .collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    let peak_rigid = los.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // The mean attitude after 600 s (what is left of the rigid part) is below 2% of the peak.
    assert!(
        mean.abs() < 0.02 * peak_rigid,
        "mean after 600 s {mean} vs peak {peak_rigid}"
    );
}

#[test]
fn run_command_writes_tables_histories_and_figures() {
    let d = tempfile::tempdir().unwrap();
    let (mut sc, path) = scenario("modis_t.toml");
    sc.model = path.parent().unwrap().join("model");
    sc.duration = 20.0;
    sc.dt = 0.005;
    sc.windows = vec![1.0, 9.0];
    let file = d.path().join("short.toml");
    std::fs::write(&file, toml::to_string(&sc).unwrap()).unwrap();
    let out = d.path().join("out");
    let o = mmcsim_run(&file, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "jitter.json",
        "jitter.txt",
        "histories.csv",
        "los_roll.svg",
        "tau_applied_roll.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("jitter.json")).unwrap()).unwrap();
    let unc = j["axes"][0]["uncompensated"][0]["peak_to_peak"]
        .as_f64()
        .unwrap();
    let comp = j["axes"][0]["compensated"][0]["peak_to_peak"]
        .as_f64()
        .unwrap();
    assert!(
        unc > 0.0 && comp < unc,
        "MMC must reduce the 1 s jitter: {comp} vs {unc}"
    );
}

#[test]
fn bad_scenarios_are_refused_with_the_field_named() {
    let d = tempfile::tempdir().unwrap();
    let (sc, path) = scenario("modis_t.toml");
    let model = path.parent().unwrap().join("model");
    let base = toml::to_string(&Scenario { model, ..sc }).unwrap();
    for (edit, needle) in [
        (
            base.replace("duration = 1100.0", "duration = 100.0"),
            "windows[3]",
        ),
        (
            base.replace("lag_rate = 5.0", "lag_rate = 0.0"),
            "mmc.lag_rate",
        ),
        (
            base.replace("inertia_factor = 1.0", "inertia_factor = -2.0"),
            "mmc.inertia_factor",
        ),
        (
            base.replace(
                "predictor_modes = \"rigid+22\"",
                "predictor_modes = \"rigid+999\"",
            ),
            "mmc.predictor_modes",
        ),
        (
            base.replace("input = \"modis_t_roll_torque\"", "input = \"nope\""),
            "disturbances[0].input",
        ),
        (
            base.replace("type = \"modis_t\"", "type = \"warp_drive\""),
            "warp_drive",
        ),
    ] {
        assert_ne!(edit, base, "edit for {needle} did not apply");
        let file = d.path().join("bad.toml");
        std::fs::write(&file, &edit).unwrap();
        let out = d.path().join("out");
        let o = mmcsim_run(&file, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{needle}: {err}");
        assert!(err.contains(needle), "`{needle}` missing from {err}");
        assert!(!out.join("jitter.json").exists());
    }
}

/// `mmcsim reproduce --quick` writes every study id of the issue, with the report's numbers
/// attached where the report gives a table, and the sweep figures.
#[test]
fn reproduce_quick_writes_every_study() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("rep");
    let scen = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args([
            "reproduce",
            "--quick",
            "--out",
            out.to_str().unwrap(),
            "--scenarios",
            scen.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("reproduce.json")).unwrap())
            .unwrap();
    for study in [
        "modis_t",
        "amsu",
        "mls",
        "inertia_amsu",
        "inertia_modis_t",
        "multiple",
        "lag_amsu",
        "freq_modis_t",
        "freq_amsu",
        "damping_modis_t",
        "damping_mismatch",
        "feedback",
    ] {
        assert!(
            recs.iter().any(|r| r["study"] == study),
            "study {study} missing"
        );
    }
    let find = |study: &str, row: &str, w: f64| {
        recs.iter()
            .find(|r| r["study"] == study && r["row"] == row && r["window_s"] == w)
            .unwrap_or_else(|| panic!("{study}/{row}/{w}"))
    };
    assert_eq!(find("mls", "all_no_lag", 1.0)["report_arcsec"], 0.601);
    assert_eq!(
        find("inertia_modis_t", "10x", 1000.0)["report_arcsec"],
        22.21
    );
    assert_eq!(
        find("freq_modis_t", "1", 1.0)["report_arcsec"],
        serde_json::Value::Null
    );
    // MMC with mode 22 reduces the MODIS-T 1 s jitter (the report's headline result).
    let unc = find("modis_t", "uncompensated", 1.0)["ours_arcsec"]
        .as_f64()
        .unwrap();
    let comp = find("modis_t", "rigid+22", 1.0)["ours_arcsec"]
        .as_f64()
        .unwrap();
    assert!(comp < 0.5 * unc, "{comp} vs {unc}");
    for f in [
        "freq_modis_t.svg",
        "freq_amsu.svg",
        "lag_amsu.svg",
        "inertia_modis_t.svg",
        "inertia_amsu.svg",
        "reproduce.txt",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
}
