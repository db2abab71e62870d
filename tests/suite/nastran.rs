//! Import of real NASTRAN normal-modes output (tests/data/nastran/README.md says
//! where each file comes from).
//!
//! The truth is the printed output itself: the eigenvalue table is read again here
//! by a few lines of independent code, and chosen shape coefficients are the
//! printed numbers, quoted with their line.

use std::path::{Path, PathBuf};

use mmcsim::backend::reference::ReferenceBackend;
use mmcsim::backend::{Backend, BatchSpec, Quantity, Shapes};
use mmcsim::discretize::Hold;
use mmcsim::io::model_files::load_model;
use mmcsim::io::nastran::{
    import, import_to_dir, DampingSpec, ImportOptions, Normalisation, SourceFormat,
};
use mmcsim::model::ModalModel;
use mmcsim::Error;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/nastran")
        .join(name)
}

/// Writes `text` to `dir/name` and returns the path.
fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn dof(name: &str, grid: u64, component: &str, kind: &str) -> String {
    format!("[[dof]]\nname = \"{name}\"\ngrid = {grid}\ncomponent = \"{component}\"\nkind = \"{kind}\"\n\n")
}

const BEAM_DOFS: &[(&str, u64, &str, &str)] = &[
    ("tip_force_y", 11, "T2", "input"),
    ("tip_y", 11, "T2", "output"),
    ("tip_z", 11, "T3", "output"),
    ("mid_rz", 6, "R3", "output"),
    ("mid_y", 6, "T2", "output"),
];

fn dofs_file(dir: &Path, dofs: &[(&str, u64, &str, &str)]) -> PathBuf {
    let text: String = dofs.iter().map(|(n, g, c, k)| dof(n, *g, c, k)).collect();
    write(dir, "dofs.toml", &text)
}

/// The REAL EIGENVALUES table as printed: (mode, eigenvalue, radians, gen. mass, gen. stiffness).
fn printed_table(f06: &Path) -> Vec<(u32, f64, f64, f64, f64)> {
    let text = std::fs::read_to_string(f06).unwrap();
    let start = text.find("R E A L   E I G E N V A L U E S").unwrap();
    let mut rows = Vec::new();
    for line in text[start..].lines().skip(3) {
        let t: Vec<&str> = line.split_whitespace().collect();
        if t.len() != 7 {
            break;
        }
        let f = |i: usize| t[i].parse::<f64>().unwrap();
        rows.push((t[0].parse().unwrap(), f(2), f(3), f(5), f(6)));
    }
    rows
}

fn out_row(m: &ModalModel, name: &str) -> Vec<f64> {
    let r = m.output_index(name).unwrap();
    m.phi_out.row(r).iter().copied().collect()
}

