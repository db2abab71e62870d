//! The walkthrough of docs/scenarios.md, run as documented: the shipped files under
//! `docs/walkthrough/` are the ones the document shows, and the `mmcsim` commands of its
//! command block, run in order from a copy of the repository's relevant files, import the
//! BAH wing, run its scenario and its study.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/scenarios.md")).unwrap()
}

/// The walkthrough files the document shows.
const FILES: [&str; 3] = ["DOFS.toml", "wing.toml", "damping_study.toml"];

/// The TOML block that follows "(`docs/walkthrough/NAME`)" in the document.
fn shown(doc: &str, name: &str) -> String {
    let marker = format!("(`docs/walkthrough/{name}`)");
    let at = doc
        .find(&marker)
        .unwrap_or_else(|| panic!("docs/scenarios.md does not show {name}"));
    let start = doc[at..].find("```toml\n").expect("a toml block") + at + "```toml\n".len();
    let end = doc[start..].find("```").expect("the block's end") + start;
    doc[start..end].to_string()
}

/// The `mmcsim` command lines of the walkthrough's command block, arguments split on spaces.
fn commands(doc: &str) -> Vec<Vec<String>> {
    let at = doc
        .find("<!-- walkthrough-commands")
        .expect("the command block's marker");
    let start = doc[at..].find("```sh\n").expect("a sh block") + at + "```sh\n".len();
    let end = doc[start..].find("```").expect("the block's end") + start;
    doc[start..end]
        .lines()
        .filter_map(|l| l.strip_prefix("mmcsim "))
        .map(|l| l.split_whitespace().map(str::to_string).collect())
        .collect()
}

/// A fresh directory laid out like the repository for the walkthrough: its files and the
/// NASTRAN results it imports.
fn workspace() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let walk = dir.path().join("docs/walkthrough");
    std::fs::create_dir_all(&walk).unwrap();
    for f in FILES {
        std::fs::copy(root().join("docs/walkthrough").join(f), walk.join(f)).unwrap();
    }
    let data = dir.path().join("tests/data/nastran");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::copy(
        root().join("tests/data/nastran/BAH_Plane.f06"),
        data.join("BAH_Plane.f06"),
    )
    .unwrap();
    dir
}

/// Runs one documented command in `dir`; panics with its stderr unless it succeeds.
fn run(dir: &Path, args: &[String]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run mmcsim");
    assert!(
        o.status.success(),
        "mmcsim {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn the_document_shows_the_shipped_files_and_four_commands() {
    let d = doc();
    for f in FILES {
        let file = std::fs::read_to_string(root().join("docs/walkthrough").join(f)).unwrap();
        assert_eq!(shown(&d, f), file, "docs/scenarios.md shows another {f}");
    }
    let c = commands(&d);
    let verbs: Vec<String> = c.iter().map(|a| a[..2].join(" ")).collect();
    assert_eq!(
        verbs,
        [
            "model import-nastran",
            "model info",
            "run docs/walkthrough/wing.toml",
            "study docs/walkthrough/damping_study.toml"
        ]
    );
}

#[test]
fn the_documented_import_writes_the_wing_model() {
    let dir = workspace();
    let c = commands(&doc());
    run(dir.path(), &c[0]);
    let info = run(dir.path(), &c[1]);
    let loaded =
        mmcsim::io::model_files::load_model(&dir.path().join("docs/walkthrough/bah_wing")).unwrap();
    let m = loaded.model;
    // The BAH wing: ten real modes, two of them rigid-body modes (omega = 0 exactly).
    assert_eq!(m.n_modes(), 10, "{info}");
    assert_eq!(m.omega.iter().filter(|w| **w == 0.0).count(), 2);
    assert!(m.zeta.iter().all(|z| *z == 0.02));
    assert!(m.input_index("root_pitch_torque").is_some());
    for out in ["root_pitch", "tip_twist"] {
        assert!(m.output_index(out).is_some(), "{out}");
    }
    assert!(info.contains("tip_twist"), "{info}");
}

/// Peak-to-peak jitter of window `w` (s) of the single LOS axis in a `run`'s jitter.json.
fn run_jitter(json: &serde_json::Value, w: f64) -> f64 {
    let axis = &json["axes"][0];
    assert_eq!(axis["output"], "tip_twist");
    axis["uncompensated"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["window_s"].as_f64() == Some(w))
        .and_then(|j| j["peak_to_peak"].as_f64())
        .unwrap()
}

#[test]

fn the_documented_run_and_study_work_on_the_wing() {
    let dir = workspace();
    for args in commands(&doc()) {
        run(dir.path(), &args);
    }
    let out = dir.path().join("out/walkthrough");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run/jitter.json")).unwrap())
            .unwrap();
    let (j1, j5) = (run_jitter(&json, 1.0), run_jitter(&json, 5.0));
    assert!(j1 > 0.0 && j1.is_finite(), "{json}");
    // A longer window contains every shorter one: its peak-to-peak is at least as large.
    assert!(j5 >= j1, "{j1} {j5}");

    // The study: three cases, one per damping; the 0.02 case is the run's scenario itself
    // (the model's own damping), so its jitter is the run's. Both come from the same f64
    // integrator, batched differently: 1e-9 relative (the backends' f64 agreement tolerance,
    // mmcsim::validate::Tolerances) is far above their rounding, far below any change of case.
    let mut rdr = csv::Reader::from_path(out.join("study/cases.csv")).unwrap();
    let header = rdr.headers().unwrap().clone();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (damping, jitter) = (col("truth_damping"), col("tip_twist_uncompensated_1s"));
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 3);
    let at = |z: f64| {
        rows.iter()
            .find(|r| r[damping].parse::<f64>().unwrap() == z)
            .map(|r| r[jitter].parse::<f64>().unwrap())
            .unwrap_or_else(|| panic!("no case with damping {z}"))
    };
    let j = at(0.02);
    assert!((j - j1).abs() <= 1e-9 * j1, "study {j}, run {j1}");
    // The other dampings give other numbers (the sweep reaches the truth model).
    assert!((at(0.01) - j).abs() > 1e-6 * j && (at(0.05) - j).abs() > 1e-6 * j);
}
