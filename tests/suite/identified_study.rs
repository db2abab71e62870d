//! Issue 13, section 2: `[study.monte_carlo] predictors`, the nominal, identified and perfect
//! predictors on the same Monte Carlo truths, end to end through `mmcsim study` on a small cut
//! of the EOS model (its rigid and gimbal modes and modes 22 and 42), a 20 s MODIS-T record
//! and a 300 s identification experiment, so that each test runs in seconds.
//!
//! Independent truths: the `model` rows equal a `perturb = "truth"` study's and the `perfect`
//! rows a `perturb = "both"` study's, bit for bit; the `identified` rows equal the library's
//! identification of that case's truth run through the pipeline; the summary's P90 and ratios
//! equal a hand computation from `cases.csv`.

use crate::common::{mmcsim, ok, stderr};

use std::path::{Path, PathBuf};

use mmcsim::backend::{CpuBackend, Precision};
use mmcsim::io::model_files::{load_model, save_model};
use mmcsim::study::definition::{identification_noise_seed, PredictorKind};
use mmcsim::study::Plan;

/// The EOS model cut to its rigid-body and gimbal modes (1-17) and modes 22 and 42 (the
/// array modes MODIS-T excites most), saved in `dir`; mode 22 is mode 18 of the cut.
fn small_eos(dir: &Path) -> PathBuf {
    let eos = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/model");
    let loaded = load_model(&eos).unwrap();
    let m = &loaded.model;
    assert!((0..17).all(|i| m.omega[i] == 0.0) && m.omega[17] > 0.0);
    let keep: Vec<usize> = (0..17).chain([21, 41]).collect();
    let sub = m.subset(&keep);
    let mut meta = loaded.metadata.clone();
    if let Some(list) = meta.get("gimbal_modes").and_then(|v| v.as_array()).cloned() {
        let renumbered: Vec<toml::Value> = list
            .iter()
            .filter_map(|v| v.as_integer())
            .filter_map(|i| keep.iter().position(|&k| k + 1 == i as usize))
            .map(|p| toml::Value::Integer(p as i64 + 1))
            .collect();
        meta.insert("gimbal_modes".into(), toml::Value::Array(renumbered));
    }
    let out = dir.join("small_model");
    save_model(&sub, &meta, &out).unwrap();
    out
}

/// The scenario table: MODIS-T on the small model, 20 s, ACS, MMC with predictor rigid+22
/// (mode 18 of the cut) and, unless `identification` is false, the experiment: 300 s of PRBS
/// on the MODIS-T torque, five sensors at 10 Hz with FOG-class noise.
fn scenario(model: &Path, identification: bool) -> String {
    let mut s = format!(
        "[scenario]\nmodel = {:?}\ndt = 0.005\nduration = 20.0\nwindows = [1.0, 9.0]\n\n\
         [[scenario.disturbances]]\ninput = \"modis_t_roll_torque\"\n\
         profile = {{ type = \"modis_t\", inertia_kg_m2 = 1.648659, accel_s = 0.5 }}\n\n\
         [scenario.acs]\n\n[scenario.mmc]\ncompensation = \"mmc\"\npredictor_modes = \"rigid+18\"\nlag_rate = 5.0\n",
        model.display().to_string()
    );
    if identification {
        s += "predictor = \"identified\"\n\n[scenario.mmc.identification]\nduration_s = 300.0\n\
              excitation = { type = \"prbs\", input = \"modis_t_roll_torque\", amplitude = 1.0, band_hz = [0.0, 0.5] }\n\
              band_hz = [0.0, 2.0]\nseed = 3\nmax_order = 12\n\n\
              [[scenario.mmc.identification.sensors]]\n\
              outputs = [\"navbase_roll\", \"navbase_pitch\", \"navbase_yaw\", \"ceres_base_roll\", \"ceres_base_yaw\"]\n\
              noise_density = 2.2e-7\nsample_rate_hz = 10.0\n";
    }
    s + "\n"
}