fn in_row(m: &ModalModel, name: &str) -> Vec<f64> {
    let r = m.input_index(name).unwrap();
    m.phi_in.row(r).iter().copied().collect()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn beam(dir: &Path) -> mmcsim::io::nastran::Imported {
    let dofs = dofs_file(dir, BEAM_DOFS);
    import(
        &data("beam_modes.f06"),
        &dofs,
        &DampingSpec::Uniform(0.01),
        &ImportOptions::default(),
    )
    .unwrap()
}

#[test]
fn beam_frequencies_equal_the_eigenvalue_table() {
    let dir = tempfile::tempdir().unwrap();
    let imp = beam(dir.path());
    let table = printed_table(&data("beam_modes.f06"));
    assert_eq!(table.len(), 10);
    assert_eq!(imp.model.n_modes(), 10);
    for (i, &(mode, lambda, radians, _, _)) in table.iter().enumerate() {
        assert_eq!(mode as usize, i + 1);
        let w = imp.model.omega[i];
        // omega = sqrt(EIGENVALUE): squaring gives it back to rounding (2 ulp).
        assert!(rel(w * w, lambda) < 1e-14, "mode {mode}: {w}^2 vs {lambda}");
        // The RADIANS column, printed to 7 digits: within 5e-7 of the truth, as is sqrt(EIGENVALUE).
        assert!(rel(w, radians) < 1e-6, "mode {mode}: {w} vs {radians}");
    }
    let r = &imp.report;
    assert_eq!(r.format, SourceFormat::F06);
    assert_eq!(r.modes, 10);
    assert_eq!(r.points, 12);
    assert!(r.rigid_modes.is_empty());
    assert_eq!(r.solver.as_deref(), Some("SIMCENTER NASTRAN 5/ 9/19"));
    assert_eq!(r.title.as_deref(), Some("SIMPLE BEAM EXAMPLE"));
    assert!(
        r.stiffness_checked && r.stiffness_mismatches.is_empty(),
        "{r}"
    );
    assert!(
        matches!(r.normalisation, Normalisation::Divided { modes: 10, .. }),
        "{r}"
    );
    // Every bound grid has CD = 0 in the echoed GRID entries.
    assert!(r.coordinate_warnings.is_empty(), "{r}");
    assert_eq!(imp.model.name, "SIMPLE BEAM EXAMPLE");
    assert_eq!(imp.model.zeta, vec![0.01; 10]);
    assert_eq!(imp.model.inputs[0].unit, "N");
    assert_eq!(imp.model.outputs[2].unit, "rad");
    assert!(imp.model.outputs[2].description.contains("grid 6 R3"));
    let text = r.to_string();
    assert!(
        text.contains("456.66") && text.contains("11111.5"),
        "frequency range in the report:\n{text}"
    );
}

#[test]
fn beam_shapes_are_the_printed_values_over_sqrt_generalized_mass() {
    let dir = tempfile::tempdir().unwrap();
    let m = beam(dir.path()).model;
    let table = printed_table(&data("beam_modes.f06"));
    let gm = |mode: usize| table[mode - 1].3;
    // (output, mode, printed value, F06 line); the division is the only arithmetic,
    // so the coefficients agree to rounding (1e-15).
    let chosen = [
        ("tip_z", 1, 1.000000E+00, 487),
        ("tip_y", 1, -1.784742E-01, 487),
        ("mid_rz", 1, -2.003778E-02, 482),
        ("tip_y", 2, 1.000000E+00, 506),
        ("mid_rz", 2, 1.122727E-01, 501),
        ("mid_y", 3, 1.000000E+00, 520),
        ("tip_z", 4, -8.325591E-01, 544),
    ];
    for (name, mode, printed, line) in chosen {
        let want = printed / gm(mode).sqrt();
        let got = out_row(&m, name)[mode - 1];
        assert!(
            rel(got, want) < 1e-15,
            "{name} mode {mode} (line {line}): {got} vs {want}"
        );
    }
    assert_eq!(in_row(&m, "tip_force_y"), out_row(&m, "tip_y"));
}

#[test]
fn mass_normalisation_satisfies_the_generalized_stiffness_identity() {
    // With shapes scaled by s = 1/sqrt(M), the mode's generalized mass is 1 and its
    // stiffness omega^2: so M = (printed / imported)^2 and omega^2 * M must give the
    // printed generalized stiffness. Both are printed to 7 digits: 1e-5 is 5x margin.
    let dir = tempfile::tempdir().unwrap();
    let m = beam(dir.path()).model;
    let table = printed_table(&data("beam_modes.f06"));
    let text = std::fs::read_to_string(data("beam_modes.f06")).unwrap();
    // The printed tip row of every mode (the grid 11 lines, in mode order).
    let tips: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| l.starts_with("            11      G"))
        .map(|l| {
            l.split_whitespace()
                .skip(2)
                .map(|v| v.parse().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(tips.len(), 10);
    for (i, &(mode, _, _, _, k_gen)) in table.iter().enumerate() {
        // The larger of T2 and T3 at the tip.
        let (c, name) = if tips[i][1].abs() > tips[i][2].abs() {
            (1, "tip_y")
        } else {
            (2, "tip_z")
        };
        let s = out_row(&m, name)[i] / tips[i][c];
        let implied_mass = 1.0 / (s * s);
        let w2 = m.omega[i] * m.omega[i];
        assert!(
            rel(w2 * implied_mass, k_gen) < 1e-5,
            "mode {mode}: {} vs {k_gen}",
            w2 * implied_mass
        );
    }
}

#[test]
fn a_mode_that_breaks_the_stiffness_identity_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(data("beam_modes.f06")).unwrap();
    let doctored = text.replacen(
        "3.668128E-03        1.830057E+06",
        "3.668128E-03        1.930057E+06",
        1,
    );
    assert_ne!(doctored, text);
    let f06 = write(dir.path(), "doctored.f06", &doctored);
    let dofs = dofs_file(dir.path(), BEAM_DOFS);
    let imp = import(
        &f06,
        &dofs,
        &DampingSpec::Uniform(0.0),
        &ImportOptions::default(),
    )
    .unwrap();
    let modes: Vec<u32> = imp
        .report
        .stiffness_mismatches
        .iter()
        .map(|m| m.mode)
        .collect();
    assert_eq!(modes, vec![5]);
    assert_eq!(imp.report.stiffness_mismatches[0].line, 433);
    assert!(
        imp.report.to_string().contains("mode 5 (line 433)"),
        "{}",
        imp.report
    );
}

const BAH_DOFS: &[(&str, u64, &str, &str)] = &[
    ("root_pitch_torque", 1, "R2", "input"),
    ("tip_twist", 6, "R2", "output"),
    ("root_pitch", 1, "R2", "output"),
    ("box_601_z", 601, "T3", "output"),
    ("box_651_z", 651, "T3", "output"),
    ("box_928_z", 928, "T3", "output"),
];

#[test]
fn bah_rigid_modes_pages_and_coordinate_systems() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BAH_DOFS);
    let f06 = data("BAH_Plane.f06");
    let imp = import(
        &f06,
        &dofs,
        &DampingSpec::Uniform(0.02),
        &ImportOptions::default(),
    )
    .unwrap();
    let (m, r) = (&imp.model, &imp.report);
    let table = printed_table(&f06);
    assert_eq!(m.n_modes(), 10);
    assert_eq!(r.rigid_modes, vec![1, 2]);
    assert_eq!((m.omega[0], m.omega[1]), (0.0, 0.0));
    for (w, row) in m.omega.iter().zip(&table).skip(2) {
        assert!(rel(*w, row.2) < 1e-6, "mode {}", row.0);
    }
    assert_eq!(r.points, 248);
    assert_eq!(r.normalisation, Normalisation::AlreadyUnit);
    assert!(r.stiffness_mismatches.is_empty(), "{r}");
    assert_eq!(r.solver.as_deref(), Some("MSC.NASTRAN 7/ 6/12"));
    // Generalized masses are 1.000000: the printed values are the coefficients.
    let chosen = [
        ("root_pitch", 1, -2.077216E-03), // line 357
        ("tip_twist", 3, -1.356173E-04),  // line 416
        ("box_601_z", 2, -7.155511E-03),  // line 890, first page of mode 2's aero block
        ("box_651_z", 1, -3.169659E-03),  // line 863, second page of mode 1's aero block
        ("box_928_z", 1, 2.761943E-02),   // line 883, last page of mode 1's aero block
    ];
    for (name, mode, printed) in chosen {
        assert_eq!(out_row(m, name)[mode - 1], printed, "{name} mode {mode}");
    }
    // The aerodynamic points have no GRID entry and are printed in ACSID 2: reported.
    let coord = r.coordinate_warnings.join("\n");
    for name in ["box_601_z", "box_651_z", "box_928_z"] {
        assert!(
            coord.contains(&format!("DOF `{name}`")) && coord.contains("ACSID = 2"),
            "{coord}"
        );
    }
    assert!(
        !coord.contains("DOF `tip_twist`") && !coord.contains("DOF `root_pitch`"),
        "{coord}"
    );
    assert!(
        coord.contains("228 printed point(s) have no GRID entry"),
        "{coord}"
    );
    // The flutter eigenvectors later in the file are skipped, and said so.
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("complex eigenvectors")),
        "{r}"
    );
    assert!(
        r.to_string().contains("rigid-body modes: 2 (modes 1, 2"),
        "{r}"
    );
}

