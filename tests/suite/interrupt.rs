//! Interruption and pre-emption of the real binary (docs/reliability.md): SIGTERM and SIGINT
//! stop `study`, `run` and `reproduce` with status 143 / 130, a one-line message that says how
//! to continue, and no temporaries; `--resume` then completes to the uninterrupted result bit
//! for bit. SIGKILL at 20 seeded random instants loses at most the chunk in flight. A full
//! or read-only output file system is a one-line error (status 2) and `--resume` completes
//! once space is back (a small tmpfs; skipped with a message where mounting is not allowed).
//!
//! The study is a 10-case sweep of MODIS-T over 30 s at dt = 5 ms (about 0.05 s a case), one
//! case per chunk (`--batch 1`), so every test takes seconds.

use crate::common::{mmcsim, ok, stderr};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn mmcsim")
}

/// The uninterrupted run of `study` into `out`, one case a batch: its `cases.csv`, the
/// reference every interrupted-then-resumed run must equal.
fn uninterrupted(study: &str, out: &Path) -> Vec<u8> {
    ok(&mmcsim(&[
        "study",
        study,
        "--out",
        out.to_str().unwrap(),
        "--batch",
        "1",
    ]));
    read(&out.join("cases.csv"))
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Sends `signal` (a `kill` name: TERM, INT) to the child.
fn signal(child: &Child, signal: &str) {
    let st = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .expect("run kill");
    assert!(st.success(), "kill -{signal} failed");
}

/// Waits for the child with a deadline (the bound on the time a stop may take).
fn wait_bounded(mut child: Child, limit: Duration) -> Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            child.kill().ok();
            panic!("mmcsim did not stop within {limit:?} of the signal");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.wait_with_output().unwrap()
}

/// Waits until `cond` holds (polling), or panics after a minute.
fn wait_for(what: &str, cond: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{what} never happened"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Every file under `dir` whose name marks a temporary (`*.partial`, `.NAME.partial-PID`).
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .contains(".partial")
        {
            out.push(p.clone());
        }
        if p.is_dir() {
            out.extend(temporaries(&p));
        }
    }
    out
}

fn finished_chunks(dir: &Path) -> usize {
    std::fs::read_dir(dir.join("chunks"))
        .map(|d| {
            d.flatten()
                .filter(|e| !e.file_name().to_string_lossy().contains(".partial"))
                .count()
        })
        .unwrap_or(0)
}

/// A short study file in `dir`, and the output of its uninterrupted run.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    study: String,
    reference: Vec<u8>,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let study = root.join("study.toml");
    let text = format!(
        "scenario = {:?}\ndt = 0.005\nduration = 30.0\nwindows = [1.0, 9.0]\n\n\
         [[study.sweep]]\nparameter = \"predictor_frequency_factor\"\nmodes = \"22\"\n\
         start = 0.95\nstop = 1.05\ncount = 10\n",
        repo()
            .join("scenarios/eos-a1/modis_t.toml")
            .display()
            .to_string()
    );
    std::fs::write(&study, text).unwrap();
    let study = study.to_str().unwrap().to_string();
    let reference = uninterrupted(&study, &root.join("full"));
    Fixture {
        _dir: dir,
        root,
        study,
        reference,
    }
}

/// `study` stopped by `sig` after its first chunk: status, message, no temporaries, and
/// `--resume` gives the uninterrupted `cases.csv` byte for byte.
fn study_stops_on(sig: &str, status: i32, name: &str) {
    let f = fixture();
    let out = f.root.join("part");
    let o = out.to_str().unwrap();
    let child = spawn(&["study", &f.study, "--out", o, "--batch", "1"]);
    wait_for("a first chunk", || finished_chunks(&out) > 0);
    signal(&child, sig);
    // Bounded: the run stops within one truth chunk of a case (milliseconds here).
    let r = wait_bounded(child, Duration::from_secs(20));
    let err = stderr(&r);
    assert_eq!(r.status.code(), Some(status), "status; stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.starts_with("error: interrupted by ") && last.contains(name),
        "last line: {last:?}"
    );
    assert!(
        err.contains(&format!("mmcsim study {} --out {o} --resume", f.study)),
        "no resume command: {err}"
    );
    assert!(temporaries(&out).is_empty(), "{:?}", temporaries(&out));
    assert!(!out.join("cases.csv").exists());
    let kept = finished_chunks(&out);
    assert!((1..10).contains(&kept), "{kept} chunks kept");
    let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1", "--resume"]);
    ok(&r);
    assert!(
        stderr(&r).contains(&format!("{} of 10 cases computed", 10 - kept)),
        "{}",
        stderr(&r)
    );
    assert!(
        read(&out.join("cases.csv")) == f.reference,
        "cases.csv differs"
    );
}

