//! Issue 13, section 2: the identification experiment with the ACS in the loop and the
//! identified predictor, against independent truths: the model's own open-loop modes and the
//! closed-loop poles of the sampled loop (`AcsDesign::analyse`), and the jitter of the
//! finite-element predictor holding the truth's exact values of the identified modes.

use mmcsim::acs::{AcsDesign, AcsParams, AcsPlant};
use mmcsim::backend::ReferenceBackend;
use mmcsim::identify::experiment::{
    identify_experiment, prbs, predictor_model, Experiment, ExperimentAcs, Sensor,
};
use mmcsim::identify::Options;
use mmcsim::model::{Dof, ModalModel};

const TAU: f64 = 2.0 * std::f64::consts::PI;

fn dof(name: &str, unit: &str) -> Dof {
    Dof {
        name: name.into(),
        unit: unit.into(),
        description: String::new(),
    }
}

/// A small spacecraft: three rigid rotations (inertia 2000, 3000, 2500 kg m^2) and two
/// flexible modes (0.12 Hz and 0.55 Hz) that the roll gyro and wheel see strongly. Inputs:
/// an excitation torque on roll, the three wheels; outputs: the three gyros and an
/// instrument base roll.
fn small_spacecraft() -> ModalModel {
    let inertia = [2000.0f64, 3000.0, 2500.0];
    let r = inertia.map(|i| 1.0 / i.sqrt());
    // columns: rigid roll, rigid pitch, rigid yaw, flex 1, flex 2
    let phi_in = nalgebra::DMatrix::from_row_slice(
        4,
        5,
        &[
            r[0], 0.0, 0.0, 0.012, 0.006, // excitation (roll)
            r[0], 0.0, 0.0, 0.010, -0.004, // wheel roll
            0.0, r[1], 0.0, 0.003, 0.002, // wheel pitch
            0.0, 0.0, r[2], 0.001, 0.005, // wheel yaw
        ],
    );
    let phi_out = nalgebra::DMatrix::from_row_slice(
        4,
        5,
        &[
            r[0], 0.0, 0.0, 0.009, -0.003, // gyro roll
            0.0, r[1], 0.0, 0.002, 0.001, // gyro pitch
            0.0, 0.0, r[2], 0.001, 0.004, // gyro yaw
            r[0], 0.0, 0.0, 0.015, 0.008, // base roll
        ],
    );
    ModalModel {
        name: "small".into(),
        omega: vec![0.0, 0.0, 0.0, TAU * 0.12, TAU * 0.55],
        zeta: vec![0.0, 0.0, 0.0, 0.004, 0.008],
        inputs: vec![
            dof("exc_roll", "N*m"),
            dof("rw_torque_roll", "N*m"),
            dof("rw_torque_pitch", "N*m"),
            dof("rw_torque_yaw", "N*m"),
        ],
        outputs: vec![
            dof("navbase_roll", "rad"),
            dof("navbase_pitch", "rad"),
            dof("navbase_yaw", "rad"),
            dof("base_roll", "rad"),
        ],
        phi_in,
        phi_out,
    }
}

/// The project's ACS design (0.03 Hz bandwidth, 10 Hz) on the small spacecraft.
fn small_acs(model: &ModalModel) -> (AcsDesign, AcsPlant) {
    let plant = AcsPlant::from_model(
        model,
        ["navbase_roll", "navbase_pitch", "navbase_yaw"],
        ["rw_torque_roll", "rw_torque_pitch", "rw_torque_yaw"],
        5.0,
        "test",
    )
    .unwrap();
    let acs = AcsDesign::new(&AcsParams::default(), Some(plant.inertia), "test").unwrap();
    (acs, plant)
}

