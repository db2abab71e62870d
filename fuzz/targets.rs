//! What each fuzz target does with its input, shared by the libFuzzer targets
//! (`fuzz/fuzz_targets/*.rs`) and the stable replay of the committed corpus
//! (`tests/suite/fuzz_regressions.rs`), so both exercise exactly the same calls.
//!
//! Every target feeds the bytes to one parser through its in-memory entry point, as if
//! they were a file in the repository (so relative references, such as a study's base
//! scenario or a manifest's arrays, resolve to the shipped files), and checks the
//! invariant of docs/reliability.md: the parser returns (no panic, no hang, no
//! allocation sized by a number read from the input) and a rejection is a one-line
//! input error (exit status 2).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mmcsim::io::nastran::{import_bytes, DampingSpec, DofsFile, ImportOptions};
use mmcsim::model::ModalModel;

/// The names of the targets, in the order `fuzz/run-all.sh` runs them.
#[allow(dead_code)] // read by the stable replay and run-all.sh, not by a libFuzzer target
pub const TARGETS: &[&str] = &[
    "scenario_toml",
    "study_toml",
    "model_manifest",
    "npy",
    "npz",
    "inputs_csv",
    "nastran_f06",
    "nastran_punch",
    "dofs_toml",
    "damping_table",
    "identify_csv",
];

/// The largest single allocation a target may make: 64 MiB, hundreds of times the largest
/// input (the seeds are at most 64 KiB and libFuzzer's inputs no longer). An allocation sized
/// by a number read from the input (a header claiming 1e12 modes) goes over it.
pub const ALLOCATION_LIMIT: usize = 64 << 20;

/// The system allocator, aborting the process (the finding) on an allocation over
/// [`ALLOCATION_LIMIT`] instead of trying it: libFuzzer records the input as a crash, and the
/// stable replay's test binary dies with the message.
struct Limited;

// SAFETY: every call is passed to the system allocator unchanged, or aborts.
unsafe impl GlobalAlloc for Limited {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        over_limit(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        over_limit(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        over_limit(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Aborts on a size over [`ALLOCATION_LIMIT`], after a message written without allocating.
fn over_limit(size: usize) {
    if size > ALLOCATION_LIMIT {
        use std::io::Write;
        let _ = std::io::stderr().write_all(
            b"fuzz invariant broken: one allocation over 64 MiB (sized by the input?)\n",
        );
        std::process::abort();
    }
}

#[global_allocator]
static ALLOCATOR: Limited = Limited;

/// The repository root.
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .find(|p| p.join("scenarios").is_dir())
        .expect("the repository root holds scenarios/")
        .to_path_buf()
}

/// The invariant on a parser's answer: success, or one line of input error. With
/// `MMCSIM_FUZZ_VERBOSE` set, the answer is printed (to see what a seed or finding does).
fn check<T>(r: mmcsim::Result<T>) {
    let verbose = std::env::var_os("MMCSIM_FUZZ_VERBOSE").is_some();
    if verbose && r.is_ok() {
        eprintln!("accepted");
    }
    if let Err(e) = r {
        let msg = e.to_string();
        if verbose {
            eprintln!("rejected: {msg}");
        }
        assert!(!msg.is_empty(), "empty error message");
        assert!(
            !msg.contains('\n'),
            "error message of several lines: {msg:?}"
        );
        assert_eq!(e.exit_code(), 2, "not an input error: {msg}");
    }
}

/// The example model, which the input-CSV target reads its columns against.
fn example_model() -> &'static ModalModel {
    static M: OnceLock<ModalModel> = OnceLock::new();
    M.get_or_init(|| {
        mmcsim::io::model_files::load_model(&repo().join("scenarios/example"))
            .expect("the example model loads")
            .model
    })
}

/// DOF bindings on grid points of both real F06 files (tests/data/nastran).
fn bindings() -> &'static DofsFile {
    static B: OnceLock<DofsFile> = OnceLock::new();
    B.get_or_init(|| {
        let text =
            "[[dof]]\nname = \"tip_force_y\"\ngrid = 11\ncomponent = \"T2\"\nkind = \"input\"\n\n\
                    [[dof]]\nname = \"tip_y\"\ngrid = 11\ncomponent = \"T2\"\nkind = \"output\"\n\n\
                    [[dof]]\nname = \"mid_rz\"\ngrid = 6\ncomponent = \"R3\"\nkind = \"output\"\n";
        DofsFile::parse(text, Path::new("fuzz-dofs.toml")).expect("the bindings parse")
    })
}

/// Runs target `name` on `data`; panics (the finding) if the invariant is broken.
pub fn run(name: &str, data: &[u8]) {
    let text = || String::from_utf8_lossy(data);
    match name {
        "scenario_toml" => check(mmcsim::scenario::Scenario::parse(
            &text(),
            &repo().join("scenarios/eos-a1/fuzz.toml"),
        )),
        "study_toml" => check(mmcsim::study::Plan::parse(
            &text(),
            &repo().join("scenarios/eos-a1/studies/fuzz.toml"),
        )),
        "model_manifest" => check(mmcsim::io::model_files::load_model_text(
            &text(),
            &repo().join("scenarios/example/model.toml"),
        )),
        "npy" => check(mmcsim::io::arrays::read_npy_bytes(data, "fuzz.npy")),
        "npz" => {
            for array in ["frequency", "phi_in"] {
                check(mmcsim::io::arrays::read_npz_bytes(data, array, "fuzz.npz"));
            }
        }
        "inputs_csv" => check(mmcsim::io::inputs_csv::InputTable::parse(
            data,
            "fuzz.csv",
            example_model(),
        )),
        "nastran_f06" | "nastran_punch" => {
            let ext = if name == "nastran_f06" { "f06" } else { "pch" };
            check(import_bytes(
                data,
                Path::new(&format!("fuzz.{ext}")),
                bindings(),
                &DampingSpec::Uniform(0.01),
                &ImportOptions::default(),
            ))
        }
        "dofs_toml" => check(DofsFile::parse(&text(), Path::new("fuzz-dofs.toml"))),
        "damping_table" => {
            let spec = DampingSpec::parse_table(&text(), Path::new("fuzz-damping.txt"));
            // A table that parses is applied to modes as an import would.
            check(spec.and_then(|s| s.zetas(&[0.0, 1.0, 60.0, 600.0], &[1, 2, 3, 7])));
        }
        "identify_csv" => check(
            mmcsim::identify::records::Record::parse(data, "fuzz.csv")
                // A record that parses is checked against itself, as `identify` pairs files.
                .and_then(|r| r.check_same_times(&r)),
        ),
        other => panic!("no fuzz target `{other}`"),
    }
}
