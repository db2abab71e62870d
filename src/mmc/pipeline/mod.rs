//! The MMC study pipeline: predictor -> command -> lag -> truth -> jitter, with the ACS closed
//! at its sample rate in both models, for a batch of cases at once, streamed one control
//! chunk at a time.
//!
//! 1. **Predictor** (`predictor.rs`): the selected modes of the truth model with the gimbals
//!    locked (gimbal modes removed), optional frequency and damping errors, the ACS, and the
//!    disturbances; it gives the predicted base angular acceleration `a_pred` of each
//!    compensated axis. Cases that share a predictor mode set are one batch.
//! 2. **Command** (`feedforward.rs`): `tau_cmd = -J_assumed * a_pred` per axis, sampled so that
//!    the straight lines between samples deliver each step's exact impulse
//!    ([`super::command`]; the `tau_cmd` history holds these corrected samples).
//! 3. **Lag** (`feedforward.rs`): `Ta' = a (Tr - Ta)` ([`super::lag::LagFilter`]), or none; its
//!    samples corrected the same way from the lag's exact step integrals.
//! 4. **Truth** (`truth.rs`): every mode, the disturbances, the ACS, and the applied torque at
//!    the gimbal DOFs: the gimbal mode turns the mirror relative to its base (`J r'' = tau`)
//!    and the reaction `-tau` on the mount disturbs the platform. LOS = base + r. Every truth
//!    case of a call is one batch, so a sweep costs one pass over the record.
//! 5. **Jitter**: each LOS sample of the record goes into a streaming [`JitterMeter`].
//!
//! The NAVBASE feedback alternative replaces 1-3 by the measured NAVBASE angular
//! acceleration of the truth run, sampled at `feedback_rate_hz`, through the lag.
//!
//! ## Lockstep streaming
//! The predictor does not see the truth, so it runs ahead: before the truth chunk of steps
//! `s0 .. s0 + k` (input samples `s0 ..= s0 + k`), every predictor has produced its samples
//! through `s0 + k + 2` (each impulse correction needs the next sample) and the command and lag
//! stages have turned them into applied torques; then the truth chunk runs, its LOS samples go
//! to the jitter meters and its history rows to the sink, and every sample before `s0 + k` is
//! dropped. Nothing whose length is the number of steps is kept: a case holds its modal
//! states, a few chunks of feed-forward samples and its jitter meters.
//!
//! The arithmetic is that of the whole-record computation, in the same order, so the results
//! are bit-identical to it (tests in `feedforward.rs`, `mmc::command`, `mmc::lag`).

mod build;
mod feedforward;
mod history;
mod identified;
mod predictor;
mod rows;
mod truth;

use std::collections::BTreeMap;

use crate::acs::AcsDesign;
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::jitter::{JitterMeter, WindowJitter};
use crate::model::{row_major, ModalModel, ModeSelection};
use crate::scenario::{Compensation, FrequencyError};
use crate::ARCSEC_PER_RAD;

pub use build::{
    acs_design, from_scenario, from_scenario_deferred, jitter_json, jitter_table, run_cases,
};
pub use history::{CaseHistory, HistoryCollector, HistorySink};
pub use identified::{is_unstable_predictor, IdentificationPlan};
pub use rows::{Needs, OutputMap, Rows};

use feedforward::FeedForward;
use predictor::PredictorStage;
use truth::TruthStage;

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
    /// The same without the reaction wheels' share (empty without wheels): the base of a case
    /// that runs the wheels at its own speeds ([`CaseSpec::wheel_speed_rpm`]).
    pub wheel_free_disturbances: Vec<(usize, Vec<f64>)>,
    /// The scenario's wheels, in `[[wheels]]` order, with their input-row bindings.
    pub wheels: Vec<StudyWheel>,
    /// The ACS design (discrete controller inside); `None` when the scenario turns it off
    /// (`[acs] enabled = false`: a model without rigid-body control DOFs).
    pub acs: Option<AcsDesign>,
    /// Steps per ACS sample (the streaming chunk when there is no ACS).
    pub control_steps: usize,
    /// Resolved DOF rows.
    pub rows: Rows,
    /// Baseline mirror inertia per compensated axis, kg m^2.
    pub mirror_inertia: Vec<f64>,
    /// The gimbal mode (0-based) of each compensated axis.
    pub gimbal_mode: Vec<usize>,
    /// Every mode locked out of the predictor (the gimbal modes).
    pub locked: Vec<usize>,
    /// The identification experiment of `[mmc] predictor = "identified"` (`None`: the
    /// finite-element predictor); [`Study::identified_predictor`] runs it on a case's truth.
    pub identification: Option<IdentificationPlan>,
}

