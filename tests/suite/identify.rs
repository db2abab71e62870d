//! `mmcsim identify` (issue 13, section 1) against the independent truth of the project's
//! own exact simulation: records of known modal models simulated by the reference backend
//! (zero-order hold, the exact per-mode step), identified back.
//!
//! * noise-free, a small model and the EOS A-1 model reduced to its significant modes
//!   (rigid body, 22, 42, 150, 153, 155): frequencies within 1e-6 relative, damping 1e-3,
//!   residues 1e-4 (the acceptance of the issue);
//! * white output noise over 30 seeds: the scatter of the identified frequencies and damping
//!   ratios agrees with the reported standard deviation within a factor 2, and a record a
//!   quarter as long reports a larger frequency std dev;
//! * the command: outputs loadable by the model loader, and every bad input one line, exit 2,
//!   nothing written.

use crate::common::mmcsim;

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

use mmcsim::backend::{Backend, ReferenceBackend};
use mmcsim::discretize::Hold;
use mmcsim::fixtures::{stream, sym};
use mmcsim::identify::records::Record;
use mmcsim::identify::{identify, to_model, Identification, Options};
use mmcsim::io::inputs_csv::InputTable;
use mmcsim::io::model_files::load_model;
use mmcsim::model::{Dof, ModalModel, ModeSelection};
use mmcsim::progress::NoProgress;
use mmcsim::simulate::OpenLoop;
use mmcsim::study::sampling::normal_quantile;

const TAU: f64 = 2.0 * std::f64::consts::PI;

fn dof(name: &str, unit: &str) -> Dof {
    Dof {
        name: name.into(),
        unit: unit.into(),
        description: String::new(),
    }
}

/// `[output][sample]` of `model` driven by `u[input][sample]` at step `dt` from rest (ZOH),
/// by the reference backend.
fn simulate(model: &ModalModel, u: &[(usize, Vec<f64>)], dt: f64) -> Vec<Vec<f64>> {
    simulate_held(model, u, dt, Hold::Zero)
}

/// [`simulate`] with the inputs held as `hold` says.
fn simulate_held(
    model: &ModalModel,
    u: &[(usize, Vec<f64>)],
    dt: f64,
    hold: Hold,
) -> Vec<Vec<f64>> {
    let n = u[0].1.len();
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let table = InputTable::from_columns(t, u.to_vec(), "test").unwrap();
    let run = OpenLoop::new(model, vec![table], dt, hold, None, ("m", "dt")).unwrap();
    assert_eq!(run.steps, n - 1);
    let backend = ReferenceBackend::new();
    let mut batch = backend.create_batch(&run.spec).unwrap();
    let p = model.outputs.len();
    let mut y = vec![vec![0.0]; p];
    run.run(batch.as_mut(), &NoProgress, &mut |_, k, _u, out| {
        for s in 0..k {
            for (o, yo) in y.iter_mut().enumerate() {
                yo.push(out[s * p + o]);
            }
        }
        Ok(())
    })
    .unwrap();
    y
}

fn record(place: &str, dt: f64, names: &[&str], columns: Vec<Vec<f64>>) -> Record {
    let n = columns[0].len();
    Record {
        place: place.into(),
        t: (0..n).map(|k| k as f64 * dt).collect(),
        dt,
        names: names.iter().map(|s| s.to_string()).collect(),
        columns,
        lines: Vec::new(),
    }
}

/// A white, zero-order-held excitation: `n` uniform samples in (-amp, amp).
fn excitation(seed: u64, n: usize, amp: f64) -> Vec<f64> {
    let mut rng = stream(seed);
    (0..n).map(|_| amp * sym(&mut rng)).collect()
}

/// Relative error `|a - b| / |b|`.
fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Residue `phi_out[o] phi_in[j]` summed over modes `modes` of `model` (inputs `ins`).
fn residue(model: &ModalModel, modes: &[usize], o: usize, j: usize) -> f64 {
    modes
        .iter()
        .map(|&i| model.phi_out[(o, i)] * model.phi_in[(j, i)])
        .sum()
}

