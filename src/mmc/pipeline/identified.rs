//! The identified predictor (issue 13, section 2): `[mmc] predictor = "identified"` runs the
//! `[mmc.identification]` experiment on each case's truth with the ACS in the loop
//! ([`crate::identify::experiment`]) and replaces the finite-element predictor's flexible
//! modes by the identified modes in the band, with their identified frequencies, damping and
//! shapes at the predictor's input rows (disturbances and wheels) and output rows (base and
//! gyro); the rigid body stays the model's (see `with_model_rigid_body` for why).

use std::path::Path;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::identify::experiment::{
    chirp, identify_experiment, prbs, predictor_model, Experiment, ExperimentAcs, Sensor,
};
use crate::identify::{Identification, Options, DEFAULT_MAX_ORDER};
use crate::model::ModalModel;
use crate::scenario::{Excitation, IdentificationParams, Scenario, SignalKind};

use super::rows::Rows;
use super::{CaseSpec, Study};

/// The resolved experiment of a scenario: what every case's experiment shares (the truth
/// differs per case).
#[derive(Debug, Clone)]
pub struct IdentificationPlan {
    /// Sensor interval, s.
    pub dt: f64,
    /// Samples in the record.
    pub samples: usize,
    /// Excitation torque per input row, held over each sensor interval.
    pub excitation: Vec<(usize, Vec<f64>)>,
    /// The measured outputs.
    pub sensors: Vec<Sensor>,
    /// Sensor intervals per ACS sample (0 without an ACS).
    pub acs_steps: usize,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// The identification's band, order and seed inputs.
    pub options: Options,
}

/// The scenario's experiment, resolved against the truth; `None` for the finite-element
/// predictor.
pub(super) fn plan(
    sc: &Scenario,
    path: &Path,
    truth: &ModalModel,
    rows: &Rows,
    disturbance_rows: &[usize],
    place: &str,
) -> Result<Option<IdentificationPlan>> {
    let Some(id) = &sc.mmc.identification else {
        return Ok(None);
    };
    let field = |k: &str| format!("{place}: mmc.identification.{k}");
    let rate = id.sensors[0].sample_rate_hz;
    let dt = 1.0 / rate;
    let samples = (id.duration_s * rate).round() as usize;
    if samples as u64 > crate::scenario::MAX_STEPS || samples < 3 {
        return Err(Error::input(
            field("duration_s"),
            format!(
                "gives {samples} samples at {rate} Hz; from 3 to {} are accepted",
                crate::scenario::MAX_STEPS
            ),
        ));
    }
    let acs_steps = match sc.acs.enabled {
        true => {
            let ratio = sc.acs.ts() * rate;
            if (ratio - ratio.round()).abs() > 1e-9 * ratio || ratio.round() < 1.0 {
                return Err(Error::input(
                    field("sensors[0].sample_rate_hz"),
                    format!(
                        "{rate} Hz must be a whole multiple of the ACS rate {} Hz",
                        sc.acs.rate_hz
                    ),
                ));
            }
            ratio.round() as usize
        }
        false => 0,
    };
    let excitation = excitation(sc, path, id, truth, dt, samples, &field)?;
    let sensors = sensors(id, truth, rate, &field)?;
    check_coverage(rows, disturbance_rows, &excitation, &sensors, truth, &field)?;
    let options = Options {
        band_hz: Some((id.band_hz[0], id.band_hz[1])),
        max_order: id.max_order.unwrap_or(DEFAULT_MAX_ORDER),
        places: (field("band_hz"), field("max_order")),
        ..Options::default()
    };
    Ok(Some(IdentificationPlan {
        dt,
        samples,
        excitation,
        sensors,
        acs_steps,
        seed: id.seed,
        options,
    }))
}

