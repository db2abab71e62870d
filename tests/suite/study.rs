//! `mmcsim study` and `mmcsim merge` end to end on the EOS A-1 model with short records
//! (30 s at dt = 5 ms, windows 1 s and 9 s): sharded runs merge into exactly the unsharded
//! result, a killed run resumes into exactly the uninterrupted result, the compensated case
//! of a sweep equals `mmcsim run`, and bad input is a one-line error with exit status 2 that
//! overwrites nothing.

use crate::common::{mmcsim, ok, stderr};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The head of a study file on a shipped EOS scenario with a short record.
fn head(scenario: &str) -> String {
    format!(
        "scenario = {:?}\ndt = 0.005\nduration = 30.0\nwindows = [1.0, 9.0]\n\n",
        repo()
            .join("scenarios/eos-a1")
            .join(scenario)
            .display()
            .to_string()
    )
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Asserts a clean user error: exit 2, one line on stderr (after the informational lines
/// the command may print first) containing every `needle`, no panic.
fn assert_user_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("error: "))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    for n in needles {
        assert!(line.contains(n), "`{n}` missing from: {line}");
    }
}

const SWEEP_2D: &str = r#"
name = "frequency x assumed inertia"
[[study.sweep]]
parameter = "predictor_frequency_factor"
modes = "22"
values = [0.95, 1.0, 1.05]

[[study.sweep]]
parameter = "assumed_inertia_factor"
values = [1.0, 2.0]
"#;

const MONTE_CARLO: &str = r#"
name = "knowledge error"
[study]
bootstrap = 200

[study.monte_carlo]
n = 6
seed = 2024
sampling = "lhs"
perturb = "truth"
sensitivity = "rank"

[[study.monte_carlo.parameter]]
parameter = "frequency_factor"
modes = "22,42"
per_mode = true
distribution = "normal"
mean = 1.0
sigma = 0.05

[[study.monte_carlo.parameter]]
parameter = "damping"
distribution = "lognormal"
median = 0.0015
sigma = 0.3
"#;

/// Runs `study` unsharded (batch 1: one chunk per case) and in three shards with the default
/// batch, merges, and compares `cases.csv` and `summary.json` byte for byte.
fn shards_merge_to_the_unsharded_run(body: &str) {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    write(&st, &(head("modis_t.toml") + body));
    let s = st.to_str().unwrap();
    let full = d.path().join("full");
    ok(&mmcsim(&[
        "study",
        s,
        "--out",
        full.to_str().unwrap(),
        "--batch",
        "1",
        "--require",
        "ceres_los_roll@1<0.03",
    ]));
    let mut dirs = Vec::new();
    for k in 1..=3 {
        let o = d.path().join(format!("shard{k}"));
        ok(&mmcsim(&[
            "study",
            s,
            "--out",
            o.to_str().unwrap(),
            "--shard",
            &format!("{k}/3"),
        ]));
        dirs.push(o.to_str().unwrap().to_string());
    }
    let merged = d.path().join("merged");
    let mut args = vec!["merge"];
    // Out of order on purpose: merge sorts the shards by their cases.
    args.extend([dirs[2].as_str(), dirs[0].as_str(), dirs[1].as_str()]);
    args.extend([
        "--out",
        merged.to_str().unwrap(),
        "--require",
        "ceres_los_roll@1<0.03",
    ]);
    ok(&mmcsim(&args));
    for f in ["cases.csv", "summary.json", "summary.txt"] {
        assert!(
            read(&full.join(f)) == read(&merged.join(f)),
            "{f} of the merged shards differs from the unsharded run"
        );
    }
    // The unsharded run had one chunk per case; every shard holds 2 of the 6 cases.
    assert_eq!(std::fs::read_dir(full.join("chunks")).unwrap().count(), 6);
    let csv = String::from_utf8(read(&merged.join("cases.csv"))).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 6);
    for (i, r) in rows.iter().enumerate() {
        assert!(r.starts_with(&format!("{i},")), "row {i}: {r}");
    }
    // Merging an incomplete set of shards is an error.
    let o = mmcsim(&[
        "merge",
        &dirs[0],
        &dirs[2],
        "--out",
        d.path().join("m2").to_str().unwrap(),
    ]);
    assert_user_error(&o, &["are in no directory given"]);
}

#[test]
fn sweep_shards_merge_bit_for_bit() {
    shards_merge_to_the_unsharded_run(SWEEP_2D);
}

