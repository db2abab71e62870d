//! Stage 4, the truth: every mode, the disturbances, the ACS, and the applied torque at the
//! gimbal DOFs. The gimbal mode turns the mirror relative to its base (`J r'' = tau`) and the
//! reaction `-tau` on the mount disturbs the platform; LOS = base + r. The NAVBASE feedback
//! alternative closes its loop here, on the truth's own measured acceleration.

use std::ops::Range;

use crate::acs::AcsBank;
use crate::backend::{Backend, BatchSpec, Quantity, Shapes};
use crate::discretize::Hold;
use crate::error::{Error, Result};
use crate::mmc::lag::LagFilter;
use crate::scenario::Compensation;
use crate::sim::Chunked;

use super::feedforward::FeedForward;
use super::rows::OutputMap;
use super::{CaseSpec, Study};

/// The truth batch's output rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Out {
    /// Line of sight per axis: what the jitter is measured on.
    Los,
    /// Gyro angles: what the ACS reads.
    Gyro,
    /// Feedback sensor angular acceleration per axis (NAVBASE feedback).
    Sensor,
    /// Instrument base rotation per axis.
    Base,
    /// Gimbal angle per axis.
    Gimbal,
}

/// The truth of every case of a call, one batch.
pub(super) struct TruthStage {
    chunked: Chunked,
    /// The output rows by name.
    pub map: OutputMap<Out>,
    acs: Option<TruthAcs>,
    control_steps: usize,
    /// Steps per chunk: the ACS period, or the feedback period when that is shorter.
    pub chunk: usize,
    feedback: Feedback,
}

/// The NAVBASE feedback loops of the cases that use it.
struct Feedback {
    lags: Vec<LagFilter>,
    /// Steps per feedback sample, per case (0: no feedback).
    steps: Vec<usize>,
    /// Commanded and applied torque, `[case][axis]`.
    cmd: Vec<f64>,
    applied: Vec<f64>,
    /// The applied torque at every input sample of the latest chunk, `[case][sample][axis]`.
    trace: Vec<f64>,
    /// Input samples of the latest chunk.
    k1: usize,
}

impl TruthStage {
    /// Sets up the truth batch of `cases`; `histories`: the run records time histories
    /// (which read the base and gimbal-angle rows).
    pub fn new(
        study: &Study,
        backend: &dyn Backend,
        cases: &[CaseSpec],
        histories: bool,
    ) -> Result<Self> {
        let map = Self::output_map(study, cases, histories);
        let spec = Self::batch_spec(study, cases, &map);
        let (chunk, fb_steps) = Self::chunking(study, cases)?;
        let batch = backend.create_batch(&spec)?;
        let (b, axes) = (cases.len(), study.n_axes());
        Ok(Self {
            chunked: Chunked::new(batch, study.steps, chunk),
            map,
            acs: study.acs.as_ref().map(|a| TruthAcs {
                bank: AcsBank::new(&a.discrete, b),
                torque: vec![0.0; b * 3],
            }),
            control_steps: study.control_steps,
            chunk,
            feedback: Feedback {
                lags: cases
                    .iter()
                    .map(|c| LagFilter::new(c.lag_rate, study.dt))
                    .collect(),
                steps: fb_steps,
                cmd: vec![0.0; b * axes],
                applied: vec![0.0; b * axes],
                trace: vec![0.0; b * (chunk + 1) * axes],
                k1: 0,
            },
        })
    }

    /// The rows the run reads, and only those: each row costs one FMA a mode-step, and the
    /// rows are independent sums, so leaving one out changes no other row's bits. The LOS
    /// (the jitter) always; the gyros with an ACS; the feedback sensor only when a case flies
    /// NAVBASE feedback; the base and gimbal angle only for histories. (A study of MMC cases
    /// then has the bench's shape, 8 inputs and 5 rows, against 8 and 11 with every row:
    /// 21 FMA a mode-step instead of 29.)
    fn output_map(study: &Study, cases: &[CaseSpec], histories: bool) -> OutputMap<Out> {
        let r = &study.rows;
        let mut map = OutputMap::new();
        map.push(Out::Los, &r.los, Quantity::Displacement);
        if let Some(g) = r.gyro {
            map.push(Out::Gyro, &g, Quantity::Displacement);
        }
        if cases
            .iter()
            .any(|c| c.compensation == Compensation::NavbaseFeedback)
        {
            map.push(Out::Sensor, &r.sensor, Quantity::Acceleration);
        }
        if histories {
            map.push(Out::Base, &r.base, Quantity::Displacement).push(
                Out::Gimbal,
                &r.gimbal_angle,
                Quantity::Displacement,
            );
        }
        map
    }