/// Checks every flexible mode of `truth` (in `modes`, by frequency) and the rigid-body
/// residues against `ident`, to the tolerances; returns the worst errors.
fn check_noise_free(ident: &Identification, truth: &ModalModel, inputs: &[usize]) -> [f64; 3] {
    let flex: Vec<usize> = (0..truth.n_modes())
        .filter(|&i| truth.omega[i] > 0.0)
        .collect();
    let rigid = truth.rigid_modes();
    let found_flex: Vec<_> = ident.modes.iter().filter(|m| m.omega > 0.0).collect();
    assert_eq!(
        found_flex.len(),
        flex.len(),
        "flexible modes found: {:?}",
        found_flex.iter().map(|m| m.omega / TAU).collect::<Vec<_>>()
    );
    let mut worst = [0.0f64; 3];
    // `f64::max` drops a NaN (a 0/0 relative error), so each error is checked finite first.
    let mut record = |k: usize, e: f64| {
        assert!(
            e.is_finite(),
            "relative error {e} ({})",
            ["frequency", "damping", "residue"][k]
        );
        worst[k] = worst[k].max(e);
    };
    for (m, &i) in found_flex.iter().zip(&flex) {
        record(0, rel(m.omega, truth.omega[i]));
        record(1, rel(m.zeta, truth.zeta[i]));
        for o in 0..truth.outputs.len() {
            for (jj, &j) in inputs.iter().enumerate() {
                let r = residue(truth, &[i], o, j);
                record(2, rel(m.residue[(o, jj)], r));
            }
        }
    }
    let found_rigid: Vec<_> = ident.modes.iter().filter(|m| m.omega == 0.0).collect();
    assert_eq!(found_rigid.len(), usize::from(!rigid.is_empty()));
    if let Some(m) = found_rigid.first() {
        for o in 0..truth.outputs.len() {
            for (jj, &j) in inputs.iter().enumerate() {
                let r = residue(truth, &rigid, o, j);
                record(2, rel(m.residue[(o, jj)], r));
            }
        }
    }
    println!(
        "worst relative errors: frequency {:.2e}, damping {:.2e}, residue {:.2e}",
        worst[0], worst[1], worst[2]
    );
    assert!(worst[0] <= 1e-6, "frequency {:.2e}", worst[0]);
    assert!(worst[1] <= 1e-3, "damping {:.2e}", worst[1]);
    assert!(worst[2] <= 1e-4, "residue {:.2e}", worst[2]);
    worst
}

/// Two flexible modes and a rigid body, two inputs, two outputs: noise-free records give the
/// model back, and the identified model re-simulates the record.
#[test]
fn noise_free_small_model_is_recovered() {
    let model = ModalModel {
        name: "small".into(),
        omega: vec![0.0, TAU * 0.4, TAU * 1.7],
        zeta: vec![0.0, 0.01, 0.03],
        inputs: vec![dof("u1", "N*m"), dof("u2", "N*m")],
        outputs: vec![dof("y1", "rad"), dof("y2", "rad")],
        phi_in: DMatrix::from_row_slice(2, 3, &[0.02, 0.5, -0.3, 0.01, 0.2, 0.6]),
        phi_out: DMatrix::from_row_slice(2, 3, &[0.03, 0.4, 0.1, -0.02, -0.7, 0.5]),
    };
    let (dt, n) = (0.05, 3000);
    let u = vec![(0, excitation(1, n, 1.0)), (1, excitation(2, n, 1.0))];
    let y = simulate(&model, &u, dt);
    let ins = record(
        "in.csv",
        dt,
        &["u1", "u2"],
        u.iter().map(|c| c.1.clone()).collect(),
    );
    let outs = record("out.csv", dt, &["y1", "y2"], y);
    let ident = identify(&ins, &outs, &Options::default()).unwrap();
    check_noise_free(&ident, &model, &[0, 1]);
    // The identified model reproduces the transfer functions: re-simulated, it gives the record.
    let back = to_model(
        &ident,
        "identified",
        model.inputs.clone(),
        model.outputs.clone(),
    );
    let y2 = simulate(&back, &u, dt);
    for (a, b) in y2.iter().zip(&outs.columns) {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (x, z)| m.max((x - z).abs()));
        assert!(
            err <= 1e-6 * scale,
            "re-simulation error {err:e} of {scale:e}"
        );
    }
}