/// The excitation samples, held over each sensor interval: the disturbances' exact interval
/// averages (the impulse they deliver over it), or the PRBS or chirp.
fn excitation(
    sc: &Scenario,
    path: &Path,
    id: &IdentificationParams,
    truth: &ModalModel,
    dt: f64,
    samples: usize,
    field: &dyn Fn(&str) -> String,
) -> Result<Vec<(usize, Vec<f64>)>> {
    match &id.excitation {
        Excitation::Named(_) => {
            let base_dir = path.parent().unwrap_or(Path::new("."));
            let mut out: Vec<(usize, Vec<f64>)> = Vec::new();
            if !sc.wheels.is_empty() {
                return Err(Error::input(
                    field("excitation"),
                    "\"disturbances\" takes the [[disturbances]] only; a scenario with [[wheels]] needs a prbs or chirp excitation",
                ));
            }
            for (i, d) in sc.disturbances.iter().enumerate() {
                let place = format!("{}: disturbances[{i}]", path.display());
                let row = truth.input_index(&d.input).ok_or_else(|| {
                    Error::input(
                        format!("{place}.input"),
                        format!("`{}` is not an input DOF", d.input),
                    )
                })?;
                let dist = d.profile.build(base_dir, &format!("{place}.profile"))?;
                let v: Vec<f64> = (0..samples)
                    .map(|k| dist.impulse(k as f64 * dt, (k + 1) as f64 * dt) / dt)
                    .collect();
                match out.iter_mut().find(|(r, _)| *r == row) {
                    Some((_, s)) => s.iter_mut().zip(&v).for_each(|(a, b)| *a += b),
                    None => out.push((row, v)),
                }
            }
            if out.is_empty() {
                return Err(Error::input(
                    field("excitation"),
                    "\"disturbances\" but the scenario has none",
                ));
            }
            Ok(out)
        }
        Excitation::Signal(s) => {
            let row = truth.input_index(&s.input).ok_or_else(|| {
                Error::input(
                    field("excitation.input"),
                    format!(
                        "`{}` is not an input DOF of model `{}`",
                        s.input, truth.name
                    ),
                )
            })?;
            let [lo, hi] = s.band_hz;
            let v = match s.kind {
                SignalKind::Prbs => {
                    let hold = ((1.0 / (2.5 * hi * dt)).round() as usize).max(1);
                    prbs(samples, hold, s.amplitude, id.seed)
                }
                SignalKind::Chirp => chirp(samples, dt, s.amplitude, lo, hi),
            };
            Ok(vec![(row, v)])
        }
    }
}

/// The sensors' output rows, noise and quantisation.
fn sensors(
    id: &IdentificationParams,
    truth: &ModalModel,
    rate: f64,
    field: &dyn Fn(&str) -> String,
) -> Result<Vec<Sensor>> {
    let mut out: Vec<Sensor> = Vec::new();
    for (i, s) in id.sensors.iter().enumerate() {
        for name in &s.outputs {
            let row = truth.output_index(name).ok_or_else(|| {
                Error::input(
                    field(&format!("sensors[{i}].outputs")),
                    format!("`{name}` is not an output DOF of model `{}`", truth.name),
                )
            })?;
            if out.iter().any(|o| o.row == row) {
                return Err(Error::input(
                    field(&format!("sensors[{i}].outputs")),
                    format!("`{name}` is measured twice"),
                ));
            }
            out.push(Sensor {
                row,
                sigma: Sensor::sigma_of_density(s.noise_density, rate),
                quantum: s.quantisation,
            });
        }
    }
    Ok(out)
}

/// The predictor reads the base and gyro rows and is driven at the disturbance and wheel
/// rows: the sensors must measure the former, the record must hold the latter.
fn check_coverage(
    rows: &Rows,
    disturbance_rows: &[usize],
    excitation: &[(usize, Vec<f64>)],
    sensors: &[Sensor],
    truth: &ModalModel,
    field: &dyn Fn(&str) -> String,
) -> Result<()> {
    let gyro: &[usize] = rows.gyro.as_ref().map_or(&[], |g| g.as_slice());
    let missing: Vec<&str> = rows
        .base
        .iter()
        .chain(gyro)
        .filter(|r| !sensors.iter().any(|s| s.row == **r))
        .map(|&r| truth.outputs[r].name.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(Error::input(
            field("sensors"),
            format!(
                "must measure every output the predictor reads (base and gyro); missing: {}",
                missing.join(", ")
            ),
        ));
    }
    let wheel: &[usize] = rows.wheel.as_ref().map_or(&[], |w| w.as_slice());
    let unexcited: Vec<&str> = disturbance_rows
        .iter()
        .filter(|r| !excitation.iter().any(|(e, _)| e == *r) && !wheel.contains(r))
        .map(|&r| truth.inputs[r].name.as_str())
        .collect();
    if !unexcited.is_empty() {
        return Err(Error::input(
            field("excitation"),
            format!(
                "must drive every input the predictor is driven at (the disturbances); not in the record: {}",
                unexcited.join(", ")
            ),
        ));
    }
    Ok(())
}

