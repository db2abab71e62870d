//! The MMC study pipeline: predictor -> command -> lag filter -> truth, with the ACS
//! closed at its sample rate in both models, for a batch of cases at once.
//!
//! 1. **Predictor**: the selected modes of the truth model with the gimbals locked
//!    (gimbal modes removed), optional frequency and damping errors, the ACS, and the
//!    disturbances; it gives the predicted base angular acceleration `a_pred` of each
//!    compensated axis.
//! 2. **Command**: `tau_cmd = -J_assumed * a_pred` per axis, sampled so that the straight
//!    lines between samples deliver each step's exact impulse ([`super::command`]; the
//!    `tau_cmd` history holds these corrected samples).
//! 3. **Lag**: `Ta' = a (Tr - Ta)` ([`super::lag::LagFilter`]), or none; its samples
//!    corrected the same way from the lag's exact step integrals.
//! 4. **Truth**: every mode, the disturbances, the ACS, and the applied torque at the
//!    gimbal DOFs: the gimbal mode turns the mirror relative to its base (`J r'' = tau`)
//!    and the reaction `-tau` on the mount disturbs the platform. LOS = base + r.
//! 5. The NAVBASE feedback alternative replaces 1-2 by the measured NAVBASE angular
//!    acceleration of the truth run, sampled at `feedback_rate_hz`.
//!
//! Cases that share a predictor mode set are integrated as one batch; every truth
//! case of a call is one batch, so a sweep costs one pass over the record.

use crate::model::row_major;
use std::collections::BTreeMap;

use crate::acs::{AcsBank, AcsDesign};
use crate::backend::{Backend, BatchSpec, Quantity, Shapes};
use crate::discretize::Hold;
use crate::error::{Error, Result};
use crate::jitter::{JitterMeter, WindowJitter};
use crate::model::{ModalModel, ModeSelection};
use crate::scenario::{Bindings, Compensation, FrequencyError};
use crate::sim::run_closed_loop;
use crate::ARCSEC_PER_RAD;

use super::command::impulse_consistent;
use super::lag::LagFilter;

/// What every case of a study shares: the truth model, the record, the disturbances, the ACS.
pub struct Study {
    /// Name shown in reports.
    pub name: String,
    /// The truth model at its baseline mirror inertia.
    pub truth: ModalModel,
    /// Step, s.
    pub dt: f64,
    /// Number of steps, the settling steps included.
    pub steps: usize,
    /// Steps simulated before the record starts (jitter and histories leave them out):
    /// lets a periodic disturbance reach steady state first.
    pub settle_steps: usize,
    /// Jitter windows, s.
    pub windows: Vec<f64>,
    /// Sampled disturbance torque per input row, `[steps + 1]` each.
    pub disturbances: Vec<(usize, Vec<f64>)>,
    /// The ACS design (discrete controller inside).
    pub acs: AcsDesign,
    /// Steps per ACS sample.
    pub control_steps: usize,
    /// Resolved DOF rows.
    pub rows: Rows,
    /// Baseline mirror inertia per compensated axis, kg m^2.
    pub mirror_inertia: Vec<f64>,
    /// The gimbal mode (0-based) of each compensated axis.
    pub gimbal_mode: Vec<usize>,
    /// Every mode locked out of the predictor (the gimbal modes).
    pub locked: Vec<usize>,
}

/// DOF rows the pipeline reads and drives.
#[derive(Debug, Clone)]
pub struct Rows {
    /// LOS outputs per axis.
    pub los: Vec<usize>,
    /// Base rotation outputs per axis.
    pub base: Vec<usize>,
    /// Gimbal torque inputs per axis.
    pub gimbal_torque: Vec<usize>,
    /// Gimbal angle outputs per axis.
    pub gimbal_angle: Vec<usize>,
    /// Gyro outputs, roll/pitch/yaw.
    pub gyro: [usize; 3],
    /// Wheel inputs, roll/pitch/yaw.
    pub wheel: [usize; 3],
    /// Feedback sensor outputs per axis.
    pub sensor: Vec<usize>,
    /// Axis names (from the LOS DOF names).
    pub axis_names: Vec<String>,
}

