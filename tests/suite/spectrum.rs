//! `mmcsim spectrum` against the time domain (issue 14 part 2's acceptance):
//!
//! * a harmonic series at one speed: the frequency-domain steady-state line at each LOS equals
//!   the time-domain simulation's, within 1e-6 relative, open loop (ACS off) and closed loop;
//! * stationary random disturbance: APE and RPE from the output PSD equal the time-domain
//!   windowed RMS of a long seeded run within four standard errors (batch means).
//!
//! The time-domain integrator does not see the continuous sinusoid: the pipeline samples
//! each disturbance as its step average (`sample_step_average`: a line gets `sinc(w dt/2)`)
//! and interpolates the samples linearly (first-order hold: `sinc^2(w dt/2)` more), so the
//! simulated line is the continuous one times `sinc^3(w dt / 2)` exactly; the images of the
//! sampled input at `w + 2 pi n / dt` also alias onto `w` in the output samples, at
//! `~(w dt)^2/(4 pi^2 n^2)` times a response `~(w dt / 2 pi n)^2` smaller: below 1e-9 here.

use crate::common::mmcsim;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mmcsim::backend::reference::ReferenceBackend;
use mmcsim::model::{Dof, ModalModel};
use mmcsim::spectrum::frf::{sinc, C64};
use mmcsim::spectrum::{report, Metric, Setup};
use nalgebra::DMatrix;

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

fn dof(name: &str, unit: &str) -> Dof {
    Dof {
        name: name.into(),
        unit: unit.into(),
        description: String::new(),
    }
}

/// A small spacecraft: three rigid axes (inertia 100, 150, 200 kg m^2) and three flexible
/// modes (4, 9 and 23 Hz) coupled to everything; gyros and wheels per axis, one disturbance
/// torque, two LOS outputs.
fn spacecraft(rigid: bool) -> ModalModel {
    let inertia = [100.0f64, 150.0, 200.0];
    let flex = [(4.0, 0.03), (9.0, 0.05), (23.0, 0.02)];
    let inputs = ["rw_torque_roll", "rw_torque_pitch", "rw_torque_yaw", "dist"];
    let outputs = [
        "navbase_roll",
        "navbase_pitch",
        "navbase_yaw",
        "los_roll",
        "los_yaw",
    ];
    // flexible shapes at [wheel r, p, y, dist] and [gyro r, p, y, los r, los y]
    let fin = [
        [0.02, -0.01, 0.015, 0.05],
        [-0.03, 0.02, 0.01, 0.04],
        [0.01, 0.01, -0.02, -0.03],
    ];
    let fout = [
        [0.02, -0.01, 0.015, 0.06, -0.02],
        [-0.03, 0.02, 0.01, 0.05, 0.03],
        [0.01, 0.01, -0.02, -0.04, 0.02],
    ];
    let n_rigid = if rigid { 3 } else { 0 };
    let n = n_rigid + flex.len();
    let mut phi_in = DMatrix::zeros(inputs.len(), n);
    let mut phi_out = DMatrix::zeros(outputs.len(), n);
    let (mut omega, mut zeta) = (Vec::new(), Vec::new());
    for a in 0..n_rigid {
        let s = 1.0 / inertia[a].sqrt();
        phi_in[(a, a)] = s;
        phi_out[(a, a)] = s;
        omega.push(0.0);
        zeta.push(0.0);
    }
    if rigid {
        // the disturbance turns roll and yaw; the LOS follows roll and yaw
        phi_in[(3, 0)] = 0.8 / inertia[0].sqrt();
        phi_in[(3, 2)] = 0.3 / inertia[2].sqrt();
        phi_out[(3, 0)] = 1.0 / inertia[0].sqrt();
        phi_out[(4, 2)] = 1.0 / inertia[2].sqrt();
    }
    for (k, &(f, z)) in flex.iter().enumerate() {
        let c = n_rigid + k;
        omega.push(TWO_PI * f);
        zeta.push(z);
        for r in 0..inputs.len() {
            phi_in[(r, c)] = fin[k][r];
        }
        for r in 0..outputs.len() {
            phi_out[(r, c)] = fout[k][r];
        }
    }
    ModalModel {
        name: "spacecraft".into(),
        omega,
        zeta,
        inputs: inputs.iter().map(|n| dof(n, "N*m")).collect(),
        outputs: outputs.iter().map(|n| dof(n, "rad")).collect(),
        phi_in,
        phi_out,
    }
}