#[test]
fn the_rigid_tolerance_is_an_option() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BAH_DOFS);
    let f06 = data("BAH_Plane.f06");
    let run = |tol: f64| {
        let o = ImportOptions {
            rigid_tolerance_hz: tol,
            ..ImportOptions::default()
        };
        import(&f06, &dofs, &DampingSpec::Uniform(0.0), &o).unwrap()
    };
    // The rigid modes print at 3.7e-8 and 2.2e-7 Hz.
    let tight = run(1e-8);
    assert!(tight.report.rigid_modes.is_empty());
    assert!(rel(tight.model.omega[0], 5.329071E-14f64.sqrt()) < 1e-15);
    // Mode 1 is within 10x the tolerance: flagged; mode 2 is not.
    let w = tight.report.warnings.join("\n");
    assert!(
        w.contains("mode(s) 1 are flexible but below 0.0000001 Hz"),
        "{w}"
    );
    // Mode 3 is at 2.454 Hz.
    assert_eq!(run(3.0).report.rigid_modes, vec![1, 2, 3]);
}

/// The response from rest of `q'' + 2 z w q' + w^2 q = sin(W t)`, exact.
fn forced_response(w: f64, z: f64, big_w: f64, t: f64) -> f64 {
    if w == 0.0 {
        return t / big_w - (big_w * t).sin() / (big_w * big_w);
    }
    let d = (w * w - big_w * big_w).powi(2) + (2.0 * z * w * big_w).powi(2);
    let a = (w * w - big_w * big_w) / d;
    let b = -2.0 * z * w * big_w / d;
    let wd = w * (1.0 - z * z).sqrt();
    let c1 = -b;
    let c2 = (z * w * c1 - a * big_w) / wd;
    a * (big_w * t).sin()
        + b * (big_w * t).cos()
        + (-z * w * t).exp() * (c1 * (wd * t).cos() + c2 * (wd * t).sin())
}