impl Rows {
    /// Resolves the bindings against `model`; `place` names the scenario in errors.
    pub fn resolve(model: &ModalModel, b: &Bindings, place: &str) -> Result<Rows> {
        let out = |field: &str, name: &str| {
            model.output_index(name).ok_or_else(|| {
                Error::input(
                    format!("{place}: bindings.{field}"),
                    format!("`{name}` is not an output DOF of model `{}`", model.name),
                )
            })
        };
        let inp = |field: &str, name: &str| {
            model.input_index(name).ok_or_else(|| {
                Error::input(
                    format!("{place}: bindings.{field}"),
                    format!("`{name}` is not an input DOF of model `{}`", model.name),
                )
            })
        };
        let outs =
            |field: &str, v: &[String]| v.iter().map(|n| out(field, n)).collect::<Result<Vec<_>>>();
        Ok(Rows {
            los: outs("los", &b.los)?,
            base: outs("base", &b.base)?,
            gimbal_torque: b
                .gimbal_torque
                .iter()
                .map(|n| inp("gimbal_torque", n))
                .collect::<Result<_>>()?,
            gimbal_angle: outs("gimbal_angle", &b.gimbal_angle)?,
            gyro: [
                out("gyro", &b.gyro[0])?,
                out("gyro", &b.gyro[1])?,
                out("gyro", &b.gyro[2])?,
            ],
            wheel: [
                inp("wheel", &b.wheel[0])?,
                inp("wheel", &b.wheel[1])?,
                inp("wheel", &b.wheel[2])?,
            ],
            sensor: outs("feedback_sensor", &b.feedback_sensor)?,
            axis_names: b.los.clone(),
        })
    }
}

/// One case of a study: what differs between sweep points and Monte Carlo samples.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSpec {
    /// Compensation scheme.
    pub compensation: Compensation,
    /// Predictor modes (0-based, gimbal modes excluded by the pipeline).
    pub predictor_modes: Vec<usize>,
    /// Predicted over nominal (model) frequency, per predictor mode (0-based truth index ->
    /// factor); the same as predicted over true unless `truth_frequency_factor` is set.
    pub predictor_frequency_factor: BTreeMap<usize, f64>,
    /// Damping of every predictor mode (None: the truth's).
    pub predictor_damping: Option<f64>,
    /// Damping of every truth mode (None: the model's).
    pub truth_damping: Option<f64>,
    /// Lag rate, 1/s (None: no lag).
    pub lag_rate: Option<f64>,
    /// True mirror inertia over baseline.
    pub inertia_factor: f64,
    /// Commanded (assumed) mirror inertia over baseline.
    pub assumed_inertia_factor: f64,
    /// NAVBASE feedback sample rate, Hz.
    pub feedback_rate_hz: f64,
    // Studies (src/study): per-mode perturbations of the truth model and per-mode damping.
    // Empty maps leave a case exactly as without them.
    /// True over nominal (model) frequency, per truth mode (0-based). The predictor's
    /// frequencies stay `nominal x predictor_frequency_factor`: a truth-only factor is a
    /// knowledge error.
    pub truth_frequency_factor: BTreeMap<usize, f64>,
    /// Damping of individual truth modes, overriding `truth_damping` for them.
    pub truth_mode_damping: BTreeMap<usize, f64>,
    /// Damping of individual predictor modes, overriding `predictor_damping` for them.
    pub predictor_mode_damping: BTreeMap<usize, f64>,
}

impl CaseSpec {
    /// The uncompensated case.
    pub fn uncompensated() -> Self {
        CaseSpec {
            compensation: Compensation::None,
            predictor_modes: Vec::new(),
            predictor_frequency_factor: BTreeMap::new(),
            predictor_damping: None,
            truth_damping: None,
            lag_rate: Some(5.0),
            inertia_factor: 1.0,
            assumed_inertia_factor: 1.0,
            feedback_rate_hz: 100.0,
            truth_frequency_factor: BTreeMap::new(),
            truth_mode_damping: BTreeMap::new(),
            predictor_mode_damping: BTreeMap::new(),
        }
    }
}

/// Resolves a predictor mode selection and its frequency errors against the truth model.
pub fn predictor_modes(
    model: &ModalModel,
    selection: &str,
    errors: &[FrequencyError],
    place: &str,
) -> Result<(Vec<usize>, BTreeMap<usize, f64>)> {
    let modes = ModeSelection::parse(selection, &format!("{place}: mmc.predictor_modes"))?
        .resolve(model, &format!("{place}: mmc.predictor_modes"))?;
    let mut factors = BTreeMap::new();
    for (i, e) in errors.iter().enumerate() {
        let field = format!("{place}: mmc.predictor_frequency_errors[{i}].modes");
        for m in ModeSelection::parse(&e.modes, &field)?.resolve(model, &field)? {
            if !modes.contains(&m) {
                return Err(Error::input(
                    field,
                    format!("mode {} is not in the predictor", m + 1),
                ));
            }
            factors.insert(m, e.factor);
        }
    }
    Ok((modes, factors))
}

/// Time histories of one case, every `every`-th step.
#[derive(Debug, Clone, Default)]
pub struct CaseHistory {
    /// Sample spacing in steps.
    pub every: usize,
    /// Times, s.
    pub t: Vec<f64>,
    /// `(name, unit, values)`.
    pub channels: Vec<(String, String, Vec<f64>)>,
}

/// The outcome of one case.
#[derive(Debug, Clone)]
pub struct CaseOutcome {
    /// Jitter of each compensated axis's LOS, `[axis][window]`, arcsec.
    pub jitter: Vec<Vec<WindowJitter>>,
    /// Histories, if asked for.
    pub history: Option<CaseHistory>,
}