#[test]
fn monte_carlo_shards_merge_bit_for_bit() {
    shards_merge_to_the_unsharded_run(MONTE_CARLO);
}

/// Reads a CSV into header and rows.
fn table(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = String::from_utf8(read(path)).unwrap();
    let mut lines = text.lines();
    let h = lines.next().unwrap().split(',').map(String::from).collect();
    (
        h,
        lines
            .map(|l| l.split(',').map(String::from).collect())
            .collect(),
    )
}

#[test]
fn sweep_point_equals_mmcsim_run_and_the_grid_is_in_order() {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    write(&st, &(head("modis_t.toml") + SWEEP_2D));
    let out = d.path().join("o");
    ok(&mmcsim(&[
        "study",
        st.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let (h, rows) = table(&out.join("cases.csv"));
    assert_eq!(
        &h[..3],
        [
            "case",
            "predictor_frequency_factor[22]",
            "assumed_inertia_factor"
        ]
    );
    // Last axis fastest.
    let grid: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r[1].as_str(), r[2].as_str()))
        .collect();
    assert_eq!(
        grid,
        [
            ("0.95", "1"),
            ("0.95", "2"),
            ("1", "1"),
            ("1", "2"),
            ("1.05", "1"),
            ("1.05", "2")
        ]
    );
    // The same case through `mmcsim run`: the scenario with the short record.
    let sc = d.path().join("sc.toml");
    let text = std::fs::read_to_string(repo().join("scenarios/eos-a1/modis_t.toml")).unwrap();
    let mut base: toml::Table = text.parse().unwrap();
    let model = repo().join("scenarios/eos-a1/model");
    base.insert("model".into(), model.display().to_string().into());
    base.insert("dt".into(), 0.005.into());
    base.insert("duration".into(), 30.0.into());
    base.insert("windows".into(), vec![1.0, 9.0].into());
    let base = toml::to_string(&base).unwrap();
    write(&sc, &base);
    let run = d.path().join("run");
    ok(&mmcsim(&[
        "run",
        sc.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--history-every",
        "1000",
    ]));
    let j: serde_json::Value = serde_json::from_slice(&read(&run.join("jitter.json"))).unwrap();
    let col = |name: &str| h.iter().position(|c| c == name).unwrap();
    for (a, axis) in ["ceres_los_roll", "ceres_los_yaw"].iter().enumerate() {
        for (w, win) in ["1", "9"].iter().enumerate() {
            let unc = j["axes"][a]["uncompensated"][w]["peak_to_peak"]
                .as_f64()
                .unwrap();
            let comp = j["axes"][a]["compensated"][w]["peak_to_peak"]
                .as_f64()
                .unwrap();
            let cu = col(&format!("{axis}_uncompensated_{win}s"));
            let cc = col(&format!("{axis}_compensated_{win}s"));
            // Row 2 is (1.0, 1.0): the scenario itself. Same pipeline, a different batch:
            // the CPU backend's cases are independent, so the numbers agree to the last bit,
            // but serde_json's default float parser is not correctly rounded (up to 1 ulp
            // off), hence 2 ulp of tolerance on the JSON side.
            let same = |a: f64, b: f64| (a - b).abs() <= 4.5e-16 * b.abs();
            let (su, sc) = (
                rows[2][cu].parse::<f64>().unwrap(),
                rows[2][cc].parse::<f64>().unwrap(),
            );
            assert!(same(su, unc), "{axis} {win} s: {su} vs {unc}");
            assert!(same(sc, comp), "{axis} {win} s: {sc} vs {comp}");
            // The uncompensated twin does not depend on the predictor or the assumed inertia.
            for r in &rows {
                assert_eq!(r[cu], rows[2][cu]);
            }
            // Reduction = uncompensated / compensated.
            let red: f64 = rows[2][col(&format!("{axis}_reduction_{win}s"))]
                .parse()
                .unwrap();
            assert_eq!(red, su / sc);
        }
    }
    // A frequency error costs jitter: the exact predictor beats +-5 % on the roll axis.
    let c = col("ceres_los_roll_compensated_1s");
    let v = |i: usize| rows[i][c].parse::<f64>().unwrap();
    assert!(v(2) < v(0) && v(2) < v(4), "{} {} {}", v(0), v(2), v(4));
    // Sweep figures exist.
    assert!(out.join("sweep_ceres_los_roll_1s.svg").exists());
}

#[test]
fn killed_run_resumes_to_the_uninterrupted_result() {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    let body = r#"
[[study.sweep]]
parameter = "predictor_frequency_factor"
modes = "22"
start = 0.95
stop = 1.05
count = 10
"#;
    write(&st, &(head("modis_t.toml") + body));
    let s = st.to_str().unwrap();
    let full = d.path().join("full");
    ok(&mmcsim(&["study", s, "--out", full.to_str().unwrap()]));
    // One chunk per case; kill as soon as the first chunk file appears.
    let part = d.path().join("part");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args(["study", s, "--out", part.to_str().unwrap(), "--batch", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let chunks = part.join("chunks");
    let count = || {
        std::fs::read_dir(&chunks)
            .map(|d| {
                d.filter(|e| {
                    e.as_ref()
                        .map(|e| !e.file_name().to_string_lossy().ends_with(".partial"))
                        .unwrap_or(false)
                })
                .count()
            })
            .unwrap_or(0)
    };
    let t0 = Instant::now();
    while count() == 0 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no chunk appeared");
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().ok();
    child.wait().unwrap();
    let done = count();
    // The kill landed mid-run: some chunks, not all, no assembled results.
    assert!((1..10).contains(&done), "{done} chunks at the kill");
    assert!(!part.join("cases.csv").exists());
    let kept: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(&chunks)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| !p.to_string_lossy().ends_with(".partial"))
        .map(|p| {
            let b = read(&p);
            (p, b)
        })
        .collect();
    // Without --resume the directory is refused and left alone.
    let o = mmcsim(&["study", s, "--out", part.to_str().unwrap()]);
    assert_user_error(&o, &["--resume"]);
    let o = mmcsim(&["study", s, "--out", part.to_str().unwrap(), "--resume"]);
    ok(&o);
    assert!(
        stderr(&o).contains(&format!("{} of 10 cases computed", 10 - done)),
        "{}",
        stderr(&o)
    );
    // Finished chunks were not recomputed (same bytes), and the result is the uninterrupted one.
    for (p, b) in &kept {
        assert!(read(p) == *b, "{} changed", p.display());
    }
    for f in ["cases.csv", "summary.json"] {
        assert!(
            read(&full.join(f)) == read(&part.join(f)),
            "{f} differs after resume"
        );
    }
    // A resume of a finished run computes nothing and changes nothing.
    let before = read(&part.join("cases.csv"));
    let o = mmcsim(&["study", s, "--out", part.to_str().unwrap(), "--resume"]);
    ok(&o);
    assert!(stderr(&o).contains("0 of 10 cases computed"));
    assert!(read(&part.join("cases.csv")) == before);
    // A resume against a changed definition is refused; nothing is touched.
    let study_json = read(&part.join("study.json"));
    write(
        &st,
        &(head("modis_t.toml") + &body.replace("count = 10", "count = 11")),
    );
    let o = mmcsim(&["study", s, "--out", part.to_str().unwrap(), "--resume"]);
    assert_user_error(&o, &["different study definition"]);
    assert!(read(&part.join("study.json")) == study_json);
    assert!(read(&part.join("cases.csv")) == before);
}

#[test]
fn saltelli_design_gives_sobol_indices_for_each_parameter() {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    let body = r#"
[study]
bootstrap = 50
[study.monte_carlo]
n = 3
seed = 5
sampling = "sobol"
sensitivity = "sobol"

[[study.monte_carlo.parameter]]
parameter = "truth_frequency_factor"
modes = "22"
distribution = "truncated_normal"
mean = 1.0
sigma = 0.05
lower = 0.9
upper = 1.1

[[study.monte_carlo.parameter]]
parameter = "lag_rate"
distribution = "uniform"
lower = 2.0
upper = 10.0
"#;
    write(&st, &(head("modis_t.toml") + body));
    let out = d.path().join("o");
    ok(&mmcsim(&[
        "study",
        st.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let (h, rows) = table(&out.join("cases.csv"));
    // n (k + 2) = 3 x 4 runs; A, B, AB1, AB2 per base point.
    assert_eq!(rows.len(), 12);
    assert_eq!(h[1], "matrix");
    let m: Vec<&str> = rows.iter().map(|r| r[2 - 1].as_str()).collect();
    assert_eq!(&m[..4], ["A", "B", "AB1", "AB2"]);
    for j in 0..3 {
        let r = &rows[4 * j..4 * j + 4];
        // AB1 = A with parameter 1 from B; AB2 = A with parameter 2 from B.
        assert_eq!((&r[2][2], &r[2][3]), (&r[1][2], &r[0][3]));
        assert_eq!((&r[3][2], &r[3][3]), (&r[0][2], &r[1][3]));
        let f: f64 = r[0][2].parse().unwrap();
        let lag: f64 = r[0][3].parse().unwrap();
        assert!((0.9..=1.1).contains(&f) && (2.0..=10.0).contains(&lag));
    }
    let s: serde_json::Value = serde_json::from_slice(&read(&out.join("summary.json"))).unwrap();
    let sens = s["sensitivity"].as_array().expect("sensitivity");
    assert_eq!(sens.len(), 4, "one ranking per compensated output");
    for r in sens {
        assert_eq!(r["method"], "sobol");
        assert_eq!(r["ranking"].as_array().unwrap().len(), 2);
        for e in r["ranking"].as_array().unwrap() {
            assert!(e["total"]["value"].is_number() && e["first_order"]["ci"][1].is_number());
        }
    }
    // Statistics use the 6 independent A and B rows only.
    assert_eq!(s["cases_in_statistics"], 6);
    assert!(out.join("hist_ceres_los_roll_1s.svg").exists());
    assert!(out.join("cdf_ceres_los_yaw_9s.svg").exists());
}

#[test]
fn every_flexible_mode_perturbed_gives_one_column_per_mode() {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    let body = r#"
[study]
bootstrap = 20
[study.monte_carlo]
n = 2
seed = 1
sampling = "sobol"
perturb = "both"

[[study.monte_carlo.parameter]]
parameter = "frequency_factor"
modes = "flexible"
per_mode = true
distribution = "normal"
mean = 1.0
sigma = 0.05
"#;
    write(&st, &(head("modis_t.toml") + body));
    let out = d.path().join("o");
    let o = mmcsim(&[
        "study",
        st.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--require",
        "@1<100",
    ]);
    ok(&o);
    let (h, rows) = table(&out.join("cases.csv"));
    let cols: Vec<&String> = h
        .iter()
        .filter(|c| c.starts_with("frequency_factor[m"))
        .collect();
    // The EOS model's flexible modes: every omega > 0 mode.
    assert!(cols.len() > 600, "{} columns", cols.len());
    assert!(cols.iter().any(|c| *c == "frequency_factor[m22]"));
    assert_eq!(rows.len(), 2);
    let s: serde_json::Value = serde_json::from_slice(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(s["requirements"][0]["met"], 2);
}

#[test]
fn bad_study_input_is_a_one_line_error_with_status_2() {
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("bad.toml");
    let out = d.path().join("o");
    let cases: &[(&str, &[&str])] = &[
        (
            "[[study.sweep]]\nparameter = \"frequency_fudge\"\nvalues = [1.0]\n",
            &["study.sweep[0].parameter", "unknown parameter `frequency_fudge`"],
        ),
        (
            "[[study.sweep]]\nparameter = \"lag_rate\"\nvalues = []\n",
            &["study.sweep[0].values", "no points"],
        ),
        (
            "[[study.sweep]]\nparameter = \"lag_rate\"\nstart = 1.0\nstop = 2.0\ncount = 0\n",
            &["study.sweep[0].count", "no points"],
        ),
        (
            "[study.monte_carlo]\nn = 4\nseed = 1\n[[study.monte_carlo.parameter]]\nparameter = \"lag_rate\"\ndistribution = \"normal\"\nmean = 5.0\nsigma = -1.0\n",
            &["study.monte_carlo.parameter[0]", "sigma must be >= 0"],
        ),
        (
            "[study.monte_carlo]\nn = 4\nseed = 1\n[[study.monte_carlo.parameter]]\nparameter = \"lag_rate\"\ndistribution = \"uniform\"\nlower = 5.0\nupper = 1.0\n",
            &["study.monte_carlo.parameter[0]", "above the upper bound"],
        ),
        (
            "[study.monte_carlo]\nn = 4\nseed = 1\n[[study.monte_carlo.parameter]]\nparameter = \"lag_rate\"\ndistribution = \"normal\"\nmean = 1.0\nsigma = 0.5\n",
            &["must be > 0", "truncated_normal"],
        ),
        (
            "[[study.sweep]]\nparameter = \"damping\"\nvalues = [0.01]\n",
            &["study.sweep[0].model", "needs model"],
        ),
        (
            "[[study.sweep]]\nparameter = \"predictor_frequency_factor\"\nmodes = \"42\"\nvalues = [1.0]\n",
            &["changes no mode of the predictor"],
        ),
        (
            "[study]\nbootstrap = 100\n",
            &["defines no study"],
        ),
    ];
    for (body, needles) in cases {
        write(&st, &(head("modis_t.toml") + body));
        let o = mmcsim(&[
            "study",
            st.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_user_error(&o, needles);
        assert!(!out.exists(), "an output directory was created for: {body}");
    }
    // A requirement without a window, or on a window the study lacks.
    write(
        &st,
        &(head("modis_t.toml") + "[[study.sweep]]\nparameter = \"lag_rate\"\nvalues = [5.0]\n"),
    );
    let s = st.to_str().unwrap();
    let o = mmcsim(&[
        "study",
        s,
        "--out",
        out.to_str().unwrap(),
        "--require",
        "ceres_los_roll<0.1",
    ]);
    assert_user_error(&o, &["--require", "no window"]);
    let o = mmcsim(&[
        "study",
        s,
        "--out",
        out.to_str().unwrap(),
        "--require",
        "@60<0.1",
    ]);
    assert_user_error(&o, &["--require", "no 60 s window"]);
    let o = mmcsim(&["study", s, "--out", out.to_str().unwrap(), "--shard", "4/3"]);
    assert_user_error(&o, &["--shard"]);
    assert!(!out.exists());
    // An existing, non-empty directory is not overwritten without --resume.
    std::fs::create_dir_all(&out).unwrap();
    write(&out.join("keep.txt"), "mine");
    let o = mmcsim(&["study", s, "--out", out.to_str().unwrap()]);
    assert_user_error(&o, &["not empty"]);
    assert_eq!(read(&out.join("keep.txt")), b"mine");
    // --resume on a directory that is not a study.
    let o = mmcsim(&["study", s, "--out", out.to_str().unwrap(), "--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(read(&out.join("keep.txt")), b"mine");
}

#[test]
fn shipped_studies_load() {
    // Every study in scenarios/ resolves (parameters, modes, distributions) without running.
    let dir = repo().join("scenarios/eos-a1/studies");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().map(|x| x == "toml").unwrap_or(false) {
            let plan = mmcsim::study::Plan::load(&p).unwrap_or_else(|e| panic!("{e}"));
            assert!(plan.n_cases > 1, "{}", p.display());
            // The first and last case build.
            plan.case(0).unwrap();
            plan.case(plan.n_cases - 1).unwrap();
            n += 1;
        }
    }
    assert!(n >= 7, "{n} study files");
}

#[test]
fn slurm_array_script_runs_the_shards_and_the_merge_script_combines_them() {
    // scripts/slurm/*.sbatch run by bash with the variables Slurm sets for `--array=1-3`.
    let d = tempfile::tempdir().unwrap();
    let st = d.path().join("study.toml");
    write(&st, &(head("modis_t.toml") + SWEEP_2D));
    let s = st.to_str().unwrap();
    let full = d.path().join("full");
    ok(&mmcsim(&["study", s, "--out", full.to_str().unwrap()]));
    let results = d.path().join("results");
    let bash = |script: &str, args: &[&str], env: &[(&str, String)]| {
        let mut c = Command::new("bash");
        c.arg(repo().join("scripts/slurm").join(script))
            .args(args)
            .env("MMCSIM", env!("CARGO_BIN_EXE_mmcsim"));
        for (k, v) in env {
            c.env(k, v);
        }
        c.output().expect("bash")
    };
    for k in 1..=3 {
        let o = bash(
            "study_array.sbatch",
            &[s, results.to_str().unwrap()],
            &[
                ("SLURM_ARRAY_TASK_ID", k.to_string()),
                ("SLURM_ARRAY_TASK_COUNT", "3".into()),
                ("SLURM_CPUS_PER_TASK", "1".into()),
            ],
        );
        ok(&o);
    }
    // A requeued task resumes: nothing left to compute.
    let o = bash(
        "study_array.sbatch",
        &[s, results.to_str().unwrap()],
        &[
            ("SLURM_ARRAY_TASK_ID", "2".into()),
            ("SLURM_ARRAY_TASK_COUNT", "3".into()),
        ],
    );
    ok(&o);
    assert!(
        stderr(&o).contains("0 of 2 cases computed"),
        "{}",
        stderr(&o)
    );
    let o = bash("merge.sbatch", &[results.to_str().unwrap()], &[]);
    ok(&o);
    for f in ["cases.csv", "summary.json"] {
        assert!(
            read(&full.join(f)) == read(&results.join("merged").join(f)),
            "{f}"
        );
    }
}