/// A noise-free closed-loop experiment on the small spacecraft: PRBS on the roll excitation,
/// 20 Hz sensors, 600 s.
fn closed_loop_experiment(acs: &AcsDesign) -> Experiment {
    let dt = 0.05;
    let samples = 12_000;
    let steps = (acs.discrete.ts / dt).round() as usize;
    Experiment {
        dt,
        samples,
        excitation: vec![(0, prbs(samples, 4, 1.0, 7))],
        sensors: (0..4)
            .map(|row| Sensor {
                row,
                sigma: 0.0,
                quantum: 0.0,
            })
            .collect(),
        acs: Some(ExperimentAcs {
            discrete: acs.discrete.clone(),
            gyro: [0, 1, 2],
            wheel: [1, 2, 3],
            steps,
        }),
        seed: 1,
    }
}

/// The direct method with known plant inputs recovers the OPEN-loop modes: noise-free, with
/// the ACS closed, the identified frequencies equal the model's within 1e-6 relative (the
/// acceptance of section 1; measured 5.7e-13 and 4.7e-15), and they are not the closed-loop
/// poles: the 0.12 Hz mode's closed-loop pole (`AcsDesign::analyse`) is 4.5e-3 away, far
/// beyond the tolerance, so the test tells the two apart.
/// The recorded wheel torques are the ACS's own (not zero): the loop acted.
#[test]
fn closed_loop_experiment_identifies_the_open_loop_modes() {
    let model = small_spacecraft();
    let (acs, plant) = small_acs(&model);
    let exp = closed_loop_experiment(&acs);
    let opts = Options {
        band_hz: Some((0.0, 2.0)),
        ..Options::default()
    };
    let (record, ident) =
        identify_experiment(&exp, &model, &ReferenceBackend::new(), &opts).unwrap();
    let wheel_rms = (record.inputs.columns[1].iter().map(|v| v * v).sum::<f64>()
        / record.inputs.t.len() as f64)
        .sqrt();
    assert!(
        wheel_rms > 1e-3,
        "the ACS did not act: wheel roll RMS {wheel_rms}"
    );
    let closed = acs.analyse(&plant.flex).unwrap();
    let flex: Vec<_> = ident.modes.iter().filter(|m| m.omega > 0.0).collect();
    assert_eq!(
        flex.len(),
        2,
        "{:?}",
        ident
            .modes
            .iter()
            .map(|m| m.omega / TAU)
            .collect::<Vec<_>>()
    );
    for (m, &w) in flex.iter().zip(&model.omega[3..]) {
        let f_true = w / TAU;
        let f_id = m.omega / TAU;
        let err = (f_id / f_true - 1.0).abs();
        // the closed-loop pole nearest the mode
        let cl = closed
            .poles
            .iter()
            .min_by(|a, b| {
                (a.freq_hz - f_true)
                    .abs()
                    .total_cmp(&(b.freq_hz - f_true).abs())
            })
            .unwrap();
        let shift = (cl.freq_hz / f_true - 1.0).abs();
        let err_cl = (f_id / cl.freq_hz - 1.0).abs();
        eprintln!(
            "mode {f_true:.6} Hz: identified {f_id:.12} (rel err {err:.2e}); closed-loop pole {:.9} Hz (shift {shift:.2e}), identified vs closed-loop {err_cl:.2e}",
            cl.freq_hz
        );
        assert!(
            err < 1e-6,
            "identified {f_id} vs open-loop {f_true}: {err:e}"
        );
        if f_true < 0.2 {
            // The mode the 0.03 Hz loop reaches (measured: the pole moves 4.5e-3; the
            // 0.55 Hz mode, beyond the structural filter, moves 5e-10 and tells nothing).
            assert!(
                shift > 1e-6,
                "the closed-loop pole moved only {shift:e}: the test cannot tell them apart"
            );
            assert!(
                err_cl > 1e-6,
                "identified equals the closed-loop pole: {err_cl:e}"
            );
        }
        let zeta_true = model.zeta[3 + flex.iter().position(|x| std::ptr::eq(*x, *m)).unwrap()];
        assert!(
            (m.zeta / zeta_true - 1.0).abs() < 1e-3,
            "damping {} vs {zeta_true}",
            m.zeta
        );
    }
    // The predictor model on the truth's DOFs reproduces the residues at the recorded rows.
    let pm = predictor_model(&ident, &record, &model);
    assert_eq!(pm.inputs.len(), model.inputs.len());
    for (k, &w) in model.omega[3..].iter().enumerate() {
        let i = (0..pm.n_modes())
            .min_by(|&a, &b| (pm.omega[a] - w).abs().total_cmp(&(pm.omega[b] - w).abs()))
            .unwrap();
        let (mi, mo) = (3 + k, 3usize);
        let r_true = model.phi_out[(mo, mi)] * model.phi_in[(0, mi)];
        let r_id = pm.phi_out[(mo, i)] * pm.phi_in[(0, i)];
        assert!(
            (r_id / r_true - 1.0).abs() < 1e-4,
            "residue {r_id} vs {r_true}"
        );
    }
}