/// Inputs linear between samples (`--hold foh`): the same exactness, the first-order-hold
/// step in the basis and the `D` term in the observer.
#[test]
fn noise_free_first_order_hold_is_recovered() {
    let model = ModalModel {
        name: "foh".into(),
        omega: vec![TAU * 0.6, TAU * 2.2],
        zeta: vec![0.015, 0.04],
        inputs: vec![dof("u", "N*m")],
        outputs: vec![dof("y", "rad")],
        phi_in: DMatrix::from_row_slice(1, 2, &[0.7, 0.4]),
        phi_out: DMatrix::from_row_slice(1, 2, &[1.1, -0.9]),
    };
    let (dt, n) = (0.04, 2500);
    let u = vec![(0, excitation(8, n, 1.0))];
    let y = simulate_held(&model, &u, dt, Hold::FirstOrder);
    let ins = record("in.csv", dt, &["u"], vec![u[0].1.clone()]);
    let outs = record("out.csv", dt, &["y"], y);
    let opts = Options {
        band_hz: Some((0.1, 5.0)),
        hold: Hold::FirstOrder,
        ..Options::default()
    };
    let ident = identify(&ins, &outs, &opts).unwrap();
    check_noise_free(&ident, &model, &[0]);
}

fn eos_reduced() -> (ModalModel, Vec<usize>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/model");
    let full = load_model(&path).unwrap().model;
    let keep = ModeSelection::parse("rigid+22,42,150,153,155", "test")
        .unwrap()
        .resolve(&full, "test")
        .unwrap();
    let input = full.input_index("modis_t_roll_torque").unwrap();
    (full.subset(&keep), vec![input])
}

/// The EOS A-1 model reduced to the significant modes of the MODIS-T case, driven by a white
/// roll torque at MODIS-T, seen at the NAVBASE roll gyro and the CERES line of sight.
#[test]
fn noise_free_eos_significant_modes_are_recovered() {
    let (model, ins) = eos_reduced();
    let outputs = ["navbase_roll", "ceres_los_roll"];
    let rows: Vec<usize> = outputs
        .iter()
        .map(|n| model.output_index(n).unwrap())
        .collect();
    let mut m = model.clone();
    m.outputs = rows.iter().map(|&r| model.outputs[r].clone()).collect();
    m.phi_out = DMatrix::from_fn(rows.len(), model.n_modes(), |o, i| {
        model.phi_out[(rows[o], i)]
    });
    let (dt, n) = (0.01, 12_000);
    let u = vec![(ins[0], excitation(3, n, 10.0))];
    let y = simulate(&m, &u, dt);
    let inr = record("in.csv", dt, &["modis_t_roll_torque"], vec![u[0].1.clone()]);
    let outr = record("out.csv", dt, &outputs, y);
    let opts = Options {
        band_hz: Some((0.0, 45.0)),
        ..Options::default()
    };
    let ident = identify(&inr, &outr, &opts).unwrap();
    check_noise_free(&ident, &m, &ins);
    // 120 s cannot resolve the 0.208 Hz mode's half-power bandwidth (1/(2 zeta f) = 1603 s):
    // exact data still give its damping, but the report says so.
    let array = ident
        .modes
        .iter()
        .find(|m| (m.omega / TAU - 0.208).abs() < 1e-3)
        .unwrap();
    assert!(!array.bandwidth_resolved);
    assert!(
        ident
            .warnings
            .iter()
            .any(|w| w.contains("0.208000 Hz") && w.contains("not resolved")),
        "{:?}",
        ident.warnings
    );
}