#[test]
fn jitter_run_on_the_imported_bah_model() {
    // A 9 Hz pitch torque at the wing root (grid 1, between modes 5 and 6 at 8.70 and
    // 9.00 Hz) and the twist at the tip (grid 6): the model written by the importer,
    // read back and integrated by the CPU backend, against the exact modal response.
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), &BAH_DOFS[..2]);
    let out = dir.path().join("bah_model");
    let imp = import_to_dir(
        &data("BAH_Plane.f06"),
        &dofs,
        &DampingSpec::Uniform(0.02),
        &ImportOptions::default(),
        &out,
    )
    .unwrap();
    let loaded = load_model(&out).unwrap();
    let m = loaded.model;
    assert_eq!(m, imp.model);
    assert_eq!(loaded.metadata["rigid_modes"].as_integer(), Some(2));
    assert!(loaded.metadata["solver"]
        .as_str()
        .unwrap()
        .contains("MSC.NASTRAN"));

    let n = m.n_modes();
    let (dt, steps, torque, big_w) = (5e-5, 40_000usize, 100.0, 2.0 * std::f64::consts::PI * 9.0);
    let spec = BatchSpec {
        dt,
        hold: Hold::FirstOrder,
        n_cases: 1,
        n_modes: n,
        n_inputs: 1,
        omega: m.omega.clone(),
        zeta: m.zeta.clone(),
        phi_in: Shapes::Shared(in_row(&m, "root_pitch_torque")),
        phi_out: Shapes::Shared(out_row(&m, "tip_twist")),
        quantities: vec![Quantity::Displacement],
    };
    let mut batch = ReferenceBackend::new().create_batch(&spec).unwrap();
    let u: Vec<f64> = (0..=steps)
        .map(|k| torque * (big_w * k as f64 * dt).sin())
        .collect();
    let mut y = vec![0.0; steps];
    batch.advance(steps, &u, &mut y).unwrap();

    let (pin, pout) = (in_row(&m, "root_pitch_torque"), out_row(&m, "tip_twist"));
    let exact: Vec<f64> = (1..=steps)
        .map(|k| {
            let t = k as f64 * dt;
            (0..n)
                .map(|i| {
                    pout[i] * pin[i] * torque * forced_response(m.omega[i], m.zeta[i], big_w, t)
                })
                .sum()
        })
        .collect();
    let p2p = |v: &[f64]| {
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().copied().fold(f64::INFINITY, f64::min)
    };
    let (p_sim, p_exact) = (p2p(&y), p2p(&exact));
    let err = y
        .iter()
        .zip(&exact)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // First-order hold interpolates the sine linearly: a relative input error of
    // (W h)^2 / 8 = 4e-7 at h = 5e-5 s, amplified up to Q = 1 / (2 zeta) = 25 by the
    // modes at 8.70 and 9.00 Hz: about 1e-5 of their resonant part, which is a
    // fraction of the peak-to-peak (measured: 7e-7 of it). 1e-5 leaves a margin of 10.
    eprintln!("p2p {p_sim:e} rad (exact {p_exact:e}), max error {err:e} rad");
    assert!(
        err <= 1e-5 * p_exact,
        "max error {err:e} rad vs peak-to-peak {p_exact:e} rad"
    );
    assert!(rel(p_sim, p_exact) < 1e-5, "{p_sim:e} vs {p_exact:e}");
    assert!(
        p_exact > 1e-6,
        "the torque must move the tip: {p_exact:e} rad"
    );
}