/// The start of the refusal of an identified predictor whose own ACS loop is unstable.
const UNSTABLE_PREDICTOR: &str = "the identified predictor's ACS loop is unstable";

/// Whether `e` is [`Study::identified_predictor`]'s refusal of an identified predictor whose
/// own ACS loop is unstable (the data did not determine the modes well enough), as opposed to
/// an error in the experiment's input: a study then flies that case without MMC.
pub fn is_unstable_predictor(e: &Error) -> bool {
    matches!(e, Error::Input { place, what } if place == "mmc.identification" && what.starts_with(UNSTABLE_PREDICTOR))
}

impl Study {
    /// Runs the identification experiment on `case`'s truth ([`Study::truth_model`]) with
    /// the ACS in the loop, on `backend`, and returns the predictor model on the truth's DOFs
    /// and the identification. Errors unless the study has an identification plan.
    pub fn identified_predictor(
        &self,
        case: &CaseSpec,
        backend: &dyn Backend,
    ) -> Result<(ModalModel, Identification)> {
        let seed = self.identification.as_ref().map_or(0, |p| p.seed);
        self.identified_predictor_seeded(case, backend, seed)
    }

    /// [`Study::identified_predictor`] with the sensor noise drawn from `noise_seed` instead
    /// of the plan's `seed` (the excitation stays the plan's): a Monte Carlo study gives each
    /// truth sample its own noise record (`study::definition::identification_noise_seed`).
    pub fn identified_predictor_seeded(
        &self,
        case: &CaseSpec,
        backend: &dyn Backend,
        noise_seed: u64,
    ) -> Result<(ModalModel, Identification)> {
        let plan = self.identification.as_ref().ok_or_else(|| {
            Error::input(
                "mmc.predictor",
                "\"identified\" needs an [mmc.identification] table",
            )
        })?;
        let truth = self.truth_model(case);
        let acs = match (&self.acs, self.rows.gyro, self.rows.wheel) {
            (Some(a), Some(gyro), Some(wheel)) => Some(ExperimentAcs {
                discrete: a.discrete.clone(),
                gyro,
                wheel,
                steps: plan.acs_steps,
            }),
            _ => None,
        };
        let exp = Experiment {
            dt: plan.dt,
            samples: plan.samples,
            excitation: plan.excitation.clone(),
            sensors: plan.sensors.clone(),
            acs,
            seed: noise_seed,
        };
        let (record, ident) = identify_experiment(&exp, &truth, backend, &plan.options)?;
        let mut id = self.with_model_rigid_body(&predictor_model(&ident, &record, &truth));
        if self.check_predictor_loop(&id, &ident).is_err() {
            // The identified gyro-wheel residues destabilise the predictor's own ACS loop:
            // the predictor then leaves out the ACS's reaction on the identified modes (their
            // wheel rows zero), so its loop is the stable rigid one, and is checked again.
            if let Some(wheel) = self.rows.wheel {
                for i in (0..id.n_modes()).filter(|&i| id.omega[i] > 0.0) {
                    for r in wheel {
                        id.phi_in[(r, i)] = 0.0;
                    }
                }
            }
            self.check_predictor_loop(&id, &ident)?;
        }
        Ok((id, ident))
    }