/// The predictor's refit of the residues at given poles (`identify::refit_residues`, used
/// when the predictor leaves identified modes out), against the model's own residues: on the
/// noise-free closed-loop record of the small spacecraft, at the model's exact poles (the
/// residues handed in are zeros: the refit does not read them), every flexible residue
/// `phi_out phi_in^T` at the recorded rows and the rigid term's are recovered to 1e-5 of the
/// largest (measured 9e-9 to 2.4e-7: the wheel columns are driven only by the ACS's
/// reactions, which follow the outputs, so their least squares is ill-conditioned), the
/// excitation column of each flexible residue to 1e-6 of itself; a computational term added
/// beside them (1.5 Hz, damping 0.4, the kind the MODIS-T fits produce) takes a residue below
/// 1e-5 of theirs (measured 1.4e-6) and leaves them within the same tolerance.
#[test]
fn refit_residues_at_the_true_poles_recover_the_model() {
    use mmcsim::identify::{refit_residues, IdentifiedMode};
    let model = small_spacecraft();
    let (acs, _) = small_acs(&model);
    let exp = closed_loop_experiment(&acs);
    let record = exp.run(&model, &ReferenceBackend::new()).unwrap();
    let mode = |omega: f64, zeta: f64| IdentifiedMode {
        omega,
        zeta,
        omega_std: Some(0.0),
        zeta_std: Some(0.0),
        residue: nalgebra::DMatrix::zeros(record.output_rows.len(), record.input_rows.len()),
        rank_one_share: 1.0,
        significance: 1.0,
        stabilisation: None,
        bandwidth_resolved: true,
    };
    let truth_residue = |cols: &[usize]| {
        nalgebra::DMatrix::from_fn(record.output_rows.len(), record.input_rows.len(), |o, i| {
            cols.iter()
                .map(|&c| {
                    model.phi_out[(record.output_rows[o], c)]
                        * model.phi_in[(record.input_rows[i], c)]
                })
                .sum::<f64>()
        })
    };
    let want = [
        truth_residue(&[3]),
        truth_residue(&[4]),
        truth_residue(&[0, 1, 2]),
    ];
    let scale = want.iter().map(|r| r.amax()).fold(0.0, f64::max);
    let poles = vec![
        mode(model.omega[3], model.zeta[3]),
        mode(model.omega[4], model.zeta[4]),
        mode(0.0, 0.0),
    ];
    let opts = Options::default();
    let got = refit_residues(&record.inputs, &record.outputs, &opts, &poles).unwrap();
    for (g, w) in got.iter().zip(&want) {
        eprintln!(
            "refit error {:.2e} of the largest residue",
            (g - w).amax() / scale
        );
        assert!((g - w).amax() < 1e-5 * scale, "{g} vs {w}");
    }
    for (g, w) in got.iter().zip(&want).take(2) {
        for o in 0..w.nrows() {
            assert!((g[(o, 0)] / w[(o, 0)] - 1.0).abs() < 1e-6, "{g} vs {w}");
        }
    }
    let mut with_extra = poles.clone();
    with_extra.insert(2, mode(TAU * 1.5, 0.4));
    let extra = refit_residues(&record.inputs, &record.outputs, &opts, &with_extra).unwrap();
    eprintln!(
        "computational term: {:.2e} of the largest residue",
        extra[2].amax() / scale
    );
    assert!(extra[2].amax() < 1e-5 * scale, "{}", extra[2]);
    for (g, w) in [&extra[0], &extra[1], &extra[3]].into_iter().zip(&want) {
        assert!((g - w).amax() < 1e-5 * scale, "{g} vs {w}");
    }
}