#[test]
fn sigterm_stops_a_study_with_143_and_resume_is_bit_identical() {
    study_stops_on("TERM", 143, "SIGTERM");
}

#[test]
fn sigint_stops_a_study_with_130_and_resume_is_bit_identical() {
    study_stops_on("INT", 130, "SIGINT");
}

#[test]
fn sigint_stops_run_with_130_and_leaves_no_histories() {
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("scenarios/eos-a1/modis_t.toml")).unwrap();
    let mut t: toml::Table = text.parse().unwrap();
    t.insert(
        "model".into(),
        repo()
            .join("scenarios/eos-a1/model")
            .display()
            .to_string()
            .into(),
    );
    // The shipped record (1100 s at 2 ms) is minutes long: the signal lands mid-run.
    let sc = d.path().join("sc.toml");
    std::fs::write(&sc, toml::to_string(&t).unwrap()).unwrap();
    let out = d.path().join("run");
    let child = spawn(&["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    wait_for("the histories' temporary", || {
        out.join("histories.csv.partial").exists()
    });
    std::thread::sleep(Duration::from_millis(200));
    signal(&child, "INT");
    let r = wait_bounded(child, Duration::from_secs(20));
    let err = stderr(&r);
    assert_eq!(r.status.code(), Some(130), "status; stderr: {err}");
    assert!(err.contains("Run the command again"), "{err}");
    assert!(
        err.lines()
            .last()
            .unwrap_or("")
            .starts_with("error: interrupted by SIGINT"),
        "{err}"
    );
    assert!(temporaries(&out).is_empty(), "{:?}", temporaries(&out));
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().collect();
    assert!(left.is_empty(), "files left in the output: {left:?}");
}

#[test]
fn sigterm_stops_reproduce_with_143_and_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("repro");
    let scen = repo().join("scenarios/eos-a1");
    let child = spawn(&[
        "reproduce",
        "--quick",
        "--out",
        out.to_str().unwrap(),
        "--scenarios",
        scen.to_str().unwrap(),
    ]);
    // Well inside the minutes a quick reproduction takes, after the handlers are installed.
    std::thread::sleep(Duration::from_millis(1500));
    signal(&child, "TERM");
    let r = wait_bounded(child, Duration::from_secs(30));
    let err = stderr(&r);
    assert_eq!(r.status.code(), Some(143), "status; stderr: {err}");
    assert!(err.contains("reproduce: stopped"), "{err}");
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none());
}

/// A small deterministic generator (SplitMix64) for the kill instants.
fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) as f64 / u64::MAX as f64
}