/// A small two-mode model with white output noise at 5 % of each output's RMS.
fn noisy_run(seed: u64, n: usize) -> Identification {
    let model = ModalModel {
        name: "noisy".into(),
        omega: vec![TAU * 0.5, TAU * 1.3],
        zeta: vec![0.02, 0.01],
        inputs: vec![dof("u", "N*m")],
        outputs: vec![dof("y", "rad")],
        phi_in: DMatrix::from_row_slice(1, 2, &[1.0, 0.6]),
        phi_out: DMatrix::from_row_slice(1, 2, &[1.0, -0.8]),
    };
    let dt = 0.05;
    // One excitation for every seed: the scatter is the noise's alone.
    let u = vec![(0, excitation(99, n, 1.0))];
    let mut y = simulate(&model, &u, dt).remove(0);
    let rms = (y.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    let mut rng = stream(1000 + seed);
    for v in y.iter_mut() {
        *v += 0.05 * rms * normal_quantile(rng.uniform());
    }
    let ins = record("in.csv", dt, &["u"], vec![u[0].1.clone()]);
    let outs = record("out.csv", dt, &["y"], vec![y]);
    let opts = Options {
        band_hz: Some((0.2, 3.0)),
        max_order: 12,
        ..Options::default()
    };
    identify(&ins, &outs, &opts).unwrap()
}

/// Over 30 noise seeds the sample standard deviation of each identified frequency is within a
/// factor 2 of the mean reported one (30 seeds estimate a standard deviation to about 13 %,
/// so an honest report lands well inside; an optimistic or pessimistic one by 2x fails), and
/// a record a quarter as long reports larger deviations.
#[test]
fn reported_frequency_std_matches_the_scatter_over_30_seeds() {
    let seeds = 30;
    let n = 4000;
    let truth = [0.5, 1.3];
    let mut est = vec![Vec::new(); 2];
    let mut reported = vec![Vec::new(); 2];
    // Damping estimates and reported std devs: the same factor-2 check.
    let (mut zest, mut zrep) = (vec![Vec::new(); 2], vec![Vec::new(); 2]);
    for seed in 0..seeds {
        let ident = noisy_run(seed, n);
        let flex: Vec<_> = ident.modes.iter().filter(|m| m.omega > 0.0).collect();
        assert_eq!(
            flex.len(),
            2,
            "seed {seed}: {:?}",
            flex.iter().map(|m| m.omega / TAU).collect::<Vec<_>>()
        );
        for (k, m) in flex.iter().enumerate() {
            est[k].push(m.omega / TAU);
            reported[k].push(m.omega_std.unwrap() / TAU);
            zest[k].push(m.zeta);
            zrep[k].push(m.zeta_std.unwrap());
        }
    }
    let short = noisy_run(0, n / 4);
    for (k, (est_k, rep_k)) in est.iter().zip(&reported).enumerate() {
        let mean = est_k.iter().sum::<f64>() / seeds as f64;
        let scatter =
            (est_k.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / (seeds - 1) as f64).sqrt();
        let rep = rep_k.iter().sum::<f64>() / seeds as f64;
        let ratio = scatter / rep;
        println!("mode {k} ({} Hz): mean {mean:.6} Hz, scatter {scatter:.3e} Hz, reported {rep:.3e} Hz, ratio {ratio:.2}", truth[k]);
        assert!(
            (0.5..=2.0).contains(&ratio),
            "mode {k}: scatter/reported = {ratio}"
        );
        assert!((mean - truth[k]).abs() < 3.0 * rep + 3.0 * scatter / (seeds as f64).sqrt());
        let zmean = zest[k].iter().sum::<f64>() / seeds as f64;
        let zscatter =
            (zest[k].iter().map(|z| (z - zmean).powi(2)).sum::<f64>() / (seeds - 1) as f64).sqrt();
        let zr = zrep[k].iter().sum::<f64>() / seeds as f64;
        let zratio = zscatter / zr;
        println!("  damping: mean {zmean:.4e}, scatter {zscatter:.3e}, reported {zr:.3e}, ratio {zratio:.2}");
        assert!(
            (0.5..=2.0).contains(&zratio),
            "mode {k}: damping scatter/reported = {zratio}"
        );
        let s = short.modes.iter().filter(|m| m.omega > 0.0).nth(k).unwrap();
        println!(
            "  a quarter of the record: reported {:.3e} Hz",
            s.omega_std.unwrap() / TAU
        );
        assert!(
            s.omega_std.unwrap() / TAU > 1.5 * rep,
            "short record reports {} vs {rep}",
            s.omega_std.unwrap() / TAU
        );
    }
}

/// Orders the memory cannot hold are refused before anything is allocated, naming
/// `--max-order` and the largest order that fits; orders past the cap or overflowing the
/// sizes are refused, not wrapped (release builds have no overflow checks).
#[test]
fn orders_beyond_the_cap_or_the_memory_budget_are_refused() {
    use mmcsim::identify::{plan, MAX_ORDER_CAP};
    // 200 000 samples, one input, one output: order 400 needs 24 (n - p) (1 + 2 p) bytes of
    // regressor copies with p = 800 (and 46 MB of Hankel), about 7.2 GiB, above the 4 GiB budget.
    let n = 200_000;
    let (inr, outr) = (
        record("in.csv", 0.01, &["u"], vec![vec![0.0; n]]),
        record("out.csv", 0.01, &["y"], vec![vec![0.0; n]]),
    );
    let opts = |max_order| Options {
        max_order,
        ..Options::default()
    };
    let e = plan(&inr, &outr, &opts(MAX_ORDER_CAP))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("--max-order: order 400 needs 7.2 GiB"), "{e}");
    assert!(!e.contains('\n'));
    let fits: usize = e.rsplit(' ').next().unwrap().parse().unwrap();
    assert!((200..400).contains(&fits), "{e}");
    plan(&inr, &outr, &opts(fits)).unwrap();
    plan(&inr, &outr, &opts(fits + 1)).unwrap_err();
    for order in [MAX_ORDER_CAP + 1, usize::MAX / 2 + 1, usize::MAX] {
        let e = plan(&inr, &outr, &opts(order)).unwrap_err().to_string();
        assert!(
            e.starts_with("--max-order: must be from 2 (one mode) to 400"),
            "{e}"
        );
    }
}