/// The MODIS-T scenario shortened to `duration` s (its model path made absolute).
fn modis_t_text(duration: f64, extra_mmc: &str) -> String {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1");
    let text = std::fs::read_to_string(dir.join("modis_t.toml")).unwrap();
    text.replace("duration = 1100.0", &format!("duration = {duration}"))
        .replace("windows = [1.0, 9.0, 60.0, 1000.0]", "windows = [1.0, 9.0]")
        .replace("lag_rate = 5.0", &format!("lag_rate = 5.0\n{extra_mmc}"))
}

/// The plumbing of the identified predictor: a predictor model on the truth's DOFs that IS
/// the finite-element predictor (the truth's rigid+22 with its exact values: perfect
/// knowledge) gives the finite-element predictor's jitter bit for bit, so any difference an
/// identified model makes is the identification's, not the pipeline's.
#[test]
fn perfect_knowledge_as_an_identified_model_reproduces_the_model_predictor() {
    use mmcsim::mmc::pipeline::from_scenario;
    use mmcsim::scenario::Scenario;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1");
    let path = dir.join("short.toml");
    let sc = Scenario::parse(&modis_t_text(20.0, ""), &path).unwrap();
    let (study, case) = from_scenario(&sc, &path).unwrap();
    let (model, _) = study.predictor_model(&case).unwrap().unwrap();
    let mut as_identified = case.clone();
    as_identified.identified = Some(std::sync::Arc::new(model));
    let backend = ReferenceBackend::new();
    let out = study.run(&backend, &[case, as_identified], None).unwrap();
    for a in 0..2 {
        for w in 0..2 {
            let (x, y) = (
                out[0].jitter[a][w].peak_to_peak,
                out[1].jitter[a][w].peak_to_peak,
            );
            assert!(x > 0.0);
            assert_eq!(x, y, "axis {a} window {w}");
        }
    }
}

/// Bad `[mmc.identification]` input: one line naming the file and the field.
#[test]
fn bad_identification_tables_name_the_file_and_field() {
    use mmcsim::scenario::Scenario;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/bad.toml");
    let good = "predictor = \"identified\"\n[mmc.identification]\nduration_s = 600.0\nexcitation = \"disturbances\"\nband_hz = [0.0, 2.0]\n[[mmc.identification.sensors]]\noutputs = [\"navbase_roll\"]\nsample_rate_hz = 10.0\n";
    Scenario::parse(&modis_t_text(20.0, good), &path).unwrap();
    let cases: &[(&str, &str, &str)] = &[
        ("duration_s = 600.0", "duration_s = -1.0", "mmc.identification.duration_s"),
        ("band_hz = [0.0, 2.0]", "band_hz = [2.0, 1.0]", "mmc.identification.band_hz"),
        ("sample_rate_hz = 10.0", "sample_rate_hz = 0.0", "sensors[0].sample_rate_hz"),
        ("outputs = [\"navbase_roll\"]", "outputs = []", "sensors[0].outputs"),
        ("sample_rate_hz = 10.0", "sample_rate_hz = 10.0\nnoise_density = -1.0", "sensors[0].noise_density"),
        ("excitation = \"disturbances\"", "excitation = \"wind\"", "bad.toml:"),
        ("excitation = \"disturbances\"", "excitation = { type = \"prbs\", input = \"modis_t_roll_torque\", amplitude = 0.0, band_hz = [0.0, 1.0] }", "excitation.amplitude"),
        ("duration_s = 600.0", "duration_s = 600.0\ncolour = 1", "bad.toml:"),
        ("predictor = \"identified\"", "predictor = \"oracle\"", "bad.toml:"),
        ("predictor = \"identified\"", "", "mmc.identification"),
    ];
    for (from, to, field) in cases {
        let text = modis_t_text(20.0, &good.replace(from, to));
        let e = Scenario::parse(&text, &path).unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        assert!(e.contains("bad.toml") && e.contains(field), "{to}: {e}");
    }
    // Resolved against the model: the sensors must cover the predictor's base and gyro rows.
    use mmcsim::mmc::pipeline::from_scenario;
    let sc = Scenario::parse(&modis_t_text(20.0, good), &path).unwrap();
    let e = from_scenario(&sc, &path).err().unwrap().to_string();
    assert!(
        e.contains("mmc.identification.sensors") && e.contains("ceres_base_roll"),
        "{e}"
    );
    let wrong = good.replace("\"navbase_roll\"", "\"no_such_dof\"");
    let sc = Scenario::parse(&modis_t_text(20.0, &wrong), &path).unwrap();
    let e = from_scenario(&sc, &path).err().unwrap().to_string();
    assert!(
        e.contains("sensors[0].outputs") && e.contains("no_such_dof"),
        "{e}"
    );
}