#[test]
fn sigkill_at_20_random_instants_then_resume_is_bit_identical() {
    let f = fixture();
    // A timed uninterrupted run: when its first chunk appears (start-up: the model, the ACS
    // design) and when it ends; the kill instants are drawn from these spans, so most land
    // while chunks are being written however loaded the machine is.
    let timed = f.root.join("timed");
    let t0 = Instant::now();
    let child = spawn(&[
        "study",
        &f.study,
        "--out",
        timed.to_str().unwrap(),
        "--batch",
        "1",
    ]);
    wait_for("a first chunk", || finished_chunks(&timed) > 0);
    let first = t0.elapsed().as_secs_f64();
    ok(&child.wait_with_output().unwrap());
    let span = t0.elapsed().as_secs_f64();
    let mut state = 20_261_221u64;
    let mut mid_run = 0;
    for i in 0..20 {
        let u = splitmix(&mut state);
        let out = f.root.join(format!("kill-{i}"));
        let o = out.to_str().unwrap();
        let mut child = spawn(&["study", &f.study, "--out", o, "--batch", "1", "--resume"]);
        // One kill in four during the start-up; the others a random time after this run's
        // own first chunk, while the rest is being computed.
        let at = if i % 4 == 0 {
            Duration::from_secs_f64(u * first)
        } else {
            wait_for("a first chunk", || finished_chunks(&out) > 0);
            Duration::from_secs_f64(u * (span - first))
        };
        std::thread::sleep(at);
        child.kill().ok();
        child.wait().unwrap();
        let kept: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(out.join("chunks"))
            .map(|d| {
                d.flatten()
                    .map(|e| e.path())
                    .filter(|p| !p.to_string_lossy().contains(".partial"))
                    .map(|p| {
                        let b = read(&p);
                        (p, b)
                    })
                    .collect()
            })
            .unwrap_or_default();
        if (1..10).contains(&kept.len()) {
            mid_run += 1;
        }
        let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1", "--resume"]);
        ok(&r);
        // Finished chunks are kept as they were: only the chunk in flight was lost.
        for (p, b) in &kept {
            assert!(read(p) == *b, "kill {i} at {at:?}: {} changed", p.display());
        }
        assert!(
            read(&out.join("cases.csv")) == f.reference,
            "kill {i} at {at:?}: cases.csv differs from the uninterrupted run"
        );
        assert!(temporaries(&out).is_empty(), "kill {i}: temporaries left");
    }
    // The instants must actually hit the run, not only its start-up or its end.
    assert!(
        mid_run >= 5,
        "only {mid_run} of 20 kills landed mid-run (first chunk at {first:.2} s of {span:.2} s)"
    );
}

/// A tmpfs of `size` mounted on `dir`, unmounted on drop; `None` where mounting is not allowed.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(Stdio::null())
            .status();
        match st {
            Ok(s) if s.success() => Some(Tmpfs(dir.to_path_buf())),
            _ => {
                eprintln!("skipped: cannot mount a tmpfs here (needs root)");
                None
            }
        }
    }

    fn remount(&self, opts: &str) {
        let st = Command::new("mount")
            .args(["-o", &format!("remount,{opts}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(st.success(), "remount {opts}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// The one-line error of a failed write: status 2, no panic, the last line names the cause.
fn assert_io_error(o: &Output, cause: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "status; stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.starts_with("error: ") && last.contains(cause),
        "last line: {last:?}"
    );
}

#[test]
fn full_disk_is_one_line_and_resume_completes_once_space_is_back() {
    let f = fixture();
    let Some(fs) = Tmpfs::mount(&f.root.join("small"), "12k") else {
        return;
    };
    // 12 KiB: study.json and a chunk or two (a page each), then no space.
    let out = f.root.join("small/out");
    let o = out.to_str().unwrap();
    let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1"]);
    assert_io_error(&r, "No space left on device");
    assert!(temporaries(&out).is_empty(), "{:?}", temporaries(&out));
    assert!(!out.join("cases.csv").exists());
    fs.remount("size=4m");
    let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1", "--resume"]);
    ok(&r);
    assert!(read(&out.join("cases.csv")) == f.reference);
}

#[test]
fn read_only_output_is_one_line_and_the_run_completes_once_writable() {
    let f = fixture();
    let Some(fs) = Tmpfs::mount(&f.root.join("ro"), "4m") else {
        return;
    };
    fs.remount("ro");
    let out = f.root.join("ro/out");
    let o = out.to_str().unwrap();
    let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1"]);
    assert_io_error(&r, "Read-only file system");
    fs.remount("rw");
    let r = mmcsim(&["study", &f.study, "--out", o, "--batch", "1", "--resume"]);
    ok(&r);
    assert!(read(&out.join("cases.csv")) == f.reference);
}

/// The model (a copy of EOS A-1's) and the scenario of a study in `dir`, with the study file.
fn private_study(dir: &Path) -> (PathBuf, PathBuf, String) {
    let model = dir.join("model");
    std::fs::create_dir_all(&model).unwrap();
    for f in ["model.toml", "model.npz"] {
        std::fs::copy(repo().join("scenarios/eos-a1/model").join(f), model.join(f)).unwrap();
    }
    let sc = dir.join("modis_t.toml");
    std::fs::copy(repo().join("scenarios/eos-a1/modis_t.toml"), &sc).unwrap();
    let study = dir.join("study.toml");
    let text = "scenario = \"modis_t.toml\"\ndt = 0.005\nduration = 30.0\nwindows = [1.0, 9.0]\n\n\
                [[study.sweep]]\nparameter = \"predictor_frequency_factor\"\nmodes = \"22\"\n\
                start = 0.95\nstop = 1.05\ncount = 10\n";
    std::fs::write(&study, text).unwrap();
    (model, sc, study.to_str().unwrap().to_string())
}

/// Rewrites the model's arrays with the first mode's damping ratio scaled by `factor`.
fn scale_first_zeta(model: &Path, factor: f64) {
    use mmcsim::io::arrays::{read_npz_array, write_npz};
    let npz = model.join("model.npz");
    let get = |n: &str| read_npz_array(&npz, n).unwrap().unwrap();
    let (f, mut z, pi, po) = (get("frequency"), get("zeta"), get("phi_in"), get("phi_out"));
    z.data[0] *= factor;
    let arrays: Vec<(&str, &[usize], &[f64])> = vec![
        ("frequency", &f.shape, &f.data),
        ("zeta", &z.shape, &z.data),
        ("phi_in", &pi.shape, &pi.data),
        ("phi_out", &po.shape, &po.data),
    ];
    std::fs::remove_file(&npz).unwrap();
    write_npz(&npz, &arrays).unwrap();
}

/// Every file under `dir` with its bytes, sorted by path.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(snapshot(&p));
        } else {
            let b = read(&p);
            out.push((p, b));
        }
    }
    out.sort();
    out
}