    /// The batch: each case's frequencies and damping; the shapes shared unless a case
    /// changes the mirror inertia.
    fn batch_spec(study: &Study, cases: &[CaseSpec], map: &OutputMap<Out>) -> BatchSpec {
        let m = &study.truth;
        let (n, n_in, b) = (m.n_modes(), m.inputs.len(), cases.len());
        let mut omega = Vec::with_capacity(b * n);
        let mut zeta = Vec::with_capacity(b * n);
        for case in cases {
            let (w, z) = study.truth_modes(case);
            omega.extend(w);
            zeta.extend(z);
        }
        let per_case = cases.iter().any(|c| c.inertia_factor != 1.0);
        let shapes_of = |case: &CaseSpec| {
            let (pi, po) = study.truth_shapes(case);
            let mut out = Vec::with_capacity(map.rows.len() * n);
            for &r in &map.rows {
                out.extend_from_slice(&po[r * n..(r + 1) * n]);
            }
            (pi, out)
        };
        let (phi_in, phi_out) = if per_case {
            let (mut pi, mut po) = (Vec::new(), Vec::new());
            for case in cases {
                let (a, b) = shapes_of(case);
                pi.extend(a);
                po.extend(b);
            }
            (Shapes::PerCase(pi), Shapes::PerCase(po))
        } else {
            let (a, b) = shapes_of(&cases[0]);
            (Shapes::Shared(a), Shapes::Shared(b))
        };
        BatchSpec {
            dt: study.dt,
            hold: Hold::FirstOrder,
            n_cases: b,
            n_modes: n,
            n_inputs: n_in,
            omega,
            zeta,
            phi_in,
            phi_out,
            quantities: map.quantities.clone(),
        }
    }

    /// The chunk length and each case's feedback period in steps.
    fn chunking(study: &Study, cases: &[CaseSpec]) -> Result<(usize, Vec<usize>)> {
        let mut chunk = study.control_steps;
        let mut fb_steps = vec![0usize; cases.len()];
        for (c, case) in cases.iter().enumerate() {
            if case.compensation != Compensation::NavbaseFeedback {
                continue;
            }
            let s = ((1.0 / (case.feedback_rate_hz * study.dt)).round() as usize).max(1);
            if (s as f64 * study.dt * case.feedback_rate_hz - 1.0).abs() > 1e-9
                || (!study.control_steps.is_multiple_of(s)
                    && !s.is_multiple_of(study.control_steps))
            {
                return Err(Error::input(
                    "mmc.feedback_rate_hz",
                    format!(
                        "{} Hz is not a whole number of steps of {} s that divides or is divided by the ACS period",
                        case.feedback_rate_hz, study.dt
                    ),
                ));
            }
            fb_steps[c] = s;
            chunk = chunk.min(s);
        }
        Ok((chunk, fb_steps))
    }

    /// Steps done so far.
    pub fn step0(&self) -> usize {
        self.chunked.step0()
    }

    /// The outputs of the latest chunk, `[case][step][row]`.
    pub fn outputs(&self) -> &[f64] {
        self.chunked.outputs()
    }

    /// Whether the record is done.
    pub fn done(&self) -> bool {
        self.chunked.done()
    }

    /// The NAVBASE feedback torque applied at input sample `s` of the latest chunk.
    pub fn feedback_applied(&self, case: usize, s: usize, axis: usize, axes: usize) -> f64 {
        self.feedback.trace[(case * self.feedback.k1 + s) * axes + axis]
    }

