//! The streaming MMC pipeline on models beyond the EOS defaults: the ACS turned off
//! (`[acs] enabled = false`) for a flexible-only model, and a model whose gyro and wheel DOFs
//! carry other names, bound through `[bindings]`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mmcsim::backend::ReferenceBackend;
use mmcsim::backend::{Backend, BatchSpec, Quantity, Shapes};
use mmcsim::discretize::Hold;
use mmcsim::io::model_files::{load_model, save_model};
use mmcsim::jitter::JitterMeter;
use mmcsim::mmc::pipeline::{from_scenario, CaseSpec};
use mmcsim::model::{row_major, ModalModel};
use mmcsim::scenario::Scenario;
use mmcsim::ARCSEC_PER_RAD;

fn eos_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1")
}

/// The EOS model without its six rigid-body modes (modes 1-6: docs/eos-a1-model.md; 7-17 are
/// the gimbal modes), every gimbal and flexible mode kept: a model with no rigid-body attitude
/// to control.
fn flexible_only(dir: &Path) -> PathBuf {
    let loaded = load_model(&eos_dir().join("model")).unwrap();
    let m = &loaded.model;
    assert!((0..17).all(|i| m.omega[i] == 0.0) && m.omega[17] > 0.0);
    let keep: Vec<usize> = (6..m.n_modes()).collect();
    assert_eq!(
        keep.len(),
        m.n_modes() - 6,
        "the EOS model has six rigid-body modes"
    );
    let sub = m.subset(&keep);
    // The metadata's 1-based gimbal mode list, renumbered for the subset.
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
    let out = dir.join("flex_model");
    save_model(&sub, &meta, &out).unwrap();
    out
}