/// A scenario wheel as a study keeps it, for cases that set their own wheel speeds.
pub struct StudyWheel {
    /// The wheel as the scenario builds it (phases drawn, its own speed profile).
    pub wheel: std::sync::Arc<crate::disturbance::Wheel>,
    /// `(input row, weights of the six loads)` of every bound DOF, in binding order.
    pub bindings: Vec<(usize, [f64; 6])>,
}

/// The backend of each stage: the truth (every mode, every case) and the predictors (a few
/// modes). An f32 truth keeps its predictor in f64: the free gimbal mode integrates the
/// predicted acceleration twice, so f32 rounding of `a_pred` grows like t^2 in the line of
/// sight (measured: 1e-3 of the AMSU LOS range after 12 s, 1.3e-5 with an f64 predictor).
#[derive(Clone, Copy)]
pub struct StageBackends<'a> {
    /// Integrates the truth batch.
    pub truth: &'a dyn Backend,
    /// Integrates the predictor batches.
    pub predictor: &'a dyn Backend,
}

impl<'a> StageBackends<'a> {
    /// One backend for both stages.
    pub fn uniform(backend: &'a dyn Backend) -> Self {
        Self {
            truth: backend,
            predictor: backend,
        }
    }

    /// The truth's backend, and the predictors' where it is another one.
    pub fn new(truth: &'a dyn Backend, predictor: Option<&'a dyn Backend>) -> Self {
        Self {
            truth,
            predictor: predictor.unwrap_or(truth),
        }
    }
}

/// Hands a predictor sample (`[member][axis]`) to the feed-forward stages of its group's cases.
fn feed(
    members: &[usize],
    sample: &predictor::PredictedSample,
    ff: &mut [Option<FeedForward>],
    axes: usize,
) {
    for (k, &c) in members.iter().enumerate() {
        let f = ff[c]
            .as_mut()
            .expect("a predictor group holds MMC cases only");
        f.push(
            &sample.acc[k * axes..(k + 1) * axes],
            &sample.vel[k * axes..(k + 1) * axes],
        );
    }
}

impl<'a, B: Backend> From<&'a B> for StageBackends<'a> {
    fn from(b: &'a B) -> Self {
        StageBackends::uniform(b)
    }
}

impl<'a> From<&'a dyn Backend> for StageBackends<'a> {
    fn from(b: &'a dyn Backend) -> Self {
        StageBackends::uniform(b)
    }
}