    /// Refuses an identified predictor whose own ACS loop is unstable (identified residues at
    /// the gyros and wheels can make it so: measured on EOS with 600 s of navigation-grade
    /// gyro data, the compensated jitter diverged to 1e6 arcsec), in one line naming the
    /// experiment.
    fn check_predictor_loop(&self, id: &ModalModel, ident: &Identification) -> Result<()> {
        let (Some(acs), Some(gyro), Some(wheel)) = (&self.acs, self.rows.gyro, self.rows.wheel)
        else {
            return Ok(());
        };
        let flex: Vec<crate::acs::FlexMode> = (0..id.n_modes())
            .filter(|&i| id.omega[i] > 0.0)
            .map(|i| crate::acs::FlexMode {
                omega: id.omega[i],
                zeta: id.zeta[i],
                gyro: gyro.map(|r| id.phi_out[(r, i)]),
                wheel: wheel.map(|r| id.phi_in[(r, i)]),
            })
            .collect();
        let cl = acs.analyse(&flex)?;
        if cl.stable {
            return Ok(());
        }
        let modes: Vec<String> = ident
            .modes
            .iter()
            .filter(|m| m.omega > 0.0)
            .map(|m| format!("{:.4} Hz", m.omega / std::f64::consts::TAU))
            .collect();
        Err(Error::input(
            "mmc.identification",
            format!(
                "{UNSTABLE_PREDICTOR} (pole |z| = {:.6}; identified modes {}): the data do not determine the modes well enough; lengthen duration_s, lower the sensor noise or narrow band_hz",
                cl.max_abs_z,
                modes.join(", ")
            ),
        ))
    }

    /// The identified flexible modes with the finite-element rigid body (the truth's
    /// `omega = 0` modes that the predictor does not lock), on the truth's DOFs.
    ///
    /// Why not the identified rigid-body term: one excitation axis leaves the other axes'
    /// rigid residues determined only by the ACS's small reactions, and the quasi-static
    /// response of the modes above the band folds into them. A wrong rigid residue at a gyro
    /// and its wheel destabilises the predictor's own ACS loop (measured on the EOS model:
    /// the compensated jitter diverged, 1e20 arcsec). The rigid body is the mass properties,
    /// known far better than the flexible modes and free of the frequency error a Monte
    /// Carlo over the finite-element knowledge draws; the identified term is fitted (the
    /// record needs it) and reported, not used.
    fn with_model_rigid_body(&self, id: &ModalModel) -> ModalModel {
        let t = &self.truth;
        let rigid: Vec<usize> = t
            .rigid_modes()
            .into_iter()
            .filter(|i| !self.locked.contains(i))
            .collect();
        let flex: Vec<usize> = (0..id.n_modes()).filter(|&i| id.omega[i] > 0.0).collect();
        let n = flex.len() + rigid.len();
        let col = |k: usize,
                   phi_id: &nalgebra::DMatrix<f64>,
                   phi_t: &nalgebra::DMatrix<f64>,
                   r: usize| {
            if k < flex.len() {
                phi_id[(r, flex[k])]
            } else {
                phi_t[(r, rigid[k - flex.len()])]
            }
        };
        ModalModel {
            name: id.name.clone(),
            omega: flex
                .iter()
                .map(|&i| id.omega[i])
                .chain(rigid.iter().map(|_| 0.0))
                .collect(),
            zeta: flex
                .iter()
                .map(|&i| id.zeta[i])
                .chain(rigid.iter().map(|_| 0.0))
                .collect(),
            inputs: id.inputs.clone(),
            outputs: id.outputs.clone(),
            phi_in: nalgebra::DMatrix::from_fn(t.inputs.len(), n, |r, k| {
                col(k, &id.phi_in, &t.phi_in, r)
            }),
            phi_out: nalgebra::DMatrix::from_fn(t.outputs.len(), n, |r, k| {
                col(k, &id.phi_out, &t.phi_out, r)
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The refusal the study turns into a run without MMC is recognised, and nothing else
    /// is: not another identification field's error, not a look-alike from another place.
    #[test]
    fn only_the_unstable_predictor_refusal_is_recognised() {
        let refusal = Error::input(
            "mmc.identification",
            format!("{UNSTABLE_PREDICTOR} (pole |z| = 1.000001; identified modes 0.2 Hz): ..."),
        );
        assert!(is_unstable_predictor(&refusal));
        for other in [
            Error::input(
                "mmc.identification.max_order",
                "exceeds what the data support",
            ),
            Error::input("mmc.identification.sensors", UNSTABLE_PREDICTOR),
            Error::input("mmc.identification", "needs at least one sensor"),
            Error::Numerical(UNSTABLE_PREDICTOR.into()),
        ] {
            assert!(!is_unstable_predictor(&other), "{other}");
        }
    }
}
