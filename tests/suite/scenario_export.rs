//! `mmcsim scenario export`: every file of the export exists and parses, holds what the
//! pipeline integrates (truth modifications, predictor modes and errors, disturbance samples,
//! the discrete ACS), and is enough to re-simulate the case: an independent closed loop written
//! here from the exported files alone reproduces the pipeline's line of sight. Bad input: exit
//! status 2, one line naming the file and field, no output directory left behind.
//!
//! Scenarios are the EOS A-1 MODIS-T case shortened to 20 s at dt = 2 ms (10,000 steps, 655
//! modes), with `model` pointing at the absolute path of scenarios/eos-a1/model.

use crate::common::{mmcsim, stderr};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use mmcsim::acs::AcsBank;
use mmcsim::backend::reference::ReferenceBackend;
use mmcsim::discretize::{discretize, Hold};
use mmcsim::io::arrays::{read_npz_array, Array};
use mmcsim::io::model_files::load_model;
use mmcsim::mmc::pipeline::from_scenario;
use mmcsim::scenario::Scenario;
use mmcsim::study::sha256::Sha256;
use mmcsim::ARCSEC_PER_RAD;

fn model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/eos-a1/model")
}

/// The MODIS-T scenario, 20 s, with `mmc` the body of its `[mmc]` table and `top` extra
/// top-level keys.
fn scenario(dir: &Path, top: &str, mmc: &str) -> PathBuf {
    let text = format!(
        r#"name = "MODIS-T export test"
model = "{model}"
dt = 0.002
duration = 20.0
windows = [1.0, 9.0]
{top}

[[disturbances]]
input = "modis_t_roll_torque"
profile = {{ type = "modis_t", inertia_kg_m2 = 1.648659, accel_s = 0.5 }}

[acs]

[mmc]
{mmc}
"#,
        model = model_dir().display()
    );
    let p = dir.join("case.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn export(sc: &Path, out: &Path) -> Output {
    mmcsim(&[
        "scenario",
        "export",
        sc.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

fn npz(path: &Path, name: &str) -> Array {
    read_npz_array(path, name)
        .unwrap()
        .unwrap_or_else(|| panic!("{}: no array `{name}`", path.display()))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn names(v: &serde_json::Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

/// A model in the export layout, read with nothing but the npz reader and serde_json.
struct Exported {
    omega: Vec<f64>,
    zeta: Vec<f64>,
    /// `[n_in][N]`.
    phi_in: Vec<Vec<f64>>,
    /// `[n_out][N]`.
    phi_out: Vec<Vec<f64>>,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

fn read_export(dir: &Path) -> Exported {
    let f = dir.join("model.npz");
    let omega = npz(&f, "omega");
    let zeta = npz(&f, "zeta");
    let n = omega.data.len();
    assert_eq!(omega.shape, [n]);
    assert_eq!(zeta.shape, [n]);
    let meta = json(&dir.join("model.json"));
    let inputs = names(&meta["inputs"]);
    let outputs = names(&meta["outputs"]);
    let rows = |name: &str, r: usize| {
        let a = npz(&f, name);
        assert_eq!(a.shape, [r, n], "{name}");
        a.data.chunks(n).map(|c| c.to_vec()).collect::<Vec<_>>()
    };
    Exported {
        phi_in: rows("phi_in", inputs.len()),
        phi_out: rows("phi_out", outputs.len()),
        omega: omega.data,
        zeta: zeta.data,
        inputs,
        outputs,
    }
}

/// `disturbances.csv`: header and columns.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols = vec![Vec::new(); header.len()];
    for (i, l) in lines.enumerate() {
        let v: Vec<f64> = l
            .split(',')
            .map(|x| x.parse().unwrap_or_else(|e| panic!("row {i}: `{x}`: {e}")))
            .collect();
        assert_eq!(v.len(), header.len(), "row {i}");
        for (c, x) in cols.iter_mut().zip(v) {
            c.push(x);
        }
    }
    (header, cols)
}

/// (a) Every file exists and parses, and holds the case: truth damping and mirror inertia
/// factor applied to the truth, the predictor's modes with its frequency error, the disturbance
/// samples the pipeline uses (bit for bit), the ACS matrices (bit for bit), case.json's fields.
#[test]
fn export_writes_every_file_and_they_parse() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario(
        d.path(),
        "settle = 0.2",
        r#"compensation = "mmc"
predictor_modes = "rigid+22"
inertia_factor = 2.0
assumed_inertia_factor = 1.5
truth_damping = 0.002
predictor_frequency_errors = [{ modes = "22", factor = 1.05 }]"#,
    );
    let out = d.path().join("export");
    let o = export(&sc, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "truth/model.npz",
        "truth/model.json",
        "predictor/model.npz",
        "predictor/model.json",
        "disturbances.csv",
        "acs.npz",
        "acs.json",
        "case.json",
        "README.txt",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Nothing but the export in the parent: the temporary directory was renamed.
    let entries: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(entries.len(), 2, "{entries:?}");

    let original = load_model(&model_dir()).unwrap().model;
    let (study, case) = from_scenario(&Scenario::read(&sc).unwrap(), &sc).unwrap();
    let cj = json(&out.join("case.json"));

    // Truth: frequencies as in the model, every damping 0.002, gimbal columns / sqrt(2).
    let truth = read_export(&out.join("truth"));
    assert_eq!(truth.omega, original.omega);
    assert!(truth.zeta.iter().all(|&z| z == 0.002));
    let gimbal: Vec<usize> = cj["axes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["gimbal_mode"].as_u64().unwrap() as usize - 1)
        .collect();
    assert_eq!(gimbal, study.gimbal_mode);
    assert_eq!(gimbal.len(), 2);
    let s = 1.0 / 2f64.sqrt();
    for (phi, orig) in [
        (&truth.phi_in, &original.phi_in),
        (&truth.phi_out, &original.phi_out),
    ] {
        for (r, row) in phi.iter().enumerate() {
            for (i, &v) in row.iter().enumerate() {
                let want = if gimbal.contains(&i) {
                    orig[(r, i)] * s
                } else {
                    orig[(r, i)]
                };
                // The pipeline multiplies by the same 1/sqrt(2): the same rounding, exactly.
                assert_eq!(v, want, "row {r} mode {}", i + 1);
            }
        }
    }
    // Some gimbal shape is nonzero, so the scaling above was really tested.
    assert!(gimbal
        .iter()
        .any(|&g| (0..original.outputs.len()).any(|r| original.phi_out[(r, g)] != 0.0)));

    // Predictor: a subset of the selection `rigid+22` (modes 1-6 and 22) that keeps 22 and
    // every rigid mode that turns a gyro, and drops only omega = 0 modes that move no gyro.
    let pred = read_export(&out.join("predictor"));
    let modes: Vec<usize> = cj["predictor"]["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(pred.omega.len(), modes.len());
    let gyro_rows: Vec<usize> = names(&json(&out.join("acs.json"))["reads"])
        .iter()
        .map(|n| original.output_index(n).unwrap())
        .collect();
    let turns_gyro = |i: usize| gyro_rows.iter().any(|&r| original.phi_out[(r, i)] != 0.0);
    for m in [1, 2, 3, 4, 5, 6, 22] {
        let i = m - 1;
        if modes.contains(&m) {
            assert!(turns_gyro(i) || original.omega[i] > 0.0, "mode {m}");
        } else {
            assert!(
                original.omega[i] == 0.0 && !turns_gyro(i),
                "mode {m} dropped"
            );
        }
    }
    assert!(modes.iter().all(|m| [1, 2, 3, 4, 5, 6, 22].contains(m)));
    assert!(modes.contains(&22) && modes.iter().any(|&m| m <= 6));
    for (k, &m) in modes.iter().enumerate() {
        let i = m - 1;
        let factor = if m == 22 { 1.05 } else { 1.0 };
        assert_eq!(pred.omega[k], original.omega[i] * factor, "mode {m}");
        // No predictor damping given: the pipeline's predictor takes the truth damping.
        assert_eq!(pred.zeta[k], 0.002, "mode {m}");
        for r in 0..original.inputs.len() {
            assert_eq!(pred.phi_in[r][k], original.phi_in[(r, i)]);
        }
        for r in 0..original.outputs.len() {
            assert_eq!(pred.phi_out[r][k], original.phi_out[(r, i)]);
        }
    }
    assert!(
        (pred.omega[modes.len() - 1] / original.omega[21] - 1.05).abs() < 1e-15,
        "the 5% error of mode 22"
    );
    assert_eq!(pred.inputs, truth.inputs);
    assert_eq!(pred.outputs, truth.outputs);

    // Disturbances: steps + 1 = 10,101 rows (0.2 s settle + 20 s), the pipeline's samples.
    let (header, cols) = read_csv(&out.join("disturbances.csv"));
    assert_eq!(header, ["t", "modis_t_roll_torque"]);
    assert_eq!(study.steps, 10_100);
    assert_eq!(cols[0].len(), 10_101);
    for (k, &t) in cols[0].iter().enumerate() {
        assert_eq!(t, k as f64 * 0.002);
    }
    assert_eq!(cols[1], study.disturbances[0].1);
    assert!(cols[1].iter().any(|&v| v != 0.0));

    // ACS matrices, bit for bit.
    let acs = out.join("acs.npz");
    let dd = &study.acs.as_ref().unwrap().discrete;
    for (name, m) in [
        ("Ad", &dd.ad),
        ("Bd", &dd.bd),
        ("Cd", &dd.cd),
        ("Dd", &dd.dd),
    ] {
        let a = npz(&acs, name);
        assert_eq!(a.shape, [m.nrows(), m.ncols()], "{name}");
        assert_eq!(a.data, mmcsim::model::row_major(m), "{name}");
    }
    let ts = npz(&acs, "ts");
    assert_eq!((ts.shape.len(), ts.data.as_slice()), (0, &[0.1][..]));
    let aj = json(&out.join("acs.json"));
    assert_eq!(
        names(&aj["reads"]),
        ["navbase_roll", "navbase_pitch", "navbase_yaw"]
    );
    assert_eq!(
        names(&aj["drives"]),
        ["rw_torque_roll", "rw_torque_pitch", "rw_torque_yaw"]
    );
    assert_eq!(aj["control_steps"], 50);

    // case.json.
    assert_eq!(cj["dt_s"], 0.002);
    assert_eq!(cj["duration_s"], 20.0);
    assert_eq!(cj["steps"], 10_100);
    assert_eq!(cj["settle_steps"], 100);
    assert_eq!(cj["record_start_step"], 100);
    assert_eq!(cj["windows_s"], serde_json::json!([1.0, 9.0]));
    assert_eq!(cj["compensation"], "mmc");
    assert_eq!(cj["lag_rate_per_s"], 5.0);
    assert_eq!(cj["inertia_factor"], 2.0);
    assert_eq!(cj["assumed_inertia_factor"], 1.5);
    let ax = &cj["axes"][0];
    assert_eq!(ax["los"], "ceres_los_roll");
    assert_eq!(ax["base"], "ceres_base_roll");
    assert_eq!(ax["gimbal_torque"], "ceres_gimbal_roll_torque");
    assert_eq!(ax["mirror_inertia_baseline_kg_m2"], 1.2);
    assert_eq!(ax["mirror_inertia_true_kg_m2"], 2.4);
    assert_eq!(
        ax["mirror_inertia_assumed_kg_m2"].as_f64().unwrap(),
        1.2 * 1.5
    );
    assert_eq!(
        names(&cj["gimbal_torque_inputs"]),
        ["ceres_gimbal_roll_torque", "ceres_gimbal_yaw_torque"]
    );
    assert_eq!(
        names(&cj["los_outputs"]),
        ["ceres_los_roll", "ceres_los_yaw"]
    );
    assert_eq!(
        names(&cj["base_outputs"]),
        ["ceres_base_roll", "ceres_base_yaw"]
    );
    assert_eq!(cj["predictor"]["frequency_factors"]["22"], 1.05);
    let mut h = Sha256::new();
    h.update(&std::fs::read(&sc).unwrap());
    assert_eq!(cj["scenario_sha256"].as_str().unwrap(), h.hex());
    assert_eq!(cj["scenario_sha256"].as_str().unwrap().len(), 64);
    assert_eq!(cj["mmcsim_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(case.lag_rate, Some(5.0));

    let readme = std::fs::read_to_string(out.join("README.txt")).unwrap();
    for needle in [
        "tau_cmd = -J a_pred",
        "Ta' = a (Tr - Ta)",
        "u[k] = -v[k]",
        // The sample correction's end terms, which the re-simulation test below uses.
        "u_0 = s_0 + e_0 / 2",
        "u_n = s_n + e_(n-1) / 2",
    ] {
        assert!(readme.contains(needle), "README lacks `{needle}`");
    }
}

/// (b) The exported controller, run by the law acs.json states (`v = Cd x + Dd y`,
/// `x' = Ad x + Bd y`, wheel torque `-v`), against the pipeline's `AcsBank` on a gyro sequence
/// that excites every state. The loop here sums in the same order as the bank, so the two agree
/// to the last bit; 1e-12 relative is allowed for a reordering by the compiler, far below any
/// convention error (a sign or a one-sample shift changes the torque by O(1)).
#[test]
fn exported_acs_reproduces_the_pipeline_controller() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario(d.path(), "", r#"compensation = "none""#);
    let out = d.path().join("export");
    let o = export(&sc, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("predictor").exists(), "no predictor without MMC");
    let acs = out.join("acs.npz");
    let (ad, bd, cd, dd) = (
        npz(&acs, "Ad"),
        npz(&acs, "Bd"),
        npz(&acs, "Cd"),
        npz(&acs, "Dd"),
    );
    let n = ad.shape[0];
    let (study, _) = from_scenario(&Scenario::read(&sc).unwrap(), &sc).unwrap();
    let mut bank = AcsBank::new(&study.acs.as_ref().unwrap().discrete, 1);
    let mut x = vec![0.0; n];
    let mut worst = 0.0f64;
    let mut scale = 0.0f64;
    for k in 0..400 {
        let t = k as f64 * 0.1;
        let y = [
            1e-5 * (0.7 * t).sin() + if k == 3 { 1e-5 } else { 0.0 },
            2e-5 * (0.3 * t).cos(),
            -1e-5 * (1.9 * t).sin(),
        ];
        let mut u_bank = [0.0; 3];
        bank.step(&y, &mut u_bank);
        let dot = |row: &[f64], v: &[f64]| -> f64 { row.iter().zip(v).map(|(m, v)| m * v).sum() };
        let u: Vec<f64> = (0..3)
            .map(|a| -(dot(&cd.data[a * n..(a + 1) * n], &x) + dot(&dd.data[3 * a..3 * a + 3], &y)))
            .collect();
        x = (0..n)
            .map(|i| dot(&ad.data[i * n..(i + 1) * n], &x) + dot(&bd.data[3 * i..3 * i + 3], &y))
            .collect();
        for a in 0..3 {
            worst = worst.max((u[a] - u_bank[a]).abs());
            scale = scale.max(u_bank[a].abs());
        }
    }
    println!("exported ACS vs AcsBank: worst |du| = {worst:e} (max |u| = {scale:e})");
    assert!(scale > 0.0);
    assert!(worst <= 1e-12 * scale, "{worst:e} vs {scale:e}");
}

/// (b) Re-simulation from the export alone: truth/ stepped mode by mode with `discretize`
/// (first-order hold on the CSV disturbance samples), the ACS from acs.npz closed every ts on
/// the `reads` outputs with its torque held (zero-order) at `drives`, compensation none; the
/// line of sight against `Study::run`'s history at every step. The truth damping override is
/// on, so the comparison also sees that truth/ carries it.
///
/// Both sides take the same exact per-mode step; they differ only in rounding (the CPU backend
/// sums 655 modes in its own order and keeps the state in increment form), ~1e-16 relative per
/// step, and the loop is stable, so 1e-9 of the LOS range leaves three orders of margin while a
/// wrong convention (ZOH vs FOH disturbance: O(dt) = 1e-3; a sample shift of the ACS; a sign)
/// fails by far.
#[test]
fn independent_resimulation_matches_the_pipeline() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario(
        d.path(),
        "",
        r#"compensation = "none"
truth_damping = 0.004"#,
    );
    let out = d.path().join("export");
    let o = export(&sc, &out);
    assert!(o.status.success(), "{}", stderr(&o));

    // Everything below comes from the export directory.
    let m = read_export(&out.join("truth"));
    let cj = json(&out.join("case.json"));
    let aj = json(&out.join("acs.json"));
    let dt = cj["dt_s"].as_f64().unwrap();
    let steps = cj["steps"].as_u64().unwrap() as usize;
    let acs = out.join("acs.npz");
    let (ad, bd, cd, dd) = (
        npz(&acs, "Ad").data,
        npz(&acs, "Bd").data,
        npz(&acs, "Cd").data,
        npz(&acs, "Dd").data,
    );
    let ts = npz(&acs, "ts").data[0];
    let cs = (ts / dt).round() as usize;
    let nx = bd.len() / 3;
    let out_row = |name: &str| m.outputs.iter().position(|o| o == name).unwrap();
    let in_row = |name: &str| m.inputs.iter().position(|o| o == name).unwrap();
    let reads: Vec<usize> = names(&aj["reads"]).iter().map(|n| out_row(n)).collect();
    let drives: Vec<usize> = names(&aj["drives"]).iter().map(|n| in_row(n)).collect();
    let los: Vec<usize> = names(&cj["los_outputs"])
        .iter()
        .map(|n| out_row(n))
        .collect();
    let (header, cols) = read_csv(&out.join("disturbances.csv"));
    let dist: Vec<(usize, &Vec<f64>)> = header[1..]
        .iter()
        .zip(&cols[1..])
        .map(|(h, c)| (in_row(h), c))
        .collect();
    assert_eq!(cols[0].len(), steps + 1);

    let n = m.omega.len();
    let coef: Vec<_> = (0..n)
        .map(|i| discretize(m.omega[i], m.zeta[i], dt, Hold::FirstOrder))
        .collect();
    let (mut q, mut v) = (vec![0.0; n], vec![0.0; n]);
    let (mut xc, mut u) = (vec![0.0; nx], [0.0; 3]);
    let modal_force = |inputs: &[(usize, f64)], i: usize| -> f64 {
        inputs.iter().map(|&(r, x)| m.phi_in[r][i] * x).sum()
    };
    let output =
        |q: &[f64], r: usize| -> f64 { m.phi_out[r].iter().zip(q).map(|(p, q)| p * q).sum() };
    let mut los_hist: Vec<Vec<f64>> = vec![vec![0.0]; los.len()];
    for s in 0..steps {
        if s % cs == 0 {
            let y: Vec<f64> = reads.iter().map(|&r| output(&q, r)).collect();
            let dot =
                |row: &[f64], w: &[f64]| -> f64 { row.iter().zip(w).map(|(a, b)| a * b).sum() };
            for a in 0..3 {
                u[a] = -(dot(&cd[a * nx..(a + 1) * nx], &xc) + dot(&dd[3 * a..3 * a + 3], &y));
            }
            xc = (0..nx)
                .map(|i| dot(&ad[i * nx..(i + 1) * nx], &xc) + dot(&bd[3 * i..3 * i + 3], &y))
                .collect();
        }
        // Inputs at both ends of the step: disturbance samples s and s + 1 (FOH), the wheel
        // torque of this control period at both (ZOH).
        let at = |k: usize| -> Vec<(usize, f64)> {
            let mut v: Vec<(usize, f64)> = dist.iter().map(|(r, c)| (*r, c[k])).collect();
            v.extend((0..3).map(|a| (drives[a], u[a])));
            v
        };
        let (u0, u1) = (at(s), at(s + 1));
        for i in 0..n {
            let (f0, f1) = (modal_force(&u0, i), modal_force(&u1, i));
            let c = &coef[i];
            let dq = c.e[0][0] * q[i] + c.e[0][1] * v[i] + c.g0[0] * f0 + c.g1[0] * f1;
            let dv = c.e[1][0] * q[i] + c.e[1][1] * v[i] + c.g0[1] * f0 + c.g1[1] * f1;
            q[i] += dq;
            v[i] += dv;
        }
        for (h, &r) in los_hist.iter_mut().zip(&los) {
            h.push(output(&q, r) * ARCSEC_PER_RAD);
        }
    }

    // The pipeline's run of the same case.
    let (study, case) = from_scenario(&Scenario::read(&sc).unwrap(), &sc).unwrap();
    let outcome = study
        .run(&ReferenceBackend::new(), &[case], Some(1))
        .unwrap();
    let h = outcome[0].history.as_ref().unwrap();
    let channels: BTreeMap<&str, &Vec<f64>> =
        h.channels.iter().map(|c| (c.0.as_str(), &c.2)).collect();
    for (name, mine) in ["los_roll", "los_yaw"].iter().zip(&los_hist) {
        let theirs = channels[name];
        assert_eq!(theirs.len(), mine.len(), "{name}");
        let range = theirs.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        let worst = mine
            .iter()
            .zip(theirs.iter())
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        println!("{name}: max |LOS| {range:.4e} arcsec, re-simulation differs by {worst:.3e} arcsec ({:.2e} relative)", worst / range);
        assert!(
            range > 1e-3,
            "{name}: the disturbance must move the LOS ({range:e} arcsec)"
        );
        assert!(worst <= 1e-9 * range, "{name}: {worst:e} vs {range:e}");
    }
}

/// The exported ACS: matrices, sample period and the DOFs it reads and drives (by name).
struct ExportedAcs {
    ad: Vec<f64>,
    bd: Vec<f64>,
    cd: Vec<f64>,
    dd: Vec<f64>,
    ts: f64,
    reads: Vec<String>,
    drives: Vec<String>,
}

fn read_acs(dir: &Path) -> ExportedAcs {
    let f = dir.join("acs.npz");
    let aj = json(&dir.join("acs.json"));
    ExportedAcs {
        ad: npz(&f, "Ad").data,
        bd: npz(&f, "Bd").data,
        cd: npz(&f, "Cd").data,
        dd: npz(&f, "Dd").data,
        ts: npz(&f, "ts").data[0],
        reads: names(&aj["reads"]),
        drives: names(&aj["drives"]),
    }
}

/// What [`closed_loop`] records at every sample time (`steps + 1` values per output).
struct Recorded {
    /// `y = phi q` of the displacement rows asked for.
    disp: Vec<Vec<f64>>,
    /// `phi q'` of the velocity rows asked for.
    vel: Vec<Vec<f64>>,
    /// `phi q''` (`q'' = f - 2 zeta omega q' - omega^2 q`, force at the sample) of the
    /// acceleration rows asked for.
    acc: Vec<Vec<f64>>,
}

/// Steps model `m` from rest with the exact FOH step, the exported ACS closed every
/// `ts` (gyro read at the sample, wheel torque held), and first-order-hold inputs
/// `inputs` (`(input DOF, samples)`): the loop a user would write from the export.
fn closed_loop(
    m: &Exported,
    acs: &ExportedAcs,
    dt: f64,
    steps: usize,
    inputs: &[(String, Vec<f64>)],
    (disp, vel, acc): (&[String], &[String], &[String]),
) -> Recorded {
    let out_row = |name: &str| m.outputs.iter().position(|o| o == name).unwrap();
    let in_row = |name: &str| m.inputs.iter().position(|o| o == name).unwrap();
    let reads: Vec<usize> = acs.reads.iter().map(|n| out_row(n)).collect();
    let drives: Vec<usize> = acs.drives.iter().map(|n| in_row(n)).collect();
    let rows = |names: &[String]| names.iter().map(|n| out_row(n)).collect::<Vec<_>>();
    let (rd, rv, ra) = (rows(disp), rows(vel), rows(acc));
    let inputs: Vec<(usize, &Vec<f64>)> = inputs.iter().map(|(n, c)| (in_row(n), c)).collect();
    let n = m.omega.len();
    let nx = acs.bd.len() / 3;
    let cs = (acs.ts / dt).round() as usize;
    let coef: Vec<_> = (0..n)
        .map(|i| discretize(m.omega[i], m.zeta[i], dt, Hold::FirstOrder))
        .collect();
    let dot = |row: &[f64], w: &[f64]| -> f64 { row.iter().zip(w).map(|(a, b)| a * b).sum() };
    let (mut q, mut v) = (vec![0.0; n], vec![0.0; n]);
    let (mut xc, mut u) = (vec![0.0; nx], [0.0; 3]);
    let force = |k: usize, u: &[f64; 3], i: usize| -> f64 {
        let f: f64 = inputs.iter().map(|&(r, c)| m.phi_in[r][i] * c[k]).sum();
        f + (0..3).map(|a| m.phi_in[drives[a]][i] * u[a]).sum::<f64>()
    };
    let mut rec = Recorded {
        disp: vec![vec![0.0]; rd.len()],
        vel: vec![vec![0.0]; rv.len()],
        acc: vec![Vec::new(); ra.len()],
    };
    // q'' at t = 0 from the inputs alone (at rest; the ACS's first torque acts from step 0 on).
    for (h, &r) in rec.acc.iter_mut().zip(&ra) {
        h.push(
            (0..n)
                .map(|i| m.phi_out[r][i] * force(0, &[0.0; 3], i))
                .sum(),
        );
    }
    for s in 0..steps {
        if s % cs == 0 {
            let y: Vec<f64> = reads.iter().map(|&r| dot(&m.phi_out[r], &q)).collect();
            for (a, ua) in u.iter_mut().enumerate() {
                *ua =
                    -(dot(&acs.cd[a * nx..(a + 1) * nx], &xc) + dot(&acs.dd[3 * a..3 * a + 3], &y));
            }
            xc = (0..nx)
                .map(|i| {
                    dot(&acs.ad[i * nx..(i + 1) * nx], &xc) + dot(&acs.bd[3 * i..3 * i + 3], &y)
                })
                .collect();
        }
        let mut qdd = vec![0.0; n];
        for i in 0..n {
            let (f0, f1) = (force(s, &u, i), force(s + 1, &u, i));
            let c = &coef[i];
            let dq = c.e[0][0] * q[i] + c.e[0][1] * v[i] + c.g0[0] * f0 + c.g1[0] * f1;
            let dv = c.e[1][0] * q[i] + c.e[1][1] * v[i] + c.g0[1] * f0 + c.g1[1] * f1;
            q[i] += dq;
            v[i] += dv;
            qdd[i] = f1 - 2.0 * m.zeta[i] * m.omega[i] * v[i] - m.omega[i] * m.omega[i] * q[i];
        }
        for (h, &r) in rec.disp.iter_mut().zip(&rd) {
            h.push(dot(&m.phi_out[r], &q));
        }
        for (h, &r) in rec.vel.iter_mut().zip(&rv) {
            h.push(dot(&m.phi_out[r], &v));
        }
        for (h, &r) in rec.acc.iter_mut().zip(&ra) {
            h.push(dot(&m.phi_out[r], &qdd));
        }
    }
    rec
}

/// (b) An MMC case re-simulated end to end from the export alone, with the export README's
/// formulas written in the test (not mmcsim's functions): the predictor model with its own
/// ACS gives `a_pred` and the base velocity; the command `-J_assumed a_pred` in
/// impulse-consistent samples, the lag (rate from case.json), the lagged samples made
/// impulse-consistent again; the truth model with the
/// disturbances, its ACS and the applied torque at the gimbal inputs. Its compensated LOS
/// equals the pipeline's to 1e-9 of the LOS range (same arithmetic up to summation order:
/// measured 2e-14 (roll) and 8e-14 (yaw) with the formulas written here; leaving out the second correction gives 9e-7, a wrong sign or inertia
/// fails by the whole LOS).
#[test]
fn mmc_case_resimulated_from_the_export_matches_the_pipeline() {
    let d = tempfile::tempdir().unwrap();
    let sc = scenario(
        d.path(),
        "",
        r#"compensation = "mmc"
predictor_modes = "rigid+22"
lag_rate = 5.0
assumed_inertia_factor = 1.5"#,
    );
    let out = d.path().join("export");
    let o = export(&sc, &out);
    assert!(o.status.success(), "{}", stderr(&o));

    let cj = json(&out.join("case.json"));
    let dt = cj["dt_s"].as_f64().unwrap();
    let steps = cj["steps"].as_u64().unwrap() as usize;
    let acs = read_acs(&out);
    let (header, cols) = read_csv(&out.join("disturbances.csv"));
    let dist: Vec<(String, Vec<f64>)> = header[1..]
        .iter()
        .cloned()
        .zip(cols[1..].iter().cloned())
        .collect();
    let axes = cj["axes"].as_array().unwrap();
    let field = |a: &serde_json::Value, k: &str| a[k].as_str().unwrap().to_string();
    let base: Vec<String> = axes.iter().map(|a| field(a, "base")).collect();
    let los: Vec<String> = axes.iter().map(|a| field(a, "los")).collect();
    let torque_in: Vec<String> = axes.iter().map(|a| field(a, "gimbal_torque")).collect();
    let j_assumed: Vec<f64> = axes
        .iter()
        .map(|a| a["mirror_inertia_assumed_kg_m2"].as_f64().unwrap())
        .collect();
    let rate = cj["lag_rate_per_s"].as_f64().expect("this case has a lag");
    // The export README's formulas, written here rather than taken from mmcsim.
    // Sample correction: u_k = s_k + (e_(k-1) + e_k) / 4, e_k = 2 (V_(k+1) - V_k) / dt - s_k - s_(k+1),
    // e continued as its end values beyond the ends: u_0 = s_0 + e_0 / 2, u_n = s_n + e_(n-1) / 2.
    let correct = |s: &[f64], big_v: &[f64]| -> Vec<f64> {
        let n = s.len() - 1;
        let e: Vec<f64> = (0..n)
            .map(|k| 2.0 * (big_v[k + 1] - big_v[k]) / dt - s[k] - s[k + 1])
            .collect();
        (0..=n)
            .map(|k| s[k] + 0.25 * (e[k.saturating_sub(1)] + e[k.min(n - 1)]))
            .collect()
    };
    // Lag Ta' = a (Tr - Ta) from Ta(0) = 0, Tr linear between samples: the closed form of
    // one step, and the exact integral of Ta over it, int Tr - (Ta_1 - Ta_0) / a.
    let lagged = |tr: &[f64]| -> (Vec<f64>, Vec<f64>) {
        let decay = (-rate * dt).exp();
        let (mut ta, mut integral) = (vec![0.0], vec![0.0]);
        for k in 0..tr.len() - 1 {
            let (y0, r0, r1) = (ta[k], tr[k], tr[k + 1]);
            let slope = (r1 - r0) / dt;
            let y1 = y0 * decay + r0 * (1.0 - decay) + slope * (dt - (1.0 - decay) / rate);
            ta.push(y1);
            integral.push(integral[k] + 0.5 * dt * (r0 + r1) - (y1 - y0) / rate);
        }
        (ta, integral)
    };

    let pred = closed_loop(
        &read_export(&out.join("predictor")),
        &acs,
        dt,
        steps,
        &dist,
        (&[], &base, &base),
    );
    let mut inputs = dist.clone();
    for a in 0..axes.len() {
        let cmd: Vec<f64> = correct(&pred.acc[a], &pred.vel[a])
            .into_iter()
            .map(|x| -j_assumed[a] * x)
            .collect();
        let (ta, integral) = lagged(&cmd);
        inputs.push((torque_in[a].clone(), correct(&ta, &integral)));
    }
    let truth = closed_loop(
        &read_export(&out.join("truth")),
        &acs,
        dt,
        steps,
        &inputs,
        (&los, &[], &[]),
    );

    let (study, case) = from_scenario(&Scenario::read(&sc).unwrap(), &sc).unwrap();
    let outcome = study
        .run(&ReferenceBackend::new(), &[case], Some(1))
        .unwrap();
    let h = outcome[0].history.as_ref().unwrap();
    let channels: BTreeMap<&str, &Vec<f64>> =
        h.channels.iter().map(|c| (c.0.as_str(), &c.2)).collect();
    for (name, mine) in ["los_roll", "los_yaw"].iter().zip(&truth.disp) {
        let theirs = channels[name];
        assert_eq!(theirs.len(), mine.len(), "{name}");
        let range = theirs.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        let worst = mine
            .iter()
            .zip(theirs.iter())
            .fold(0.0f64, |a, (x, y)| a.max((x * ARCSEC_PER_RAD - y).abs()));
        println!("{name}: max |LOS| {range:.4e} arcsec, re-simulation differs by {worst:.3e} ({:.2e} relative)", worst / range);
        assert!(
            range > 1e-3,
            "{name}: the compensated LOS must move ({range:e} arcsec)"
        );
        assert!(worst <= 1e-9 * range, "{name}: {worst:e} vs {range:e}");
    }
    // And the compensation did something: the LOS moves far less than the mount (the
    // assumed inertia 1.5 x the true one overcompensates by half: LOS ~ -0.5 x base).
    let span = |c: &[f64]| {
        c.iter().cloned().fold(f64::MIN, f64::max) - c.iter().cloned().fold(f64::MAX, f64::min)
    };
    let (base_pp, los_pp) = (span(channels["base_roll"]), span(channels["los_roll"]));
    assert!(
        los_pp < 0.7 * base_pp,
        "LOS {los_pp} vs base {base_pp} arcsec p-p"
    );
}

/// Asserts a clean user error: exit 2, one line on stderr containing every needle, no panic,
/// and nothing written (no `out`, no temporary directory beside it).
fn assert_refused(o: &Output, out: &Path, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
    assert!(!out.exists(), "{} was left behind", out.display());
    let parent = out.parent().unwrap();
    if parent.exists() {
        for e in std::fs::read_dir(parent).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            assert!(!name.contains("partial"), "temporary {name} left behind");
        }
    }
}

/// (c) Bad input: a missing scenario file, a bad field, an unknown field, a frequency error on
/// a mode outside the predictor, a predictor of gimbal modes only, a non-empty output directory.
#[test]
fn bad_input_exits_2_and_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out").join("export");

    let missing = d.path().join("nope.toml");
    let o = export(&missing, &out);
    assert_refused(&o, &out, &["nope.toml"]);

    let sc = scenario(d.path(), "settle = -1.0", r#"compensation = "mmc""#);
    assert_refused(&export(&sc, &out), &out, &["case.toml", "settle"]);

    let sc = scenario(d.path(), "", "compensation = \"mmc\"\nlag_rate = 0.0");
    assert_refused(&export(&sc, &out), &out, &["case.toml", "mmc.lag_rate"]);

    let sc = scenario(d.path(), "", "compensation = \"mmc\"\nlag_rat = 5.0");
    assert_refused(&export(&sc, &out), &out, &["case.toml", "lag_rat"]);

    // `--out .` cannot be renamed onto: refused up front, with the reason.
    let sc = scenario(d.path(), "", r#"compensation = "mmc""#);
    let dot = mmcsim(&["scenario", "export", sc.to_str().unwrap(), "--out", "."]);
    assert_eq!(dot.status.code(), Some(2), "{}", stderr(&dot));
    assert!(
        stderr(&dot).contains("must name a new directory"),
        "{}",
        stderr(&dot)
    );

    let sc = scenario(
        d.path(),
        "",
        r#"compensation = "mmc"
predictor_modes = "rigid"
predictor_frequency_errors = [{ modes = "22", factor = 1.05 }]"#,
    );
    assert_refused(
        &export(&sc, &out),
        &out,
        &["case.toml", "mmc.predictor_frequency_errors[0].modes", "22"],
    );

    // Mode 7 is the CERES roll gimbal mode: locked out, nothing left to predict with.
    let sc = scenario(
        d.path(),
        "",
        "compensation = \"mmc\"\npredictor_modes = \"7\"",
    );
    assert_refused(
        &export(&sc, &out),
        &out,
        &["case.toml", "mmc.predictor_modes"],
    );

    let sc = scenario(d.path(), "", r#"compensation = "none""#);
    let full = d.path().join("full");
    std::fs::create_dir(&full).unwrap();
    std::fs::write(full.join("keep.txt"), "mine").unwrap();
    let o = export(&sc, &full);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("full"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_dir(&full).unwrap().count(),
        1,
        "the directory was touched"
    );
    assert_eq!(
        std::fs::read_to_string(full.join("keep.txt")).unwrap(),
        "mine"
    );
}