/// A record built in memory with no DOF column or ragged columns is an input error, not a
/// panic (division by zero columns, an index past a short column).
#[test]
fn hand_built_records_of_bad_shape_are_refused() {
    let n = 500;
    let good = record("in.csv", 0.01, &["u"], vec![excitation(1, n, 1.0)]);
    let mut none = record("out.csv", 0.01, &["y"], vec![vec![0.0; n]]);
    none.names.clear();
    none.columns.clear();
    let ragged = record(
        "out.csv",
        0.01,
        &["y", "z"],
        vec![vec![0.0; n], vec![0.0; n - 1]],
    );
    let short_names = Record {
        names: vec!["y".into(), "z".into()],
        ..record("out.csv", 0.01, &["y"], vec![vec![0.0; n]])
    };
    for (bad, want) in [
        (&none, "out.csv: has no DOF column"),
        (&ragged, "out.csv: z: has 499 samples, `t` has 500"),
        (&short_names, "out.csv: has 1 columns for 2 names"),
    ] {
        let e = identify(&good, bad, &Options::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(want), "{e}");
        let e = identify(bad, &good, &Options::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(want), "{e}");
    }
}

// ----- the command -----

fn write_csv(path: &Path, names: &[&str], t: &[f64], cols: &[Vec<f64>]) {
    let mut s = format!("t,{}\n", names.join(","));
    for (k, tk) in t.iter().enumerate() {
        s.push_str(&format!("{tk}"));
        for c in cols {
            s.push_str(&format!(",{:e}", c[k]));
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// The records of a one-mode model, written as CSV into `dir`: (inputs, outputs).
fn one_mode_csvs(dir: &Path) -> (PathBuf, PathBuf, Vec<f64>, Vec<f64>, Vec<f64>) {
    let model = ModalModel {
        name: "one".into(),
        omega: vec![TAU * 0.8],
        zeta: vec![0.02],
        inputs: vec![dof("u", "N*m")],
        outputs: vec![dof("y", "rad")],
        phi_in: DMatrix::from_element(1, 1, 0.5),
        phi_out: DMatrix::from_element(1, 1, 2.0),
    };
    let (dt, n) = (0.05, 1200);
    let u = excitation(5, n, 1.0);
    let y = simulate(&model, &[(0, u.clone())], dt).remove(0);
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let (i, o) = (dir.join("in.csv"), dir.join("out.csv"));
    write_csv(&i, &["u"], &t, std::slice::from_ref(&u));
    write_csv(&o, &["y"], &t, std::slice::from_ref(&y));
    (i, o, t, u, y)
}

/// The command writes a model the loader reads (one mode at 0.8 Hz, residue 1.0), the report
/// and the diagram, and nothing else.
#[test]
fn identify_command_writes_a_loadable_model_report_and_diagram() {
    let d = tempfile::tempdir().unwrap();
    let (i, o, ..) = one_mode_csvs(d.path());
    let out = d.path().join("id");
    let r = mmcsim(&[
        "identify",
        "--inputs",
        i.to_str().unwrap(),
        "--outputs",
        o.to_str().unwrap(),
        "--band-hz",
        "0.1",
        "5",
        "--max-order",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let loaded = load_model(&out).unwrap().model;
    assert_eq!(loaded.n_modes(), 1);
    assert!(rel(loaded.omega[0], TAU * 0.8) < 1e-6, "{:?}", loaded.omega);
    assert!(rel(loaded.zeta[0], 0.02) < 1e-3);
    assert!(rel(loaded.phi_out[(0, 0)] * loaded.phi_in[(0, 0)], 1.0) < 1e-4);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("identify.json")).unwrap()).unwrap();
    let mode = &json["modes"][0];
    for key in [
        "frequency_hz",
        "frequency_std_hz",
        "damping",
        "damping_std",
        "stabilisation",
    ] {
        assert!(mode[key].is_number(), "{key}: {mode}");
    }
    assert!(json["fit"]["y"]["fit_residual"].as_f64().unwrap() < 1e-6);
    assert_eq!(json["converged"], serde_json::json!(true), "{json}");
    assert!(json["unconverged_reason"].is_null());
    let svg = std::fs::read_to_string(out.join("stabilisation.svg")).unwrap();
    assert!(svg.starts_with("<svg"));
    let mut names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "identify.json",
            "model.npz",
            "model.toml",
            "stabilisation.svg"
        ]
    );
}

/// Every bad input: exit 2, one line naming the file (and line or field), nothing written.
#[test]
fn bad_identify_inputs_are_one_line_exit_2_and_write_nothing() {
    let d = tempfile::tempdir().unwrap();
    let (i, o, t, u, y) = one_mode_csvs(d.path());
    let p = |name: &str| d.path().join(name);
    let mut t_shift = t.clone();
    t_shift[10] += 0.01;
    // Mismatched times, but each file uniform: the outputs start one sample later.
    let t_late: Vec<f64> = t.iter().map(|v| v + 0.05).collect();
    write_csv(&p("late.csv"), &["y"], &t_late, std::slice::from_ref(&y));
    write_csv(
        &p("nonuniform.csv"),
        &["y"],
        &t_shift,
        std::slice::from_ref(&y),
    );
    let mut y_nan = y.clone();
    y_nan[7] = f64::NAN;
    write_csv(&p("nan.csv"), &["y"], &t, &[y_nan]);
    write_csv(&p("short_in.csv"), &["u"], &t[..40], &[u[..40].to_vec()]);
    write_csv(&p("short_out.csv"), &["y"], &t[..40], &[y[..40].to_vec()]);
    std::fs::write(p("nocol.csv"), "t\n0\n0.05\n0.1\n").unwrap();
    let model_dir = p("ref");
    let gen = mmcsim(&[
        "model",
        "generate",
        "example",
        "--out",
        model_dir.to_str().unwrap(),
    ]);
    assert!(gen.status.success());
    let (i, o) = (
        i.to_str().unwrap().to_string(),
        o.to_str().unwrap().to_string(),
    );
    let s = |x: PathBuf| x.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            vec!["--outputs".into(), s(p("late.csv"))],
            format!("{}:2: time", s(p("late.csv"))),
        ),
        (
            vec!["--outputs".into(), s(p("nonuniform.csv"))],
            format!(
                "{}:12:1: non-uniform sample spacing",
                s(p("nonuniform.csv"))
            ),
        ),
        (
            vec!["--outputs".into(), s(p("nan.csv"))],
            format!("{}:9:2: value NaN is not finite", s(p("nan.csv"))),
        ),
        (
            vec!["--band-hz".into(), "0.1".into(), "30".into()],
            "--band-hz: too few samples for the band: 30 Hz is above the Nyquist".into(),
        ),
        (
            vec!["--band-hz".into(), "0.01".into(), "5".into()],
            "--band-hz: too few samples for the band: the record".into(),
        ),
        (
            vec!["--max-order".into(), "400".into()],
            "--max-order: order 400 is above what the data support".into(),
        ),
        (
            vec!["--max-order".into(), usize::MAX.to_string()],
            "--max-order: must be from 2 (one mode) to 400".into(),
        ),
        (
            vec![
                "--inputs".into(),
                s(p("short_in.csv")),
                "--outputs".into(),
                s(p("short_out.csv")),
                "--band-hz".into(),
                "0".into(),
                "5".into(),
            ],
            "--max-order: order 8 is above what the data support".into(),
        ),
        (
            vec!["--outputs".into(), s(p("nocol.csv"))],
            format!("{}:1: has only the column `t`", s(p("nocol.csv"))),
        ),
        (
            vec!["--model".into(), s(model_dir.clone())],
            format!("{i}:1: column `u` is not an input DOF"),
        ),
    ];
    for (extra, want) in cases {
        let out = p("out");
        let mut args: Vec<String> = vec![
            "identify".into(),
            "--inputs".into(),
            i.clone(),
            "--outputs".into(),
            o.clone(),
            "--band-hz".into(),
            "0.1".into(),
            "5".into(),
            "--max-order".into(),
            "8".into(),
            "--out".into(),
            s(out.clone()),
        ];
        // The case's own options replace the defaults.
        args.extend(extra);
        let args = dedupe(args);
        let r = mmcsim(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(&want), "want `{want}` in: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

/// `args` with each option kept once, its last occurrence winning (clap refuses repeats).
fn dedupe(args: Vec<String>) -> Vec<String> {
    let mut opts: Vec<(String, Vec<String>)> = Vec::new();
    let mut it = args.into_iter().skip(1).peekable();
    while let Some(a) = it.next() {
        let mut vals = Vec::new();
        while let Some(v) = it.peek() {
            if v.starts_with("--") {
                break;
            }
            vals.push(it.next().unwrap());
        }
        opts.retain(|(k, _)| *k != a);
        opts.push((a, vals));
    }
    let mut out = vec!["identify".to_string()];
    for (k, v) in opts {
        out.push(k);
        out.extend(v);
    }
    out
}