#[test]
fn punch_gives_the_same_model_as_the_f06() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BEAM_DOFS);
    let from_f06 = beam(dir.path());
    let opts = ImportOptions {
        generalized_mass_from: Some(data("beam_modes.f06")),
        ..ImportOptions::default()
    };
    let pch = data("beam_modes_real.pch");
    let from_pch = import(&pch, &dofs, &DampingSpec::Uniform(0.01), &opts).unwrap();
    assert_eq!(from_pch.report.format, SourceFormat::Punch);
    assert!(matches!(
        from_pch.report.normalisation,
        Normalisation::Divided { modes: 10, .. }
    ));
    assert!(from_pch.report.stiffness_checked && from_pch.report.stiffness_mismatches.is_empty());
    // The fixture's eigenvalues and shapes are the F06's digits: the models are equal.
    assert_eq!(from_pch.model.omega, from_f06.model.omega);
    assert_eq!(from_pch.model.phi_in, from_f06.model.phi_in);
    assert_eq!(from_pch.model.phi_out, from_f06.model.phi_out);
    assert_eq!(from_pch.model.name, from_f06.model.name);

    // Without generalized masses the shapes are taken as printed, and the report says so.
    let bare = import(
        &pch,
        &dofs,
        &DampingSpec::Uniform(0.01),
        &ImportOptions::default(),
    )
    .unwrap();
    assert_eq!(bare.report.normalisation, Normalisation::Assumed);
    assert_eq!(out_row(&bare.model, "tip_z")[0], 1.0);
    assert!(bare
        .report
        .warnings
        .iter()
        .any(|w| w.contains("no generalized masses")));
    assert!(bare
        .report
        .coordinate_warnings
        .iter()
        .any(|w| w.contains("punch file")));
}

