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
use crate::identify::{Identification, IdentifiedMode, Options, DEFAULT_MAX_ORDER};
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

/// Largest damping ratio of an identified mode the predictor flies. Structural modes of a
/// spacecraft are damped 0.1 % to a few percent; a refined "mode" beyond 10 % is a
/// computational one (an overdamped pole pair standing in for a first-order lag, the
/// quasi-static tail of the modes above the band, or two close modes merged into one wide
/// peak: measured on the MODIS-T Monte Carlo, zeta 0.17 to 2900 at 0.23 to 4722 Hz).
pub const PREDICTOR_MAX_ZETA: f64 = 0.1;

/// Fewest standard deviations by which an identified mode's damping must clear zero for the
/// predictor to fly it: a mode at the fit's bound `zeta = 0` (measured: 3e-14 with a standard
/// deviation of 1.4e-4) rings undamped in the predictor, whose feed-forward then never decays.
pub const PREDICTOR_MIN_ZETA_SIGMAS: f64 = 3.0;

/// Why the predictor leaves the identified flexible mode `m` out (`None`: it flies it): out
/// of the identification's band, damping beyond [`PREDICTOR_MAX_ZETA`] or not clear of zero
/// by [`PREDICTOR_MIN_ZETA_SIGMAS`]. The rigid-body term (`omega = 0`) is never left out here.
/// Applied only to a predictor whose own ACS loop is unstable with every identified mode
/// (the first fallback of [`Study::identified_predictor_seeded`]).
///
/// Not a criterion: the stabilisation share. The ERA poles of a closed-loop record with
/// coloured residual are biased, and the refinement moves a mode away from them: measured on
/// the MODIS-T Monte Carlo, an array mode identified to 2e-5 Hz of the truth's (significance
/// 5.7e8, damping within 1.2 %) had a share of 0.11, and leaving it out took the sample's 1 s
/// jitter from perfect knowledge's 0.075 to 0.28 arcsec.
pub fn predictor_rejection(m: &IdentifiedMode, band_hz: (f64, f64)) -> Option<String> {
    if m.omega == 0.0 {
        return None;
    }
    let f = m.omega / std::f64::consts::TAU;
    if !(band_hz.0..=band_hz.1).contains(&f) {
        return Some(format!(
            "outside the band {} to {} Hz",
            band_hz.0, band_hz.1
        ));
    }
    // NaN damping is left out too.
    if m.zeta.is_nan() || m.zeta > PREDICTOR_MAX_ZETA {
        return Some(format!(
            "damping {:.3e} above {PREDICTOR_MAX_ZETA} (a computational mode)",
            m.zeta
        ));
    }
    match m.zeta_std {
        Some(s) if m.zeta > PREDICTOR_MIN_ZETA_SIGMAS * s => None,
        Some(s) => Some(format!(
            "damping {:.3e} not {PREDICTOR_MIN_ZETA_SIGMAS} standard deviations ({s:.2e}) clear of zero",
            m.zeta
        )),
        None => Some("damping without a standard deviation".into()),
    }
}