    /// Advances one chunk. `ff[c]` holds the applied MMC torque of case `c` for every input
    /// sample of the chunk. Returns `(step0, outputs [case][step][row])`.
    pub fn advance(
        &mut self,
        study: &Study,
        cases: &[CaseSpec],
        ff: &[Option<FeedForward>],
    ) -> Result<(usize, &[f64])> {
        let b = cases.len();
        let p = self.map.len();
        let n_in = study.truth.inputs.len();
        let axes = study.n_axes();
        let gyro_at = self.map.range(Out::Gyro);
        let sensor_at = self.map.range(Out::Sensor);
        let (acs, control_steps, fb) = (&mut self.acs, self.control_steps, &mut self.feedback);
        self.chunked.advance(
            self.chunk,
            |step0, k, buf| study.fill_case_disturbances(cases, step0, k, buf),
            |step0, y, buf| {
                let k1 = buf.len() / (b * n_in);
                fb.k1 = k1;
                if let (Some(acs), Some(wheel)) = (acs.as_mut(), study.rows.wheel) {
                    acs.drive(step0, control_steps, y, p, gyro_at, wheel, n_in, k1, buf);
                }
                for (c, case) in cases.iter().enumerate() {
                    let gimbal = |buf: &mut [f64], s: usize, a: usize, v: f64| {
                        buf[(c * k1 + s) * n_in + study.rows.gimbal_torque[a]] += v;
                    };
                    match case.compensation {
                        Compensation::None => {}
                        Compensation::Mmc => {
                            let q = &ff[c]
                                .as_ref()
                                .expect("an MMC case has its feed-forward")
                                .applied;
                            for s in 0..k1 {
                                for a in 0..axes {
                                    gimbal(buf, s, a, q.get(step0 + s, a));
                                }
                            }
                        }
                        Compensation::NavbaseFeedback => {
                            fb.step(
                                study,
                                case,
                                c,
                                step0,
                                &y[c * p + sensor_at.start..c * p + sensor_at.end],
                                k1,
                                axes,
                            );
                            for s in 0..k1 {
                                for a in 0..axes {
                                    gimbal(buf, s, a, fb.trace[(c * k1 + s) * axes + a]);
                                }
                            }
                        }
                    }
                }
                Ok(())
            },
        )
    }
}

/// The ACS of every case in the truth: the bank and its held wheel torque.
struct TruthAcs {
    bank: AcsBank,
    /// The wheel torque held since the last control instant, `[case][3]`.
    torque: Vec<f64>,
}

impl TruthAcs {
    /// A sample at each control instant (from the gyro rows of `y`), then the wheel torque
    /// held over the chunk's `k1` input samples.
    #[allow(clippy::too_many_arguments)]
    fn drive(
        &mut self,
        step0: usize,
        control_steps: usize,
        y: &[f64],
        p: usize,
        gyro_at: Range<usize>,
        wheel: [usize; 3],
        n_in: usize,
        k1: usize,
        buf: &mut [f64],
    ) {
        let b = self.torque.len() / 3;
        if step0.is_multiple_of(control_steps) {
            let mut gyro = vec![0.0; b * 3];
            for c in 0..b {
                gyro[c * 3..c * 3 + 3]
                    .copy_from_slice(&y[c * p + gyro_at.start..c * p + gyro_at.end]);
            }
            self.bank.step(&gyro, &mut self.torque);
        }
        for c in 0..b {
            for s in 0..k1 {
                for a in 0..3 {
                    buf[(c * k1 + s) * n_in + wheel[a]] += self.torque[c * 3 + a];
                }
            }
        }
    }
}

impl Feedback {
    /// Case `c`'s feedback over a chunk of `k1` input samples: a new command at its sample
    /// instants from the measured acceleration `acc` (`[axis]`), through the lag, into the trace.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        study: &Study,
        case: &CaseSpec,
        c: usize,
        step0: usize,
        acc: &[f64],
        k1: usize,
        axes: usize,
    ) {
        if step0.is_multiple_of(self.steps[c]) {
            for (a, &acc) in acc.iter().enumerate().take(axes) {
                self.cmd[c * axes + a] =
                    -study.mirror_inertia[a] * case.assumed_inertia_factor * acc;
            }
        }
        for a in 0..axes {
            let r = self.cmd[c * axes + a];
            let mut ta = self.applied[c * axes + a];
            for s in 0..k1 {
                if s > 0 {
                    ta = self.lags[c].step(ta, r, r);
                }
                self.trace[(c * k1 + s) * axes + a] = ta;
            }
            self.applied[c * axes + a] = ta;
        }
    }
}
