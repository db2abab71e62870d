//! `mmcsim scenario export SCENARIO.toml --out DIR`: everything another tool needs to
//! re-simulate one scenario case independently of mmcsim.
//!
//! ```text
//! DIR/truth/model.{npz,json}      the truth model of the case (damping, inertia factor applied)
//! DIR/predictor/model.{npz,json}  the predictor model (MMC only): its modes, its errors
//! DIR/disturbances.csv            t, then one column per disturbed input DOF, steps + 1 rows
//! DIR/acs.npz, DIR/acs.json       the discrete 3-axis controller and how it is wired
//! DIR/case.json                   step, record, lag, mirror inertia, DOF roles, provenance
//! DIR/README.txt                  what each file is and the equations
//! ```
//!
//! The layout is described in docs/scenario-export.md. Everything is checked and computed
//! before anything is written; the files are written into a temporary directory beside `DIR`
//! that is renamed to `DIR` at the end, so a failed export never leaves a `DIR` that looks
//! complete.

use std::io::Write;
use std::path::Path;

use serde_json::json;

use crate::error::{Error, Result};
use crate::io::arrays::write_npz;
use crate::io::atomic::{require_new_or_empty_dir, write_dir_atomically};
use crate::io::model_files::export_model;
use crate::mmc::pipeline::{from_scenario, CaseSpec, Study};
use crate::model::{row_major, ModalModel};
use crate::scenario::{Compensation, Scenario};
use crate::study::sha256::Sha256;

/// Runs `mmcsim scenario export`: reads `scenario`, builds its case exactly as `mmcsim run`
/// does, and writes the export into `out` (which must not exist, or be empty).
pub fn export(scenario: &Path, out: &Path) -> Result<()> {
    let sc = Scenario::read(scenario)?;
    let bytes = std::fs::read(scenario).map_err(|e| Error::io(scenario, e))?;
    let (study, case) = from_scenario(&sc, scenario)?;
    let place = scenario.display().to_string();
    if study.acs.is_none() {
        return Err(Error::input(
            format!("{place}: acs.enabled"),
            "the export describes the case with its attitude control (acs.npz, the README's equations); this scenario has none, so there is nothing it could export faithfully",
        ));
    }
    let predictor = study.predictor_model(&case).map_err(|e| match e {
        // The pipeline's message names the field only; add the file.
        Error::Input { place: p, what } => Error::input(format!("{place}: {p}"), what),
        e => e,
    })?;
    let truth = study.truth_model(&case);
    check_out_dir(out)?;
    let mut hash = Sha256::new();
    hash.update(&bytes);
    let ctx = Context {
        scenario,
        sc: &sc,
        sha256: hash.hex(),
        study: &study,
        case: &case,
        truth: &truth,
        predictor: predictor.as_ref(),
    };
    write_dir_atomically(out, |dir| ctx.write(dir))?;
    println!("wrote {}", out.display());
    Ok(())
}

/// Refuses an output directory that exists and holds anything (nothing is overwritten).
fn check_out_dir(out: &Path) -> Result<()> {
    // The export is renamed into place at the end, so DIR must name a new directory: `.`,
    // `..` or `/` cannot be renamed onto.
    if out.file_name().is_none() {
        return Err(Error::input(
            format!("--out {}", out.display()),
            "must name a new directory (e.g. --out case.export), not `.`, `..` or a root",
        ));
    }
    require_new_or_empty_dir(
        out,
        &format!("--out {}", out.display()),
        "already exists and is not an empty directory; choose a new output directory",
    )
}

/// Everything the files are made of.
struct Context<'a> {
    scenario: &'a Path,
    sc: &'a Scenario,
    sha256: String,
    study: &'a Study,
    case: &'a CaseSpec,
    truth: &'a ModalModel,
    predictor: Option<&'a (ModalModel, Vec<usize>)>,
}