/// The identification the predictor is built from: `ident` less the flexible modes
/// [`predictor_rejection`] leaves out, each of which gets a warning in `ident` (the
/// identification itself, as reported, keeps every mode). When any is left out, the kept
/// modes' residues are refitted to the experiment's record at their poles
/// ([`crate::identify::refit_residues`]): the identified residues of the kept terms were fitted
/// beside the ones left out and can cancel them (measured on the MODIS-T Monte Carlo: leaving
/// out a 5 Hz term of residue norm 5.9 without the refit took a sample's 1 s jitter from
/// perfect knowledge's 0.093 to 0.33 arcsec).
fn predictor_identification(
    ident: &mut Identification,
    band_hz: (f64, f64),
    record: &crate::identify::experiment::ExperimentRecord,
    opts: &Options,
) -> Result<Identification> {
    let mut flown = ident.clone();
    flown.modes.clear();
    for m in &ident.modes {
        match predictor_rejection(m, band_hz) {
            None => flown.modes.push(m.clone()),
            Some(why) => ident.warnings.push(format!(
                "mode at {:.6} Hz left out of the predictor: {why}",
                m.omega / std::f64::consts::TAU
            )),
        }
    }
    if flown.modes.len() < ident.modes.len() && !flown.modes.is_empty() {
        let residues =
            crate::identify::refit_residues(&record.inputs, &record.outputs, opts, &flown.modes)?;
        for (m, r) in flown.modes.iter_mut().zip(residues) {
            m.residue = r;
        }
    }
    Ok(flown)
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
    ///
    /// The predictor flies every identified mode while its own ACS loop is stable; when it
    /// is not, first only the modes the data determine (`predictor_rejection`, residues
    /// refitted), then those without the ACS's reaction on them; still unstable, it is
    /// refused ([`is_unstable_predictor`]). Why the modes are not always checked: on the
    /// MODIS-T Monte Carlo the check on every predictor broke as many samples as it mended
    /// (docs/identification.md, "What the predictor keeps").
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
        let (record, mut ident) = identify_experiment(&exp, &truth, backend, &plan.options)?;
        let mut id = self.with_model_rigid_body(&predictor_model(&ident, &record, &truth));
        let mut stable = self.check_predictor_loop(&id, &ident).is_ok();
        // The identification the predictor flies when the first fallback leaves modes out.
        let mut flown = None;
        if !stable {
            // The identified modes destabilise the predictor's own ACS loop. First fallback:
            // fly only the modes the data determine, their residues refitted (the band the
            // identification searched); with none left out the predictor is the same one.
            let band = ident.settings.band_hz;
            let kept = predictor_identification(&mut ident, band, &record, &plan.options)?;
            if kept.modes.len() < ident.modes.len() {
                id = self.with_model_rigid_body(&predictor_model(&kept, &record, &truth));
                stable = self.check_predictor_loop(&id, &kept).is_ok();
                flown = Some(kept);
            }
        }
        if !stable {
            // Second fallback: the identified gyro-wheel residues still destabilise it: the
            // predictor leaves out the ACS's reaction on the identified modes (their wheel
            // rows zero), so its loop is the stable rigid one, and is checked again.
            if let Some(wheel) = self.rows.wheel {
                for i in (0..id.n_modes()).filter(|&i| id.omega[i] > 0.0) {
                    for r in wheel {
                        id.phi_in[(r, i)] = 0.0;
                    }
                }
            }
            self.check_predictor_loop(&id, flown.as_ref().unwrap_or(&ident))?;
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

    /// A well-determined mode as the MODIS-T experiment identifies the array mode (case 13
    /// of the shipped study: 0.20192 Hz, zeta 0.001494 +- 1.5e-5, stabilisation 0.84).
    fn array_mode() -> IdentifiedMode {
        IdentifiedMode {
            omega: std::f64::consts::TAU * 0.20192,
            zeta: 0.001494,
            omega_std: Some(std::f64::consts::TAU * 5.6e-6),
            zeta_std: Some(1.476e-5),
            residue: nalgebra::DMatrix::from_element(2, 2, 1e-5),
            rank_one_share: 0.9855,
            significance: 2.9e8,
            stabilisation: Some(0.84),
            bandwidth_resolved: true,
        }
    }

    /// Each criterion leaves out exactly the modes it names, at its boundary, with the
    /// reason; the measured computational modes of the MODIS-T study are left out and its
    /// array mode flies, whatever its stabilisation share; the rigid term always flies.
    #[test]
    fn the_predictor_flies_only_modes_the_data_determine() {
        let band = (0.0, 2.0);
        let hz = std::f64::consts::TAU;
        let with = |f: &dyn Fn(&mut IdentifiedMode)| {
            let mut m = array_mode();
            f(&mut m);
            predictor_rejection(&m, band)
        };
        assert_eq!(with(&|_| {}), None);
        // Band: its edges fly, beyond them not (case 5: 4722 Hz, zeta 2916).
        assert_eq!(with(&|m| m.omega = 2.0 * hz), None);
        let out = with(&|m| m.omega = 4722.3 * hz).unwrap();
        assert!(out.contains("outside the band 0 to 2 Hz"), "{out}");
        assert!(with(&|m| m.omega = 2.0001 * hz).is_some());
        let lo = predictor_rejection(
            &IdentifiedMode {
                omega: 0.05 * hz,
                ..array_mode()
            },
            (0.1, 2.0),
        );
        assert!(lo.unwrap().contains("outside the band"));
        // Damping ceiling (case 5's array mode merged with mode 21: zeta 0.1745), and NaN.
        assert_eq!(with(&|m| m.zeta = PREDICTOR_MAX_ZETA), None);
        let wide = with(&|m| m.zeta = 0.1745).unwrap();
        assert!(wide.contains("computational mode"), "{wide}");
        assert!(with(&|m| m.zeta = f64::NAN).is_some());
        // Damping at the fit's bound zeta = 0 (case 13: 3.07e-14 +- 1.37e-4) or within 3
        // standard deviations of it, or without a standard deviation.
        let bound = with(&|m| {
            m.zeta = 3.07e-14;
            m.zeta_std = Some(1.37e-4)
        })
        .unwrap();
        assert!(bound.contains("clear of zero"), "{bound}");
        assert!(with(&|m| m.zeta_std = Some(0.001494 / 2.99)).is_some());
        assert_eq!(with(&|m| m.zeta_std = Some(0.001494 / 3.01)), None);
        assert!(with(&|m| m.zeta_std = None)
            .unwrap()
            .contains("without a standard deviation"));
        // The stabilisation share is no criterion (case 7's array mode: share 0.11).
        assert_eq!(with(&|m| m.stabilisation = Some(0.0)), None);
        // The rigid term flies whatever its indicators.
        let rigid = IdentifiedMode {
            omega: 0.0,
            zeta: 0.0,
            stabilisation: None,
            ..array_mode()
        };
        assert_eq!(predictor_rejection(&rigid, (0.5, 2.0)), None);
    }

    /// The identification the predictor is built from keeps the flying modes in order and
    /// warns once per mode left out, naming its frequency; the reported one keeps them all.
    /// The kept modes' residues are refitted to the record when a mode is left out (here to
    /// a record the mode does not fit, so they change), and left as they are, bit for bit,
    /// when none is (then the first fallback flies the identified residues unchanged).
    #[test]
    fn left_out_modes_are_warned_and_the_kept_ones_refitted() {
        let n = 400;
        let column = |f: &dyn Fn(f64) -> f64| (0..n).map(|k| f(k as f64)).collect::<Vec<f64>>();
        let record_of = |names: [&str; 2], cols: Vec<Vec<f64>>| crate::identify::records::Record {
            place: "test".into(),
            t: (0..n).map(|k| k as f64 * 0.1).collect(),
            dt: 0.1,
            names: names.iter().map(|s| s.to_string()).collect(),
            columns: cols,
            lines: Vec::new(),
        };
        let record = crate::identify::experiment::ExperimentRecord {
            inputs: record_of(
                ["u0", "u1"],
                vec![column(&|k| (0.37 * k).sin()), column(&|k| (0.11 * k).cos())],
            ),
            outputs: record_of(
                ["y0", "y1"],
                vec![column(&|k| 1e-3 * (0.05 * k).sin()), column(&|k| 1e-4 * k)],
            ),
            input_rows: vec![0, 1],
            output_rows: vec![0, 1],
        };
        let ident_of = |modes: Vec<IdentifiedMode>| Identification {
            settings: crate::identify::Settings {
                dt: 0.1,
                samples: n,
                duration_s: 39.9,
                band_hz: (0.0, 2.0),
                min_flexible_hz: 0.05,
                observer_order: 4,
                hankel_blocks: (8, 8),
                max_order: 10,
            },
            modes,
            diagram: Vec::new(),
            fit_residual: vec![0.1, 0.1],
            noise_sigma: vec![1e-7, 1e-7],
            iterations: 5,
            unconverged: None,
            warnings: Vec::new(),
        };
        let rigid = IdentifiedMode {
            omega: 0.0,
            zeta: 0.0,
            stabilisation: None,
            ..array_mode()
        };
        let clamped = IdentifiedMode {
            omega: std::f64::consts::TAU * 0.3392,
            zeta: 3.07e-14,
            zeta_std: Some(1.37e-4),
            ..array_mode()
        };
        let opts = Options::default();
        let mut ident = ident_of(vec![array_mode(), clamped, rigid.clone()]);
        let flown = predictor_identification(&mut ident, (0.0, 2.0), &record, &opts).unwrap();
        let f: Vec<f64> = flown.modes.iter().map(|m| m.omega).collect();
        assert_eq!(f, vec![ident.modes[0].omega, 0.0]);
        assert_eq!(ident.modes.len(), 3);
        assert_eq!(ident.warnings.len(), 1, "{:?}", ident.warnings);
        assert!(
            ident.warnings[0].starts_with("mode at 0.339200 Hz left out of the predictor: damping")
        );
        let want = crate::identify::refit_residues(
            &record.inputs,
            &record.outputs,
            &opts,
            &[array_mode(), rigid.clone()],
        )
        .unwrap();
        for (m, w) in flown.modes.iter().zip(&want) {
            assert_eq!(&m.residue, w);
            assert_ne!(m.residue, array_mode().residue);
        }
        let mut kept = ident_of(vec![array_mode(), rigid]);
        let flown = predictor_identification(&mut kept, (0.0, 2.0), &record, &opts).unwrap();
        assert!(kept.warnings.is_empty());
        assert_eq!(flown.modes.len(), kept.modes.len());
        for (a, b) in flown.modes.iter().zip(&kept.modes) {
            assert_eq!(a.residue, b.residue);
        }
    }
}