/// Writes the model and a scenario with `body` after the common header; returns its path.
/// The uncompensated pipeline binds base, gimbal and sensor DOFs only where the model has
/// them: the names given (one per LOS axis, as the scenario check asks) are not in the model.
fn scenario(dir: &Path, model: &ModalModel, body: &str) -> PathBuf {
    mmcsim::io::model_files::save_model(model, &BTreeMap::new(), &dir.join("model")).unwrap();
    let path = dir.join("scenario.toml");
    let text = format!(
        "model = \"model\"\n{body}\n[bindings]\nlos = [\"los_roll\", \"los_yaw\"]\n\
         base = [\"none_r\", \"none_y\"]\ngimbal_torque = [\"none_r\", \"none_y\"]\n\
         gimbal_angle = [\"none_r\", \"none_y\"]\nfeedback_sensor = [\"none_r\", \"none_y\"]\n\
         mirror_inertia_keys = [\"none_r\", \"none_y\"]\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// The ACS of the EOS study scaled ten times faster (0.3 Hz bandwidth at 100 Hz, filter
/// corners 0.9 and 1.2 Hz): the same loop shape, transients gone in a few hundred seconds.
const FAST_ACS: &str = "[acs]\nbandwidth_hz = 0.3\nrate_hz = 100.0\narray_mode_hz = 2.08\n\
                        [acs.filter]\ncorner_hz = [0.9, 1.2]\nzeta = [0.5, 0.5]\n";

/// `(2/N) sum y_k e^{-j w t_k}` over the last `n` samples: the complex amplitude of the line
/// at `w` when the samples span whole periods of `w` and of every alias.
fn project(t: &[f64], y: &[f64], w: f64, n: usize) -> C64 {
    let s = t.len() - n;
    let mut acc = C64::new(0.0, 0.0);
    for k in s..t.len() {
        acc += C64::new(0.0, -w * t[k]).exp() * y[k];
    }
    acc * (2.0 / n as f64)
}

/// Runs the scenario in the time domain (reference backend, uncompensated case) and returns
/// the times and the LOS histories, rad.
fn time_domain(path: &Path) -> (Vec<f64>, Vec<Vec<f64>>) {
    let sc = mmcsim::scenario::Scenario::read(path).unwrap();
    let (study, _) = mmcsim::mmc::pipeline::from_scenario(&sc, path).unwrap();
    let cases = [mmcsim::mmc::pipeline::CaseSpec::uncompensated()];
    let out = study
        .run(&ReferenceBackend::new(), &cases, Some(1))
        .unwrap();
    let h = out[0].history.clone().unwrap();
    let los = h.channels[..2]
        .iter()
        .map(|c| c.2.iter().map(|v| v / mmcsim::ARCSEC_PER_RAD).collect())
        .collect();
    (h.t, los)
}

/// The harmonic series 4.3 Hz + 8.6 Hz (next to the 9 Hz mode) as cosines (no rigid-body drift
/// open loop), compared line by line: 10 s of record after `settle` s are 43 and 86 periods
/// and 1000 control periods, so the projection separates each line from the others, the
/// alias lines at `f + 100 m` Hz and the constant offset.
fn compare_harmonics(acs: &str, rigid: bool, settle: f64) {
    let d = tempfile::tempdir().unwrap();
    let dt: f64 = 0.001;
    let body = format!(
        "dt = {dt}\nduration = 10.0\nsettle = {settle}\nwindows = [1.0]\n\
         [[disturbances]]\ninput = \"dist\"\n\
         profile = {{ type = \"harmonics\", fundamental_hz = 4.3, amplitudes = [1.0, 0.5], phases_deg = [90.0, 90.0] }}\n\
         {acs}"
    );
    let path = scenario(d.path(), &spacecraft(rigid), &body);
    let sc = mmcsim::scenario::Scenario::read(&path).unwrap();
    let setup = Setup::from_scenario(&sc, &path).unwrap();
    assert_eq!(setup.response.is_closed(), !acs.contains("enabled = false"));
    let (lines, _) = mmcsim::spectrum::analysis::nominal_lines(&setup).unwrap();
    let (t, los) = time_domain(&path);
    let n = (10.0 / dt).round() as usize;
    assert_eq!(lines.len(), 2);
    for l in &lines {
        let w = TWO_PI * l.frequency_hz;
        let hold = sinc(0.5 * w * dt).powi(3);
        for (o, y) in los.iter().enumerate() {
            let fd = C64::from_polar(l.amplitude[o], l.phase_deg[o].to_radians()) * hold;
            let td = project(&t, y, w, n);
            let rel = (td - fd).norm() / fd.norm();
            eprintln!("{} Hz LOS {o}: {rel:.2e} relative", l.frequency_hz);
            assert!(
                rel < 1e-6,
                "{} Hz, LOS {o}: time domain {td} vs frequency domain {fd}: {rel:.3e} relative",
                l.frequency_hz
            );
        }
    }
}

#[test]
fn a_harmonic_line_matches_the_time_domain_open_loop() {
    compare_harmonics("[acs]\nenabled = false\n", true, 40.0);
}

#[test]
fn a_harmonic_line_matches_the_time_domain_closed_loop() {
    compare_harmonics(FAST_ACS, true, 400.0);
}

/// Mean over non-overlapping windows of `n` samples of the variance about the window mean
/// (RPE^2), or of the plain variance (APE^2, `about_mean = false`), for each of `batches`
/// equal batches of `y`: the batch means give the estimate and its standard error.
fn windowed_variance(y: &[f64], n: usize, about_mean: bool, batches: usize) -> (f64, f64) {
    let per = y.len() / batches;
    let est: Vec<f64> = (0..batches)
        .map(|b| {
            let seg = &y[b * per..(b + 1) * per];
            let windows: Vec<f64> = seg
                .chunks_exact(n)
                .map(|w| {
                    let m = if about_mean {
                        w.iter().sum::<f64>() / n as f64
                    } else {
                        0.0
                    };
                    w.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n as f64
                })
                .collect();
            windows.iter().sum::<f64>() / windows.len() as f64
        })
        .collect();
    let mean = est.iter().sum::<f64>() / batches as f64;
    let var = est.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (batches - 1) as f64;
    (mean, (var / batches as f64).sqrt())
}

/// Seeded white noise (uniform, variance 1/3, point samples every `dt`, linear between them)
/// through the flexible modes, ACS off. The interpolated sequence has the one-sided PSD
/// `2 sigma^2 dt sinc^4(pi f dt)` (the triangle kernel's transform squared), tabulated for
/// the frequency domain on 400 log-spaced points from 1e-3 Hz to 0.9/dt. The time domain:
/// 2000 s at 5 ms after 20 s of start-up (20x the slowest decay time), the windowed
/// variances of 40 batches of 50 s; the statistical error of their mean is the standard error
/// of the batch means, asserted below 5 % so the comparison can fail.
#[test]
fn windowed_rms_of_random_noise_matches_the_time_domain() {
    let d = tempfile::tempdir().unwrap();
    let dt: f64 = 0.005;
    let sigma2 = 1.0 / 3.0;
    let f: Vec<f64> = (0..400)
        .map(|k| 1e-3 * (0.9 / dt / 1e-3f64).powf(k as f64 / 399.0))
        .collect();
    let psd: Vec<f64> = f
        .iter()
        .map(|&f| 2.0 * sigma2 * dt * sinc(std::f64::consts::PI * f * dt).powi(4))
        .collect();
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let windows = [0.1, 0.5, 2.0];
    let body = format!(
        "dt = {dt}\nduration = 2000.0\nwindows = [0.1, 0.5, 2.0]\n[acs]\nenabled = false\n\
         [spectrum]\nmetrics = [\"ape\", \"rpe\"]\nf_max_hz = {}\n\
         [[spectrum.psd]]\ninput = \"dist\"\nf_hz = [{}]\npsd = [{}]\n",
        0.9 / dt,
        list(&f),
        list(&psd)
    );
    let model = spacecraft(false);
    let path = scenario(d.path(), &model, &body);
    let sc = mmcsim::scenario::Scenario::read(&path).unwrap();
    let setup = Setup::from_scenario(&sc, &path).unwrap();
    let r = report::analyse(&setup).unwrap();
    assert_eq!(setup.metrics, [Metric::Ape, Metric::Rpe]);

    // time domain: OpenLoop over the same model, the noise at `dist`
    let skip = (20.0 / dt) as usize;
    let steps = skip + (2000.0 / dt) as usize;
    let mut rng = mmcsim::fixtures::stream(20261221);
    let u: Vec<f64> = (0..=steps)
        .map(|_| mmcsim::fixtures::sym(&mut rng))
        .collect();
    let t: Vec<f64> = (0..=steps).map(|k| k as f64 * dt).collect();
    let table = mmcsim::io::inputs_csv::InputTable::from_columns(t, vec![(3, u)], "noise").unwrap();
    let run = mmcsim::simulate::OpenLoop::new(
        &model,
        vec![table],
        dt,
        mmcsim::discretize::Hold::FirstOrder,
        None,
        ("model", "dt"),
    )
    .unwrap();
    let backend = ReferenceBackend::new();
    let mut batch = mmcsim::backend::Backend::create_batch(&backend, &run.spec).unwrap();
    let p = model.outputs.len();
    let mut los = [Vec::new(), Vec::new()];
    run.run(
        batch.as_mut(),
        &mmcsim::progress::NoProgress,
        &mut |_, k, _, out| {
            for s in 0..k {
                los[0].push(out[s * p + 3]);
                los[1].push(out[s * p + 4]);
            }
            Ok(())
        },
    )
    .unwrap();
    for (o, y) in los.iter().enumerate() {
        let y = &y[skip..];
        let (ape, se) = windowed_variance(y, 1, false, 40);
        check(r.metrics[o][0][0], ape, se, &format!("LOS {o} APE"));
        for (w, &win) in windows.iter().enumerate() {
            let n = (win / dt).round() as usize;
            let (v, se) = windowed_variance(y, n, true, 40);
            check(r.metrics[o][1][w], v, se, &format!("LOS {o} RPE {win} s"));
        }
    }
}

/// `fd` (an RMS) against the time-domain variance `v` with standard error `se`.
fn check(fd: f64, v: f64, se: f64, what: &str) {
    assert!(
        se < 0.05 * v,
        "{what}: standard error {se:.3e} of {v:.3e} too large to test"
    );
    let diff = fd * fd - v;
    assert!(
        diff.abs() < 4.0 * se,
        "{what}: frequency domain {:.5e} vs time domain {v:.5e} +- {se:.2e} ({:.2} standard errors)",
        fd * fd,
        diff / se
    );
    eprintln!(
        "{what}: fd {:.5e}, td {v:.5e} +- {se:.2e} ({:+.2} se)",
        fd * fd,
        diff / se
    );
}

/// Exit 2, one line on stderr holding every needle, no panic, no output directory.
fn assert_user_error(o: &std::process::Output, out: &Path, needles: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "exit status; stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
    assert!(!out.exists(), "{} was written", out.display());
}

const LINE: &str = "[[disturbances]]\ninput = \"dist\"\n\
                    profile = { type = \"harmonics\", fundamental_hz = 4.3, amplitudes = [1.0, 0.5] }\n";

#[test]
fn the_cli_writes_every_file_and_refuses_bad_input_on_one_line() {
    let d = tempfile::tempdir().unwrap();
    let body = format!(
        "dt = 0.001\nduration = 100.0\nwindows = [0.1, 1.0]\n{LINE}{FAST_ACS}\
         [spectrum]\nf_max_hz = 60.0\n[[spectrum.psd]]\ninput = \"dist\"\nf_hz = [0.01, 100.0]\npsd = [1e-4, 1e-4]\n\
         [spectrum.sweep]\nspeed_hz = [3.0, 20.0]\nspeeds = 200\n"
    );
    let path = scenario(d.path(), &spacecraft(true), &body);
    let out = d.path().join("out");
    let o = mmcsim(&[
        "spectrum",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "spectrum.json",
        "lines.csv",
        "metrics.csv",
        "window_rms.csv",
        "window_rms.svg",
        "psd.csv",
        "campbell.csv",
        "worst_speeds.csv",
        "campbell.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("spectrum.json")).unwrap()).unwrap();
    assert_eq!(json["closed_loop"], true);
    assert_eq!(json["metrics"].as_array().unwrap().len(), 2 * 4 * 2);
    // the worst speed puts a harmonic on a mode (4, 9 or 23 Hz); from 3 Hz up the rigid
    // response (1/w^2, largest at the lowest speed) stays below the 4 Hz resonance
    let w = &json["worst_speeds"][0];
    let line = w["line_hz"].as_f64().unwrap();
    let mode = w["nearest_mode_hz"].as_f64().unwrap();
    assert!((line - mode).abs() < 0.1 * mode, "{w}");

    let bad = |name: &str, body: &str, needles: &[&str]| {
        let dd = tempfile::tempdir().unwrap();
        let p = scenario(dd.path(), &spacecraft(true), body);
        let out = dd.path().join(name);
        let o = mmcsim(&[
            "spectrum",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_user_error(&o, &out, needles);
    };
    let head = format!("dt = 0.001\nduration = 100.0\nwindows = [1.0]\n{LINE}{FAST_ACS}");
    bad(
        "psd",
        &format!("{head}[spectrum]\n[[spectrum.psd]]\ninput = \"dist\"\nf_hz = [1.0, 2.0]\npsd = [1e-4, -1e-4]\n"),
        &["scenario.toml: spectrum.psd[0].psd[1]", "must be positive"],
    );
    bad(
        "window",
        &format!("{head}[spectrum]\nwindows = [1.0, 500.0]\n"),
        &[
            "scenario.toml: spectrum.windows[1]",
            "longer than the record",
        ],
    );
    bad(
        "metric",
        &format!("{head}[spectrum]\nmetrics = [\"rpe\", \"jitter\"]\n"),
        &[
            "scenario.toml: spectrum.metrics[1]",
            "unknown metric `jitter`",
        ],
    );
}