/// The Monte Carlo table: 4 random samples, flexible frequencies sigma 5 % per mode, damping
/// log-normal; `perturb` and `predictors` as given (`predictors` empty: left out).
fn monte_carlo(perturb: &str, predictors: &str) -> String {
    let p = if predictors.is_empty() {
        String::new()
    } else {
        format!("predictors = {predictors}\n")
    };
    format!(
        "[study]\nbootstrap = 100\n\n[study.monte_carlo]\nn = 4\nseed = 77\nsampling = \"random\"\n\
         perturb = \"{perturb}\"\n{p}\n\
         [[study.monte_carlo.parameter]]\nparameter = \"frequency_factor\"\nmodes = \"flexible\"\n\
         per_mode = true\ndistribution = \"normal\"\nmean = 1.0\nsigma = 0.05\n\n\
         [[study.monte_carlo.parameter]]\nparameter = \"damping\"\ndistribution = \"lognormal\"\n\
         median = 0.0015\nsigma = 0.3\n"
    )
}

const THREE: &str = r#"["model", "identified", "perfect"]"#;

fn write_study(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run_study(study: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "study",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&mmcsim(&args));
}

fn table(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (h, rows)
}

/// The rows of `predictor` with the predictor column (1) removed.
fn rows_of(rows: &[Vec<String>], predictor: &str) -> Vec<Vec<String>> {
    rows.iter()
        .filter(|r| r[1] == predictor)
        .map(|r| {
            let mut r = r.clone();
            r.remove(1);
            r
        })
        .collect()
}

/// The three predictors run on the same truths: the `model` rows are a `perturb = "truth"`
/// study's and the `perfect` rows a `perturb = "both"` study's, bit for bit (same parameter
/// draws, same jitter text); the `identified` rows are what the library gives for that case:
/// the experiment on the case's truth with its noise seed (`identification_noise_seed`),
/// then the pipeline, to the last bit. Every case's rows share one uncompensated twin.
#[test]
fn three_predictors_run_on_the_same_truths() {
    let d = tempfile::tempdir().unwrap();
    let model = small_eos(d.path());
    let three = write_study(
        d.path(),
        "three.toml",
        &(scenario(&model, true) + &monte_carlo("truth", THREE)),
    );
    let nominal = write_study(
        d.path(),
        "nominal.toml",
        &(scenario(&model, false) + &monte_carlo("truth", "")),
    );
    let both = write_study(
        d.path(),
        "both.toml",
        &(scenario(&model, false) + &monte_carlo("both", "")),
    );
    let (o3, on, ob) = (
        d.path().join("o3"),
        d.path().join("on"),
        d.path().join("ob"),
    );
    run_study(&three, &o3, &["--batch", "3"]);
    run_study(&nominal, &on, &[]);
    run_study(&both, &ob, &[]);
    let (h3, r3) = table(&o3.join("cases.csv"));
    let (hn, rn) = table(&on.join("cases.csv"));
    let (_, rb) = table(&ob.join("cases.csv"));
    assert_eq!(h3[..2], ["case".to_string(), "predictor".to_string()]);
    let mut h = h3.clone();
    h.remove(1);
    assert_eq!(h, hn, "the header less the predictor column");
    assert_eq!(r3.len(), 12, "4 cases x 3 predictors");
    for (k, r) in r3.iter().enumerate() {
        assert_eq!(r[0], (k / 3).to_string());
        assert_eq!(r[1], ["model", "identified", "perfect"][k % 3]);
    }
    assert_eq!(rows_of(&r3, "model"), rn);
    assert_eq!(rows_of(&r3, "perfect"), rb);
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    let (cu, cc) = (
        col("ceres_los_roll_uncompensated_1s"),
        col("ceres_los_roll_compensated_1s"),
    );
    let ident = rows_of(&r3, "identified");
    for (i, r) in ident.iter().enumerate() {
        assert_eq!(
            r[..cc],
            rn[i][..cc],
            "same truth draws and uncompensated twin"
        );
    }
    // The library's identification of case 1's truth and its MMC run.
    let plan = Plan::load(&three).unwrap();
    let cpu = CpuBackend::new(Precision::F64, None);
    let seed = plan.base.identification.as_ref().unwrap().seed;
    for i in [0u64, 3] {
        let mut spec = plan
            .predictor_case(i, PredictorKind::Identified)
            .unwrap()
            .spec;
        let (m, _) = plan
            .base
            .identified_predictor_seeded(&spec, &cpu, identification_noise_seed(seed, i))
            .unwrap();
        spec.identified = Some(std::sync::Arc::new(m));
        let out = plan.base.run(&cpu, &[spec], None).unwrap();
        for (a, axis) in ["ceres_los_roll", "ceres_los_yaw"].iter().enumerate() {
            for (w, win) in ["1", "9"].iter().enumerate() {
                let c = col(&format!("{axis}_compensated_{win}s"));
                let v: f64 = ident[i as usize][c].parse().unwrap();
                assert_eq!(
                    v.to_bits(),
                    out[0].jitter[a][w].peak_to_peak.to_bits(),
                    "case {i} {axis} {win} s"
                );
            }
        }
    }
    // The identified predictor does something: it differs from both others somewhere.
    let differs = |o: &[Vec<String>]| ident.iter().zip(o).any(|(a, b)| a[cc] != b[cc]);
    assert!(differs(&rn) && differs(&rb));
    assert!(ident.iter().all(|r| r[cu].parse::<f64>().unwrap() > 0.0));
    assert!(o3.join("cdf_predictors_ceres_los_roll_1s.svg").exists());
}