#[test]
fn a_model_or_scenario_edited_under_a_resume_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let (model, sc, study) = private_study(d.path());
    let reference = uninterrupted(&study, &d.path().join("full"));
    let out = d.path().join("part");
    let o = out.to_str().unwrap();
    let child = spawn(&["study", &study, "--out", o, "--batch", "1"]);
    wait_for("a first chunk", || finished_chunks(&out) > 0);
    signal(&child, "TERM");
    let r = wait_bounded(child, Duration::from_secs(20));
    assert_eq!(r.status.code(), Some(143), "{}", stderr(&r));
    let before = snapshot(&out);
    let resume = || mmcsim(&["study", &study, "--out", o, "--batch", "1", "--resume"]);
    let refused = |what: &str| {
        let r = resume();
        let err = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{what}: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
        let last = err.lines().last().unwrap_or("");
        assert!(
            last.starts_with("error: ") && last.contains("different study definition"),
            "{what}: {err}"
        );
        assert!(
            snapshot(&out) == before,
            "{what}: the directory was changed"
        );
    };
    // The scenario edited: a different lag rate of the predictor.
    let text = std::fs::read_to_string(&sc).unwrap();
    assert!(text.contains("lag_rate = 5.0"));
    std::fs::write(&sc, text.replace("lag_rate = 5.0", "lag_rate = 4.0")).unwrap();
    refused("scenario edited");
    std::fs::write(&sc, &text).unwrap();
    // The model's arrays edited: one damping ratio.
    let npz = read(&model.join("model.npz"));
    scale_first_zeta(&model, 1.5);
    refused("model arrays edited");
    // Written back, the definition is the same again and the run completes.
    std::fs::write(model.join("model.npz"), npz).unwrap();
    let r = resume();
    ok(&r);
    assert!(
        stderr(&r).contains(&format!(
            "{} of 10 cases computed",
            10 - finished_before(&before)
        )),
        "{}",
        stderr(&r)
    );
    assert!(
        read(&out.join("cases.csv")) == reference,
        "cases.csv differs"
    );
}

/// The finished chunks in a [`snapshot`].
fn finished_before(files: &[(PathBuf, Vec<u8>)]) -> usize {
    files
        .iter()
        .filter(|(p, _)| p.parent().is_some_and(|d| d.ends_with("chunks")))
        .count()
}