/// A scenario file in `dir`: MODIS-T on `model`, 60 s, with `extra` TOML appended.
fn scenario_file(dir: &Path, model: &Path, extra: &str) -> PathBuf {
    let text = format!(
        "name = \"test\"\nmodel = \"{}\"\ndt = 0.002\nduration = 60.0\nwindows = [1.0, 9.0]\n\n\
         [[disturbances]]\ninput = \"modis_t_roll_torque\"\n\
         profile = {{ type = \"modis_t\", inertia_kg_m2 = 1.648659, accel_s = 0.5 }}\n\n{extra}",
        model.display()
    );
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Peak-to-peak LOS jitter of an open-loop run of `model` driven by `samples` at `row`, by the
/// plain driver (no pipeline): what the pipeline must give without an ACS and uncompensated.
fn open_loop_jitter(
    model: &ModalModel,
    samples: &[f64],
    row: usize,
    los: &[usize],
    dt: f64,
    windows: &[f64],
) -> Vec<Vec<f64>> {
    let n = model.n_modes();
    let n_in = model.inputs.len();
    let po = row_major(&model.phi_out);
    let spec = BatchSpec {
        dt,
        hold: Hold::FirstOrder,
        n_cases: 1,
        n_modes: n,
        n_inputs: n_in,
        omega: model.omega.clone(),
        zeta: model.zeta.clone(),
        phi_in: Shapes::Shared(row_major(&model.phi_in)),
        phi_out: Shapes::Shared(
            los.iter()
                .flat_map(|&r| po[r * n..(r + 1) * n].to_vec())
                .collect(),
        ),
        quantities: vec![Quantity::Displacement; los.len()],
    };
    let mut batch = ReferenceBackend::new().create_batch(&spec).unwrap();
    let mut meters: Vec<JitterMeter> = los
        .iter()
        .map(|_| JitterMeter::new(dt, windows).unwrap())
        .collect();
    for m in meters.iter_mut() {
        m.push(0.0);
    }
    let steps = samples.len() - 1;
    mmcsim::sim::run_open_loop(
        batch.as_mut(),
        steps,
        100,
        |s0, k, buf| {
            buf.fill(0.0);
            for s in 0..=k {
                buf[s * n_in + row] = samples[s0 + s];
            }
        },
        &mut |_s0: usize, k: usize, o: &[f64]| {
            for s in 0..k {
                for (a, m) in meters.iter_mut().enumerate() {
                    m.push(o[s * los.len() + a]);
                }
            }
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    meters
        .iter()
        .map(|m| {
            m.finish()
                .iter()
                .map(|w| w.peak_to_peak * ARCSEC_PER_RAD)
                .collect()
        })
        .collect()
}

/// Without an ACS the uncompensated pipeline is the open-loop response, bit for bit; MMC on the
/// same flexible-only model (predictor: the gimbals and the 0.208 Hz array mode) still works.
#[test]
fn acs_off_flexible_model_runs_open_loop_and_mmc() {
    let d = tempfile::tempdir().unwrap();
    let model = flexible_only(d.path());
    let sc_path = scenario_file(
        d.path(),
        &model,
        "[acs]\nenabled = false\n\n[mmc]\ncompensation = \"mmc\"\npredictor_modes = \"<=0.21hz\"\nlag_rate = 5.0\n",
    );
    let sc = Scenario::read(&sc_path).unwrap();
    let (study, case) = from_scenario(&sc, &sc_path).unwrap();
    assert!(study.acs.is_none() && study.rows.gyro.is_none() && study.rows.wheel.is_none());
    let backend = ReferenceBackend::new();
    let out = study
        .run(&backend, &[CaseSpec::uncompensated(), case], None)
        .unwrap();
    let (row, samples) = &study.disturbances[0];
    let want = open_loop_jitter(
        &study.truth,
        samples,
        *row,
        &study.rows.los,
        study.dt,
        &study.windows,
    );
    for (a, w) in want.iter().enumerate() {
        for (k, &x) in w.iter().enumerate() {
            assert_eq!(out[0].jitter[a][k].peak_to_peak, x, "axis {a} window {k}");
        }
    }
    // The array mode dominates the roll response; predicting it removes most of the jitter
    // (lag and reaction torques leave the rest: well under half at 1 s).
    let (unc, comp) = (
        out[0].jitter[0][0].peak_to_peak,
        out[1].jitter[0][0].peak_to_peak,
    );
    assert!(unc > 0.01, "the disturbance must move the LOS: {unc}");
    assert!(
        comp < 0.5 * unc,
        "MMC without ACS: {comp} vs uncompensated {unc}"
    );
}

/// A model whose gyro and wheel DOFs carry other names runs once they are bound, with the
/// results of the original names bit for bit; an unbound name is an input error naming the field.
#[test]
fn renamed_gyro_and_wheel_dofs_bind_through_bindings() {
    let d = tempfile::tempdir().unwrap();
    let loaded = load_model(&eos_dir().join("model")).unwrap();
    let mut m = loaded.model.clone();
    let rename: BTreeMap<&str, &str> = [
        ("navbase_roll", "imu_x"),
        ("navbase_pitch", "imu_y"),
        ("navbase_yaw", "imu_z"),
        ("rw_torque_roll", "wheels_tx"),
        ("rw_torque_pitch", "wheels_ty"),
        ("rw_torque_yaw", "wheels_tz"),
    ]
    .into_iter()
    .collect();
    for dof in m.outputs.iter_mut().chain(m.inputs.iter_mut()) {
        if let Some(new) = rename.get(dof.name.as_str()) {
            dof.name = new.to_string();
        }
    }
    let renamed = d.path().join("renamed");
    save_model(&m, &loaded.metadata, &renamed).unwrap();
    let mmc = "[mmc]\ncompensation = \"mmc\"\npredictor_modes = \"rigid+22\"\nlag_rate = 5.0\n";
    let original = scenario_file(d.path(), &eos_dir().join("model"), mmc);
    let (study, case) = from_scenario(&Scenario::read(&original).unwrap(), &original).unwrap();
    let want = study.run(&ReferenceBackend::new(), &[case], None).unwrap();
    let bound = scenario_file(
        d.path(),
        &renamed,
        &format!(
            "{mmc}\n[bindings]\ngyro = [\"imu_x\", \"imu_y\", \"imu_z\"]\nwheel = [\"wheels_tx\", \"wheels_ty\", \"wheels_tz\"]\nfeedback_sensor = [\"imu_x\", \"imu_z\"]\n"
        ),
    );
    let (study, case) = from_scenario(&Scenario::read(&bound).unwrap(), &bound).unwrap();
    let got = study.run(&ReferenceBackend::new(), &[case], None).unwrap();
    assert_eq!(got[0].jitter, want[0].jitter);
    // Left at the EOS names, the gyro binding does not resolve.
    let unbound = scenario_file(d.path(), &renamed, mmc);
    let e = from_scenario(&Scenario::read(&unbound).unwrap(), &unbound)
        .err()
        .expect("must fail");
    assert_eq!(e.exit_code(), 2);
    assert!(
        e.to_string().contains("bindings.gyro") && e.to_string().contains("navbase_roll"),
        "{e}"
    );
    assert!(study.rows.gyro.is_some());
}

/// `scenario export` describes a case with its ACS; a scenario without one is refused with one
/// line naming the field, exit status 2, and nothing written.
#[test]
fn scenario_export_refuses_a_scenario_without_acs() {
    let d = tempfile::tempdir().unwrap();
    let model = flexible_only(d.path());
    let sc = scenario_file(
        d.path(),
        &model,
        "[acs]\nenabled = false\n\n[mmc]\ncompensation = \"none\"\n",
    );
    let out = d.path().join("export");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_mmcsim"))
        .args(["scenario", "export"])
        .arg(&sc)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("acs.enabled"), "{err}");
    assert!(!out.exists());
}

/// The shipped MODIS-T scenario on the EOS model, `duration_s` long, windows 1 and 9 s.
fn modis_t_study(duration_s: f64) -> (mmcsim::mmc::pipeline::Study, CaseSpec) {
    let path = eos_dir().join("modis_t.toml");
    let mut sc = Scenario::read(&path).unwrap();
    sc.duration = duration_s;
    sc.windows = vec![1.0, 9.0];
    from_scenario(&sc, &path).unwrap()
}

/// The pipeline's results do not depend on the threads around it: the jitter meters of a
/// truth chunk are fed in parallel over cases (each meter its own samples, in order), and
/// the cpu-simd backend's sums are fixed by its layout. MODIS-T on the EOS model, 60 s, an
/// uncompensated and two MMC cases (one with a predictor frequency error), run in rayon pools
/// of 1 and 3 threads: every jitter figure equal, bit for bit.
#[test]
fn pipeline_jitter_is_the_same_for_any_thread_count() {
    let (study, case) = modis_t_study(60.0);
    let mut off = case.clone();
    off.predictor_frequency_factor = off
        .predictor_modes
        .iter()
        .map(|&m| (m, 1.05))
        .collect::<BTreeMap<_, _>>();
    let cases = [CaseSpec::uncompensated(), case, off];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let backend = mmcsim::backend::CpuBackend::new(mmcsim::backend::Precision::F64, None);
        pool.install(|| study.run(&backend, &cases, None).unwrap())
    };
    let (one, three) = (run(1), run(3));
    let bits = |o: &[mmcsim::mmc::pipeline::CaseOutcome]| -> Vec<u64> {
        o.iter()
            .flat_map(|c| c.jitter.iter().flatten())
            .flat_map(|w| [w.peak_to_peak.to_bits(), w.rms.to_bits()])
            .collect()
    };
    assert!(one[0].jitter[0][0].peak_to_peak > 0.0);
    assert_ne!(bits(&one[..1]), bits(&one[1..2]), "the cases must differ");
    assert_eq!(bits(&one), bits(&three));
}

/// The truth batch reads only the rows a run uses (the base and gimbal angle for histories,
/// the feedback sensor for a NAVBASE feedback case), and each row is its own sum over the
/// modes, so the rows present change no other row's bits. MODIS-T on the EOS model, 20 s:
/// an MMC case alone (LOS and gyro rows: the bench's kernel shape), the same with histories
/// (9 rows), and beside a NAVBASE feedback case (sensor rows too) give the MMC case the same
/// jitter bit for bit; the feedback case's loop acts; the histories hold the base and gimbal
/// angles they need.
#[test]
fn the_rows_a_run_reads_do_not_change_its_jitter() {
    let (study, case) = modis_t_study(20.0);
    let mut feedback = case.clone();
    feedback.compensation = mmcsim::scenario::Compensation::NavbaseFeedback;
    let backend = mmcsim::backend::CpuBackend::new(mmcsim::backend::Precision::F64, Some(2));
    let bits = |o: &mmcsim::mmc::pipeline::CaseOutcome| -> Vec<u64> {
        o.jitter
            .iter()
            .flatten()
            .flat_map(|w| [w.peak_to_peak.to_bits(), w.rms.to_bits()])
            .collect()
    };
    let alone = study
        .run(&backend, std::slice::from_ref(&case), None)
        .unwrap();
    let with_histories = study
        .run(&backend, std::slice::from_ref(&case), Some(50))
        .unwrap();
    let beside_feedback = study
        .run(&backend, &[case, feedback, CaseSpec::uncompensated()], None)
        .unwrap();
    assert!(alone[0].jitter[0][0].peak_to_peak > 0.0);
    assert_eq!(bits(&alone[0]), bits(&with_histories[0]));
    assert_eq!(bits(&alone[0]), bits(&beside_feedback[0]));
    // The feedback loop acts (without its sensor rows it would read zeros and fly as the
    // uncompensated case does).
    assert_ne!(bits(&beside_feedback[1]), bits(&beside_feedback[2]));
    // LOS = base + gimbal angle (the mirror turns on its base): the three history groups
    // must be the truth's own rows, each in its place (rounding leaves ~1e-15 of the range;
    // a misplaced group is off by its whole size).
    let h = with_histories[0]
        .history
        .as_ref()
        .expect("histories asked for");
    let column = |name: &str| -> &Vec<f64> {
        &h.channels
            .iter()
            .find(|(n, _, _)| n == name)
            .unwrap_or_else(|| panic!("no channel `{name}`"))
            .2
    };
    for axis in ["roll", "yaw"] {
        let (los, base, gimbal) = (
            column(&format!("los_{axis}")),
            column(&format!("base_{axis}")),
            column(&format!("gimbal_{axis}")),
        );
        let scale = los.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(scale > 0.0 && gimbal.iter().any(|x| *x != 0.0), "{axis}");
        for k in 0..los.len() {
            assert!(
                (los[k] - base[k] - gimbal[k]).abs() <= 1e-9 * scale,
                "{axis} row {k}: los {} base {} gimbal {}",
                los[k],
                base[k],
                gimbal[k]
            );
        }
    }
}