impl Study {
    /// Number of compensated axes.
    pub fn n_axes(&self) -> usize {
        self.rows.los.len()
    }

    /// The truth model's rows and modes of one case (inertia, damping applied).
    fn truth_case(&self, case: &CaseSpec) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let m = &self.truth;
        let mut omega = m.omega.clone();
        for (&i, &f) in &case.truth_frequency_factor {
            omega[i] *= f;
        }
        let mut zeta = match case.truth_damping {
            Some(z) => vec![z; m.n_modes()],
            None => m.zeta.clone(),
        };
        for (&i, &z) in &case.truth_mode_damping {
            zeta[i] = z;
        }
        let mut phi_in = row_major(&m.phi_in);
        let mut phi_out = row_major(&m.phi_out);
        let n = m.n_modes();
        if case.inertia_factor != 1.0 {
            // The gimbal mode is normalised to the mirror inertia: shape 1/sqrt(J).
            let s = 1.0 / case.inertia_factor.sqrt();
            for &g in &self.gimbal_mode {
                for r in 0..m.inputs.len() {
                    phi_in[r * n + g] *= s;
                }
                for r in 0..m.outputs.len() {
                    phi_out[r * n + g] *= s;
                }
            }
        }
        (omega, zeta, phi_in, phi_out)
    }

    /// Frequency (rad/s) and damping of truth mode `i` (0-based) in the predictor of `case`.
    fn predictor_mode(&self, case: &CaseSpec, i: usize) -> (f64, f64) {
        let m = &self.truth;
        let omega = m.omega[i]
            * case
                .predictor_frequency_factor
                .get(&i)
                .copied()
                .unwrap_or(1.0);
        let zeta = case
            .predictor_mode_damping
            .get(&i)
            .copied()
            .or(case.predictor_damping)
            .or(case.truth_mode_damping.get(&i).copied())
            .or(case.truth_damping)
            .unwrap_or(m.zeta[i]);
        (omega, zeta)
    }

    /// The truth model of `case` as [`Study::run`] integrates it: frequency factors,
    /// damping overrides and the mirror inertia factor (gimbal mode shapes `/ sqrt(k)`) applied.
    pub fn truth_model(&self, case: &CaseSpec) -> ModalModel {
        let (omega, zeta, phi_in, phi_out) = self.truth_case(case);
        let m = &self.truth;
        let n = m.n_modes();
        ModalModel {
            name: m.name.clone(),
            omega,
            zeta,
            inputs: m.inputs.clone(),
            outputs: m.outputs.clone(),
            phi_in: nalgebra::DMatrix::from_row_slice(m.inputs.len(), n, &phi_in),
            phi_out: nalgebra::DMatrix::from_row_slice(m.outputs.len(), n, &phi_out),
        }
    }

    /// The predictor of `case` as [`Study::run`] integrates it: the selected truth modes
    /// without the locked (gimbal) ones, in ascending order, with the case's frequency and
    /// damping errors, and the truth's mode shapes at every DOF. Returns the model and the
    /// modes (0-based truth indices); `None` unless the case uses MMC.
    pub fn predictor_model(&self, case: &CaseSpec) -> Result<Option<(ModalModel, Vec<usize>)>> {
        if case.compensation != Compensation::Mmc {
            return Ok(None);
        }
        let modes: Vec<usize> = case
            .predictor_modes
            .iter()
            .copied()
            .filter(|m| !self.locked.contains(m))
            .collect();
        if modes.is_empty() {
            return Err(Error::input(
                "mmc.predictor_modes",
                "selects only gimbal modes: the predictor has no modes",
            ));
        }
        let mut model = self.truth.subset(&modes);
        for (k, &i) in modes.iter().enumerate() {
            (model.omega[k], model.zeta[k]) = self.predictor_mode(case, i);
        }
        Ok(Some((model, modes)))
    }

    /// Runs the predictors of `cases` (those with MMC) and returns the applied gimbal
    /// torque `[case][steps + 1][axis]` plus `a_pred` and `tau_cmd` for the histories.
    fn predict(&self, backend: &dyn Backend, cases: &[CaseSpec]) -> Result<Vec<Option<Predicted>>> {
        let mut out: Vec<Option<Predicted>> = vec![None; cases.len()];
        // Group by predictor mode set: one batch per group.
        let mut groups: BTreeMap<Vec<usize>, Vec<usize>> = BTreeMap::new();
        for (c, case) in cases.iter().enumerate() {
            if case.compensation == Compensation::Mmc {
                let modes: Vec<usize> = case
                    .predictor_modes
                    .iter()
                    .copied()
                    .filter(|m| !self.locked.contains(m))
                    .collect();
                groups.entry(modes).or_default().push(c);
            }
        }
        let axes = self.n_axes();
        let m = &self.truth;
        let n_in = m.inputs.len();
        for (modes, members) in groups {
            if modes.is_empty() {
                return Err(Error::input(
                    "mmc.predictor_modes",
                    "selects only gimbal modes: the predictor has no modes",
                ));
            }
            let n = modes.len();
            let b = members.len();
            let mut omega = Vec::with_capacity(b * n);
            let mut zeta = Vec::with_capacity(b * n);
            for &c in &members {
                for &i in &modes {
                    let (w, z) = self.predictor_mode(&cases[c], i);
                    omega.push(w);
                    zeta.push(z);
                }
            }
            let pick = |phi: &nalgebra::DMatrix<f64>, rows: &[usize]| {
                let mut v = Vec::with_capacity(rows.len() * n);
                for &r in rows {
                    for &i in &modes {
                        v.push(phi[(r, i)]);
                    }
                }
                v
            };
            let all_in: Vec<usize> = (0..n_in).collect();
            // Outputs: base acceleration (the command), gyro angles (the ACS), base
            // velocity (the step impulses the command must deliver; see impulse_consistent).
            let mut out_rows = self.rows.base.clone();
            out_rows.extend(self.rows.gyro);
            out_rows.extend(self.rows.base.iter().copied());
            let mut quantities = vec![Quantity::Acceleration; axes];
            quantities.extend([Quantity::Displacement; 3]);
            quantities.extend(vec![Quantity::Velocity; axes]);
            let spec = BatchSpec {
                dt: self.dt,
                hold: Hold::FirstOrder,
                n_cases: b,
                n_modes: n,
                n_inputs: n_in,
                omega,
                zeta,
                phi_in: Shapes::Shared(pick(&m.phi_in, &all_in)),
                phi_out: Shapes::Shared(pick(&m.phi_out, &out_rows)),
                quantities,
            };
            let mut batch = backend.create_batch(&spec)?;
            let p = spec.n_outputs();
            let steps = self.steps;
            let mut a_pred = vec![0.0; b * (steps + 1) * axes];
            // Predicted base velocity; zero at t = 0 (the predictor starts at rest).
            let mut v_pred = vec![0.0; b * (steps + 1) * axes];
            // a at t = 0: the states are zero, so q'' = f(0) and a = phi_base . phi_in^T u(0).
            for k in 0..members.len() {
                for a in 0..axes {
                    let mut acc = 0.0;
                    for &i in &modes {
                        let f: f64 = self
                            .disturbances
                            .iter()
                            .map(|(r, s)| m.phi_in[(*r, i)] * s[0])
                            .sum();
                        acc += m.phi_out[(self.rows.base[a], i)] * f;
                    }
                    a_pred[(k * (steps + 1)) * axes + a] = acc;
                }
            }
            let mut bank = AcsBank::new(&self.acs.discrete, b);
            let mut gyro = vec![0.0; b * 3];
            let mut torque = vec![0.0; b * 3];
            let wheel = self.rows.wheel;
            run_closed_loop(
                batch.as_mut(),
                steps,
                self.control_steps,
                |step0, k, buf| self.fill_disturbances(b, step0, k, buf),
                |_step0, y, buf| {
                    for c in 0..b {
                        gyro[c * 3..c * 3 + 3].copy_from_slice(&y[c * p + axes..c * p + axes + 3]);
                    }
                    bank.step(&gyro, &mut torque);
                    let k1 = buf.len() / (b * n_in);
                    for c in 0..b {
                        for s in 0..k1 {
                            for a in 0..3 {
                                buf[(c * k1 + s) * n_in + wheel[a]] += torque[c * 3 + a];
                            }
                        }
                    }
                    Ok(())
                },
                &mut |step0: usize, k: usize, o: &[f64]| -> Result<()> {
                    for c in 0..b {
                        for s in 0..k {
                            for a in 0..axes {
                                let at = (c * (steps + 1) + step0 + s + 1) * axes + a;
                                a_pred[at] = o[(c * k + s) * p + a];
                                v_pred[at] = o[(c * k + s) * p + axes + 3 + a];
                            }
                        }
                    }
                    Ok(())
                },
                |_| {},
            )?;
            for (k, &c) in members.iter().enumerate() {
                let case = &cases[c];
                let lag = LagFilter::new(case.lag_rate, self.dt);
                let mut cmd = vec![0.0; (steps + 1) * axes];
                let mut applied = vec![0.0; (steps + 1) * axes];
                let mut ap = vec![0.0; (steps + 1) * axes];
                for a in 0..axes {
                    let j = self.mirror_inertia[a] * case.assumed_inertia_factor;
                    let at = |s: usize| (k * (steps + 1) + s) * axes + a;
                    let acc: Vec<f64> = (0..=steps).map(|s| a_pred[at(s)]).collect();
                    let vel: Vec<f64> = (0..=steps).map(|s| v_pred[at(s)]).collect();
                    let series: Vec<f64> = impulse_consistent(&acc, &vel, self.dt)
                        .into_iter()
                        .map(|x| -j * x)
                        .collect();
                    // The lag's output is not linear between samples either: correct its
                    // samples the same way, from the exact integral of each step.
                    let lagged = {
                        let ta = lag.apply(&series);
                        if lag.is_passthrough() {
                            ta
                        } else {
                            let mut integral = Vec::with_capacity(ta.len());
                            integral.push(0.0);
                            for d in lag.step_integrals(&series, &ta) {
                                integral.push(integral.last().unwrap() + d);
                            }
                            impulse_consistent(&ta, &integral, self.dt)
                        }
                    };
                    for s in 0..=steps {
                        ap[s * axes + a] = a_pred[(k * (steps + 1) + s) * axes + a];
                        cmd[s * axes + a] = series[s];
                        applied[s * axes + a] = lagged[s];
                    }
                }
                out[c] = Some(Predicted {
                    a_pred: ap,
                    cmd,
                    applied,
                });
            }
        }
        Ok(out)
    }

    /// Adds the disturbance samples of steps `step0 ..= step0 + k` into `buf` (`[case][k+1][n_in]`), zeroing it first.
    fn fill_disturbances(&self, b: usize, step0: usize, k: usize, buf: &mut [f64]) {
        let n_in = self.truth.inputs.len();
        buf.fill(0.0);
        for c in 0..b {
            for s in 0..=k {
                let row = &mut buf[(c * (k + 1) + s) * n_in..(c * (k + 1) + s + 1) * n_in];
                for (r, samples) in &self.disturbances {
                    row[*r] += samples[step0 + s];
                }
            }
        }
    }

    /// Runs every case; histories every `history_every` steps if asked.
    pub fn run(
        &self,
        backend: &dyn Backend,
        cases: &[CaseSpec],
        history_every: Option<usize>,
    ) -> Result<Vec<CaseOutcome>> {
        // An f32 truth keeps its predictor in f64 (on the fast CPU backend): the free gimbal
        // mode integrates the predicted acceleration twice, so f32 rounding of `a_pred` grows
        // like t^2 in the line of sight (measured: 1e-3 of the AMSU LOS range after 12 s,
        // 1.3e-5 with an f64 predictor). The predictor is usually a handful of modes.
        let predicted = if backend.info().precision == crate::backend::Precision::F32 {
            let f64_predictor =
                crate::backend::simd::SimdBackend::new(crate::backend::Precision::F64, None);
            self.predict(&f64_predictor, cases)?
        } else {
            self.predict(backend, cases)?
        };
        let axes = self.n_axes();
        let m = &self.truth;
        let (n, n_in) = (m.n_modes(), m.inputs.len());
        let b = cases.len();
        let mut omega = Vec::with_capacity(b * n);
        let mut zeta = Vec::with_capacity(b * n);
        let mut phi_in_all = Vec::new();
        let mut phi_out_all = Vec::new();
        let per_case = cases.iter().any(|c| c.inertia_factor != 1.0);
        let mut out_rows: Vec<usize> = self.rows.los.clone();
        out_rows.extend(self.rows.gyro);
        out_rows.extend(&self.rows.sensor);
        out_rows.extend(&self.rows.base);
        out_rows.extend(&self.rows.gimbal_angle);
        let mut quantities = vec![Quantity::Displacement; axes + 3];
        quantities.extend(vec![Quantity::Acceleration; axes]);
        quantities.extend(vec![Quantity::Displacement; 2 * axes]);
        for (c, case) in cases.iter().enumerate() {
            let (w, z, pi, po) = self.truth_case(case);
            omega.extend(w);
            zeta.extend(z);
            if per_case || c == 0 {
                phi_in_all.extend(pi);
                for &r in &out_rows {
                    phi_out_all.extend_from_slice(&po[r * n..(r + 1) * n]);
                }
            }
        }
        let spec = BatchSpec {
            dt: self.dt,
            hold: Hold::FirstOrder,
            n_cases: b,
            n_modes: n,
            n_inputs: n_in,
            omega,
            zeta,
            phi_in: if per_case {
                Shapes::PerCase(phi_in_all)
            } else {
                Shapes::Shared(phi_in_all)
            },
            phi_out: if per_case {
                Shapes::PerCase(phi_out_all)
            } else {
                Shapes::Shared(phi_out_all)
            },
            quantities,
        };
        let p = spec.n_outputs();
        let mut batch = backend.create_batch(&spec)?;
        // Control chunk: the ACS period, or the feedback period when it is shorter.
        let mut chunk = self.control_steps;
        let mut fb_steps = vec![0usize; b];
        for (c, case) in cases.iter().enumerate() {
            if case.compensation == Compensation::NavbaseFeedback {
                let s = (1.0 / (case.feedback_rate_hz * self.dt)).round() as usize;
                let s = s.max(1);
                if (s as f64 * self.dt * case.feedback_rate_hz - 1.0).abs() > 1e-9
                    || (!self.control_steps.is_multiple_of(s)
                        && !s.is_multiple_of(self.control_steps))
                {
                    return Err(Error::input(
                        "mmc.feedback_rate_hz",
                        format!(
                            "{} Hz is not a whole number of steps of {} s that divides or is divided by the ACS period",
                            case.feedback_rate_hz, self.dt
                        ),
                    ));
                }
                fb_steps[c] = s;
                chunk = chunk.min(s);
            }
        }
        let mut meters: Vec<Vec<JitterMeter>> = (0..b)
            .map(|_| {
                (0..axes)
                    .map(|_| JitterMeter::new(self.dt, &self.windows))
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<_>>()?;
        if self.settle_steps == 0 {
            for mc in meters.iter_mut() {
                for mt in mc.iter_mut() {
                    mt.push(0.0);
                }
            }
        }
        let settle = self.settle_steps;
        let mut bank = AcsBank::new(&self.acs.discrete, b);
        let mut gyro = vec![0.0; b * 3];
        let mut torque = vec![0.0; b * 3];
        let lags: Vec<LagFilter> = cases
            .iter()
            .map(|c| LagFilter::new(c.lag_rate, self.dt))
            .collect();
        let mut fb_cmd = vec![0.0; b * axes];
        let mut fb_applied = vec![0.0; b * axes];
        let mut histories: Vec<Option<HistoryRecorder>> = (0..b)
            .map(|c| history_every.map(|e| HistoryRecorder::new(self, &cases[c], e)))
            .collect();
        let steps = self.steps;
        let rows = &self.rows;
        let control_steps = self.control_steps;
        let last_gimbal = std::cell::RefCell::new(vec![0.0; b * axes]);
        run_closed_loop(
            batch.as_mut(),
            steps,
            chunk,
            |step0, k, buf| self.fill_disturbances(b, step0, k, buf),
            |step0, y, buf| {
                let k1 = buf.len() / (b * n_in);
                if step0 % control_steps == 0 {
                    for c in 0..b {
                        gyro[c * 3..c * 3 + 3].copy_from_slice(&y[c * p + axes..c * p + axes + 3]);
                    }
                    bank.step(&gyro, &mut torque);
                }
                for c in 0..b {
                    for s in 0..k1 {
                        for a in 0..3 {
                            buf[(c * k1 + s) * n_in + rows.wheel[a]] += torque[c * 3 + a];
                        }
                    }
                    match cases[c].compensation {
                        Compensation::None => {}
                        Compensation::Mmc => {
                            let pr = predicted[c].as_ref().expect("predicted");
                            for s in 0..k1 {
                                for a in 0..axes {
                                    buf[(c * k1 + s) * n_in + rows.gimbal_torque[a]] +=
                                        pr.applied[(step0 + s) * axes + a];
                                }
                            }
                            for a in 0..axes {
                                last_gimbal.borrow_mut()[c * axes + a] =
                                    pr.applied[(step0 + k1 - 1) * axes + a];
                            }
                        }
                        Compensation::NavbaseFeedback => {
                            if step0 % fb_steps[c] == 0 {
                                for a in 0..axes {
                                    let acc = y[c * p + axes + 3 + a];
                                    fb_cmd[c * axes + a] = -self.mirror_inertia[a]
                                        * cases[c].assumed_inertia_factor
                                        * acc;
                                }
                            }
                            for a in 0..axes {
                                let r = fb_cmd[c * axes + a];
                                let mut ta = fb_applied[c * axes + a];
                                for s in 0..k1 {
                                    if s > 0 {
                                        ta = lags[c].step(ta, r, r);
                                    }
                                    buf[(c * k1 + s) * n_in + rows.gimbal_torque[a]] += ta;
                                }
                                fb_applied[c * axes + a] = ta;
                                last_gimbal.borrow_mut()[c * axes + a] = ta;
                            }
                        }
                    }
                }
                Ok(())
            },
            &mut |step0: usize, k: usize, o: &[f64]| -> Result<()> {
                for c in 0..b {
                    for s in 0..k {
                        if step0 + s + 1 < settle {
                            continue;
                        }
                        let row = &o[(c * k + s) * p..(c * k + s + 1) * p];
                        for a in 0..axes {
                            meters[c][a].push(row[a]);
                        }
                        if let Some(h) = histories[c].as_mut() {
                            h.record(
                                step0 + s + 1,
                                row,
                                predicted[c].as_ref(),
                                axes,
                                &last_gimbal.borrow()[c * axes..(c + 1) * axes],
                            );
                        }
                    }
                }
                Ok(())
            },
            |_| {},
        )?;
        Ok((0..b)
            .map(|c| CaseOutcome {
                jitter: meters[c]
                    .iter()
                    .map(|mt| {
                        mt.finish()
                            .into_iter()
                            .map(|w| w.scaled(ARCSEC_PER_RAD))
                            .collect()
                    })
                    .collect(),
                history: histories[c].take().map(|h| h.history),
            })
            .collect())
    }
}

#[derive(Debug, Clone)]
struct Predicted {
    a_pred: Vec<f64>,
    cmd: Vec<f64>,
    applied: Vec<f64>,
}

struct HistoryRecorder {
    history: CaseHistory,
    dt: f64,
}

impl HistoryRecorder {
    fn new(study: &Study, case: &CaseSpec, every: usize) -> Self {
        let mut channels = Vec::new();
        let names: Vec<String> = study
            .rows
            .axis_names
            .iter()
            .map(|n| n.rsplit('_').next().unwrap_or(n).to_string())
            .collect();
        for n in &names {
            channels.push((format!("los_{n}"), "arcsec".to_string(), Vec::new()));
        }
        for n in &names {
            channels.push((format!("base_{n}"), "arcsec".to_string(), Vec::new()));
        }
        for n in &names {
            channels.push((format!("gimbal_{n}"), "arcsec".to_string(), Vec::new()));
        }
        if case.compensation != Compensation::None {
            for n in &names {
                channels.push((format!("tau_applied_{n}"), "N*m".to_string(), Vec::new()));
            }
        }
        if case.compensation == Compensation::Mmc {
            for n in &names {
                channels.push((format!("a_pred_{n}"), "rad/s^2".to_string(), Vec::new()));
            }
            for n in &names {
                channels.push((format!("tau_cmd_{n}"), "N*m".to_string(), Vec::new()));
            }
        }
        let mut h = HistoryRecorder {
            history: CaseHistory {
                every: every.max(1),
                t: Vec::new(),
                channels,
            },
            dt: study.dt,
        };
        h.history.t.push(0.0);
        for ch in h.history.channels.iter_mut() {
            ch.2.push(0.0);
        }
        h
    }

    fn record(
        &mut self,
        step: usize,
        row: &[f64],
        pred: Option<&Predicted>,
        axes: usize,
        gimbal: &[f64],
    ) {
        if !step.is_multiple_of(self.history.every) {
            return;
        }
        self.history.t.push(step as f64 * self.dt);
        let mut k = 0;
        let mut push = |h: &mut CaseHistory, v: f64| {
            h.channels[k].2.push(v);
            k += 1;
        };
        for &v in &row[..axes] {
            push(&mut self.history, v * ARCSEC_PER_RAD);
        }
        let base0 = axes + 3 + axes;
        for a in 0..axes {
            push(&mut self.history, row[base0 + a] * ARCSEC_PER_RAD);
        }
        for a in 0..axes {
            push(&mut self.history, row[base0 + axes + a] * ARCSEC_PER_RAD);
        }
        if self.history.channels.len() > 3 * axes {
            match pred {
                Some(p) => {
                    for a in 0..axes {
                        push(&mut self.history, p.applied[step * axes + a]);
                    }
                    for a in 0..axes {
                        push(&mut self.history, p.a_pred[step * axes + a]);
                    }
                    for a in 0..axes {
                        push(&mut self.history, p.cmd[step * axes + a]);
                    }
                }
                None => {
                    for &g in gimbal.iter().take(axes) {
                        push(&mut self.history, g);
                    }
                }
            }
        }
    }
}

/// Builds the study and the scenario's own case from a scenario file.
pub fn from_scenario(
    sc: &crate::scenario::Scenario,
    path: &std::path::Path,
) -> Result<(Study, CaseSpec)> {
    let place = path.display().to_string();
    let loaded = crate::io::model_files::load_model(&sc.model_path(path))?;
    let truth = loaded.model;
    let rows = Rows::resolve(&truth, &sc.bindings, &place)?;
    let axes = rows.los.len();
    // Baseline mirror inertias from the model metadata.
    let mut mirror_inertia = Vec::with_capacity(axes);
    for key in &sc.bindings.mirror_inertia_keys {
        let v = loaded
            .metadata
            .get(key)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| {
                Error::input(
                    format!("{place}: bindings.mirror_inertia_keys"),
                    format!("the model's metadata has no number `{key}` (the baseline mirror inertia, kg m^2)"),
                )
            })?;
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::input(
                format!("{place}: bindings.mirror_inertia_keys"),
                format!("`{key}` = {v} must be > 0"),
            ));
        }
        mirror_inertia.push(v);
    }
    // The gimbal mode of each axis: the omega = 0 mode that turns its gimbal angle.
    let mut gimbal_mode = Vec::with_capacity(axes);
    for a in 0..axes {
        let r = rows.gimbal_angle[a];
        let g = (0..truth.n_modes())
            .filter(|&i| truth.omega[i] == 0.0 && truth.phi_out[(r, i)] != 0.0)
            .max_by(|&x, &y| {
                truth.phi_out[(r, x)]
                    .abs()
                    .total_cmp(&truth.phi_out[(r, y)].abs())
            })
            .ok_or_else(|| {
                Error::input(
                    format!("{place}: bindings.gimbal_angle"),
                    format!(
                        "no omega = 0 mode moves `{}`: the model has no gimbal mode for it",
                        sc.bindings.gimbal_angle[a]
                    ),
                )
            })?;
        gimbal_mode.push(g);
    }
    // Locked in the predictor: gimbal modes, i.e. omega = 0 modes that do not move the spacecraft
    // (zero at every gyro), listed in the metadata as `gimbal_modes` where the model says so.
    let mut locked: Vec<usize> = (0..truth.n_modes())
        .filter(|&i| {
            truth.omega[i] == 0.0 && rows.gyro.iter().all(|&g| truth.phi_out[(g, i)] == 0.0)
        })
        .filter(|&i| {
            // keep rigid translations (zero at rotational gyros too) only if they move nothing we use
            gimbal_mode.contains(&i) || rows.base.iter().all(|&b| truth.phi_out[(b, i)] == 0.0)
        })
        .collect();
    if let Some(list) = loaded
        .metadata
        .get("gimbal_modes")
        .and_then(|v| v.as_array())
    {
        for v in list {
            if let Some(i) = v.as_integer() {
                if i >= 1 && (i as usize) <= truth.n_modes() && !locked.contains(&(i as usize - 1))
                {
                    locked.push(i as usize - 1);
                }
            }
        }
    }
    for g in &gimbal_mode {
        if !locked.contains(g) {
            locked.push(*g);
        }
    }
    locked.sort_unstable();
    let settle_steps = ((sc.settle / sc.dt) * (1.0 + 1e-12)).floor() as usize;
    let steps = ((sc.duration / sc.dt) * (1.0 + 1e-12)).floor() as usize + settle_steps;
    let mut disturbances: Vec<(usize, Vec<f64>)> = Vec::new();
    let base_dir = path.parent().unwrap_or(std::path::Path::new("."));
    for (i, d) in sc.disturbances.iter().enumerate() {
        let field = format!("{place}: disturbances[{i}]");
        let row = truth.input_index(&d.input).ok_or_else(|| {
            Error::input(
                format!("{field}.input"),
                format!(
                    "`{}` is not an input DOF of model `{}`",
                    d.input, truth.name
                ),
            )
        })?;
        let dist = d.profile.build(base_dir, &format!("{field}.profile"))?;
        let samples = crate::disturbance::sample_step_average(dist.as_ref(), sc.dt, steps + 1);
        match disturbances.iter_mut().find(|(r, _)| *r == row) {
            Some((_, s)) => s.iter_mut().zip(&samples).for_each(|(a, b)| *a += b),
            None => disturbances.push((row, samples)),
        }
    }
    let plant = crate::acs::AcsPlant::from_model(
        &truth,
        [
            &sc.bindings.gyro[0],
            &sc.bindings.gyro[1],
            &sc.bindings.gyro[2],
        ],
        [
            &sc.bindings.wheel[0],
            &sc.bindings.wheel[1],
            &sc.bindings.wheel[2],
        ],
        5.0,
        &place,
    )?;
    let acs = AcsDesign::new(&sc.acs, Some(plant.inertia), &place)?;
    acs.require_stable(&plant.flex, &place)?;
    let control_steps = sc.acs.steps_per_sample(sc.dt, &place)?;
    let m = &sc.mmc;
    let (pmodes, factors) = match m.compensation {
        Compensation::Mmc => predictor_modes(
            &truth,
            &m.predictor_modes,
            &m.predictor_frequency_errors,
            &place,
        )?,
        _ => (Vec::new(), BTreeMap::new()),
    };
    let case = CaseSpec {
        compensation: m.compensation,
        predictor_modes: pmodes,
        predictor_frequency_factor: factors,
        predictor_damping: m.predictor_damping,
        truth_damping: m.truth_damping,
        lag_rate: if m.lag { Some(m.lag_rate) } else { None },
        inertia_factor: m.inertia_factor,
        assumed_inertia_factor: m.assumed_inertia_factor.unwrap_or(m.inertia_factor),
        feedback_rate_hz: m.feedback_rate_hz,
        truth_frequency_factor: BTreeMap::new(),
        truth_mode_damping: BTreeMap::new(),
        predictor_mode_damping: BTreeMap::new(),
    };
    Ok((
        Study {
            name: if sc.name.is_empty() {
                place.clone()
            } else {
                sc.name.clone()
            },
            truth,
            dt: sc.dt,
            steps,
            settle_steps,
            windows: sc.windows.clone(),
            disturbances,
            acs,
            control_steps,
            rows,
            mirror_inertia,
            gimbal_mode,
            locked,
        },
        case,
    ))
}
