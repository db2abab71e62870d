//! Reaction wheels and the ECSS indices through `mmcsim run`: the indices in jitter.json
//! against their definitions on the written history, and every bad-input case of issue 14
//! parts 1 and 3 (one line, exit status 2).

use crate::common::{mmcsim, stderr};

use std::path::{Path, PathBuf};
use std::process::Output;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A short scenario with one wheel on the EOS reference model; `extra` is appended to the
/// wheel table, `top` to the top level.
fn scenario(dir: &Path, top: &str, wheel: &str) -> PathBuf {
    let text = format!(
        "model = {:?}\ndt = 0.0005\nduration = 0.6\nwindows = [0.05, 0.2]\n{top}\n\n[mmc]\ncompensation = \"none\"\n\n\
         [[wheels]]\nspin_axis = [0.0, 0.6, 0.8]\nlocation_m = [0.1, 0.0, 0.3]\n\
         torque_inputs = [\"rw_torque_roll\", \"rw_torque_pitch\", \"rw_torque_yaw\"]\n\
         static_imbalance_g_cm = 1.0\ndynamic_imbalance_g_cm2 = 30.0\n{wheel}\n",
        repo().join("scenarios/eos-a1/model").display().to_string()
    );
    let p = dir.join("s.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn assert_user_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
}

/// `rpe_rms` from its definition (O(n w)): RMS over window positions of the mean-removed
/// windowed RMS, `w = round(W / dt)` samples.
fn rpe_rms(x: &[f64], w: usize) -> f64 {
    let p = x.len() - w + 1;
    let mut acc = 0.0;
    for k in 0..p {
        let m = x[k..k + w].iter().sum::<f64>() / w as f64;
        acc += x[k..k + w].iter().map(|v| (v - m) * (v - m)).sum::<f64>() / w as f64;
    }
    (acc / p as f64).sqrt()
}

#[test]
fn run_reports_the_ecss_indices_of_the_recorded_history() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario(
        dir.path(),
        "metrics = [\"rpe_rms\", \"pde_rms\", \"rpe_rms_curve\"]",
        "speed = { type = \"ramp\", from_rpm = 1500, to_rpm = 2500, duration_s = 0.6 }",
    );
    let out = dir.path().join("out");
    let o = mmcsim(&[
        "run",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--history-every",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let txt = std::fs::read_to_string(out.join("jitter.txt")).unwrap();
    assert!(txt.contains("ECSS-E-ST-60-10C WINDOWED INDICES"), "{txt}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("jitter.json")).unwrap()).unwrap();
    let ecss = &json["ecss"];
    assert_eq!(ecss["dt_s"].as_f64(), Some(0.0005));
    // The history the indices were computed on: histories.csv, LOS roll column (arcsec).
    let csv = std::fs::read_to_string(out.join("histories.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = head
        .iter()
        .position(|h| h.starts_with("los_roll"))
        .unwrap_or_else(|| panic!("{head:?}"));
    let x: Vec<f64> = lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let ch = ecss["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["channel"] == "los_roll")
        .unwrap();
    assert_eq!(ch["metrics"][0][0], "rpe_rms");
    for (k, w) in [(0, 100usize), (1, 400)] {
        let got = ch["metrics"][0][1][k].as_f64().unwrap();
        let want = rpe_rms(&x, w);
        // The CSV writes each f64 with `{:e}`, which reads back to the same bits: the only
        // difference is the summation order (sliding sums vs per-window): 1e-9 relative.
        assert!(
            got > 0.0 && (got - want).abs() < 1e-9 * want,
            "window {k}: {got} vs {want}"
        );
    }
    assert_eq!(ch["curve"].as_array().unwrap().len(), 16);

    // A thinned history (the default `--history-every 10`) thins the CSV only: the indices
    // still come from every step (a 200 Hz record would alias the wheel lines above 100 Hz).
    let thin = dir.path().join("thin");
    let o = mmcsim(&["run", s.to_str().unwrap(), "--out", thin.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let thin_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(thin.join("jitter.json")).unwrap()).unwrap();
    assert_eq!(thin_json["ecss"], json["ecss"]);
    let thin_rows = std::fs::read_to_string(thin.join("histories.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(thin_rows, (x.len() - 1) / 10 + 1);
}

#[test]
fn bad_wheel_and_metric_input_is_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("h.csv"),
        "component,coefficient\nradial_force,1e-9\n",
    )
    .unwrap();
    let run = |s: &Path| {
        let out = dir.path().join("out");
        mmcsim(&["run", s.to_str().unwrap(), "--out", out.to_str().unwrap()])
    };
    let constant = "speed = { type = \"constant\", rpm = 2000 }";
    let cases: [(&str, String, &[&str]); 8] = [
        (
            "",
            format!("{constant}\nharmonics_file = \"h.csv\""),
            &["h.csv:1: no `harmonic` column"],
        ),
        (
            "",
            "speed = { type = \"ramp\", from_rpm = 0, to_rpm = 10, duration_s = -2 }".into(),
            &["wheels[0].speed.duration_s: must be positive"],
        ),
        (
            "metrics = [\"rpe_rms\", \"jitter\"]",
            constant.into(),
            &["s.toml: metrics[1]: unknown metric `jitter`"],
        ),
        (
            "metrics = [\"pde_max\"]\nwindows = [0.4]",
            constant.into(),
            &["s.toml: metrics: pde_max needs 1600 samples for a 0.4 s window"],
        ),
        (
            "",
            format!("{constant}\nforce_inputs = [\"fx\", \"fy\", \"fz\"]"),
            &["wheels[0].force_inputs: `fx` is not an input DOF"],
        ),
        (
            "metrics = [\"pde_rms\"]\npde_separation_s = -1.0",
            constant.into(),
            &["s.toml: pde_separation_s: must be a positive number of seconds, got -1"],
        ),
        (
            // 0.2 s windows 0.45 s apart need 0.65 s of a 0.6 s record.
            "metrics = [\"pde_max\"]\npde_separation_s = 0.45\nwindows = [0.2]",
            constant.into(),
            &["s.toml: metrics: pde_max needs 1300 samples for a 0.2 s window"],
        ),
        (
            // Saturates window_cells to usize::MAX: an error, not an overflow.
            "metrics = [\"pde_rms\"]\npde_separation_s = 1e20",
            constant.into(),
            &["s.toml: pde_separation_s: 100000000000000000000 s is longer than the record"],
        ),
    ];
    for (top, wheel, needles) in cases {
        // `windows` given twice would be a TOML error: the case's replaces the default.
        let s = scenario(dir.path(), top, &wheel);
        if top.contains("windows") {
            let t = std::fs::read_to_string(&s)
                .unwrap()
                .replacen("windows = [0.05, 0.2]\n", "", 1);
            std::fs::write(&s, t).unwrap();
        }
        assert_user_error(&run(&s), needles);
        assert!(!dir.path().join("out/jitter.txt").exists());
    }
}

// ---- wheel-speed sweeps: one batch, and the same worst speeds in both domains ----

use std::collections::BTreeMap;

use mmcsim::backend::reference::ReferenceBackend;
use mmcsim::mmc::pipeline::{from_scenario, CaseSpec};
use mmcsim::model::{Dof, ModalModel};

/// A flexible-only structure (no rigid modes: with the ACS off, nothing drifts): modes at
/// 10, 17 and 29 Hz, 5 % damping (time constants 0.32, 0.19, 0.11 s), driven through three
/// torque DOFs, seen by two LOS outputs.
fn three_mode_model() -> ModalModel {
    let dof = |n: &str, u: &str| Dof {
        name: n.into(),
        unit: u.into(),
        description: String::new(),
    };
    let hz = [10.0, 17.0, 29.0];
    let phi_in = nalgebra::DMatrix::from_row_slice(
        4,
        3,
        &[
            0.8, -0.3, 0.5, //
            0.2, 0.9, -0.4, //
            -0.5, 0.4, 0.7, //
            0.6, 0.1, -0.2,
        ],
    );
    let phi_out = nalgebra::DMatrix::from_row_slice(2, 3, &[1.0, 0.6, -0.8, -0.4, 1.1, 0.5]);
    ModalModel {
        name: "three modes".into(),
        omega: hz.iter().map(|f| std::f64::consts::TAU * f).collect(),
        zeta: vec![0.05; 3],
        inputs: ["tx", "ty", "tz", "dist"]
            .iter()
            .map(|n| dof(n, "N*m"))
            .collect(),
        outputs: ["los_roll", "los_yaw"]
            .iter()
            .map(|n| dof(n, "rad"))
            .collect(),
        phi_in,
        phi_out,
    }
}

/// The model and a scenario around one wheel (spin axis tilted off z, 0.2 m from the torque
/// DOFs: the radial forces act through their moment), the ACS off; `extra` is appended.
fn wheel_scenario(dir: &Path, top: &str, extra: &str) -> PathBuf {
    mmcsim::io::model_files::save_model(&three_mode_model(), &BTreeMap::new(), &dir.join("model"))
        .unwrap();
    let text = format!(
        "model = \"model\"\n{top}\n\
         [bindings]\nlos = [\"los_roll\", \"los_yaw\"]\n\
         base = [\"none_r\", \"none_y\"]\ngimbal_torque = [\"none_r\", \"none_y\"]\n\
         gimbal_angle = [\"none_r\", \"none_y\"]\nfeedback_sensor = [\"none_r\", \"none_y\"]\n\
         mirror_inertia_keys = [\"none_r\", \"none_y\"]\n\
         [acs]\nenabled = false\n[mmc]\ncompensation = \"none\"\n\
         [[wheels]]\nspin_axis = [0.2, -0.1, 1.0]\nlocation_m = [0.1, 0.0, 0.2]\n\
         torque_inputs = [\"tx\", \"ty\", \"tz\"]\nspeed = {{ type = \"constant\", rpm = 900 }}\n\
         static_imbalance_g_cm = 1.0\ndynamic_imbalance_g_cm2 = 30.0\n\
         harmonics = [{{ component = \"radial_torque\", harmonic = 2.0, coefficient = 1e-8 }},\n\
         {{ component = \"axial_force\", harmonic = 2.9, coefficient = 2e-8 }}]\n\
         phase_seed = 5\n{extra}\n"
    );
    let p = dir.join("wheel.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A case of a batch with its own wheel speed equals, bit for bit up to 1e-13 relative, the
/// same case run from its own study build (the scenario with that constant speed): the batch
/// generates the wheel loads a chunk at a time with the arithmetic, and the summation order,
/// of the study's sampled record. The tolerance leaves room for nothing but the order of
/// the backend's batch lanes; a wrong phase stream, speed, binding or a lost non-wheel
/// disturbance is off by order one.
#[test]
fn batched_wheel_speeds_equal_their_own_study_builds() {
    let dir = tempfile::tempdir().unwrap();
    let top = "dt = 0.001\nduration = 1.5\nwindows = [0.5]\n\
               [[disturbances]]\ninput = \"tx\"\nprofile = { type = \"sine\", amplitude = 1e-4, frequency_hz = 3.0 }";
    let path = wheel_scenario(dir.path(), top, "");
    let sc = mmcsim::scenario::Scenario::read(&path).unwrap();
    let (study, base) = from_scenario(&sc, &path).unwrap();
    let speeds = [450.0, 1020.0, -1500.0];
    let mut cases: Vec<CaseSpec> = speeds
        .iter()
        .map(|&rpm| CaseSpec {
            wheel_speed_rpm: vec![(None, rpm)],
            ..base.clone()
        })
        .collect();
    cases.push(base.clone());
    let batch = study
        .run(&ReferenceBackend::new(), &cases, Some(1))
        .unwrap();
    let los = |o: &mmcsim::mmc::pipeline::CaseOutcome| {
        let h = o.history.as_ref().unwrap();
        h.channels[..2]
            .iter()
            .map(|c| c.2.clone())
            .collect::<Vec<_>>()
    };
    for (c, rpm) in speeds.iter().map(Some).chain([None]).enumerate() {
        let mut own = sc.clone();
        if let Some(&rpm) = rpm {
            own.wheels[0].speed = mmcsim::disturbance::SpeedSpec::Constant { rpm };
        }
        let (single, case) = from_scenario(&own, &path).unwrap();
        let one = single
            .run(&ReferenceBackend::new(), &[case], Some(1))
            .unwrap();
        let (got, want) = (los(&batch[c]), los(&one[0]));
        let scale = want.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        for (g, w) in got.iter().flatten().zip(want.iter().flatten()) {
            assert!((g - w).abs() <= 1e-13 * scale, "case {c}: {g} vs {w}");
        }
    }
    // The cases really differ (the speeds are not ignored).
    assert_ne!(los(&batch[0]), los(&batch[1]));
}

/// An MMC case cannot carry its own wheel speeds (its predictor runs on the study's shared
/// disturbances): the pipeline refuses it rather than predict the wrong loads.
#[test]
fn an_mmc_case_with_its_own_wheel_speed_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = wheel_scenario(
        dir.path(),
        "dt = 0.001\nduration = 0.2\nwindows = [0.1]",
        "",
    );
    let sc = mmcsim::scenario::Scenario::read(&path).unwrap();
    let (study, base) = from_scenario(&sc, &path).unwrap();
    let case = CaseSpec {
        compensation: mmcsim::scenario::Compensation::Mmc,
        wheel_speed_rpm: vec![(Some(0), 1000.0)],
        ..base
    };
    let Err(err) = study.run(&ReferenceBackend::new(), &[case], None) else {
        panic!("an MMC case with its own wheel speed ran");
    };
    let err = err.to_string();
    assert!(err.contains("wheel_speed_rpm"), "{err}");
}

/// The per-case wheel loads of a batch are the same bits as a build at that speed: for each
/// speed, every step of a 1.5 s record (1501 samples, in chunks of 400 steps: four chunks,
/// step 0 included, the last partial) and every input row, `case_disturbances` equals the
/// summed samples of `from_scenario` at that speed, compared with `to_bits`. Row `tx`
/// carries both the sine disturbance and the wheel's torque, so the summation order counts.
#[test]
fn batched_wheel_loads_are_bit_identical_to_a_build_at_that_speed() {
    let dir = tempfile::tempdir().unwrap();
    let top = "dt = 0.001\nduration = 1.5\nwindows = [0.5]\n\
               [[disturbances]]\ninput = \"tx\"\nprofile = { type = \"sine\", amplitude = 1e-4, frequency_hz = 3.0 }";
    let path = wheel_scenario(dir.path(), top, "");
    let sc = mmcsim::scenario::Scenario::read(&path).unwrap();
    let (study, base) = from_scenario(&sc, &path).unwrap();
    let n_in = study.truth.inputs.len();
    let tx = study
        .truth
        .inputs
        .iter()
        .position(|d| d.name == "tx")
        .unwrap();
    assert!(study.wheel_free_disturbances.iter().any(|(r, _)| *r == tx));
    for rpm in [450.0, 1020.0, -1500.0] {
        let mut own = sc.clone();
        own.wheels[0].speed = mmcsim::disturbance::SpeedSpec::Constant { rpm };
        let (single, _) = from_scenario(&own, &path).unwrap();
        let case = CaseSpec {
            wheel_speed_rpm: vec![(None, rpm)],
            ..base.clone()
        };
        let (steps, chunk) = (single.steps, 400);
        assert_eq!(steps, 1500);
        let mut step0 = 0;
        let mut compared = 0;
        while step0 < steps {
            let k = chunk.min(steps - step0);
            let got = study.case_disturbances(&case, step0, k);
            for s in 0..=k {
                for r in 0..n_in {
                    let want: f64 = single
                        .disturbances
                        .iter()
                        .filter(|(row, _)| *row == r)
                        .map(|(_, v)| v[step0 + s])
                        // From +0, as the truth's buffer of a build at that speed starts
                        // (`f64::sum` starts at -0).
                        .fold(0.0, |a, v| a + v);
                    assert_eq!(
                        got[s * n_in + r].to_bits(),
                        want.to_bits(),
                        "{rpm} rpm, step {}, row {r}: {} vs {want}",
                        step0 + s,
                        got[s * n_in + r]
                    );
                    compared += 1;
                }
            }
            step0 += k;
        }
        assert!(compared > (steps + 1) * n_in, "{compared}");
        // The wheel-loaded row is not trivially zero.
        assert!(single
            .disturbances
            .iter()
            .any(|(r, v)| *r == tx && v[700] != 0.0));
    }
}

/// Interior local maxima of `v` over the grid, largest first: indices. The grid's end
/// points are left out: a value rising into an end is a crest cut off, not one located.
fn ranked_peaks(v: &[f64]) -> Vec<usize> {
    let mut p: Vec<usize> = (1..v.len().saturating_sub(1))
        .filter(|&i| v[i] >= v[i - 1] && v[i] > v[i + 1])
        .collect();
    p.sort_by(|&a, &b| v[b].total_cmp(&v[a]));
    p
}

/// Issue 14's sweep acceptance on a reduced model: a 300-1500 rpm sweep (41 speeds, 30 rpm
/// apart) runs as one study batch in the time domain (2 s records after 3 s of settling:
/// the slowest mode's transient is down by exp(-3 / 0.32) = 1e-4), and `mmcsim spectrum`'s
/// screen over the same speeds ranks the same worst speeds.
///
/// Tolerance: the ranked interior crests of both rankings are the same crossings, each
/// within one speed step. The time domain ranks the peak-to-peak LOS over the record, the
/// frequency domain the steady-state RMS of all lines; at a crossing one line dominates, and
/// both measures follow its resonance, but the other lines add to a peak-to-peak by their
/// amplitudes and to an RMS by their squares, so the two grid points either side of a crest
/// (which differ by less than that) may swap: a peak can move by one step, not to another
/// crossing. The crossings 60 f_mode / h (modes 10, 17, 29 Hz; lines h = 1, 2, 2.9) inside
/// the grid are 351.7, 510, 600, 870 and 1020 rpm, >= 90 rpm apart; 300 rpm (2 x 10 Hz) is
/// the grid's first point, 52 rpm from 351.7, which is why end points are not peaks. The
/// time domain has two interior crests (600 and 1020 rpm: the imbalance lines on the 10 and
/// 17 Hz modes; the weaker lines' crossings are shoulders on their flanks): those are the
/// ranks compared. Every top-3 speed of the spectrum's screen (whose third is the 300 rpm
/// end) and every interior crest must lie within one step of a computed crossing.
#[test]
fn a_wheel_speed_sweep_runs_as_one_batch_and_both_domains_pick_the_same_worst_speeds() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = wheel_scenario(
        dir.path(),
        "dt = 0.001\nduration = 2.0\nsettle = 3.0\nwindows = [2.0]",
        "",
    );
    let study = dir.path().join("sweep.toml");
    std::fs::write(
        &study,
        "scenario = \"wheel.toml\"\n[[study.sweep]]\nparameter = \"wheel_speed_rpm\"\n\
         start = 300.0\nstop = 1500.0\ncount = 41\n",
    )
    .unwrap();
    let plan = mmcsim::study::Plan::load(&study).unwrap();
    assert!(plan.wheel_speeds_batched() && !plan.has_groups());
    assert!(plan.case(7).unwrap().group.is_empty());
    let out = dir.path().join("out");
    let opts = mmcsim::study::RunOptions::from_args(&out, None, false, None, None, &[]).unwrap();
    let backend = ReferenceBackend::new();
    let report = mmcsim::study::run_study(&plan, (&backend).into(), &opts).unwrap();
    assert!(report.batch >= 41, "one batch: {}", report.batch);
    let (head, rows) = mmcsim::study::runner::read_csv(&out.join("cases.csv")).unwrap();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let (rpm_c, roll_c, yaw_c) = (
        col("wheel_speed_rpm"),
        col("los_roll_uncompensated_2s"),
        col("los_yaw_uncompensated_2s"),
    );
    let num = |r: &Vec<String>, c: usize| r[c].parse::<f64>().unwrap();
    let rpm: Vec<f64> = rows.iter().map(|r| num(r, rpm_c)).collect();
    let td: Vec<f64> = rows
        .iter()
        .map(|r| num(r, roll_c).max(num(r, yaw_c)))
        .collect();

    let sc = mmcsim::scenario::Scenario::read(&scenario).unwrap();
    let setup = mmcsim::spectrum::Setup::from_scenario(&sc, &scenario).unwrap();
    let hz: Vec<f64> = rpm.iter().map(|r| r / 60.0).collect();
    let c = mmcsim::spectrum::campbell::sweep(&setup, 0, &hz).unwrap();
    let fd_worst = mmcsim::spectrum::campbell::worst_speeds(&setup, &c, 3);
    let td_worst = ranked_peaks(&td);
    assert!(fd_worst.len() == 3 && td_worst.len() == 2, "{td_worst:?}");
    let crossings: Vec<f64> = [10.0, 17.0, 29.0]
        .iter()
        .flat_map(|f| [1.0, 2.0, 2.9].map(|h| 60.0 * f / h))
        .collect();
    let near_crossing = |r: f64| crossings.iter().any(|c| (r - c).abs() <= 30.0 + 1e-9);
    for r in fd_worst.iter().map(|w| w.speed_hz * 60.0) {
        assert!(
            near_crossing(r),
            "spectrum: {r} rpm is no crossing of {crossings:?}"
        );
    }
    for r in td_worst.iter().map(|&i| rpm[i]) {
        assert!(
            near_crossing(r),
            "time domain: {r} rpm is no crossing of {crossings:?}"
        );
    }
    for (k, w) in fd_worst.iter().take(td_worst.len()).enumerate() {
        let fd_rpm = w.speed_hz * 60.0;
        let td_rpm = rpm[td_worst[k]];
        eprintln!(
            "rank {}: spectrum {fd_rpm} rpm, time domain {td_rpm} rpm",
            k + 1
        );
        assert!(
            (fd_rpm - td_rpm).abs() <= 30.0 + 1e-9,
            "rank {}: spectrum {fd_rpm} rpm vs time domain {td_rpm} rpm",
            k + 1
        );
    }
}

/// A study with `metrics` reports each case's ECSS indices in `cases.csv`, and they are the
/// numbers `src/ecss.rs` gives on that case's own LOS record (the record `mmcsim run`'s
/// indices use: every step, arcsec): exact up to the CSV's shortest round-trip formatting
/// and the batch lanes, 1e-12 relative. A study without `metrics` has no such column.
#[test]
fn a_study_reports_the_ecss_indices_of_each_case() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = wheel_scenario(
        dir.path(),
        "dt = 0.001\nduration = 1.0\nwindows = [0.1, 0.4]",
        "",
    );
    let study = dir.path().join("ecss.toml");
    std::fs::write(
        &study,
        "scenario = \"wheel.toml\"\nmetrics = [\"rpe_rms\", \"pde_max\"]\n\
         [[study.sweep]]\nparameter = \"wheel_speed_rpm\"\nstart = 600.0\nstop = 1200.0\ncount = 3\n",
    )
    .unwrap();
    let plan = mmcsim::study::Plan::load(&study).unwrap();
    let out = dir.path().join("out");
    let opts = mmcsim::study::RunOptions::from_args(&out, None, false, None, None, &[]).unwrap();
    let backend = ReferenceBackend::new();
    mmcsim::study::run_study(&plan, (&backend).into(), &opts).unwrap();
    let (head, rows) = mmcsim::study::runner::read_csv(&out.join("cases.csv")).unwrap();
    assert_eq!(rows.len(), 3);
    let sc = mmcsim::scenario::Scenario::read(&scenario).unwrap();
    for (i, rpm) in [600.0, 900.0, 1200.0].into_iter().enumerate() {
        let mut own = sc.clone();
        own.wheels[0].speed = mmcsim::disturbance::SpeedSpec::Constant { rpm };
        let (single, case) = from_scenario(&own, &scenario).unwrap();
        let run = single
            .run(&ReferenceBackend::new(), &[case], Some(1))
            .unwrap();
        let h = run[0].history.as_ref().unwrap();
        for (axis, ch) in ["los_roll", "los_yaw"].iter().zip(&h.channels) {
            for (m, name) in [
                (mmcsim::ecss::Metric::RpeRms, "rpe_rms"),
                (mmcsim::ecss::Metric::PdeMax, "pde_max"),
            ] {
                for (w, label) in [(0.1, "0.1"), (0.4, "0.4")] {
                    let want = mmcsim::ecss::metric(&ch.2, 0.001, w, m, "t").unwrap();
                    let col = format!("{axis}_{name}_{label}s");
                    let c = head.iter().position(|h| *h == col).unwrap_or_else(|| {
                        panic!("no column {col} in {head:?}");
                    });
                    let got: f64 = rows[i][c].parse().unwrap();
                    assert!(
                        want > 0.0 && (got - want).abs() <= 1e-12 * want,
                        "case {i} {col}: {got} vs {want}"
                    );
                }
            }
        }
    }
    // Without metrics: no ECSS column.
    let plain = dir.path().join("plain.toml");
    std::fs::write(
        &plain,
        "scenario = \"wheel.toml\"\n[[study.sweep]]\nparameter = \"wheel_speed_rpm\"\nstart = 600.0\nstop = 1200.0\ncount = 3\n",
    )
    .unwrap();
    let plan = mmcsim::study::Plan::load(&plain).unwrap();
    assert!(mmcsim::study::runner::header(&plan)
        .iter()
        .all(|h| !h.contains("rpe") && !h.contains("pde")));
}

/// A bad `metrics` or `windows` in the *study* file is reported against the study file's
/// field (where the typo is), not the base scenario; the RMS-vs-window curve, not a per-case
/// value, is refused rather than silently dropped.
#[test]
fn a_bad_study_metric_or_window_names_the_study_file() {
    let dir = tempfile::tempdir().unwrap();
    wheel_scenario(
        dir.path(),
        "dt = 0.001\nduration = 1.0\nwindows = [0.1, 0.4]",
        "",
    );
    let study = dir.path().join("bad.toml");
    let sweep = "[[study.sweep]]\nparameter = \"wheel_speed_rpm\"\nstart = 600.0\nstop = 1200.0\ncount = 3\n";
    let cases = [
        (
            "metrics = [\"rpe_rms\", \"rpe_rsm\"]",
            "bad.toml: metrics[1]: unknown metric `rpe_rsm`",
        ),
        (
            "metrics = [\"rpe_rms_curve\"]",
            "bad.toml: metrics[0]: `rpe_rms_curve` is not a per-case value",
        ),
        (
            "windows = [0.1, -2.0]",
            "bad.toml: windows[1]: must be a positive number of seconds",
        ),
        (
            "windows = [5.0]",
            "bad.toml: windows[0]: 5 s is longer than the run",
        ),
    ];
    for (top, want) in cases {
        std::fs::write(&study, format!("scenario = \"wheel.toml\"\n{top}\n{sweep}")).unwrap();
        let e = match mmcsim::study::Plan::load(&study) {
            Ok(_) => panic!("{top}: loaded"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(want), "{top}: {e}");
        assert!(!e.contains("wheel.toml"), "{top}: {e}");
    }
    // The same study without the overrides loads.
    std::fs::write(&study, format!("scenario = \"wheel.toml\"\n{sweep}")).unwrap();
    assert!(mmcsim::study::Plan::load(&study).is_ok());
}

/// Where a case can be an MMC one (here `compensation` is a sweep axis), `wheel_speed_rpm`
/// stays study-level: each speed is its own build, whose scenario carries the speed.
#[test]
fn wheel_speed_stays_study_level_where_a_case_can_be_mmc() {
    let dir = tempfile::tempdir().unwrap();
    wheel_scenario(
        dir.path(),
        "dt = 0.001\nduration = 0.2\nwindows = [0.1]",
        "",
    );
    let study = dir.path().join("s.toml");
    std::fs::write(
        &study,
        "scenario = \"wheel.toml\"\n\
         [[study.sweep]]\nparameter = \"wheel_speed_rpm\"\nstart = 600.0\nstop = 1200.0\ncount = 3\n\
         [[study.sweep]]\nparameter = \"compensation\"\nvalues = [\"none\"]\n",
    )
    .unwrap();
    let plan = mmcsim::study::Plan::load(&study).unwrap();
    assert!(!plan.wheel_speeds_batched() && plan.has_groups());
    let c = plan.case(2).unwrap();
    assert!(c.spec.wheel_speed_rpm.is_empty() && !c.group.is_empty());
    let g = plan.group_scenario(&c.group);
    assert_eq!(
        g.wheels[0].speed,
        mmcsim::disturbance::SpeedSpec::Constant { rpm: 1200.0 }
    );
}