/// Noise-free EOS A-1 (the full 655-mode truth), MODIS-T: the predictor identified from the
/// shipped 1 h experiment (PRBS on the MODIS-T torque, ACS closed, 10 Hz gyros and base
/// sensor, band 0-2 Hz, order 40) gives the jitter of perfect knowledge (the finite-element
/// predictor rigid+22 with the truth's exact values) within 10 % over a 60 s record. The
/// identified gyro-wheel residues make the predictor's own ACS loop unstable (|z| = 1.0019),
/// so the predictor leaves out the ACS's reaction on the identified modes (measured 0.0731
/// against 0.0683 arcsec at 1 s, 0.1209 against 0.1180 at 9 s; with that reaction kept,
/// 0.0676 and 0.1189 over 60 s, growing later; uncompensated 0.45). The identified modes: 0.2079993 Hz (truth 0.208, 3.4e-6)
/// at damping 1.5125e-3 (truth 1.5e-3), 1.008975 Hz, and a 0.320 Hz term the unmodelled
/// modes above the band leave. About 100 s in the test profile (2 shared cores).
#[test]
fn eos_identified_predictor_matches_perfect_knowledge_noise_free() {
    use mmcsim::mmc::pipeline::from_scenario;
    use mmcsim::scenario::Scenario;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1");
    let path = dir.join("short.toml");
    let text = std::fs::read_to_string(dir.join("modis_t_identified.toml"))
        .unwrap()
        .replace("duration = 1100.0", "duration = 60.0")
        .replace("windows = [1.0, 9.0, 60.0, 1000.0]", "windows = [1.0, 9.0]")
        .replace("noise_density = 2.2e-7", "noise_density = 0.0");
    let sc = Scenario::parse(&text, &path).unwrap();
    let (study, case) = from_scenario(&sc, &path).unwrap();
    let id = case.identified.clone().unwrap();
    let f22 = id
        .omega
        .iter()
        .map(|w| w / TAU)
        .find(|f| (f - 0.208).abs() < 1e-3)
        .expect("mode 22 identified");
    assert!((f22 / 0.208 - 1.0).abs() < 1e-5, "{f22}");
    let mut perfect = case.clone();
    perfect.identified = None;
    perfect.predictor_modes = (0..study.truth.n_modes())
        .filter(|&i| {
            study.truth.omega[i] == 0.0 || (study.truth.omega[i] / TAU - 0.208).abs() < 1e-3
        })
        .collect();
    let out = study
        .run(&ReferenceBackend::new(), &[perfect, case], None)
        .unwrap();
    for w in 0..2 {
        let (p, i) = (
            out[0].jitter[0][w].peak_to_peak,
            out[1].jitter[0][w].peak_to_peak,
        );
        eprintln!("window {w}: perfect {p:.4}, identified {i:.4} arcsec");
        assert!(
            (i / p - 1.0).abs() < 0.10,
            "window {w}: identified {i} vs perfect {p}"
        );
    }
}