impl Context<'_> {
    fn write(&self, dir: &Path) -> Result<()> {
        export_model(self.truth, &dir.join("truth"))?;
        if let Some((p, _)) = self.predictor {
            export_model(p, &dir.join("predictor"))?;
        }
        self.write_disturbances(&dir.join("disturbances.csv"))?;
        self.write_acs(dir)?;
        write_json(&dir.join("case.json"), &self.case_json())?;
        let readme = dir.join("README.txt");
        std::fs::write(&readme, self.readme()).map_err(|e| Error::io(&readme, e))
    }

    fn input_name(&self, row: usize) -> &str {
        &self.truth.inputs[row].name
    }

    fn output_name(&self, row: usize) -> &str {
        &self.truth.outputs[row].name
    }

    /// `t` then one column per disturbed input, every sample `0 ..= steps` (settling included).
    /// Values in Rust's shortest round-trip form, so a reader gets the pipeline's bits back.
    fn write_disturbances(&self, path: &Path) -> Result<()> {
        let io = |e| Error::io(path, e);
        let file = std::fs::File::create(path).map_err(io)?;
        let mut w = std::io::BufWriter::new(file);
        write!(w, "t").map_err(io)?;
        for (row, _) in &self.study.disturbances {
            write!(w, ",{}", self.input_name(*row)).map_err(io)?;
        }
        writeln!(w).map_err(io)?;
        for k in 0..=self.study.steps {
            write!(w, "{:e}", k as f64 * self.study.dt).map_err(io)?;
            for (_, s) in &self.study.disturbances {
                write!(w, ",{:e}", s[k]).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        w.flush().map_err(io)
    }

    fn write_acs(&self, dir: &Path) -> Result<()> {
        let d = &self
            .study
            .acs
            .as_ref()
            .expect("export checks the ACS")
            .discrete;
        let n = d.n_states();
        let (ad, bd, cd, dd) = (
            row_major(&d.ad),
            row_major(&d.bd),
            row_major(&d.cd),
            row_major(&d.dd),
        );
        write_npz(
            &dir.join("acs.npz"),
            &[
                ("Ad", &[n, n], &ad),
                ("Bd", &[n, 3], &bd),
                ("Cd", &[3, n], &cd),
                ("Dd", &[3, 3], &dd),
                ("ts", &[], &[d.ts]),
            ],
        )?;
        let rows = &self.study.rows;
        let acs = json!({
            "reads": rows.gyro.iter().flatten().map(|&r| self.output_name(r)).collect::<Vec<_>>(),
            "reads_quantity": "displacement (rad), sampled at t = k ts",
            "drives": rows.wheel.iter().flatten().map(|&r| self.input_name(r)).collect::<Vec<_>>(),
            "drives_unit": "N*m",
            "n_states": n,
            "law": "v[k] = Cd x[k] + Dd y[k]; x[k+1] = Ad x[k] + Bd y[k]; x[0] = 0",
            "sign": "u[k] = -v[k]: the torque applied at drives[a] is -(Cd x[k] + Dd y[k])[a] (negative feedback, u = -C(z) y)",
            "sample": "y[k] = the outputs `reads` at t = k ts, k = 0, 1, 2, ... (y[0] = 0: the models start at rest)",
            "hold": "zero-order hold on the wheel torque: u[k] is applied constant over [k ts, (k+1) ts)",
            "ts_s": d.ts,
            "rate_hz": 1.0 / d.ts,
            "control_steps": self.study.control_steps,
            "runs_in": "the truth and the predictor, each with its own controller state reading its own model's `reads` outputs and driving its own `drives` inputs",
            "block_diagonal": "axis a (0 roll, 1 pitch, 2 yaw) reads reads[a] and drives drives[a]",
        });
        write_json(&dir.join("acs.json"), &acs)
    }

    fn case_json(&self) -> serde_json::Value {
        let (st, c, sc) = (self.study, self.case, self.sc);
        let rows = &st.rows;
        let names_out = |v: &[usize]| v.iter().map(|&r| self.output_name(r)).collect::<Vec<_>>();
        let one_based = |v: &[usize]| v.iter().map(|m| m + 1).collect::<Vec<_>>();
        let axes: Vec<serde_json::Value> = (0..st.n_axes())
            .map(|a| {
                let j = st.mirror_inertia.get(a).copied().unwrap_or(f64::NAN);
                json!({
                    "los": self.output_name(rows.los[a]),
                    "base": self.output_name(rows.base[a]),
                    "gimbal_torque": self.input_name(rows.gimbal_torque[a]),
                    "gimbal_angle": self.output_name(rows.gimbal_angle[a]),
                    "feedback_sensor": self.output_name(rows.sensor[a]),
                    "gimbal_mode": st.gimbal_mode[a] + 1,
                    "mirror_inertia_baseline_kg_m2": j,
                    "mirror_inertia_true_kg_m2": j * c.inertia_factor,
                    "mirror_inertia_assumed_kg_m2": j * c.assumed_inertia_factor,
                })
            })
            .collect();
        let predictor = self.predictor.map(|(_, modes)| {
            json!({
                "modes": one_based(modes),
                "frequency_factors": c.predictor_frequency_factor.iter()
                    .map(|(m, f)| (format!("{}", m + 1), json!(f)))
                    .collect::<serde_json::Map<_, _>>(),
                // The damping the predictor runs with: its own override, else the truth's,
                // else null (each mode keeps the model's value; predictor/model.npz has them).
                "damping": c.predictor_damping.or(c.truth_damping),
                "selection": sc.mmc.predictor_modes,
            })
        });
        json!({
            "name": st.name,
            "scenario": self.scenario.display().to_string(),
            "scenario_sha256": self.sha256,
            "model": sc.model_path(self.scenario).display().to_string(),
            "mmcsim_version": env!("CARGO_PKG_VERSION"),
            "dt_s": st.dt,
            "duration_s": sc.duration,
            "settle_s": sc.settle,
            "steps": st.steps,
            "settle_steps": st.settle_steps,
            "record_start_step": st.settle_steps,
            "record_start_s": st.settle_steps as f64 * st.dt,
            "windows_s": st.windows,
            "hold": "first-order (inputs linear between the samples at t = k dt), except the wheel torque (zero-order, see acs.json)",
            "compensation": c.compensation,
            "lag_rate_per_s": c.lag_rate,
            "inertia_factor": c.inertia_factor,
            "assumed_inertia_factor": c.assumed_inertia_factor,
            "feedback_rate_hz": c.feedback_rate_hz,
            "axes": axes,
            "gimbal_torque_inputs": rows.gimbal_torque.iter().map(|&r| self.input_name(r)).collect::<Vec<_>>(),
            "los_outputs": names_out(&rows.los),
            "base_outputs": names_out(&rows.base),
            "disturbed_inputs": st.disturbances.iter().map(|(r, _)| self.input_name(*r)).collect::<Vec<_>>(),
            "truth": {
                "damping": c.truth_damping,
                "gimbal_modes_scaled_by_inv_sqrt_inertia_factor": one_based(&st.gimbal_mode),
            },
            "locked_modes": one_based(&st.locked),
            "predictor": predictor,
        })
    }

    fn readme(&self) -> String {
        let st = self.study;
        let c = self.case;
        let lag = match c.lag_rate {
            Some(a) => format!("a = {a} 1/s"),
            None => "none in this case (Ta = Tr)".into(),
        };
        let comp = match c.compensation {
            Compensation::None => "none: no gimbal torque, no predictor (predictor/ is absent)",
            Compensation::Mmc => "mmc: predictor -> command -> lag -> truth",
            Compensation::NavbaseFeedback => {
                "navbase_feedback: measured NAVBASE acceleration fed back (predictor/ is absent)"
            }
        };
        format!(
            "\
mmcsim {version} scenario export of {scenario}
case: {name}
compensation: {comp}

FILES
  truth/model.npz, truth/model.json
      The truth model of this case in the model-export layout (as `mmcsim model export`):
      omega [N] rad/s, zeta [N], phi_in [n_in, N], phi_out [n_out, N] (float64, row-major);
      model.json names the DOFs in row order. The case's truth damping and mirror inertia
      factor are applied (gimbal mode shapes divided by sqrt(inertia_factor)).
  predictor/model.npz, predictor/model.json   (MMC cases only)
      The predictor: the selected truth modes minus the locked gimbal modes, with the case's
      frequency factors and damping applied; the truth's shapes at every DOF.
  disturbances.csv
      Column t (s), then one column per disturbed input DOF (N*m), steps + 1 = {rows} rows at
      t = k dt, k = 0 ..= steps, settling included. The record (jitter) starts at step
      settle_steps = {settle} (case.json: record_start_step).
  acs.npz, acs.json
      The discrete 3-axis ACS (block diagonal): Ad, Bd, Cd, Dd, ts (0-d). acs.json: the gyro
      outputs it reads and the wheel inputs it drives, in controller order, and its law.
  case.json
      dt, duration, settle, steps, windows, compensation, lag rate, mirror inertia per axis,
      DOF roles per axis, predictor modes (1-based), scenario path and sha256, mmcsim version.

EQUATIONS (SI units; every model starts at rest)
  Modes: q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = sum_j phi_in[j,i] u_j(t),
         y_k = sum_i phi_out[k,i] q_i   (acceleration outputs: q_i'' in place of q_i).
  Step: dt = {dt} s, exact for inputs linear between samples (first-order hold);
         the disturbances are the CSV samples joined by straight lines.
  ACS (truth and predictor, each its own state x, x[0] = 0), every ts = {ts} s
         ({cs} steps): y[k] = the `reads` outputs at t = k ts,
         v[k] = Cd x[k] + Dd y[k],  x[k+1] = Ad x[k] + Bd y[k],
         wheel torque at `drives`: u[k] = -v[k], held constant over [k ts, (k+1) ts).
  Predictor (MMC): predictor/ with the disturbances and its own ACS; per compensated axis
         a_pred = the acceleration of the `base` output at each sample t = k dt, with the
         force at the END of step k-1: at an ACS sample the wheel torque of the period
         that is ending (the left limit); a_pred[0] from the t = 0 inputs, wheel torque 0.
         Velocity V (for the sample correction) likewise, V[0] = 0.
  Command: tau_cmd = -J a_pred, J = baseline mirror inertia x assumed_inertia_factor
         (mmcsim's tau_cmd history holds the corrected samples, see below).
  Lag: Ta' = a (Tr - Ta), Ta(0) = 0, Tr = tau_cmd, {lag};
         advanced exactly for Tr linear between samples.
  Truth: truth/ with the disturbances, its own ACS and Ta at the `gimbal_torque` inputs
         (linear between samples). Jitter: sliding-window peak-to-peak of the `los`
         outputs over the record, per window of windows_s.
  Sample correction: mmcsim replaces each torque sample s_k (tau_cmd, then Ta) by
         u_k = s_k + (e_(k-1) + e_k) / 4, e_k = 2 (V_(k+1) - V_k) / dt - s_k - s_(k+1),
         V the signal's exact running integral (-J x the predictor's base velocity; the
         lag's exact integral), so the straight lines deliver each step's exact impulse;
         without it a re-simulation drifts by O(dt^2) (src/mmc/command.rs).
         End terms (samples k = 0 .. n): e is continued as its end value beyond the ends,
         u_0 = s_0 + e_0 / 2 and u_n = s_n + e_(n-1) / 2 (not zero: a case that starts
         mid-move, such as AMSU, would be off by 4.6e-3 in jitter).
  NAVBASE feedback: the command -J x (acceleration of the feedback_sensor output of the
         truth) sampled every 1/feedback_rate_hz, held, through the lag.
",
            version = env!("CARGO_PKG_VERSION"),
            scenario = self.scenario.display(),
            name = st.name,
            rows = st.steps + 1,
            settle = st.settle_steps,
            dt = st.dt,
            ts = st.acs.as_ref().expect("export checks the ACS").discrete.ts,
            cs = st.control_steps,
        )
    }
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v).expect("a JSON value always serialises");
    std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A failed write leaves neither `out` nor the temporary directory behind.
    #[test]
    fn failed_write_leaves_nothing() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("x");
        let r = write_dir_atomically(&out, |dir| {
            std::fs::write(dir.join("half"), "written").unwrap();
            Err(Error::input("test", "fails half way"))
        });
        assert!(r.is_err());
        assert!(!out.exists());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    }

    /// A non-empty output directory is refused; an empty one is replaced.
    #[test]
    fn out_dir_rules() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("x");
        std::fs::create_dir(&out).unwrap();
        check_out_dir(&out).unwrap();
        write_dir_atomically(&out, |dir| {
            std::fs::write(dir.join("f"), "ok").map_err(|e| Error::io(dir, e))
        })
        .unwrap();
        assert_eq!(std::fs::read_to_string(out.join("f")).unwrap(), "ok");
        let e = check_out_dir(&out).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("not an empty directory"), "{e}");
    }
}
