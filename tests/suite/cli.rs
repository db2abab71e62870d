//! The command line end to end: `simulate`, `model info/export/generate`, and every
//! bad-input case the core issue lists (one-line error naming the file and field,
//! exit status 2, no panic, nothing half-written).

use crate::common::{mmcsim, stderr};

use std::path::{Path, PathBuf};
use std::process::Output;

use mmcsim::io::arrays::{read_npz_array, write_npz};

/// Asserts a clean user error: exit 2, one line on stderr containing every `needle`, no panic.
fn assert_user_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
}

/// A two-input example model written by `model generate example`.
fn example(dir: &Path) -> PathBuf {
    let m = dir.join("model");
    let o = mmcsim(&["model", "generate", "example", "--out", m.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    m
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

#[test]
fn simulate_writes_outputs_and_jitter() {
    let d = tempfile::tempdir().unwrap();
    let model = example(d.path());
    let inputs = d.path().join("in.csv");
    // A 1 N m torque pulse on the bus from 1 s to 2 s, ramped over 10 ms.
    write(
        &inputs,
        "t,bus_torque\n0,0\n1,0\n1.01,1\n2,1\n2.01,0\n20,0\n",
    );
    let out = d.path().join("run");
    let o = mmcsim(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--inputs",
        inputs.to_str().unwrap(),
        "--dt",
        "0.001",
        "--out",
        out.to_str().unwrap(),
        "--windows",
        "1,9",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("outputs.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,bus_rotation,boom_rotation,panel_rotation,instrument_rotation"
    );
    assert_eq!(
        csv.lines().count(),
        1 + 20001,
        "header + samples at 0, 1 ms, ..., 20 s"
    );
    // Rigid-body check: the flexible modes are mass-orthogonal to the rigid one, so the
    // inertia-weighted mean rotation is the rigid-body rotation alone. The pulse has
    // impulse 1.0 N m s (two 5 mN m s ramps and a 0.99 s plateau) centred at 1.505 s,
    // so at 20 s the mean rotation is 1.0 * (20 - 1.505) / J_total. The integrator is
    // exact for this piecewise-linear input: tolerance 1e-9 relative covers CSV printing.
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let j_total: f64 = mmcsim::model::example::INERTIAS.iter().sum();
    let mean: f64 = last[1..]
        .iter()
        .zip(mmcsim::model::example::INERTIAS)
        .map(|(th, j)| th * j)
        .sum::<f64>()
        / j_total;
    let want = 1.0 * (20.0 - 1.505) / j_total;
    assert!(
        (mean - want).abs() < 1e-9 * want.abs(),
        "mean rotation {mean} vs {want}"
    );
    let jitter: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("jitter.json")).unwrap()).unwrap();
    let w = &jitter["outputs"]["bus_rotation"]["windows"];
    assert_eq!(jitter["outputs"]["bus_rotation"]["unit"], "arcsec");
    assert_eq!(w[0]["window_s"], 1.0);
    assert_eq!(w[1]["window_s"], 9.0);
    let (j1, j9) = (
        w[0]["peak_to_peak"].as_f64().unwrap(),
        w[1]["peak_to_peak"].as_f64().unwrap(),
    );
    assert!(
        j1 > 0.0 && j9 > j1,
        "jitter must grow with the window: {j1} {j9}"
    );
    assert!(!out.join("outputs.csv.partial").exists());
}

#[test]
fn model_info_and_export() {
    let d = tempfile::tempdir().unwrap();
    let model = example(d.path());
    let o = mmcsim(&["model", "info", model.to_str().unwrap(), "--modes"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        s.contains("modes      4 (1 with omega = 0, 3 flexible)"),
        "{s}"
    );
    assert!(
        s.contains("bus_torque") && s.contains("instrument_rotation"),
        "{s}"
    );
    let ex = d.path().join("export");
    let o = mmcsim(&[
        "model",
        "export",
        model.to_str().unwrap(),
        "--out",
        ex.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = mmcsim::model::example::example_model();
    let omega = read_npz_array(&ex.join("model.npz"), "omega")
        .unwrap()
        .unwrap();
    assert_eq!(omega.shape, vec![4]);
    assert_eq!(omega.data, want.omega);
    let phi_in = read_npz_array(&ex.join("model.npz"), "phi_in")
        .unwrap()
        .unwrap();
    assert_eq!(phi_in.shape, vec![2, 4]);
    assert_eq!(phi_in.data[4 + 2], want.phi_in[(1, 2)], "row-major layout");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ex.join("model.json")).unwrap()).unwrap();
    assert_eq!(
        json["inputs"],
        serde_json::json!(["bus_torque", "instrument_torque"])
    );
    assert_eq!(json["outputs"][3], "instrument_rotation");
}

/// Writes a one-mode model with the given arrays and manifest, returns the manifest path.
fn custom_model(dir: &Path, manifest: &str, arrays: &[(&str, &[usize], &[f64])]) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    write_npz(&dir.join("model.npz"), arrays).unwrap();
    let p = dir.join("model.toml");
    write(&p, manifest);
    p
}

const MANIFEST: &str = "name = \"m\"\nfrequency_unit = \"hz\"\narrays = \"model.npz\"\n[[inputs]]\nname = \"u\"\nunit = \"N*m\"\n[[outputs]]\nname = \"y\"\nunit = \"rad\"\n";

fn simulate_with(model: &Path, inputs_csv: &str, dt: &str, windows: &str) -> (Output, PathBuf) {
    let dir = model.parent().unwrap();
    let inputs = dir.join("in.csv");
    write(&inputs, inputs_csv);
    let out = dir.join("out");
    let o = mmcsim(&[
        "simulate",
        "--model",
        model.to_str().unwrap(),
        "--inputs",
        inputs.to_str().unwrap(),
        "--dt",
        dt,
        "--out",
        out.to_str().unwrap(),
        "--windows",
        windows,
    ]);
    (o, out)
}

const GOOD_CSV: &str = "t,u\n0,0\n1,1\n2,0\n";

#[test]
fn missing_model_file() {
    let d = tempfile::tempdir().unwrap();
    let o = mmcsim(&[
        "model",
        "info",
        d.path().join("nope.toml").to_str().unwrap(),
    ]);
    assert_user_error(&o, &["nope.toml"]);
}

#[test]
fn malformed_toml_names_line_and_column() {
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(d.path(), "name = \"m\nfrequency_unit = 3\n", &[]);
    let o = mmcsim(&["model", "info", p.to_str().unwrap()]);
    assert_user_error(&o, &["model.toml:1:"]);
}

#[test]
fn unknown_manifest_field_and_bad_unit() {
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(d.path(), &format!("dampnig = 0.1\n{MANIFEST}"), &[]);
    assert_user_error(
        &mmcsim(&["model", "info", p.to_str().unwrap()]),
        &["dampnig"],
    );
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(
        d.path(),
        &MANIFEST.replace("\"hz\"", "\"kHz\""),
        &[
            ("frequency", &[1], &[1.0]),
            ("zeta", &[1], &[0.01]),
            ("phi_in", &[1, 1], &[1.0]),
            ("phi_out", &[1, 1], &[1.0]),
        ],
    );
    assert_user_error(
        &mmcsim(&["model", "info", p.to_str().unwrap()]),
        &["frequency_unit", "kHz"],
    );
}

#[test]
fn array_of_the_wrong_shape() {
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(
        d.path(),
        MANIFEST,
        &[
            ("frequency", &[2], &[1.0, 2.0]),
            ("zeta", &[2], &[0.01, 0.01]),
            ("phi_in", &[1, 3], &[1.0, 1.0, 1.0]),
            ("phi_out", &[1, 2], &[1.0, 1.0]),
        ],
    );
    assert_user_error(
        &mmcsim(&["model", "info", p.to_str().unwrap()]),
        &["phi_in", "[1, 2]", "[1, 3]"],
    );
}

#[test]
fn nan_and_infinite_values() {
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(
        d.path(),
        MANIFEST,
        &[
            ("frequency", &[1], &[1.0]),
            ("zeta", &[1], &[0.01]),
            ("phi_in", &[1, 1], &[f64::NAN]),
            ("phi_out", &[1, 1], &[1.0]),
        ],
    );
    assert_user_error(
        &mmcsim(&["model", "info", p.to_str().unwrap()]),
        &["phi_in", "NaN"],
    );
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(
        d.path(),
        MANIFEST,
        &[
            ("frequency", &[1], &[f64::INFINITY]),
            ("zeta", &[1], &[0.01]),
            ("phi_in", &[1, 1], &[1.0]),
            ("phi_out", &[1, 1], &[1.0]),
        ],
    );
    assert_user_error(
        &mmcsim(&["model", "info", p.to_str().unwrap()]),
        &["frequency", "inf"],
    );
    // NaN in the inputs CSV.
    let d = tempfile::tempdir().unwrap();
    let p = custom_model(
        d.path(),
        MANIFEST,
        &[
            ("frequency", &[1], &[1.0]),
            ("zeta", &[1], &[0.01]),
            ("phi_in", &[1, 1], &[1.0]),
            ("phi_out", &[1, 1], &[1.0]),
        ],
    );
    let (o, out) = simulate_with(&p, "t,u\n0,0\n1,NaN\n", "0.01", "1");
    assert_user_error(&o, &["in.csv:3:2", "not finite"]);
    assert!(!out.join("outputs.csv").exists());
}

#[test]
fn negative_omega_and_zeta() {
    for (f, z, needle) in [(-1.0, 0.01, "frequency"), (1.0, -0.01, "zeta")] {
        let d = tempfile::tempdir().unwrap();
        let p = custom_model(
            d.path(),
            MANIFEST,
            &[
                ("frequency", &[1], &[f]),
                ("zeta", &[1], &[z]),
                ("phi_in", &[1, 1], &[1.0]),
                ("phi_out", &[1, 1], &[1.0]),
            ],
        );
        assert_user_error(
            &mmcsim(&["model", "info", p.to_str().unwrap()]),
            &[needle, "negative"],
        );
    }
}

fn good_model(dir: &Path) -> PathBuf {
    custom_model(
        dir,
        MANIFEST,
        &[
            ("frequency", &[1], &[1.0]),
            ("zeta", &[1], &[0.01]),
            ("phi_in", &[1, 1], &[1.0]),
            ("phi_out", &[1, 1], &[1.0]),
        ],
    )
}

#[test]
fn unknown_dof_name_in_inputs() {
    let d = tempfile::tempdir().unwrap();
    let p = good_model(d.path());
    let (o, out) = simulate_with(&p, "t,u,v\n0,0,0\n1,1,1\n", "0.01", "1");
    assert_user_error(&o, &["in.csv:1:3", "`v`", "not an input DOF"]);
    assert!(!out.join("outputs.csv").exists());
}

#[test]
fn non_positive_dt() {
    for dt in ["0", "-0.001", "nan"] {
        let d = tempfile::tempdir().unwrap();
        let p = good_model(d.path());
        let (o, _) = simulate_with(&p, GOOD_CSV, dt, "1");
        assert_user_error(&o, &["--dt"]);
    }
}

#[test]
fn non_increasing_time_column() {
    let d = tempfile::tempdir().unwrap();
    let p = good_model(d.path());
    let (o, out) = simulate_with(&p, "t,u\n0,0\n1,1\n1,2\n", "0.01", "1");
    assert_user_error(&o, &["in.csv:4:1", "increase"]);
    assert!(!out.join("outputs.csv").exists());
}

#[test]
fn non_positive_window() {
    for w in ["0", "-1", "1,0"] {
        let d = tempfile::tempdir().unwrap();
        let p = good_model(d.path());
        let (o, out) = simulate_with(&p, GOOD_CSV, "0.01", w);
        assert_user_error(&o, &["--windows"]);
        assert!(!out.join("outputs.csv").exists());
    }
}

#[test]
fn missing_inputs_file() {
    let d = tempfile::tempdir().unwrap();
    let p = good_model(d.path());
    let out = d.path().join("out");
    let o = mmcsim(&[
        "simulate",
        "--model",
        p.to_str().unwrap(),
        "--inputs",
        d.path().join("missing.csv").to_str().unwrap(),
        "--dt",
        "0.01",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_user_error(&o, &["missing.csv"]);
}

/// `simulate --truncate-above`: the example chain cut at 3 Hz (its 4.68 Hz mode dropped)
/// under a slow 0.05 Hz torque. Once the dropped mode's start transient has decayed
/// (zeta 0.005 at 4.68 Hz: e-folding 6.8 s; compared from 40 s), the truncated run with
/// the static correction matches the full run to 0.1 % of the correction itself (its own
/// error is the dropped mode's dynamic amplification (0.05/4.68)^2 = 1.1e-4 and damping
/// lag 2 zeta 0.05/4.68 = 1.1e-4 of it), while the run without the correction (the same
/// output minus D u) misses by the whole correction; both holds. Bad cut-offs exit 2.
#[test]
fn simulate_truncated_with_static_correction_matches_the_full_model() {
    let d = tempfile::tempdir().unwrap();
    let model = example(d.path());
    let inputs = d.path().join("in.csv");
    let mut csv = String::from("t,bus_torque,instrument_torque\n");
    for k in 0..=600 {
        let t = k as f64 * 0.1;
        let u = (2.0 * std::f64::consts::PI * 0.05 * t).sin();
        csv += &format!("{t},{u},{}\n", -0.5 * u);
    }
    write(&inputs, &csv);
    let run = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "simulate",
            "--model",
            model.to_str().unwrap(),
            "--inputs",
            inputs.to_str().unwrap(),
            "--dt",
            "0.01",
            "--out",
            out.to_str().unwrap(),
            "--windows",
            "1,9",
        ];
        args.extend_from_slice(extra);
        mmcsim(&args)
    };
    let read = |out: &Path| -> Vec<Vec<f64>> {
        std::fs::read_to_string(out.join("outputs.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let loaded = mmcsim::io::model_files::load_model(&model).unwrap();
    let t = mmcsim::model::truncation::truncate(&loaded.model, 3.0, "x").unwrap();
    for hold in ["foh", "zoh"] {
        let (full_dir, cut_dir) = (
            d.path().join(format!("full_{hold}")),
            d.path().join(format!("cut_{hold}")),
        );
        let o = run(&["--hold", hold], &full_dir);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = run(&["--hold", hold, "--truncate-above", "3"], &cut_dir);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("APPROXIMATION: 3 of 4 modes"));
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(cut_dir.join("jitter.json")).unwrap())
                .unwrap();
        assert_eq!(j["truncation"]["modes_integrated"], 3);
        assert_eq!(j["truncation"]["cutoff_hz"], 3.0);
        let (full, cut) = (read(&full_dir), read(&cut_dir));
        let (mut worst_corrected, mut worst_uncorrected, mut correction) = (0.0f64, 0.0f64, 0.0f64);
        for (f, c) in full.iter().zip(&cut).filter(|(f, _)| f[0] >= 40.0) {
            // The input the step ends on: the end sample (FOH) or the held one (ZOH).
            let tu = if hold == "foh" { c[0] } else { c[0] - 0.01 };
            let u = (2.0 * std::f64::consts::PI * 0.05 * tu).sin();
            for r in 0..4 {
                let du = t.residual[(r, 0)] * u + t.residual[(r, 1)] * (-0.5 * u);
                correction = correction.max(du.abs());
                worst_corrected = worst_corrected.max((c[r + 1] - f[r + 1]).abs());
                worst_uncorrected = worst_uncorrected.max((c[r + 1] - du - f[r + 1]).abs());
            }
        }
        assert!(correction > 0.0);
        // FOH: the correction's own error is ~1.6e-4 of it (doc above): bound 1e-3. ZOH: the
        // dropped mode rings on the held input's stairs (1.5e-3 of the correction, measured),
        // as large as the choice of the held sample itself makes: bound 1e-2, a consistency
        // check only.
        let bound = if hold == "foh" { 1e-3 } else { 1e-2 };
        assert!(
            worst_corrected < bound * correction,
            "{hold}: corrected {worst_corrected:e} vs correction {correction:e}"
        );
        assert!(
            worst_uncorrected > 0.5 * correction,
            "{hold}: uncorrected {worst_uncorrected:e} vs correction {correction:e}"
        );
    }

    for bad in ["0", "-2", "nan"] {
        let out = d.path().join(format!("bad{bad}"));
        let o = run(&["--truncate-above", bad], &out);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        assert!(stderr(&o).contains("--truncate-above"), "{}", stderr(&o));
        assert_eq!(stderr(&o).trim().lines().count(), 1, "{}", stderr(&o));
        assert!(!out.join("outputs.csv").exists());
    }
}