#[test]
fn units_scale_translations_and_rotations() {
    // A model in mm and tonnes: T scales by L/sqrt(M), R by 1/(sqrt(M) L).
    let dir = tempfile::tempdir().unwrap();
    let base = beam(dir.path()).model;
    let text: String = "[units]\nlength = 0.001\nmass = 1000.0\n\n".to_string()
        + &BEAM_DOFS
            .iter()
            .map(|(n, g, c, k)| dof(n, *g, c, k))
            .collect::<String>();
    let dofs = write(dir.path(), "mm.toml", &text);
    let mm = import(
        &data("beam_modes.f06"),
        &dofs,
        &DampingSpec::Uniform(0.01),
        &ImportOptions::default(),
    )
    .unwrap()
    .model;
    let (t, r) = (0.001 / 1000f64.sqrt(), 1.0 / (1000f64.sqrt() * 0.001));
    for i in 0..10 {
        assert!(rel(out_row(&mm, "tip_y")[i], out_row(&base, "tip_y")[i] * t) < 1e-15);
        assert!(rel(out_row(&mm, "mid_rz")[i], out_row(&base, "mid_rz")[i] * r) < 1e-15);
    }
    assert_eq!(mm.omega, base.omega);
}

#[test]
fn damping_table_by_mode() {
    let dir = tempfile::tempdir().unwrap();
    let table = write(dir.path(), "zeta.csv", "mode,zeta\n1-2,0\n3-,1%\n");
    let spec = DampingSpec::parse(table.to_str().unwrap()).unwrap();
    let dofs = dofs_file(dir.path(), BAH_DOFS);
    let m = import(
        &data("BAH_Plane.f06"),
        &dofs,
        &spec,
        &ImportOptions::default(),
    )
    .unwrap()
    .model;
    assert_eq!(m.zeta[..2], [0.0, 0.0]);
    assert!(m.zeta[2..].iter().all(|&z| z == 0.01));
}

/// Runs `import_to_dir` expecting a bad-input error; checks that nothing was
/// written and returns the message.
fn refused(results: &Path, dofs: &Path) -> String {
    let parent = tempfile::tempdir().unwrap();
    let out = parent.path().join("model");
    let e = import_to_dir(
        results,
        dofs,
        &DampingSpec::Uniform(0.01),
        &ImportOptions::default(),
        &out,
    )
    .unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e:?}");
    assert_eq!(e.exit_code(), 2);
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(parent.path()).unwrap().count(),
        0,
        "something was left behind"
    );
    e.to_string()
}

fn lines(text: &str) -> Vec<&str> {
    text.split_inclusive('\n').collect()
}

#[test]
fn complex_modes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), &[("x", 1, "T3", "output")]);
    let e = refused(&data("fsi.pch"), &dofs);
    assert!(
        e.contains("fsi.pch:5: ") && e.contains("complex eigenvectors (REAL-IMAGINARY OUTPUT)"),
        "{e}"
    );
}

#[test]
fn truncated_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BAH_DOFS);
    let text = std::fs::read_to_string(data("BAH_Plane.f06")).unwrap();
    let all = lines(&text);
    // Cut at a line boundary in the middle of mode 7's aerodynamic points.
    let title = "R E A L   E I G E N V E C T O R   N O .          7";
    let second = all
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains(title))
        .nth(1)
        .unwrap()
        .0;
    let cut = second + 30;
    let f = write(dir.path(), "cut.f06", &all[..cut].concat());
    let e = refused(&f, &dofs);
    assert!(
        e.contains(&format!("cut.f06:{cut}: ")) && e.contains("mode 7") && e.contains("truncated"),
        "{e}"
    );

    // Cut inside a row: the short row is named.
    let row = all
        .iter()
        .position(|l| l.starts_with("           655      G"))
        .unwrap();
    let partial = all[..row].concat() + &all[row][..50];
    let f = write(dir.path(), "cut_row.f06", &partial);
    let e = refused(&f, &dofs);
    assert!(
        e.contains(&format!("cut_row.f06:{}: ", row + 1))
            && e.contains("grid point 655 has 2 values"),
        "{e}"
    );
}

