//! The fuzzing regression corpus on stable (docs/reliability.md): every file under
//! `fuzz/regressions/TARGET/` (inputs that once broke a parser, found by `cargo fuzz`)
//! and every seed under `fuzz/seeds/TARGET/` is fed to the same call the libFuzzer target
//! makes (`fuzz/targets.rs`), which panics if the invariant is broken: a parser returns,
//! and a rejection is a one-line input error. This is the CI-sized part of the fuzzing;
//! the long runs need nightly (`fuzz/run-all.sh`).

#[path = "../../fuzz/targets.rs"]
mod targets;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

/// The files of `dir` (none if it does not exist), sorted by name.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Runs target `name` on every file of `dir`, each within a bound (no hang); the count.
fn replay(name: &str, dir: &Path) -> usize {
    let all = files(dir);
    for f in &all {
        let data = std::fs::read(f).unwrap();
        let t0 = Instant::now();
        let r = std::panic::catch_unwind(|| targets::run(name, &data));
        assert!(r.is_ok(), "target {name} broke on {}", f.display());
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "target {name} took {:?} on {}",
            t0.elapsed(),
            f.display()
        );
    }
    all.len()
}

#[test]
fn every_regression_input_is_handled() {
    let root = fuzz_dir().join("regressions");
    let mut n = 0;
    for name in targets::TARGETS {
        n += replay(name, &root.join(name));
    }
    // A folder of the corpus whose name is no target would never be replayed.
    for d in std::fs::read_dir(&root).unwrap().flatten() {
        let dir = d.file_name().to_string_lossy().into_owned();
        assert!(
            targets::TARGETS.contains(&dir.as_str()),
            "fuzz/regressions/{dir}: no such target"
        );
    }
    assert!(n > 0, "the regression corpus is empty");
}

#[test]
fn every_seed_is_handled() {
    for name in targets::TARGETS {
        let n = replay(name, &fuzz_dir().join("seeds").join(name));
        assert!(n > 0, "no seeds for target {name}");
    }
    // The shipped study files as they are (with the ACS design, seconds each: too slow to
    // fuzz from, so the fuzz seeds are short ACS-less variants of them).
    assert_eq!(
        replay("study_toml", &fuzz_dir().join("seeds/study_toml-acs")),
        10
    );
}

/// A record length read from a file is refused before the disturbances are sampled at every
/// step (fuzz/regressions/study_toml/record-of-1e11-steps.toml allocated 800 GB).
#[test]
fn a_record_of_too_many_steps_is_refused_in_one_line() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/modis_t.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("duration = 1100.0"));
    let long = text.replace("duration = 1100.0", "duration = 1.0e9");
    let e = mmcsim::scenario::Scenario::parse(&long, &path).unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.exit_code(), 2);
    assert!(msg.contains("modis_t.toml: duration:"), "{msg}");
    assert!(
        msg.contains("5.000e11 steps, more than the 134217728"),
        "{msg}"
    );
    // The longest record allowed still parses.
    let max = mmcsim::scenario::MAX_STEPS as f64 * 0.002 * (1.0 - 1e-12);
    let ok = text.replace("duration = 1100.0", &format!("duration = {max:?}"));
    mmcsim::scenario::Scenario::parse(&ok, &path).unwrap();
}

/// The harness can fail: a broken invariant is reported, not swallowed.
#[test]
#[should_panic(expected = "no fuzz target")]
fn an_unknown_target_is_a_failure() {
    targets::run("no_such_target", b"");
}