/// The backend the predictor stages need beside `truth` ([`StageBackends`]): `None` when the
/// truth's own will do (f64), else the fast CPU backend in f64 with `threads` workers (the
/// predictors are a few modes).
pub fn predictor_backend_for(
    truth: &dyn Backend,
    threads: Option<usize>,
) -> Option<Box<dyn Backend>> {
    (truth.info().precision == crate::backend::Precision::F32).then(|| {
        Box::new(crate::backend::CpuBackend::new(
            crate::backend::Precision::F64,
            threads,
        )) as Box<dyn Backend>
    })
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
    /// knowledge error. Shared (`Arc`): a Monte Carlo's map holds every flexible mode, and a
    /// case, its uncompensated twin and the batch's copy of the case would each hold one.
    pub truth_frequency_factor: std::sync::Arc<BTreeMap<usize, f64>>,
    /// Damping of individual truth modes, overriding `truth_damping` for them.
    pub truth_mode_damping: BTreeMap<usize, f64>,
    /// Damping of individual predictor modes, overriding `predictor_damping` for them.
    pub predictor_mode_damping: BTreeMap<usize, f64>,
    /// An identified predictor (issue 13, section 2) on the truth's DOFs, replacing the
    /// truth's selected modes: its own frequencies, damping and shapes
    /// ([`crate::identify::experiment::predictor_model`]); the frequency and damping fields
    /// above do not apply to it. `None`: the finite-element predictor.
    pub identified: Option<std::sync::Arc<ModalModel>>,
    /// Constant reaction-wheel speeds of this case, rpm, replacing the scenario's profiles:
    /// `(wheel index, or None for every wheel, rpm)`, applied in order. Its loads are
    /// generated a chunk at a time, so the cases of a wheel-speed sweep share one batch
    /// (docs/wheels.md). Empty: the study's own disturbances. Not for MMC cases (the
    /// predictor runs on the study's disturbances).
    pub wheel_speed_rpm: Vec<(Option<usize>, f64)>,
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
            truth_frequency_factor: Default::default(),
            truth_mode_damping: BTreeMap::new(),
            predictor_mode_damping: BTreeMap::new(),
            identified: None,
            wheel_speed_rpm: Vec::new(),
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

/// The outcome of one case.
#[derive(Debug, Clone)]
pub struct CaseOutcome {
    /// Jitter of each compensated axis's LOS, `[axis][window]`, arcsec.
    pub jitter: Vec<Vec<WindowJitter>>,
    /// Histories, if asked for (with [`Study::run`]).
    pub history: Option<CaseHistory>,
}

impl Study {
    /// Number of compensated axes.
    pub fn n_axes(&self) -> usize {
        self.rows.los.len()
    }

    /// Host memory one case needs in a batch, bytes (an upper estimate, for sizing batches):
    /// its truth modes in the backend (frequencies, damping, 10 step coefficients and 2
    /// states per mode; 160 bytes a mode covers every CPU backend's layout), its own mode
    /// shapes (when a study varies the mirror inertia), one chunk of inputs and outputs, the
    /// feed-forward samples of a few chunks and the jitter meters.
    pub fn bytes_per_case(&self) -> u64 {
        let m = &self.truth;
        let (n, n_in) = (m.n_modes() as u64, m.inputs.len() as u64);
        let axes = self.n_axes() as u64;
        let p = axes * 4 + 3;
        let chunk = self.control_steps as u64;
        let modes = 160 * n;
        let shapes = 8 * (n_in + p) * n;
        let buffers = 8 * ((chunk + 1) * n_in + chunk * p);
        let feedforward = 8 * 3 * axes * (3 * chunk + 8);
        let meters = axes
            * crate::jitter::JitterMeter::memory_bound_bytes(self.dt, &self.windows).unwrap_or(0);
        modes + shapes + buffers + feedforward + meters
    }

    /// Frequencies (rad/s) and damping of the truth modes of `case`.
    fn truth_modes(&self, case: &CaseSpec) -> (Vec<f64>, Vec<f64>) {
        let m = &self.truth;
        let mut omega = m.omega.clone();
        for (&i, &f) in case.truth_frequency_factor.iter() {
            omega[i] *= f;
        }
        let mut zeta = match case.truth_damping {
            Some(z) => vec![z; m.n_modes()],
            None => m.zeta.clone(),
        };
        for (&i, &z) in &case.truth_mode_damping {
            zeta[i] = z;
        }
        (omega, zeta)
    }

    /// The truth's mode shapes of `case`, row-major `[row][mode]` (inputs, outputs): the gimbal
    /// mode is normalised to the mirror inertia, so a factor `k` scales its shapes by `1/sqrt(k)`.
    fn truth_shapes(&self, case: &CaseSpec) -> (Vec<f64>, Vec<f64>) {
        let m = &self.truth;
        let mut phi_in = row_major(&m.phi_in);
        let mut phi_out = row_major(&m.phi_out);
        let n = m.n_modes();
        if case.inertia_factor != 1.0 {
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
        (phi_in, phi_out)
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
        let (omega, zeta) = self.truth_modes(case);
        let (phi_in, phi_out) = self.truth_shapes(case);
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
    /// modes (0-based truth indices; for an identified predictor, its own model and modes);
    /// `None` unless the case uses MMC.
    pub fn predictor_model(&self, case: &CaseSpec) -> Result<Option<(ModalModel, Vec<usize>)>> {
        if case.compensation != Compensation::Mmc {
            return Ok(None);
        }
        if let Some(id) = &case.identified {
            return Ok(Some(((**id).clone(), (0..id.n_modes()).collect())));
        }
        let modes = self.predictor_set(case)?;
        let mut model = self.truth.subset(&modes);
        for (k, &i) in modes.iter().enumerate() {
            (model.omega[k], model.zeta[k]) = self.predictor_mode(case, i);
        }
        Ok(Some((model, modes)))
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

    /// The disturbance samples `case` is driven by over steps `step0 ..= step0 + k`,
    /// `[k + 1][n_in]`: what the truth stage gets for it (one case of
    /// `fill_case_disturbances`), so a test can compare a batched wheel speed's loads with
    /// a build at that speed.
    pub fn case_disturbances(&self, case: &CaseSpec, step0: usize, k: usize) -> Vec<f64> {
        let mut buf = vec![0.0; (k + 1) * self.truth.inputs.len()];
        self.fill_case_disturbances(std::slice::from_ref(case), step0, k, &mut buf);
        buf
    }

    /// Adds the disturbance samples of steps `step0 ..= step0 + k` of every case into `buf`
    /// (`[case][k+1][n_in]`), zeroing it first: the study's samples, or for a case with its
    /// own wheel speeds the wheel-free samples plus its wheels' loads, generated here (one
    /// chunk at a time: no `[case][steps]` array). The sums run in the order the study's
    /// samples were summed in, so a case at a wheel's own speed gets the same bits.
    fn fill_case_disturbances(&self, cases: &[CaseSpec], step0: usize, k: usize, buf: &mut [f64]) {
        use rayon::prelude::*;
        if cases.iter().all(|c| c.wheel_speed_rpm.is_empty()) {
            return self.fill_disturbances(cases.len(), step0, k, buf);
        }
        let n_in = self.truth.inputs.len();
        buf.par_chunks_mut((k + 1) * n_in)
            .zip(cases.par_iter())
            .for_each(|(cb, case)| {
                cb.fill(0.0);
                let own = !case.wheel_speed_rpm.is_empty();
                let base = if own {
                    &self.wheel_free_disturbances
                } else {
                    &self.disturbances
                };
                for (r, samples) in base {
                    for s in 0..=k {
                        cb[s * n_in + r] += samples[step0 + s];
                    }
                }
                if !own {
                    return;
                }
                for (sw, wheel) in self.wheels.iter().zip(self.case_wheels(case)) {
                    for (row, weights) in &sw.bindings {
                        let load = crate::disturbance::WheelLoad::new(wheel.clone(), *weights, "");
                        for s in 0..=k {
                            cb[s * n_in + row] +=
                                crate::disturbance::step_average(&load, self.dt, step0 + s);
                        }
                    }
                }
            });
    }

    /// The study's wheels with `case`'s speeds applied.
    fn case_wheels(&self, case: &CaseSpec) -> Vec<std::sync::Arc<crate::disturbance::Wheel>> {
        let mut wheels: Vec<_> = self.wheels.iter().map(|w| w.wheel.clone()).collect();
        for &(which, rpm) in &case.wheel_speed_rpm {
            for (i, w) in wheels.iter_mut().enumerate() {
                if which.is_none() || which == Some(i) {
                    *w = std::sync::Arc::new(w.at_constant_speed(rpm));
                }
            }
        }
        wheels
    }

    /// Whether the study's bindings serve `case`'s compensation (a study built from an
    /// uncompensated scenario has no gimbal or mirror bindings).
    fn check_supported(&self, case: &CaseSpec) -> Result<()> {
        let r = &self.rows;
        let missing = match case.compensation {
            Compensation::None => None,
            _ if r.gimbal_torque.is_empty() || self.mirror_inertia.is_empty() => {
                Some("gimbal torque and mirror inertia bindings")
            }
            Compensation::Mmc if r.base.is_empty() => Some("base bindings"),
            Compensation::NavbaseFeedback if r.sensor.is_empty() => {
                Some("feedback sensor bindings")
            }
            _ => None,
        };
        if !case.wheel_speed_rpm.is_empty() {
            let problem = if self.wheels.is_empty() {
                Some("needs [[wheels]], which this study's scenario has none of")
            } else if case.compensation == Compensation::Mmc {
                // The predictor (predictor.rs) runs on the study's shared disturbances.
                Some("cannot be an MMC case's own: its predictor runs on the study's disturbances (give it its own study build)")
            } else {
                None
            };
            if let Some(what) = problem {
                return Err(Error::input("wheel_speed_rpm", what));
            }
        }
        match missing {
            Some(what) => Err(Error::input(
                "mmc.compensation",
                format!(
                    "a {:?} case needs {what}, which this study's scenario does not resolve",
                    case.compensation
                ),
            )),
            None => Ok(()),
        }
    }

    /// The predictor mode set of an MMC case: its modes without the locked (gimbal) ones.
    fn predictor_set(&self, case: &CaseSpec) -> Result<Vec<usize>> {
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
        Ok(modes)
    }

    /// Runs every case on the stages' backends (one backend converts into both stages; give
    /// an f32 truth an f64 predictor, see [`StageBackends`]), keeping histories every `history_every` steps in memory
    /// if asked: for short records and tests. [`run_streaming`](Self::run_streaming) streams
    /// them instead.
    pub fn run<'a>(
        &self,
        backends: impl Into<StageBackends<'a>>,
        cases: &[CaseSpec],
        history_every: Option<usize>,
    ) -> Result<Vec<CaseOutcome>> {
        let backends = backends.into();
        let mut collector = history_every.map(HistoryCollector::new);
        let sink = history_every
            .zip(collector.as_mut())
            .map(|(every, c)| (every, c as &mut dyn HistorySink));
        let jitter = self.run_streaming(backends, cases, sink, &mut |_| Ok(()))?;
        let mut histories = collector.map(|c| c.cases.into_iter());
        Ok(jitter
            .into_iter()
            .map(|jitter| CaseOutcome {
                jitter,
                history: histories.as_mut().and_then(|h| h.next()),
            })
            .collect())
    }

    /// Runs every case in lockstep (module docs) and returns the jitter of each case,
    /// `[case][axis][window]` (arcsec); history rows every `every` steps go to the sink if
    /// one is given, and `progress(steps_done)` is called after every chunk (an error it returns
    /// stops the run and is returned: an interruption).
    pub fn run_streaming(
        &self,
        backends: StageBackends<'_>,
        cases: &[CaseSpec],
        mut history: Option<(usize, &mut dyn HistorySink)>,
        progress: &mut dyn FnMut(usize) -> Result<()>,
    ) -> Result<Vec<Vec<Vec<WindowJitter>>>> {
        for case in cases {
            self.check_supported(case)?;
        }
        let mut predictors = self.predictor_stages(backends.predictor, cases)?;
        let mut ff = self.feedforward_stages(cases, &mut predictors)?;
        let mut truth = TruthStage::new(self, backends.truth, cases, history.is_some())?;
        let mut meters = self.meters(cases.len())?;
        if let Some((every, sink)) = history.as_mut() {
            if *every == 0 {
                return Err(Error::input("--history-every", "must be at least 1"));
            }
            let channels: Vec<_> = cases
                .iter()
                .map(|c| history::channels(self, c.compensation))
                .collect();
            sink.begin(&channels)?;
        }
        let mut finished = false;
        while !truth.done() {
            let step0 = truth.step0();
            let k = truth.chunk.min(self.steps - step0);
            // The feed-forward through input sample step0 + k needs predictor samples through
            // step0 + k + 2.
            finished |=
                self.run_predictors_to(&mut predictors, &mut ff, (step0 + k + 2).min(self.steps))?;
            if step0 == 0 && self.settle_steps == 0 {
                if let Some((_, sink)) = history.as_mut() {
                    self.record_initial_row(*sink, cases, &ff)?;
                }
            }
            debug_assert!(ff.iter().flatten().all(|f| f.applied.end() > step0 + k));
            let (at, _) = truth.advance(self, cases, &ff)?;
            debug_assert_eq!(at, step0);
            // Read in place (no copy of the chunk): the meters and the sink borrow the stage.
            let out = truth.outputs();
            self.meter_chunk(&truth, &mut meters, step0, k, out);
            if let Some((every, sink)) = history.as_mut() {
                self.record_chunk(&truth, *every, *sink, cases, &ff, step0, k, out)?;
            }
            for f in ff.iter_mut().flatten() {
                f.drop_before(step0 + k);
            }
            progress(step0 + k)?;
            // A SIGINT/SIGTERM drops the batch here, within one truth chunk of the signal.
            crate::cancel::check()?;
        }
        debug_assert!(finished || predictors.is_empty());
        Ok(meters
            .iter()
            .map(|mc| {
                mc.iter()
                    .map(|mt| {
                        mt.finish()
                            .into_iter()
                            .map(|w| w.scaled(ARCSEC_PER_RAD))
                            .collect()
                    })
                    .collect()
            })
            .collect())
    }

    /// One predictor stage per predictor mode set of the MMC cases, with their first sample.
    fn predictor_stages(
        &self,
        backend: &dyn Backend,
        cases: &[CaseSpec],
    ) -> Result<Vec<(PredictorStage, predictor::PredictedSample)>> {
        // An identified predictor is its case's own model: a group of one (keyed by the
        // case), after the finite-element groups.
        let mut groups: BTreeMap<(Option<usize>, Vec<usize>), Vec<usize>> = BTreeMap::new();
        for (c, case) in cases.iter().enumerate() {
            if case.compensation == Compensation::Mmc {
                let key = match &case.identified {
                    Some(id) => (Some(c), (0..id.n_modes()).collect()),
                    None => (None, self.predictor_set(case)?),
                };
                groups.entry(key).or_default().push(c);
            }
        }
        groups
            .into_iter()
            .map(|((own, modes), members)| {
                let id = own.and_then(|c| cases[c].identified.as_deref());
                PredictorStage::new(self, backend, cases, &modes, members, id)
            })
            .collect()
    }

    /// The command and lag stages of every MMC case, fed the predictors' first samples.
    fn feedforward_stages(
        &self,
        cases: &[CaseSpec],
        predictors: &mut [(PredictorStage, predictor::PredictedSample)],
    ) -> Result<Vec<Option<FeedForward>>> {
        let axes = self.n_axes();
        let mut ff: Vec<Option<FeedForward>> = cases
            .iter()
            .map(|c| {
                (c.compensation == Compensation::Mmc).then(|| {
                    let j: Vec<f64> = self
                        .mirror_inertia
                        .iter()
                        .map(|m| m * c.assumed_inertia_factor)
                        .collect();
                    FeedForward::new(
                        &j,
                        crate::mmc::lag::LagFilter::new(c.lag_rate, self.dt),
                        self.dt,
                    )
                })
            })
            .collect();
        for (stage, first) in predictors.iter() {
            feed(&stage.members, first, &mut ff, axes);
        }
        Ok(ff)
    }

    /// Advances every predictor until it has produced sample `need` (or the record's end,
    /// where its cases' feed-forward is closed). Returns whether the predictors are done.
    fn run_predictors_to(
        &self,
        predictors: &mut [(PredictorStage, predictor::PredictedSample)],
        ff: &mut [Option<FeedForward>],
        need: usize,
    ) -> Result<bool> {
        let axes = self.n_axes();
        let mut all_done = true;
        for (stage, _) in predictors.iter_mut() {
            let at_end = |s: &PredictorStage| s.produced() == self.steps + 1;
            if at_end(stage) {
                continue;
            }
            while stage.produced() <= need {
                let members = stage.members.clone();
                stage.advance(self, |sample| {
                    feed(&members, sample, ff, axes);
                    Ok(())
                })?;
            }
            if at_end(stage) {
                for &c in &stage.members {
                    ff[c].as_mut().expect("an MMC case").finish()?;
                }
            } else {
                all_done = false;
            }
        }
        Ok(all_done)
    }

    /// A jitter meter per case and axis (the first sample is the state at rest unless the
    /// record starts after a settling time).
    fn meters(&self, n_cases: usize) -> Result<Vec<Vec<JitterMeter>>> {
        (0..n_cases)
            .map(|_| {
                (0..self.n_axes())
                    .map(|_| {
                        let mut m = JitterMeter::new(self.dt, &self.windows)?;
                        if self.settle_steps == 0 {
                            m.push(0.0);
                        }
                        Ok(m)
                    })
                    .collect::<Result<Vec<_>>>()
            })
            .collect()
    }

    /// The LOS samples of a truth chunk that lie in the record, into the meters: in
    /// parallel over cases (each meter gets its own samples in order on one thread, so
    /// the results do not depend on the threads).
    fn meter_chunk(
        &self,
        truth: &TruthStage,
        meters: &mut [Vec<JitterMeter>],
        step0: usize,
        k: usize,
        out: &[f64],
    ) {
        use rayon::prelude::*;
        let p = truth.map.len();
        let los = truth.map.range(truth::Out::Los);
        meters.par_iter_mut().enumerate().for_each(|(c, mc)| {
            for s in 0..k {
                if step0 + s + 1 < self.settle_steps {
                    continue;
                }
                let row = &out[(c * k + s) * p..(c * k + s + 1) * p];
                for (a, mt) in mc.iter_mut().enumerate() {
                    mt.push(row[los.start + a]);
                }
            }
        });
    }

    /// The history row at t = 0 when the record starts there: the structure at rest, the
    /// feed-forward's first samples.
    fn record_initial_row(
        &self,
        sink: &mut dyn HistorySink,
        cases: &[CaseSpec],
        ff: &[Option<FeedForward>],
    ) -> Result<()> {
        let axes = self.n_axes();
        let values: Vec<Vec<f64>> = cases
            .iter()
            .enumerate()
            .map(|(c, case)| {
                let n = history::channels(self, case.compensation).len();
                let mut v = vec![0.0; n];
                if let Some(f) = &ff[c] {
                    // tau_applied, a_pred, tau_cmd are the last 3 * axes channels.
                    for a in 0..axes {
                        v[n - 3 * axes + a] = f.applied.get(0, a);
                        v[n - 2 * axes + a] = f.a_pred.get(0, a);
                        v[n - axes + a] = f.cmd.get(0, a);
                    }
                }
                v
            })
            .collect();
        sink.record(0.0, &values)
    }

    /// The history rows of a truth chunk: every `every`-th step of the record.
    #[allow(clippy::too_many_arguments)]
    fn record_chunk(
        &self,
        truth: &TruthStage,
        every: usize,
        sink: &mut dyn HistorySink,
        cases: &[CaseSpec],
        ff: &[Option<FeedForward>],
        step0: usize,
        k: usize,
        out: &[f64],
    ) -> Result<()> {
        let p = truth.map.len();
        let axes = self.n_axes();
        let [los, base, gimbal] =
            [truth::Out::Los, truth::Out::Base, truth::Out::Gimbal].map(|o| truth.map.range(o));
        for s in 0..k {
            let step = step0 + s + 1;
            if step < self.settle_steps || !(step - self.settle_steps).is_multiple_of(every) {
                continue;
            }
            let values: Vec<Vec<f64>> = cases
                .iter()
                .enumerate()
                .map(|(c, case)| {
                    let row = &out[(c * k + s) * p..(c * k + s + 1) * p];
                    let mut v: Vec<f64> = [&los, &base, &gimbal]
                        .into_iter()
                        .flat_map(|r| row[r.clone()].iter().map(|x| x * ARCSEC_PER_RAD))
                        .collect();
                    match (case.compensation, &ff[c]) {
                        (Compensation::Mmc, Some(f)) => {
                            v.extend((0..axes).map(|a| f.applied.get(step, a)));
                            v.extend((0..axes).map(|a| f.a_pred.get(step, a)));
                            v.extend((0..axes).map(|a| f.cmd.get(step, a)));
                        }
                        (Compensation::NavbaseFeedback, _) => {
                            v.extend((0..axes).map(|a| truth.feedback_applied(c, s + 1, a, axes)));
                        }
                        _ => {}
                    }
                    v
                })
                .collect();
            sink.record(step as f64 * self.dt, &values)?;
        }
        Ok(())
    }
}