#[test]
fn a_mode_missing_from_the_eigenvectors_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BEAM_DOFS);
    let text = std::fs::read_to_string(data("beam_modes.f06")).unwrap();
    let all = lines(&text);
    // Drop mode 4's page (its page header to the next page header).
    let title = all
        .iter()
        .position(|l| l.contains("E I G E N V E C T O R   N O .          4"))
        .unwrap();
    let start = (0..title).rev().find(|&i| all[i].starts_with('1')).unwrap();
    let end = (title..all.len())
        .find(|&i| all[i].starts_with('1'))
        .unwrap();
    let f = write(
        dir.path(),
        "no_mode4.f06",
        &(all[..start].concat() + &all[end..].concat()),
    );
    let e = refused(&f, &dofs);
    // Line 432 is mode 4's row of the eigenvalue table.
    assert!(
        e.contains(
            "no_mode4.f06:432: mode 4 is in the eigenvalue table but has no REAL EIGENVECTOR"
        ),
        "{e}"
    );

    // A mode whose eigenvector lost one page of points.
    let bah = std::fs::read_to_string(data("BAH_Plane.f06")).unwrap();
    let all = lines(&bah);
    let title = "R E A L   E I G E N V E C T O R   N O .          3";
    let second = all
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains(title))
        .nth(2)
        .unwrap()
        .0;
    let start = (0..second)
        .rev()
        .find(|&i| all[i].starts_with('1'))
        .unwrap();
    let end = (second..all.len())
        .find(|&i| all[i].starts_with('1'))
        .unwrap();
    let f = write(
        dir.path(),
        "short3.f06",
        &(all[..start].concat() + &all[end..].concat()),
    );
    let dofs = dofs_file(dir.path(), BAH_DOFS);
    let e = refused(&f, &dofs);
    assert!(
        e.contains("short3.f06:") && e.contains("mode 3 lacks point(s) 651-"),
        "{e}"
    );
}

#[test]
fn bad_dof_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let f06 = data("beam_modes.f06");
    let good = dof("a", 11, "T2", "input");
    let cases = [
        (
            good.clone() + &dof("b", 999, "T1", "output"),
            "dofs.toml:9: ",
            "grid 999 (DOF `b`) is not among the points",
        ),
        (
            good.clone() + &dof("b", 6, "R9", "output"),
            "dofs.toml:10: ",
            "component `R9`",
        ),
        (
            good.clone() + &dof("b", 6, "0", "output"),
            "dofs.toml:10: ",
            "component must be 1-6",
        ),
        (
            good.clone() + &dof("a", 6, "T1", "output"),
            "dofs.toml:8: ",
            "DOF name `a` is used twice (first at line 2)",
        ),
        (
            good.clone() + "[[dof]]\nname = \"c\"\ngrid = 6\ncomponent = 1\n",
            "dofs.toml:7:1: ",
            "missing field `kind`",
        ),
    ];
    for (text, place, what) in cases {
        let dofs = write(dir.path(), "dofs.toml", &text);
        let e = refused(&f06, &dofs);
        assert!(
            e.contains(place) && e.contains(what),
            "{e}\n--- for ---\n{text}"
        );
    }
}

#[test]
fn empty_and_foreign_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let dofs = dofs_file(dir.path(), BEAM_DOFS);
    let e = refused(&write(dir.path(), "empty.f06", ""), &dofs);
    assert!(
        e.starts_with(&format!(
            "{}:1: the file is empty",
            dir.path().join("empty.f06").display()
        )),
        "{e}"
    );
    let e = refused(&write(dir.path(), "notes.txt", "hello\nworld\n"), &dofs);
    assert!(e.contains("notes.txt:1: is neither a NASTRAN F06"), "{e}");
}