/// Sharded runs of a predictor study merge into exactly the unsharded run, and a run with a
/// chunk lost resumes into it (the predictor column and three rows per case included); the
/// definition hash covers `predictors`: the directory of the same study without them is
/// refused on resume.
#[test]
fn predictor_study_shards_merge_and_resume_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let model = small_eos(d.path());
    let st = write_study(
        d.path(),
        "s.toml",
        &(scenario(&model, true) + &monte_carlo("truth", r#"["identified", "perfect"]"#)),
    );
    let full = d.path().join("full");
    run_study(&st, &full, &["--batch", "1"]);
    let mut shards = Vec::new();
    for k in 1..=3 {
        let o = d.path().join(format!("shard{k}"));
        run_study(&st, &o, &["--shard", &format!("{k}/3")]);
        shards.push(o);
    }
    let merged = d.path().join("merged");
    let mut args = vec!["merge"];
    let names: Vec<String> = shards.iter().map(|p| p.display().to_string()).collect();
    args.extend(names.iter().map(|s| s.as_str()));
    args.extend(["--out", merged.to_str().unwrap()]);
    ok(&mmcsim(&args));
    for f in ["cases.csv", "summary.json", "summary.txt"] {
        assert_eq!(
            std::fs::read(full.join(f)).unwrap(),
            std::fs::read(merged.join(f)).unwrap(),
            "{f}"
        );
    }
    // Resume after losing a chunk and the outputs.
    let resumed = d.path().join("resumed");
    std::fs::create_dir_all(resumed.join("chunks")).unwrap();
    std::fs::copy(full.join("study.json"), resumed.join("study.json")).unwrap();
    for e in std::fs::read_dir(full.join("chunks")).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.contains("0000000002-") {
            std::fs::copy(e.path(), resumed.join("chunks").join(&name)).unwrap();
        }
    }
    run_study(&st, &resumed, &["--batch", "1", "--resume"]);
    for f in ["cases.csv", "summary.json"] {
        assert_eq!(
            std::fs::read(full.join(f)).unwrap(),
            std::fs::read(resumed.join(f)).unwrap(),
            "{f}"
        );
    }
    let plain = write_study(
        d.path(),
        "s.toml",
        &(scenario(&model, true) + &monte_carlo("truth", "")),
    );
    let o = mmcsim(&[
        "study",
        plain.to_str().unwrap(),
        "--out",
        full.to_str().unwrap(),
        "--resume",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("different study definition"));
}

/// Bad `predictors` input: one line naming the study file and the field, exit 2, no output
/// directory.
#[test]
fn bad_predictors_are_one_line_errors_naming_the_field() {
    let d = tempfile::tempdir().unwrap();
    let model = small_eos(d.path());
    let cases = [
        // "identified" on a scenario without [mmc.identification].
        (
            scenario(&model, false) + &monte_carlo("truth", r#"["model", "identified"]"#),
            "study.monte_carlo.predictors[1]",
            "[mmc.identification]",
        ),
        (
            scenario(&model, true) + &monte_carlo("truth", r#"["perfect", "perfect"]"#),
            "study.monte_carlo.predictors[1]",
            "listed twice",
        ),
        (
            scenario(&model, true) + &monte_carlo("both", r#"["model"]"#),
            "study.monte_carlo.parameter[0].model",
            "perturb the truth",
        ),
        (
            scenario(&model, true) + &monte_carlo("truth", r#"["nominal"]"#),
            "bad.toml",
            "nominal",
        ),
    ];
    for (text, field, what) in cases {
        let st = write_study(d.path(), "bad.toml", &text);
        let out = d.path().join("never");
        let o = mmcsim(&[
            "study",
            st.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        let line = err
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_else(|| panic!("no error line: {err}"));
        for n in ["bad.toml", field, what] {
            assert!(line.contains(n), "`{n}` missing from: {line}");
        }
        assert!(!out.exists(), "{} was written", out.display());
    }
}

/// Linear-interpolation percentile of sorted values (the usual `(n - 1) p` definition).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The summary's per-predictor P90 and its ratios identified/perfect and model/identified
/// equal a hand computation from `cases.csv` (to 1e-12 relative: the table's numbers are
/// the shortest round-trip text, the summary's JSON parse is within an ulp or two);
/// `--require` reports each predictor's probability.
#[test]
fn summary_ratios_match_a_hand_computation_from_cases_csv() {
    let d = tempfile::tempdir().unwrap();
    let model = small_eos(d.path());
    let st = write_study(
        d.path(),
        "s.toml",
        &(scenario(&model, true) + &monte_carlo("truth", THREE)),
    );
    let out = d.path().join("o");
    run_study(&st, &out, &["--require", "ceres_los_roll@1<1e9"]);
    let (h, rows) = table(&out.join("cases.csv"));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let metric = "ceres_los_roll_compensated_1s";
    let c = h.iter().position(|x| x == metric).unwrap();
    let p90 = |pred: &str| {
        let mut v: Vec<f64> = rows
            .iter()
            .filter(|r| r[1] == pred)
            .map(|r| r[c].parse().unwrap())
            .collect();
        v.sort_by(f64::total_cmp);
        assert_eq!(v.len(), 4);
        percentile(&v, 0.9)
    };
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
    let preds = s["predictors"].as_array().unwrap();
    assert_eq!(preds.len(), 3);
    for p in preds {
        let name = p["predictor"].as_str().unwrap();
        let m = p["summary"]["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["metric"] == metric)
            .unwrap();
        let got = m["p90"]["value"].as_f64().unwrap();
        assert!(close(got, p90(name)), "{name}: {got} vs {}", p90(name));
        let r = &p["summary"]["requirements"][0];
        assert_eq!((r["met"].as_u64(), r["n"].as_u64()), (Some(4), Some(4)));
    }
    let r = s["p90_ratios"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["metric"] == metric)
        .unwrap();
    let ip = r["identified_over_perfect"].as_f64().unwrap();
    let mi = r["model_over_identified"].as_f64().unwrap();
    assert!(close(ip, p90("identified") / p90("perfect")), "{ip}");
    assert!(close(mi, p90("model") / p90("identified")), "{mi}");
    let text = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    assert!(text.contains("=== PREDICTOR identified ===") && text.contains("P90 RATIOS"));
}

/// A batch of more study-level groups than the runner caches studies (8): nine cases, each
/// its own ACS design (`acs_bandwidth_hz` drawn), identified in one batch of 9, give the rows
/// of the same study run one case a batch (where no batch holds two groups), bit for bit. The
/// batch of 9 once lost its first groups' studies to the cache's eviction before its parallel
/// experiments read them (a panic).
#[test]
fn a_batch_of_more_groups_than_the_cache_holds_identifies_every_case() {
    let d = tempfile::tempdir().unwrap();
    let model = small_eos(d.path());
    let mc =
        "[study]\nbootstrap = 10\n\n[study.monte_carlo]\nn = 9\nseed = 5\nsampling = \"random\"\n\
              perturb = \"truth\"\npredictors = [\"identified\"]\n\n\
              [[study.monte_carlo.parameter]]\nparameter = \"acs_bandwidth_hz\"\n\
              distribution = \"uniform\"\nlower = 0.02\nupper = 0.04\n";
    let study = write_study(d.path(), "groups.toml", &(scenario(&model, true) + mc));
    let (wide, one) = (d.path().join("wide"), d.path().join("one"));
    run_study(&study, &wide, &["--batch", "9"]);
    run_study(&study, &one, &["--batch", "1"]);
    let (hw, rw) = table(&wide.join("cases.csv"));
    let (ho, ro) = table(&one.join("cases.csv"));
    assert_eq!(hw, ho);
    assert_eq!(rw.len(), 9);
    assert_eq!(rw, ro);
}
